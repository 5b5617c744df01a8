"""The refinement's tangent-plane step: exact on the plane, never worse on the sphere."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.tangent import tangent_basis
from tests.conftest import SHIPPED
from tests.friction.references import G, P, shipped


def test_the_tangent_basis_completes_a_direction():
    """(omega, B) is orthonormal."""
    omega = np.array([0.48, -0.6, 0.64])
    Q = np.column_stack([omega, tangent_basis(omega)])
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", SHIPPED)
def test_a_step_never_costs_more_than_its_start(name):
    """From a feasible direction, the step's V(w / |w|) is at most V there and is the exact cost."""
    model = FrictionModel(shipped(name), 0.5, G, margin=1.5, push=0.0)
    Mg2 = model.Mg**2
    stepped = 0
    for u in fibonacci_sphere(10):
        start = model.solve(u)
        if not start.feasible:
            continue
        w, value = model.tangent_step(u)
        assert w is not None and value <= start.cost / Mg2 * (1 + 1e-7)
        assert model.solve(w).cost == pytest.approx(value * Mg2, rel=1e-6)
        stepped += 1
    assert stepped >= 3


def test_with_pushes_a_step_is_exact_at_its_frozen_axes():
    """With pushes the step's axes are its start's: at the start it cannot cost more than there."""
    model = FrictionModel(shipped("egg"), 0.5, G, margin=1.5, push=P)
    for u in fibonacci_sphere(8):
        start = model.solve(u)
        if start.feasible:
            w, value = model.tangent_step(u)
            assert w is not None and value <= start.cost / model.Mg**2 * (1 + 1e-7)
