"""The reduced cone program: input checks, frictionless eliminations, the rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from tests.friction.references import (
    PLAIN,
    G,
    P,
    Reference,
    agreeing,
    random_grasp,
    shipped,
)


def test_bad_mu_is_refused():
    """Mu must be finite, >= 0, one value or one per contact."""
    grasp = random_grasp(np.random.default_rng(0))
    for bad in (-0.1, math.nan, [0.5, 0.5]):
        with pytest.raises(InputError):
            FrictionModel(grasp, bad, G, **PLAIN)


def test_frictionless_contacts_carry_no_tangential_force():
    """Contacts with mu = 0: zero tangential force, and the cost is exactly sum |f_i|^2.

    (A pseudo-inverse with its default cutoff once inverted a 2.4e-15 singular value here,
    letting frictionless contacts carry tangential force: 5.0018 vs 4.3827 N^2.)
    """
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(30):
        n = int(rng.integers(3, 6))
        grasp = random_grasp(rng, n)
        mu = rng.uniform(0.3, 1.0, n)
        mu[rng.choice(n, size=int(rng.integers(1, n)), replace=False)] = 0.0
        model = FrictionModel(grasp, mu, G, **PLAIN)
        ref = Reference(grasp, mu)
        for sol, value in agreeing(model, ref, fibonacci_sphere(40)):
            f = np.asarray(sol.forces)
            normals = np.asarray(grasp.contacts.normals)
            fn = -np.einsum("ij,ij->i", f, normals)
            ft = np.linalg.norm(f + fn[:, None] * normals, axis=1)
            Mg = grasp.weight(G)
            assert (ft[mu == 0] <= 1e-9 * Mg).all()
            assert sol.cost == pytest.approx(float((f**2).sum()), rel=1e-12)
            assert sol.cost == pytest.approx(value, rel=1e-6)
            checked += 1
    assert checked > 20


def test_no_push_is_the_model_without_pushes():
    """Push = 0 adds no rows: the rest rows of the pushed program alone, and a cheaper optimum."""
    grasp = shipped("cylinder")
    a = FrictionModel(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=P)
    b = FrictionModel(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0)
    assert (
        b.program.rows.dims.tolist()
        == a.program.rows.dims[: a.program.rows.rest_cones].tolist()
        == [3] * grasp.n
    )
    U = fibonacci_sphere(20)
    np.testing.assert_array_equal(a.program.rows.h(U)[:, : a.program.rows.rest], b.program.rows.h(U))
    ra = friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=P)
    rb = friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0)
    assert rb.friction.push == 0.0 and rb.cost < ra.cost
    again = b.solve(rb.push_direction)
    assert again.cost == rb.cost
    np.testing.assert_array_equal(again.forces, rb.forces)


def test_eliminating_frictionless_contacts_solves_their_equalities_exactly():
    """On the allowed directions Qu, a = Ap u + Z y keeps every frictionless tangent force 0.

    Z is an orthonormal basis of the equalities' null space in a, orthogonal to Ap u (the
    minimum-norm part), and a direction outside Qu has no solution a at all.
    """
    from handpose.core.grasp import internal_force_basis
    from handpose.friction.program import eliminate, frictionless_rows

    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(20):
        n = int(rng.integers(3, 6))
        grasp = random_grasp(rng, n)
        which = np.zeros(n, dtype=bool)
        which[rng.choice(n, size=int(rng.integers(1, n)), replace=False)] = True
        E_f = frictionless_rows(np.asarray(grasp.contacts.frames), which)
        Phi, N = np.asarray(grasp.force_map), internal_force_basis(np.asarray(grasp.L))
        Qu, Ap, Z = eliminate(E_f, Phi, N)
        assert E_f.shape == (2 * which.sum(), 3 * n)
        np.testing.assert_allclose(Qu.T @ Qu, np.eye(Qu.shape[1]), atol=1e-12)
        np.testing.assert_allclose(Z.T @ Z, np.eye(Z.shape[1]), atol=1e-12)
        for u in Qu.T:
            y = rng.normal(size=Z.shape[1])
            assert np.abs(E_f @ (Phi @ u + N @ (Ap @ u + Z @ y))).max() < 1e-10
            assert np.abs(Z.T @ (Ap @ u)).max(initial=0.0) < 1e-10
        if Qu.shape[1] < 3:  # a direction the contacts forbid: no internal force balances it
            v = np.linalg.svd(Qu.T if Qu.shape[1] else np.zeros((1, 3)))[2][-1]
            a = np.linalg.lstsq(E_f @ N, -E_f @ Phi @ v, rcond=None)[0]
            assert np.abs(E_f @ (Phi @ v + N @ a)).max() > 1e-6
            checked += 1
    assert checked >= 5
