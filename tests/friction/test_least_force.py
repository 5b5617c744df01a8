"""The disturbance-robust friction model: the least forces that hold pushes, their capacity."""

from __future__ import annotations

import json
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.core.posture import rotation_to_world
from handpose.friction.model import FrictionModel, fibonacci_sphere, friction_result, push_vectors
from handpose.geometry.objects import load_object
from handpose.hand.torques import TorqueMap
from tests.conftest import SHIPPED, run_cli

G = 9.81
P = 0.3


def shipped(name):
    obj = load_object(name)
    return build_grasp(obj, project_contacts(obj, obj.default_contacts))


class RobustReference:
    """The robust program in cvxpy + Clarabel on all 3n forces, written from the physics.

    minimize |f|^2 s.t. L f = w(u); every contact in its cone |f_t| <= (mu / S) f_n at rest
    and in each disturbed state f + L^+ (-p_k, -c x p_k), p_k = +-P M g R(u)^T e_j the push
    on the object at its COM c (R the reported rotation mesh -> world); with a torque map, |tau| <= limits in
    every state, tau = gravity (-g u) + contact f.
    """

    def __init__(self, grasp, mu, margin, push, torques=None, stiffness=None):
        self.grasp, self.mu, self.push, self.torques = grasp, mu / margin, push, torques
        self.L = np.asarray(grasp.L)
        if stiffness is None:
            self.Lp = np.linalg.pinv(self.L)
        else:  # springs K at the contacts: the object's twist x with L K L^T x = w, forces K L^T x
            K = stiffness
            self.Lp = K @ self.L.T @ np.linalg.inv(self.L @ K @ self.L.T)
        self.inward = -np.asarray(grasp.contacts.normals)

    def states(self, u):
        """The forces added at rest (none) and by the six pushes +-P along the world axes at u."""
        Mg = self.grasp.weight(G)
        R = rotation_to_world(u)
        arm = np.asarray(self.grasp.object.com) - np.asarray(self.grasp.reference)  # the push acts at the COM
        out = [np.zeros(self.L.shape[1])]
        for sign in (1.0, -1.0):
            for j in range(3):
                p = sign * self.push * Mg * R[j]  # world axis j in the mesh frame
                out.append(self.Lp @ np.concatenate([-p, np.cross(arm, -p)]))
        return out

    def solve(self, u):
        """(V, (n, 3) forces) of the least-force program at push direction u (cvxpy), or (None, None)."""
        f = cp.Variable(self.L.shape[1])
        cons = [self.L @ f == np.asarray(self.grasp.wrench(u, G))]
        for d in self.states(u):
            x = f + d
            for i in range(self.grasp.n):
                xi = x[3 * i : 3 * i + 3]
                fn = self.inward[i] @ xi
                cons.append(cp.SOC(self.mu * fn, xi - fn * self.inward[i]))
            if self.torques is not None:
                tau = self.torques.gravity @ (-G * u) + self.torques.contact @ x
                cons += [tau <= self.torques.limits, -tau <= self.torques.limits]
        prob = cp.Problem(cp.Minimize(cp.sum_squares(f)), cons)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL)
        if prob.status != "optimal":
            return None, None
        return prob.value, f.value.reshape(-1, 3)


def test_push_axes_are_the_reported_rotations():
    """The pushes are +-P times the rows of rotation_to_world(u), also near u = -Z."""
    U = np.vstack([fibonacci_sphere(60), [[0, 0, -1.0]], [[1e-7, 0, -1.0]], [[0, 0, 1.0]]])
    D = push_vectors(U, 0.7)
    for u, d in zip(U, D):
        R = rotation_to_world(u)
        np.testing.assert_allclose(d[:3], 0.7 * R, atol=1e-12)
        np.testing.assert_allclose(d[3:], -0.7 * R, atol=1e-12)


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


def test_no_push_is_the_model_without_pushes():
    """Push = 0 adds no rows: the rest rows of the pushed program alone, and a cheaper optimum."""
    grasp = shipped("cylinder")
    a = FrictionModel(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=P)
    b = FrictionModel(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0)
    assert b.rows.dims.tolist() == a.rows.dims[: a.rows.rest_cones].tolist() == [3] * grasp.n
    U = fibonacci_sphere(20)
    np.testing.assert_array_equal(a.rows.h(U)[:, : a.rows.rest], b.rows.h(U))
    ra = friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=P)
    rb = friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0)
    assert rb.friction.push == 0.0 and rb.cost < ra.cost
    again = b.solve(rb.push_direction)
    assert again.cost == rb.cost
    np.testing.assert_array_equal(again.forces, rb.forces)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_optimum_holds_its_pushes_and_costs_more(name):
    """The global optimum keeps the planned cones in every disturbed state, at a moderate cost.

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


def _bisect_capacity(model, u, forces):
    """The largest P whose pushed states keep the real cones (mu, not mu / S), by bisection."""

    def holds(p):  # every contact pushes and stays within mu (the squeeze is a rest constraint)
        return all(
            (model.normal_forces(f) >= 0).all() and (model.friction_usage(f) <= 1 + 1e-12).all()
            for f in model.disturbed_forces(u, forces, p)
        )

    lo, hi = 0.0, 1.0
    while holds(hi):
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo


@pytest.mark.parametrize("name", SHIPPED)
def test_push_capacity_matches_bisection(name):
    """The exact ray exit equals bisection on the real cones, for squeezed and plain forces."""
    grasp = shipped(name)
    squeezed = {"min_normal": grasp.weight(G), "push": 0.0}
    compared = 0
    optimum = friction_result(grasp, 0.5, G, margin=2.0, push=P).push_direction  # the least force that holds
    for kwargs in (squeezed, {"min_normal": 0.5 * grasp.weight(G), "push": 0.2}, {"push": P}):
        model = FrictionModel(grasp, 0.5, G, margin=2.0, **kwargs)
        for u in [*fibonacci_sphere(6), optimum]:
            sol = model.solve(u)
            if not sol.feasible:
                continue
            compared += 1
            cap = model.push_capacity(u, sol.forces)
            assert cap == pytest.approx(_bisect_capacity(model, u, sol.forces), abs=1e-6)
    assert compared >= 3


@pytest.mark.parametrize("name", SHIPPED)
def test_push_capacity_is_the_reserve_of_the_margin(name):
    """At a least-force optimum the push capacity is at least the planned push P.

    Strictly more with S > 1 when a friction cone binds; with S = 1 the planned cones are the
    real ones and the capacity is the planned push P.
    """
    grasp = shipped(name)
    greater = 0
    for margin in (1.0, 1.5, 2.0):
        model = FrictionModel(grasp, 0.5, G, margin=margin, push=P)
        for u in fibonacci_sphere(8):
            sol = model.solve(u)
            if not sol.feasible:
                continue
            cap = model.push_capacity(u, sol.forces)
            # the planned cones (the old meaning): the planned mu / S, tight at P
            planned = FrictionModel(grasp, model.mu_plan, G, margin=1.0, push=P).push_capacity(u, sol.forces)
            assert planned == pytest.approx(P, rel=1e-5)
            if margin == 1.0:
                assert cap == pytest.approx(planned, rel=1e-12)
            else:  # no torque limits here: a friction cone binds, and the real cone holds more
                assert cap > P * (1 + 1e-3)
                greater += 1
    assert greater >= 2


def test_cli_json_reports_pushes(tmp_path):
    """Schema 3: posture.push, response, push_capacity; worst_usage per force."""
    out = tmp_path / "egg.json"
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--json", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    post = doc["posture"]
    assert doc["schema_version"] == 3
    assert post["push"] == 0.3 and post["response"] == "min_norm" and post["min_normal"] == 0.0
    assert post["push_capacity"] > 0.3 * (1 + 1e-3)  # the real cones hold more than the planned mu / S
    usage = [f["worst_usage"] for f in doc["forces"]]
    assert len(usage) == 3 and max(usage) == pytest.approx(1 / post["margin"], rel=1e-5)
    assert all(f["worst_usage"] >= f["friction_usage"] for f in doc["forces"])
    off = tmp_path / "off.json"
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--push", "0", "--margin", "1", "--json", str(off))
    assert r.returncode == 0, r.stderr
    plain = json.loads(off.read_text())["posture"]
    grasp = shipped("egg")
    assert plain["push"] == 0.0
    assert plain["cost"] == pytest.approx(
        friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0).cost, rel=1e-12
    )


@pytest.mark.parametrize("bad", ["-0.1", "11", "nan", "x"])
def test_cli_bad_push_exit_2(bad):
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--push", bad)
    assert r.returncode == 2
    assert r.stderr.startswith("error:") or "error:" in r.stderr
    assert "Traceback" not in r.stderr


def test_planner_prefers_capacity_within_a_cost_tie():
    """Costs within COST_TIE: the larger capacity first; beyond it, the cheaper first."""
    from types import SimpleNamespace

    from handpose.planning.planner import COST_TIE, rank

    def sol(cost, capacity, x):
        fr = SimpleNamespace(push_capacity=capacity)
        return SimpleNamespace(
            posture=SimpleNamespace(cost=cost, friction=fr), contacts=SimpleNamespace(positions=[[x, 0, 0]])
        )

    a, b = sol(10.0, 0.3, 0), sol(10.0 * (1 + COST_TIE / 2), 0.5, 1)
    c = sol(10.0 * (1 + 3 * COST_TIE), 0.9, 2)
    assert [s.contacts.positions[0][0] for s in rank([c, a, b])] == [1, 0, 2]
    assert math.isfinite(COST_TIE)


def test_a_grasp_over_a_torque_limit_under_a_push_is_not_planned():
    """The box in the Allegro hand at S = 2: within the limits at rest, over them under a push."""
    from handpose.hand.torques import torque_map
    from handpose.io.scene import Scene
    from handpose.pipeline import _disturbed_model, solve

    over = solve(Scene(object="box", mu=0.5, hand="allegro_right", margin=2.0, push=P))
    assert not over.realized and not over.hand.torque_ok
    assert "under a push of 0.3 M g" in over.reason
    fine = solve(Scene(object="box", mu=0.5, hand="allegro_right", margin=1.5, push=P))
    assert fine.realized
    tm = torque_map(fine.hand, fine.contacts)
    post = fine.posture
    model = _disturbed_model(post, tm, G)
    for f in model.disturbed_forces(post.push_direction, post.forces):
        assert (np.abs(tm.torques(post.push_direction, G, f)) <= tm.limits * (1 + 1e-9)).all()
    assert post.friction.push_capacity >= P * (1 - 1e-6)


def test_scene_push_key(tmp_path):
    """A scene's push is read as a number (not a boolean) and planned with; without mu it warns."""
    from handpose.exceptions import HandposeWarning, InputError
    from handpose.io.scene import Scene, load_scene
    from handpose.pipeline import solve

    path = tmp_path / "s.toml"
    path.write_text('object = "egg"\nmu = 0.5\npush = 0.2\n')
    scene = load_scene(path)
    assert scene.push == 0.2
    assert solve(scene).posture.friction.push == 0.2
    path.write_text('object = "egg"\npush = true\n')
    with pytest.raises(InputError):
        load_scene(path)
    with pytest.warns(HandposeWarning, match="push"):
        solve(Scene(object="egg", push=0.2))


def _spd(rng, n):
    A = rng.normal(size=(3 * n, 3 * n))
    return A @ A.T + 3 * n * np.eye(3 * n)


def test_stiffness_response_balances_and_is_min_norm_for_equal_springs():
    """L R = support for any stiffness; R = Phi (the minimum-norm map) when K is a multiple of I."""
    from handpose.friction.model import stiffness_response

    grasp = shipped("bottle")
    rng = np.random.default_rng(1)
    R = stiffness_response(grasp, _spd(rng, grasp.n))
    np.testing.assert_allclose(np.asarray(grasp.L) @ R, np.asarray(grasp.support), atol=1e-12)
    np.testing.assert_allclose(stiffness_response(grasp, 7.0 * np.eye(9)), grasp.force_map, atol=1e-12)


def test_stiffness_robust_forces_match_an_independent_program():
    """With a stiffness-weighted response V and the forces equal cvxpy's program."""
    grasp = shipped("egg")
    K = _spd(np.random.default_rng(2), grasp.n)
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


def test_contact_stiffness_is_joints_in_series_with_pads():
    """A force at the contacts moves them by the joints' and the pads' compliance together."""
    from handpose.hand.torques import contact_stiffness

    rng = np.random.default_rng(4)
    J = rng.normal(size=(12, 9)) * 0.05  # (joints, 3n): the transposed Jacobian
    tm = TorqueMap(tuple("abcdefghijkl"), np.zeros((12, 3)), J, np.ones(12))
    K = contact_stiffness(tm, 10.0, 5e4)
    f = rng.normal(size=9)
    dq = J.T.T @ f / 10.0  # each joint turns by its torque J^T f over kp
    moved = J.T @ dq + f / 5e4  # the contact points: through the joints, plus the pads
    np.testing.assert_allclose(np.linalg.solve(K, f), moved, rtol=1e-10)


def test_the_hand_plans_with_its_stiffness():
    """With a hand the response is the stiffness-weighted one by default, min_norm on request."""
    from handpose.hand.torques import torque_map
    from handpose.io.scene import Scene
    from handpose.pipeline import _disturbed_model, solve

    sol = solve(Scene(object="egg", mu=0.5, hand="allegro_right"))
    fr = sol.posture.friction
    assert sol.realized and fr.response == "stiffness" and fr.push_capacity >= P * (1 - 1e-6)
    tm = torque_map(sol.hand, sol.contacts)
    model = _disturbed_model(sol.posture, tm, G)
    assert model.response == "stiffness"
    u = sol.posture.push_direction
    for f in model.disturbed_forces(u, sol.posture.forces):
        assert (model.friction_usage(f) <= 1 / fr.margin + 1e-6).all()
        assert (np.abs(tm.torques(u, G, f)) <= tm.limits * (1 + 1e-9)).all()
    plain = solve(Scene(object="egg", mu=0.5, hand="allegro_right", response="min_norm"))
    assert plain.posture.friction.response == "min_norm"
    assert plain.posture.cost != sol.posture.cost  # another response, another optimum


def test_cli_stiffness_needs_a_hand():
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--response", "stiffness")
    assert r.returncode == 2 and "needs a hand" in r.stderr and "Traceback" not in r.stderr


def test_batch_rows_carry_the_pushes(tmp_path):
    """The batch table has push, response, push_capacity and worst_usage per grasp."""
    import pyarrow.parquet as pq
    import trimesh

    from handpose.planning.batch import Settings, read_input, run_batch

    folder = tmp_path / "in"
    folder.mkdir()
    trimesh.creation.icosphere(subdivisions=2, radius=0.035).export(folder / "ball.stl")
    out = tmp_path / "t.parquet"
    run_batch(read_input(folder, mass=0.2), Settings(candidates=60, top=1), out, workers=0)
    rows = [r for r in pq.read_table(out).to_pylist() if r["status"] == "ok"]
    assert rows
    for r in rows:
        assert r["push"] == 0.3 and r["response"] == "min_norm" and r["min_normal"] == 0.0
        assert r["push_capacity"] > 0.3 * (1 + 1e-3)  # measured in the real cones: the margin's reserve
        assert len(r["worst_usage"]) == 3
        assert all(w >= u - 1e-12 for w, u in zip(r["worst_usage"], r["friction_usage"]))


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


def test_a_frictionless_contact_answers_a_push_along_its_normal_only():
    """With one frictionless contact the response gives it no tangential force and still balances."""
    grasp = shipped("box")
    model = FrictionModel(grasp, [0.5, 0.0, 0.5], G, push=P)
    assert model.push_balanced
    R = model.Phi_d
    np.testing.assert_allclose(np.asarray(grasp.L) @ R, np.asarray(grasp.support), atol=1e-12)
    frame = np.asarray(grasp.contacts.frames)[1]
    assert np.abs(frame[:, :2].T @ R[3:6]).max() < 1e-12  # contact 2: normal changes only
    res = friction_result(grasp, [0.5, 0.0, 0.5], G, push=P)
    assert res.feasible
    for f in model.disturbed_forces(-np.asarray(res.gravity_direction), res.forces):
        tangential = frame[:, :2].T @ np.reshape(f, (-1, 3))[1]
        assert np.abs(tangential).max() < 1e-9 * grasp.weight(G)


def test_a_row_already_outside_at_rest_gives_no_capacity():
    """A linear row (a torque limit) violated at P = 0 ends the ray at 0, even if a push would ease it."""
    from handpose.friction.model import _ray_exit

    assert _ray_exit(np.array([-0.1]), np.array([1.0]), [1]) == 0.0
    assert _ray_exit(np.array([0.1]), np.array([-1.0]), [1]) == pytest.approx(0.1)
    assert math.isinf(_ray_exit(np.array([0.1]), np.array([1.0]), [1]))
