"""FrictionModel at fixed postures against independent programs (margins, pushes, torques, stiffness)."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from handpose.geometry.objects import load_object
from handpose.hand.torques import TorqueMap
from tests.conftest import SHIPPED, run_cli
from tests.friction.references import (
    PLAIN,
    G,
    MarginReference,
    P,
    Reference,
    RobustReference,
    agreeing,
    random_grasp,
    shipped,
    spd,
)


def test_fixed_posture_matches_clarabel_on_random_grasps():
    """Same optimal value within 1e-6 relative and same feasibility verdict, many grasps x postures."""
    rng = np.random.default_rng(2024)
    counts = {"feasible": 0, "infeasible": 0}
    for _ in range(25):
        n = int(rng.integers(3, 5))
        grasp = random_grasp(rng, n)
        mu = rng.uniform(0.2, 1.2, n)
        model = FrictionModel(grasp, mu, G, **PLAIN)
        ref = Reference(grasp, mu)
        U = fibonacci_sphere(12) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
        batch = model.solve_many(U)
        feasible, cost = batch.feasible, batch.cost
        for k, u in enumerate(U):
            ok, value = ref.solve(u)
            if ok is None:  # the reference gave no verdict
                continue
            assert ok == feasible[k]
            single = model.solve(u)
            assert single.feasible == ok
            if ok:
                assert cost[k] == pytest.approx(value, rel=1e-6)
                assert single.cost == pytest.approx(value, rel=1e-6)
                counts["feasible"] += 1
            else:
                counts["infeasible"] += 1
    assert counts["feasible"] > 50 and counts["infeasible"] > 20


@pytest.mark.parametrize("margin, min_normal", [(1.5, 0.0), (1.0, 0.5), (2.0, 1.0)])
def test_margins_hold_exactly_and_match_the_reference(margin, min_normal):
    """With S and FN: |f_t| <= mu f_n / S and f_n >= FN in the returned forces, values as the reference's."""
    rng = np.random.default_rng(int(10 * margin + min_normal))
    checked = 0
    for _ in range(8):
        grasp = random_grasp(rng, 3)
        mu = rng.uniform(0.4, 1.2, 3)
        model = FrictionModel(grasp, mu, G, margin=margin, min_normal=min_normal, push=0.0)
        ref = MarginReference(grasp, mu, margin, min_normal)
        for sol, value in agreeing(model, ref, fibonacci_sphere(16)):
            f = np.asarray(sol.forces)
            Mg = grasp.weight(G)
            fn = model.normal_forces(f)
            assert (fn >= min_normal - 1e-9 * Mg).all()
            assert (model.friction_usage(f) <= 1 / margin + 1e-7).all()
            assert sol.cost == pytest.approx(value, rel=1e-6)
            checked += 1
    assert checked > 40


def test_the_model_classes_default_to_the_pipelines_margins():
    """Without margins, friction_result and FrictionModel plan as solve does (inputs.py's defaults)."""
    from handpose.inputs import DEFAULT_MARGIN, DEFAULT_MIN_NORMAL_WEIGHTS, DEFAULT_PUSH
    from handpose.io.scene import Scene
    from handpose.pipeline import solve

    obj = load_object("egg")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    model = FrictionModel(grasp, 0.5, G)
    assert model.margin == DEFAULT_MARGIN and model.min_normal == DEFAULT_MIN_NORMAL_WEIGHTS * obj.mass * G
    assert model.push == DEFAULT_PUSH
    by_default = friction_result(grasp, 0.5, G)
    piped = solve(Scene(object="egg", mu=0.5, gravity=G)).posture
    assert by_default.cost == piped.cost
    np.testing.assert_array_equal(by_default.forces, piped.forces)
    plain = friction_result(grasp, 0.5, G, **PLAIN)  # S = 1, FN = 0, no pushes: asked for, given
    assert plain.friction.margin == 1.0 and plain.friction.min_normal == 0.0 and plain.friction.push == 0.0
    assert plain.cost < by_default.cost


def test_batch_verdicts_match_clarabel_with_little_friction_and_margins():
    """Little friction (mu 1e-3 .. 0.1), margins and squeezes: every batch verdict is Clarabel's."""
    from handpose.friction import socp as _socp

    rng = np.random.default_rng(0)
    for _ in range(12):
        n = int(rng.integers(3, 6))
        grasp = random_grasp(rng, n)
        mu = float(10 ** rng.uniform(-3, -1))
        model = FrictionModel(
            grasp, mu, G, margin=float(rng.uniform(1, 2)), min_normal=float(rng.uniform(0, 1)), push=0.0
        )
        U = fibonacci_sphere(100)
        batch = model.solve_many(U)
        program = _socp.ConeProgram(
            model.program.P, model.program.c, model.program.G, model.program.rows.dims
        )
        for k, h in enumerate(model.program.rows.h(U)):
            inside = bool(_socp.in_cones(h[None], model.program.rows.dims)[0])
            status, _, _, _ = program.solve(h)
            assert batch.feasible[k] == (inside or status == _socp.OPTIMAL)


@pytest.mark.parametrize("name", SHIPPED)
def test_robust_forces_match_an_independent_program(name):
    """At fixed postures V and the forces equal cvxpy's program on the 3n forces."""
    grasp = shipped(name)
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P)
    ref = RobustReference(grasp, 0.5, 1.5, P)
    Mg2 = grasp.weight(G) ** 2
    compared = 0
    for u in fibonacci_sphere(12):
        value, forces = ref.solve(u)
        sol = model.solve(u)
        assert sol.feasible == (value is not None)
        if value is None:
            continue
        compared += 1
        assert sol.cost == pytest.approx(value, rel=1e-6, abs=1e-7 * Mg2)
        np.testing.assert_allclose(sol.forces, forces, atol=1e-4 * grasp.weight(G))
    assert compared >= 6


def test_torque_limits_hold_under_every_push():
    """With a torque map the limits bind in a disturbed state, and the forces match cvxpy's."""
    grasp = shipped("egg")
    rng = np.random.default_rng(0)
    contact = rng.normal(size=(2, 3 * grasp.n)) * 0.02
    gravity = rng.normal(size=(2, 3)) * 0.002
    free = FrictionModel(grasp, 0.5, G, margin=1.5, push=P)
    u = fibonacci_sphere(12)[3]
    f_free = free.solve(u).forces
    states = [f_free.ravel()] + list(free.disturbed_forces(u, f_free).reshape(6, -1))
    tau = np.array([np.abs(gravity @ (-G * u) + contact @ f) for f in states])
    limits = tau.max(axis=0) * np.array([0.9, 10.0])
    assert (tau[0] < limits).all()  # at rest within the limits: only a pushed state is over
    tm = TorqueMap(("a", "b"), gravity, contact, limits)
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, torques=tm)
    value, forces = RobustReference(grasp, 0.5, 1.5, P, tm).solve(u)
    sol = model.solve(u)
    assert value is not None and sol.feasible
    assert sol.cost > free.solve(u).cost * (1 + 1e-4)  # the limit costs force
    assert sol.cost == pytest.approx(value, rel=1e-6)
    np.testing.assert_allclose(sol.forces, forces, atol=1e-4 * grasp.weight(G))
    for f in [sol.forces.ravel()] + list(model.disturbed_forces(u, sol.forces).reshape(6, -1)):
        assert (np.abs(tm.torques(u, G, f)) <= limits * (1 + 1e-6)).all()
    assert model.push_capacity(u, sol.forces) == pytest.approx(P, rel=1e-5)  # the torque limit binds at P
    assert model.push_capacity(u, f_free) < P * (1 - 1e-3)  # the forces planned without it break it


def test_stiffness_robust_forces_match_an_independent_program():
    """With a stiffness-weighted response V and the forces equal cvxpy's program."""
    grasp = shipped("egg")
    K = spd(np.random.default_rng(2), grasp.n)
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, stiffness=K)
    assert model.response == "stiffness"
    ref = RobustReference(grasp, 0.5, 1.5, P, stiffness=K)
    compared = 0
    for u in fibonacci_sphere(10):
        value, forces = ref.solve(u)
        sol = model.solve(u)
        assert sol.feasible == (value is not None)
        if value is not None:
            compared += 1
            assert sol.cost == pytest.approx(value, rel=1e-6)
            np.testing.assert_allclose(sol.forces, forces, atol=1e-4 * grasp.weight(G))
    assert compared >= 5


def test_frictionless_contacts_cannot_hold_a_push():
    """Three frictionless contacts push only along their normals: no posture holds a push.

    Independent check: their normal-force span (3 wrenches) cannot contain the six push
    wrenches, so the model must say infeasible (and capacity 0), while without pushes the
    paper's frictionless question keeps its answer.
    """
    grasp = shipped("box")
    Mg = grasp.weight(G)
    normals = np.asarray(grasp.contacts.normals)
    # the wrenches frictionless contacts can apply: L restricted to the normals (6 x 3)
    B = np.zeros((9, 3))
    for i in range(3):
        B[3 * i : 3 * i + 3, i] = normals[i]
    W = np.asarray(grasp.L) @ B
    support = np.asarray(grasp.support)
    x = np.linalg.lstsq(W, support, rcond=None)[0]
    assert np.abs(W @ x - support).max() > 1e-3  # a push at the COM is not in their span
    res = friction_result(grasp, 0.0, G, push=P)
    assert not res.feasible and "frictionless" in res.friction.reason and "--push 0" in res.friction.reason
    model = FrictionModel(grasp, 0.0, G, push=P)
    assert not model.solve(np.array([0.0, 0.0, 1.0])).feasible
    assert not model.solve_many(fibonacci_sphere(200)).feasible.any()
    plain = friction_result(grasp, 0.0, G, push=0.0, margin=1.0, min_normal=0.0)
    assert plain.feasible and plain.cost >= (Mg**2) / 3 * (1 - 1e-9)
    r = run_cli("solve", "--object", "box", "--mu", "0")
    assert r.returncode == 3 and "frictionless" in r.stderr, r.stderr


@pytest.mark.parametrize("name", ["egg", "bottle"])
def test_push_floor_matches_an_independent_program(name):
    """A floor that binds (delta 1.5, above the free optimum's 0.6-1 M g / n under a push).

    V and the forces equal cvxpy's, every pushed normal force keeps delta M g / n, V rises.
    """
    grasp = shipped(name)
    delta = 1.5
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=delta)
    free = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=0.0)
    ref = RobustReference(grasp, 0.5, 1.5, P, floor=delta)
    Mg = grasp.weight(G)
    compared = raised = 0
    for u in fibonacci_sphere(12):
        value, forces = ref.solve(u)
        sol = model.solve(u)
        assert sol.feasible == (value is not None)
        if value is None:
            continue
        compared += 1
        assert sol.cost == pytest.approx(value, rel=1e-6, abs=1e-7 * Mg**2)
        np.testing.assert_allclose(sol.forces, forces, atol=1e-4 * Mg)
        pushed = np.array([model.normal_forces(f) for f in model.disturbed_forces(u, sol.forces)])
        assert pushed.min() >= delta * Mg / grasp.n * (1 - 1e-6)
        base = free.solve(u)
        raised += base.feasible and sol.cost > base.cost * (1 + 1e-6)
    assert compared >= 4 and raised >= 1


def test_push_floor_adds_pushed_rows_only():
    """The floor adds n half-lines to each pushed state and none at rest; without pushes, none at all."""
    grasp = shipped("egg")
    n = grasp.n
    with_floor = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=0.3).program.rows
    without = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=0.0).program.rows
    assert with_floor.rest == without.rest and with_floor.rest_cones == without.rest_cones
    assert len(with_floor.dims) == len(without.dims) + 6 * n
    U = fibonacci_sphere(8)
    np.testing.assert_array_equal(with_floor.h(U)[:, : with_floor.rest], without.h(U)[:, : without.rest])
    plain = FrictionModel(grasp, 0.5, G, margin=1.0, push=0.0, push_floor=0.3)
    coulomb = FrictionModel(grasp, 0.5, G, margin=1.0, push=0.0, push_floor=0.0)
    assert plain.program.rows.dims.tolist() == coulomb.program.rows.dims.tolist() == [3] * n
    a, b = (
        friction_result(grasp, 0.5, G, margin=1.0, push=0.0, push_floor=0.3),
        friction_result(grasp, 0.5, G, margin=1.0, push=0.0, push_floor=0.0),
    )
    assert a.cost == b.cost and a.friction.push_floor == 0.3
    np.testing.assert_array_equal(a.forces, b.forces)


def test_the_batched_screen_keeps_the_floor():
    """The planner's batched screen (cost_matrix) solves the same floored program as a single solve."""
    from handpose.friction.search import cost_matrix

    grasp = shipped("egg")
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=1.5)
    U = fibonacci_sphere(10)
    V = cost_matrix([model], U)[0]
    exact = np.array([model.solve(u).cost or np.inf for u in U])
    assert np.isfinite(V).sum() >= 4
    np.testing.assert_array_equal(np.isfinite(V), np.isfinite(exact))
    finite = np.isfinite(V)
    np.testing.assert_allclose(V[finite], exact[finite], rtol=1e-4)
