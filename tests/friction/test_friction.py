"""Coulomb friction: fixed-posture forces against Clarabel, the posture search, the limits."""

from __future__ import annotations

import json
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.core.posture import direction_from_angles
from handpose.exceptions import HandposeWarning, InputError
from handpose.friction.model import (
    ForceSolution,
    FrictionModel,
    fibonacci_sphere,
    friction_result,
    optimize_posture,
)
from handpose.geometry.objects import load_object
from tests.conftest import SHIPPED, contact_set, point_object, run_cli

G = 9.81
# the plain Coulomb model (the classes default to inputs.py's margins)
PLAIN = {"margin": 1.0, "min_normal": 0.0, "push": 0.0}


class Reference:
    """The fixed-posture problem in cvxpy + Clarabel, written from the physics directly.

    Variables: all contact forces f (3n). Constraints: L f = w (force and torque balance
    against gravity), f_i . (-n_i) >= 0 and |f_i - f_in (-n_i)| <= mu_i f_in. Objective:
    sum |f_i|^2. Parametrized by the wrench, so one problem serves every posture.
    """

    def __init__(self, grasp, mu):
        n = grasp.n
        self.grasp = grasp
        self.f = cp.Variable(3 * n)
        self.w = cp.Parameter(6)
        normals = np.asarray(grasp.contacts.normals)
        cons = [np.asarray(grasp.L) @ self.f == self.w]
        for i in range(n):
            fi = self.f[3 * i : 3 * i + 3]
            fn = -normals[i] @ fi
            ft = fi + fn * normals[i]
            cons += [fn >= 0, ft == 0] if mu[i] == 0 else [fn >= 0, cp.SOC(mu[i] * fn, ft)]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.f)), cons)

    def solve(self, u):
        """(feasible, optimal value) at push direction u; (None, None) if Clarabel gives up."""
        self.w.value = np.asarray(self.grasp.wrench(u, G))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # cvxpy's 'may be inaccurate': the status says it
                self.problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:  # near-degenerate random problems, not handpose's
            return None, None
        if self.problem.status.endswith("inaccurate"):  # the reference is unsure: no verdict
            return None, None
        ok = self.problem.status == "optimal"
        return ok, (self.problem.value if ok else math.inf)


def _agreeing(model, ref, U):
    """(solution, reference value) at each direction both find feasible; the verdicts must agree."""
    for u in U:
        sol = model.solve(u)
        ok, value = ref.solve(u)
        if ok is None:  # the reference gave no verdict
            continue
        assert sol.feasible == ok
        if ok:
            yield sol, value


def random_grasp(rng, n=3):
    """Contacts on a ball of radius 4 cm around an offset COM, outward normals."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    com = rng.uniform(-0.01, 0.01, 3)
    obj = point_object(mass=rng.uniform(0.1, 1.0), com=com)
    return build_grasp(obj, contact_set(0.04 * d, normals=d))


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


@pytest.mark.parametrize("name", SHIPPED)
def test_forces_balance_gravity_and_respect_the_cones(name):
    """At the optimum: balance to 1e-9 relative, f_n >= 0 and |f_t| <= mu f_n."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, **PLAIN)
    assert res.feasible and res.model == "friction"
    Mg = obj.mass * G
    assert res.residual() < 1e-9 * Mg
    fr = res.friction
    assert (fr.normal_forces >= -1e-9 * Mg).all()
    assert (fr.friction_usage <= 1 + 1e-7).all()
    model = FrictionModel(grasp, 0.5, G, **PLAIN)
    # Clarabel's own accuracy (RETRY_TOL, relative to the weight): 1e-9 is below what the
    # solver promises and failed on some BLAS kernels (4e-9 on the box)
    assert model.violation(res.forces) < 1e-8
    assert res.cost == pytest.approx(float((np.asarray(res.forces) ** 2).sum()), rel=1e-12)
    assert res.cost >= fr.frictionless_cost * (1 - 1e-12)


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


def test_resting_on_the_fingers_gives_the_papers_optimum():
    """Three contacts under a ball: the paper's equal shares Mg u/n fit the cones; V = (Mg)^2/3."""
    obj = load_object("sphere")
    r = 0.035
    pts = [
        [r * math.sin(0.5) * math.cos(a), r * math.sin(0.5) * math.sin(a), -r * math.cos(0.5)]
        for a in (0, 2.1, 4.2)
    ]
    grasp = build_grasp(obj, project_contacts(obj, pts))
    res = friction_result(grasp, 0.6, G, **PLAIN)
    Mg = obj.mass * G
    assert res.cost == pytest.approx(Mg**2 / 3, rel=1e-6)
    # the object rests on the fingers (pushed up, the centroid below the COM) with the
    # paper's equal shares, which fit in the cones there
    u = res.push_direction
    assert u[2] > 0.999
    np.testing.assert_allclose(res.forces, np.tile(Mg * u / 3, (3, 1)), atol=1e-5 * Mg)
    assert res.friction.angle_to_frictionless < 1e-3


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


def normal_force_balance_matrix(grasp):
    """(6, 6) matrix of [forces; torques] for normal-only forces lambda_i and the weight u.

    Balance with frictionless contacts reads M (lambda, u) = 0 with lambda_i the normal
    force magnitudes; if M is nonsingular only lambda = 0, u = 0 solves it: no posture.
    """
    inward = -np.asarray(grasp.contacts.normals)
    com = np.asarray(grasp.object.com)
    P = np.asarray(grasp.contacts.positions) - com
    Mg = grasp.weight(G)
    M = np.zeros((6, 6))
    M[:3, :3] = inward.T
    M[3:, :3] = np.cross(P, inward).T
    M[:3, 3:] = -Mg * np.eye(3)
    return M


def test_frictionless_side_contacts_cannot_hold_at_any_posture(tmp_path):
    """Mu = 0, contacts on three side faces of a box at generic heights: no posture holds.

    Why: normal-only forces and the weight must satisfy six balance equations in six
    unknowns (three normal forces, the weight's direction), and that matrix is nonsingular.
    """
    obj = load_object("box")
    pts = [[-0.03, 0.0, 0.02], [0.03, 0.01, 0.035], [0.0, 0.04, -0.01]]
    grasp = build_grasp(obj, project_contacts(obj, pts))
    sv = np.linalg.svd(normal_force_balance_matrix(grasp), compute_uv=False)
    assert sv.min() > 1e-3 * sv.max()
    res = friction_result(grasp, 0.0, G, **PLAIN)
    assert not res.feasible and "mu = 0" in res.friction.reason
    out = tmp_path / "r.json"
    r = run_cli(
        "solve",
        "--object",
        "box",
        "--mu",
        "0",
        "--contacts=" + ";".join(",".join(map(str, p)) for p in pts),
        "--json",
        str(out),
    )
    assert r.returncode == 3 and r.stderr.count("\n") == 1
    doc = json.loads(out.read_text())
    assert doc["posture"]["feasible"] is False and doc["posture"]["reason"]
    assert doc["posture"]["cost"] is None and doc["forces"] == []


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


def test_given_posture_is_evaluated():
    """--posture with --mu evaluates the friction optimum there."""
    obj = load_object("box")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, posture=(math.radians(100), math.radians(10)), **PLAIN)
    u = direction_from_angles(math.radians(100), math.radians(10))
    ok, value = Reference(grasp, np.full(3, 0.5)).solve(u)
    assert res.mode == "given" and res.feasible == ok
    assert res.cost == pytest.approx(value, rel=1e-6)


def test_bad_mu_is_refused():
    """Mu must be finite, >= 0, one value or one per contact."""
    grasp = random_grasp(np.random.default_rng(0))
    for bad in (-0.1, math.nan, [0.5, 0.5]):
        with pytest.raises(InputError):
            FrictionModel(grasp, bad, G, **PLAIN)


def test_cli_friction_json_fields():
    """The JSON of a friction solve: model, frictionless cost, angle, fraction, per-contact data."""
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    p = doc["posture"]
    assert p["model"] == "friction" and p["feasible"] is True
    assert p["frictionless_cost"] == pytest.approx((doc["object"]["mass"] * G) ** 2 / 3)
    assert 0 <= p["angle_to_frictionless"] <= math.pi and 0 < p["feasible_fraction"] <= 1
    assert p["cost"] >= p["frictionless_cost"]
    for f in doc["forces"]:
        assert f["normal_force"] >= 0 and 0 <= f["friction_usage"] <= 1 + 1e-7
    s = run_cli("solve", "--object", "egg", "--mu", "0.5")
    assert "friction  mu 0.5" in s.stdout and "deg from the paper's posture" in s.stdout


@pytest.mark.parametrize("mu", ["-1", "abc", "0.5,0.5", "inf"])
def test_cli_bad_mu_exit_2(mu):
    """Malformed --mu values are bad input: exit 2, one error line."""
    r = run_cli("solve", "--object", "box", f"--mu={mu}")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and r.stderr.count("\n") == 1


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
        for sol, value in _agreeing(model, ref, fibonacci_sphere(40)):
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
    assert base.feasible and zero.Qu.shape[1] == 1  # mu = 0: upright only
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


class MarginReference(Reference):
    """The reference with margins: |f_t| <= (mu / S) f_n and f_n >= FN, from the physics directly."""

    def __init__(self, grasp, mu, margin, min_normal):
        n = grasp.n
        self.grasp = grasp
        self.f = cp.Variable(3 * n)
        self.w = cp.Parameter(6)
        normals = np.asarray(grasp.contacts.normals)
        cons = [np.asarray(grasp.L) @ self.f == self.w]
        for i in range(n):
            fi = self.f[3 * i : 3 * i + 3]
            fn = -normals[i] @ fi
            cons += [fn >= min_normal, cp.SOC(mu[i] / margin * fn, fi + fn * normals[i])]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.f)), cons)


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
        for sol, value in _agreeing(model, ref, fibonacci_sphere(16)):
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


@pytest.mark.parametrize("name", SHIPPED)
def test_the_global_optimum_with_margins_keeps_them(name):
    """The optimum with S = 1.5, FN = 0.3 N: every contact keeps both; a sweep does not beat it."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, margin=1.5, min_normal=0.3, push=0.0)
    assert res.feasible and res.friction.margin == 1.5 and res.friction.min_normal == 0.3
    assert (res.friction.normal_forces >= 0.3 - 1e-9).all()
    assert (res.friction.friction_usage <= 1 / 1.5 + 1e-7).all()
    model = FrictionModel(grasp, 0.5, G, margin=1.5, min_normal=0.3, push=0.0)
    assert res.cost <= model.solve_many(fibonacci_sphere(5000)).cost.min() * (1 + 1e-3)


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
        program = _socp.ConeProgram(model._P, model._c, model._G, model.rows.dims)
        for k, h in enumerate(model.rows.h(U)):
            inside = bool(_socp.in_cones(h[None], model.rows.dims)[0])
            status, _, _, _ = program.solve(h)
            assert batch.feasible[k] == (inside or status == _socp.OPTIMAL)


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
            return np.zeros(B, dtype=bool), np.full(B, math.inf), np.zeros((B, model.free_dims))

        def infeasible(u):
            return ForceSolution(False, np.asarray(u), None, None, None)

        monkeypatch.setattr(model, "_solve_many", nothing)
        monkeypatch.setattr(model, "solve", infeasible)
        monkeypatch.setattr(model, "tangent_step", lambda omega: (None, math.inf))
        with pytest.warns(HandposeWarning, match="feasible but not the least"):
            best = optimize_posture(model)
        assert best.feasible
        assert model.violation(best.forces) <= 0.0
        assert (model.normal_forces(best.forces) >= 0.1 * (1 - 1e-12)).all()
        residual = np.asarray(grasp.L) @ np.ravel(best.forces) - np.asarray(grasp.wrench(best.u, G))
        assert np.abs(residual).max() <= 1e-9 * grasp.weight(G)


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
