"""Exact feasibility: margin programs, their verdicts on any machine, certified forces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.exceptions import HandposeWarning
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.search import optimize_posture
from handpose.friction.solution import ForceSolution
from handpose.geometry.objects import load_object
from tests.conftest import contact_set, point_object
from tests.friction.references import (
    PLAIN,
    G,
)


def test_squeezing_makes_every_posture_feasible():
    """Two opposing contacts with friction can squeeze: every direction holds."""
    obj = load_object("sphere")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    model = FrictionModel(grasp, 0.8, G, **PLAIN)
    assert model.squeeze_margin() > 0
    best = optimize_posture(model)
    assert best.feasible_fraction == 1.0
    feasible = model.solve_many(fibonacci_sphere(2000)).feasible
    assert feasible.all()


# The second grasp of test_little_friction_with_many_contacts_never_fails[4] (numpy's
# default_rng(4)), at full precision (the unit directions d as random_grasp makes them; the
# contacts are 0.04 d): four contacts on a 4 cm ball with radial normals, so
# no posture is strictly feasible at mu = 0.01 and both margin programs have the optimum 0.
# With OpenBLAS's AVX2 (Haswell) kernels Clarabel answered the squeeze margin 1.9e-8 (it is
# 1.9e-10 with AVX-512) and the search raised NumericalError.
SEED4_NORMALS = [
    [-0.857345822661557, 0.49311064594691606, -0.14764833632179236],
    [-0.6839569055233153, -0.5097058309758259, -0.5219223287580382],
    [0.24776175361627922, -0.07172308700784955, 0.9661624667906794],
    [-0.8988514116130769, -0.0015136222939733084, -0.43825089707692605],
]


SEED4_MASS = 0.6770538315685254


SEED4_COM = [-0.003001252003554904, -0.005524577064435681, 0.0004417400442289533]


def _seed4_model(mu=0.01):
    normals = np.array(SEED4_NORMALS)
    obj = point_object(mass=SEED4_MASS, com=SEED4_COM)
    return FrictionModel(build_grasp(obj, contact_set(0.04 * normals, normals=normals)), mu, G, **PLAIN)


def _shifted_solver(monkeypatch, shift):
    """Make every margin program's answer (w, y, tau) off by ``shift``, as another machine's may be."""
    import handpose.friction.socp as socp

    original = socp.solve_one

    def solve_one(*args, **kwargs):
        status, x, z, iterations = original(*args, **kwargs)
        return status, x + shift, z, iterations

    monkeypatch.setattr(socp, "solve_one", solve_one)


@pytest.mark.parametrize("shift", [0.0, 1e-8, -1e-8, 1e-7])
def test_a_grasp_without_a_strict_posture_has_one_verdict_on_any_machine(monkeypatch, shift):
    """The margin is the slack of the solver's point, not its reported optimum.

    So solver answers that differ within its tolerance (as on another machine) agree.
    """
    _shifted_solver(monkeypatch, shift)
    for mu in (0.01, 2e-3):
        model = _seed4_model(mu)
        assert not model.squeeze_margin() > 1e-12 and not model.posture_margin()[0] > 1e-12  # NaN: no answer
        best = optimize_posture(model)
        assert not best.feasible and "best friction-cone margin 0 x Mg" in best.reason


def test_a_certified_grasp_holds_even_when_every_exact_solve_fails(monkeypatch):
    """Margin > 0 but no solver finds a direction: the certificate's own forces, with a warning."""
    obj = load_object("cylinder")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    for mu, squeeze in ((0.05, False), (0.8, True)):  # a small cap (posture margin), squeezing holds
        model = FrictionModel(grasp, mu, G, margin=1.0, min_normal=0.1, push=0.0)
        assert (model.squeeze_margin() > 1e-6) == squeeze

        def nothing(U, accuracy, model=model):
            B = len(np.atleast_2d(U))
            return np.zeros(B, dtype=bool), np.full(B, math.inf), np.zeros((B, model.program.free_dims))

        def infeasible(u):
            return ForceSolution(False, np.asarray(u), None, None, None)

        monkeypatch.setattr(model, "evaluate", nothing)
        monkeypatch.setattr(model, "solve", infeasible)
        monkeypatch.setattr(model, "tangent_step", lambda omega: (None, math.inf))
        with pytest.warns(HandposeWarning, match="feasible but not the least"):
            best = optimize_posture(model)
        assert best.feasible
        assert model.violation(best.forces) <= 0.0
        assert (model.normal_forces(best.forces) >= 0.1 * (1 - 1e-12)).all()
        residual = np.asarray(grasp.L) @ np.ravel(best.forces) - np.asarray(grasp.wrench(best.u, G))
        assert np.abs(residual).max() <= 1e-9 * grasp.weight(G)
