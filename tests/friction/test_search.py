"""The global posture search: optimality against dense sweeps, little friction, the pushes' optimum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.exceptions import HandposeError
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from handpose.friction.search import optimize_posture
from handpose.geometry.objects import load_object
from tests.conftest import SHIPPED
from tests.friction.references import (
    PLAIN,
    G,
    P,
    Reference,
    random_grasp,
    shipped,
)


@pytest.mark.parametrize("name, mu", [(n, m) for n in SHIPPED for m in (0.3, 0.8)])
def test_no_direction_of_a_dense_sweep_does_better(name, mu):
    """The global optimum is at most 1e-3 above the best of 20000 directions (in practice below)."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    model = FrictionModel(grasp, mu, G, **PLAIN)
    best = optimize_posture(model)
    assert best.feasible
    cost = model.solve_many(fibonacci_sphere(20000)).cost
    assert best.cost <= cost.min() * (1 + 1e-3)
    # and the reported cost is the independent reference's at that direction
    ok, value = Reference(grasp, model.mu).solve(best.u)
    assert ok and best.cost == pytest.approx(value, rel=1e-6)


def test_random_grasps_global_optimum():
    """Random grasps with mu 0.3-1: the search beats a 10000-direction sweep (within 1e-3)."""
    rng = np.random.default_rng(7)
    for _ in range(8):
        grasp = random_grasp(rng)
        model = FrictionModel(grasp, rng.uniform(0.3, 1.0), G, **PLAIN)
        best = optimize_posture(model)
        batch = model.solve_many(fibonacci_sphere(10000))
        feasible, cost = batch.feasible, batch.cost
        assert best.feasible == feasible.any()
        if best.feasible:
            assert best.cost <= cost.min() * (1 + 1e-3)


@pytest.mark.parametrize("name", ["box", "egg", "bottle"])
def test_cost_never_increases_with_friction(name):
    """More friction can only help: the optimal cost is non-increasing in mu."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    costs = []
    for mu in (0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0):
        best = optimize_posture(FrictionModel(grasp, mu, G, **PLAIN))
        costs.append(best.cost if best.feasible else math.inf)
    for a, b in zip(costs, costs[1:]):
        assert b <= a * (1 + 1e-6), costs


def test_a_small_feasible_cap_is_found():
    """Little friction: only a small cap of directions holds; the search still finds its best."""
    obj = load_object("cylinder")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    model = FrictionModel(grasp, 0.05, G, **PLAIN)
    best = optimize_posture(model)
    assert best.feasible and best.feasible_fraction < 0.01
    batch = model.solve_many(fibonacci_sphere(50000))
    feasible, cost = batch.feasible, batch.cost
    assert 0 < feasible.mean() < 0.01
    assert best.cost <= cost.min() * (1 + 1e-3)


def _resting_box(mu):
    """A box on three contacts under its bottom face: without friction it rests on them upright."""
    obj = load_object("box")  # 0.06 x 0.08 x 0.10, centred
    pts = [[-0.02, -0.02, -0.05], [0.02, -0.015, -0.05], [0.0, 0.025, -0.05]]
    grasp = build_grasp(obj, project_contacts(obj, pts))
    return grasp, FrictionModel(grasp, mu, G, **PLAIN)


@pytest.mark.parametrize("mu", [1e-1, 1e-2, 3e-3, 1e-3, 1e-4, 1e-6, 1e-9, 1e-12])
def test_little_friction_converges_to_the_frictionless_answer(mu):
    """As mu -> 0 the optimum meets the mu = 0 one: same verdict, cost within ~mu, constraints exact."""
    grasp, zero = _resting_box(0.0)
    base = optimize_posture(zero)
    assert base.feasible and zero.program.Qu.shape[1] == 1  # mu = 0: upright only
    _, model = _resting_box(mu)
    best = optimize_posture(model)
    assert best.feasible
    assert best.cost <= base.cost * (1 + 1e-6)  # more friction never costs more
    assert best.cost >= base.cost * (1 - 50 * mu - 1e-6)
    Mg = grasp.weight(G)
    assert model.violation(best.forces) <= 1e-8
    assert (model.normal_forces(best.forces) >= -1e-9 * Mg).all()
    assert (model.friction_usage(best.forces) <= 1 + 1e-6).all()


@pytest.mark.parametrize("n", [4, 5])
def test_little_friction_with_many_contacts_never_fails(n):
    """Four or five contacts with mu 1e-2 .. 1e-9: a verdict (no crash), forces within the cones."""
    rng = np.random.default_rng(n)
    for _ in range(6):
        grasp = random_grasp(rng, n)
        for mu in (1e-2, 2e-3, 1e-3, 1e-6, 1e-9):
            model = FrictionModel(grasp, mu, G, **PLAIN)
            best = optimize_posture(model)
            if best.feasible:
                Mg = grasp.weight(G)
                assert model.violation(best.forces) <= 1e-8
                assert (model.normal_forces(best.forces) >= -1e-8 * Mg).all()
            else:
                assert best.reason


@pytest.mark.parametrize("name", SHIPPED)
def test_the_optimum_holds_its_pushes_and_costs_more(name):
    """The global optimum keeps the planned cones in every disturbed state, at a cost.

    It costs more than without pushes, less than the fixed squeeze of one weight per finger
    (notes: 0.44-0.86).
    """
    grasp = shipped(name)
    res = friction_result(grasp, 0.5, G, margin=2.0, push=P)
    plain = friction_result(grasp, 0.5, G, margin=2.0, push=0.0)
    squeeze = friction_result(grasp, 0.5, G, margin=2.0, min_normal=grasp.weight(G), push=0.0)
    assert res.feasible
    assert plain.cost < res.cost < squeeze.cost
    model = FrictionModel(grasp, 0.5, G, margin=2.0, push=P)
    u = res.push_direction
    for f in model.disturbed_forces(u, res.forces):
        assert (model.friction_usage(f) <= 0.5 * (1 + 1e-6)).all()
    fr = res.friction
    assert fr.push == P and fr.response == "min_norm"
    # the least force is tight at P in the planned cones mu / S; in the real cones mu it holds more
    assert fr.push_capacity > P * (1 + 1e-3)
    assert (fr.worst_usage >= fr.friction_usage - 1e-12).all()
    assert fr.worst_usage.max() == pytest.approx(0.5, rel=1e-5)


def test_a_frictionless_question_gets_information_not_advice():
    """Mu = 0 is a fair question: the reason says what was measured, and advises no larger mu."""
    from handpose.io.scene import Scene
    from handpose.pipeline import solve

    sol = solve(Scene(object="box", mu=0.0, min_normal=2.943, push=0.0))  # a squeeze of M g, no push
    assert not sol.realized
    assert "with mu = 0 planned with min_normal 2.943 N" in sol.reason  # a margin does nothing at mu 0
    assert "would have to pull (best friction-cone margin" in sol.reason
    assert "frictionless contacts push only along their normals" in sol.reason
    assert "more friction" not in sol.reason and "smaller margin" not in sol.reason


@pytest.mark.parametrize("name", ["box", "egg", "bottle"])
def test_the_push_free_cost_bounds_the_pushed_one_at_every_posture(name):
    """push_free_costs <= cost_matrix (and least_costs) on random grasps and postures, squeezed or not.

    Infeasible without the pushes (inf) implies infeasible with them; the bound is not vacuous:
    it is finite wherever the pushed cost is, and strictly below it at most postures.
    """
    from handpose.friction.search import cost_matrix, least_costs, push_free_costs
    from handpose.geometry.surface import Surface

    obj = load_object(name)
    rng = np.random.default_rng(7)
    points, _ = Surface(obj).sample(rng, 3 * 40)
    models = []
    for i, p in enumerate(points.reshape(40, 3, 3)):
        try:
            grasp = build_grasp(obj, project_contacts(obj, p))
        except HandposeError:  # coincident or collinear draws
            continue
        squeeze = obj.mass * 9.81 if i % 2 else 0.0
        models.append(FrictionModel(grasp, 0.5, 9.81, margin=2.0, min_normal=squeeze, push=0.3))
    U = rng.normal(size=(48, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    bound, pushed = push_free_costs(models, U), cost_matrix(models, U)
    assert len(models) >= 30 and np.isfinite(pushed).sum() >= 50
    assert np.all(bound <= pushed * (1 + 1e-6))  # inf <= inf: infeasible without pushes, so with them
    assert np.all(np.isfinite(bound[np.isfinite(pushed)]))
    assert (bound[np.isfinite(pushed)] < 0.99 * pushed[np.isfinite(pushed)]).mean() > 0.5
    least, _ = least_costs(models, U)
    np.testing.assert_array_equal(least, pushed.min(axis=1))
    assert np.all(bound.min(axis=1) <= least * (1 + 1e-6))
    # a mask solves the chosen pairs only, the others inf
    mask = rng.random(pushed.shape) < 0.3
    np.testing.assert_allclose(cost_matrix(models, U, mask), np.where(mask, pushed, np.inf), rtol=1e-9)


def test_each_model_may_have_its_own_postures():
    """U (n, D, 3): each model at its own directions, the same costs as one model at a time."""
    from handpose.friction.search import cost_matrix, least_costs, push_free_costs
    from handpose.geometry.surface import Surface

    obj = load_object("box")
    rng = np.random.default_rng(3)
    points, _ = Surface(obj).sample(rng, 3 * 12)
    models = []
    for p in points.reshape(12, 3, 3):
        try:
            models.append(FrictionModel(build_grasp(obj, project_contacts(obj, p)), 0.5, 9.81, push=0.3))
        except HandposeError:
            continue
    U = rng.normal(size=(len(models), 20, 3))
    U /= np.linalg.norm(U, axis=2, keepdims=True)
    for costs in (cost_matrix, push_free_costs):
        one_by_one = np.vstack([costs([m], U[i]) for i, m in enumerate(models)])
        np.testing.assert_allclose(costs(models, U), one_by_one, rtol=1e-9)
    least, best = least_costs(models, U)
    j = np.argmin(cost_matrix(models, U), axis=1)
    np.testing.assert_array_equal(best, U[np.arange(len(models)), j])
    assert np.isfinite(least).sum() >= 1
