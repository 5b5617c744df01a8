"""The cone-program solvers (Clarabel directly, the vectorized batch solver) against cvxpy."""

from __future__ import annotations

import subprocess
import sys

import cvxpy as cp
import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.exceptions import InputError
from handpose.friction import socp as _socp
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.geometry.objects import load_object
from tests.conftest import SHIPPED

LAYOUTS = [[3, 3, 3], [3, 1, 4], [1, 1, 1, 1, 3], [5, 3], [3, 3, 3, 3, 3, 3, 1, 1]]
VALUE_REL = 1e-6  # optimal values against the reference (both solved to 1e-9)
VALUE_ABS = 1e-8  # floor for values near 0 [units of the objective]
CERT_TOL = 1e-6  # |G^T z| of a certificate over |G| |z|: Clarabel stops near 2e-7 at tol 1e-9


class Reference:
    """One P, c, G and cone layout in cvxpy, parametrized by h and solved by Clarabel."""

    def __init__(self, P, c, G, dims):
        self.x = cp.Variable(G.shape[1])
        self.h = cp.Parameter(G.shape[0])
        s = self.h - G @ self.x
        cons, o = [], 0
        for q in dims:
            cons.append(s[o] >= 0 if q == 1 else cp.SOC(s[o], s[o + 1 : o + q]))
            o += q
        objective = 0.5 * cp.quad_form(self.x, cp.psd_wrap(P)) + c @ self.x
        self.problem = cp.Problem(cp.Minimize(objective), cons)

    def solve(self, h):
        """(status, value): 'optimal', 'infeasible', or 'error' when Clarabel is unsure."""
        self.h.value = np.asarray(h, dtype=float)
        try:
            self.problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return "error", None
        status = self.problem.status
        return (status, self.problem.value) if status in ("optimal", "infeasible") else ("error", None)


def random_data(rng, d, dims):
    """P positive definite, c, G for a cone layout, then a ball cone |x| <= t of dimension d + 1.

    The ball keeps the feasible sets bounded, so that no problem is feasible only at infinity
    (weakly infeasible), where solvers' verdicts depend on their tolerances.
    """
    A = rng.normal(size=(d, d))
    P = A @ A.T / d + 0.1 * np.eye(d)
    G = np.vstack([rng.normal(size=(int(sum(dims)), d)), np.zeros((1, d)), -np.eye(d)])
    return P, rng.normal(size=d), G, np.array([*dims, d + 1])


def random_offsets(rng, dims, count, scale=1.0):
    """(count, m) offsets h: noise plus multiples -4 to 4 of the cones' identity e.

    Shifted far along e a problem is feasible, far against it infeasible, so both kinds
    occur for any G; the ball's radius (the last cone's t) is 1 to 10.
    """
    e = np.zeros(int(sum(dims)))
    heads = np.concatenate([[0], np.cumsum(dims)[:-1]])
    e[heads] = 1.0
    H = rng.normal(size=(count, len(e))) + np.linspace(-4.0, 4.0, count)[:, None] * e
    H[:, heads[-1] :] = 0.0
    H[:, heads[-1]] = rng.uniform(1.0, 10.0, count)
    return scale * H


def value(P, c, x):
    return 0.5 * x @ P @ x + c @ x


def assert_feasible(G, h, dims, x, tol=1e-7):
    """Check that h - G x lies in K up to tol (relative to |h| + |G x|)."""
    s = h - G @ x
    scale = 1.0 + np.abs(h).max() + np.abs(G @ x).max()
    o = 0
    for q in dims:
        assert s[o] >= -tol * scale and np.linalg.norm(s[o + 1 : o + q]) <= s[o] + tol * scale
        o += q


def assert_certificate(G, h, dims, z):
    """Check that z proves infeasibility: z in K, G^T z = 0, h.z = -1."""
    assert h @ z == pytest.approx(-1.0, rel=1e-9)
    assert np.linalg.norm(G.T @ z) <= CERT_TOL * np.linalg.norm(G) * np.linalg.norm(z)
    assert_feasible(np.zeros_like(G), z, dims, np.zeros(G.shape[1]), tol=CERT_TOL)


@pytest.mark.parametrize("dims", LAYOUTS)
def test_both_solvers_match_cvxpy_on_random_problems(dims):
    """Both solvers give cvxpy's verdict and its optimal value within 1e-6, with certificates."""
    rng = np.random.default_rng(len(LAYOUTS) * sum(dims) + len(dims))
    P, c, G, dims = random_data(rng, 3, dims)
    H = random_offsets(rng, dims, 60)
    ref = Reference(P, c, G, dims)
    status_b, X_b = _socp.solve_batch(P, c, G, H, dims)
    program = _socp.ConeProgram(P, c, G, dims)
    seen = {"optimal": 0, "infeasible": 0}
    for b, h in enumerate(H):
        ref_status, ref_value = ref.solve(h)
        if ref_status == "error":
            continue
        status, x, z, _ = program.solve(h)
        if ref_status == "infeasible":
            assert status == _socp.INFEASIBLE and status_b[b] == _socp.INFEASIBLE
            assert_certificate(G, h, dims, z)
            assert np.isnan(x).all() and np.isnan(X_b[b]).all()
        else:
            assert ref_status == "optimal"
            assert status == _socp.OPTIMAL and status_b[b] == _socp.OPTIMAL
            for xs in (x, X_b[b]):
                assert value(P, c, xs) == pytest.approx(ref_value, rel=VALUE_REL, abs=VALUE_ABS)
                assert_feasible(G, h, dims, xs)
        seen[ref_status] += 1
    assert seen["optimal"] >= 3 and seen["infeasible"] >= 3  # both kinds were exercised


def margin_problem(rng, ncones=3, ny=2):
    """The margin problem: max t s.t. Cy y + h - t e in K (contact cones), |y| <= 1."""
    m = 3 * ncones
    Cy = rng.normal(size=(m, ny))
    e = np.zeros(m)
    e[::3] = 1.0
    G = np.zeros((m + 1 + ny, ny + 1))  # x = (y, t)
    h = np.zeros(m + 1 + ny)
    G[:m, :ny] = -Cy
    G[:m, ny] = e
    h[:m] = rng.normal(size=m)
    h[m] = 1.0
    G[m + 1 :, :ny] = -np.eye(ny)
    c = np.zeros(ny + 1)
    c[ny] = -1.0
    return np.zeros((ny + 1, ny + 1)), c, G, h, np.array([3] * ncones + [1 + ny])


def test_linear_objective_margin_problem():
    """With P = 0 and a ball cone of dimension 1 + ny, both solvers find cvxpy's margin."""
    rng = np.random.default_rng(3)
    for k in range(20):
        P, c, G, h, dims = margin_problem(rng, ny=2 + k % 2)  # ball of dimension 3 or 4
        ref_status, ref_value = Reference(P, c, G, dims).solve(h)
        status, x, _, _ = _socp.solve_one(P, c, G, h, dims)
        status_b, X_b = _socp.solve_batch(P, c, G, h[None], dims)
        assert ref_status == "optimal" and status == _socp.OPTIMAL and status_b[0] == _socp.OPTIMAL
        assert c @ x == pytest.approx(ref_value, rel=VALUE_REL, abs=VALUE_ABS)
        assert c @ X_b[0] == pytest.approx(ref_value, rel=VALUE_REL, abs=VALUE_ABS)


def test_badly_scaled_problems_are_still_solved():
    """Constraint offsets a thousand times larger than G: both solvers within 1e-6 of cvxpy."""
    rng = np.random.default_rng(11)
    solved = 0
    for k in range(40):
        P, c, G, dims = random_data(rng, 3, [3, 3, 3])
        h = random_offsets(rng, dims, 40, scale=1000.0)[k]  # the k-th shift along e
        ref_status, ref_value = Reference(P, c, G, dims).solve(h)
        status, x, _, _ = _socp.solve_one(P, c, G, h, dims)
        status_b, X_b = _socp.solve_batch(P, c, G, h[None], dims)
        if ref_status == "optimal":
            assert status == _socp.OPTIMAL and status_b[0] == _socp.OPTIMAL
            assert value(P, c, x) == pytest.approx(ref_value, rel=VALUE_REL)
            assert value(P, c, X_b[0]) == pytest.approx(ref_value, rel=VALUE_REL)
            solved += 1
        elif ref_status == "infeasible":
            assert status == _socp.INFEASIBLE and status_b[0] == _socp.INFEASIBLE
    assert solved > 3


def test_batch_equals_one_by_one():
    """A problem's answer in a batch is its answer alone: same verdict, value within 1e-9."""
    rng = np.random.default_rng(5)
    P, c, G, dims = random_data(rng, 3, [3, 3, 3])
    H = random_offsets(rng, dims, 50)
    status, X = _socp.solve_batch(P, c, G, H, dims)
    for b in range(50):
        st, x = _socp.solve_batch(P, c, G, H[b : b + 1], dims)
        assert st[0] == status[b]
        if st[0] == _socp.OPTIMAL:
            assert value(P, c, X[b]) == pytest.approx(value(P, c, x[0]), rel=1e-9, abs=1e-12)


def test_warm_program_equals_a_fresh_one():
    """Re-solving a set-up ConeProgram for a new h gives what a freshly built one gives."""
    rng = np.random.default_rng(8)
    P, c, G, dims = random_data(rng, 3, [3, 1, 4])
    program = _socp.ConeProgram(P, c, G, dims)
    for h in random_offsets(rng, dims, 10):
        warm, fresh = program.solve(h), _socp.solve_one(P, c, G, h, dims)
        assert warm[0] == fresh[0]
        np.testing.assert_allclose(warm[1], fresh[1], rtol=1e-12, atol=1e-12)


def test_unbounded_problems_are_not_optimal():
    """For max x s.t. x >= 0 Clarabel says UNBOUNDED and the batch solver claims no optimum."""
    P, c, G, h, dims = np.zeros((1, 1)), np.array([-1.0]), np.array([[-1.0], [0.0]]), np.zeros(2), [1, 1]
    assert _socp.solve_one(P, c, G, h, dims)[0] == _socp.UNBOUNDED
    assert _socp.solve_batch(P, c, G, h[None], dims)[0][0] != _socp.OPTIMAL


def test_solvers_agree_on_the_friction_problems_of_the_shipped_objects():
    """On the posture sweep of each shipped object both solvers agree: verdicts, V within 1e-6."""
    for name in SHIPPED:
        obj = load_object(name)
        grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
        for mu in (0.2, 0.5, 1.0):
            model = FrictionModel(grasp, mu, margin=1.0, min_normal=0.0)
            U = fibonacci_sphere(300)
            H = model.program.rows.h(U)
            status_b, Y_b = _socp.solve_batch(
                model.program.P, model.program.c, model.program.G, H, model.program.rows.dims
            )
            program = _socp.ConeProgram(
                model.program.P, model.program.c, model.program.G, model.program.rows.dims
            )
            base = model.program.base_cost(U)
            for b, h in enumerate(H):
                status, y, _, _ = program.solve(h)
                assert status == status_b[b] and status in (_socp.OPTIMAL, _socp.INFEASIBLE)
                if status == _socp.OPTIMAL:  # V / (Mg)^2
                    assert base[b] + Y_b[b] @ Y_b[b] == pytest.approx(base[b] + y @ y, rel=VALUE_REL)


def test_in_cones_matches_a_cone_by_cone_check():
    """in_cones agrees with t >= 0 and |v| <= t checked cone by cone, for mixed layouts."""
    rng = np.random.default_rng(4)
    for dims in LAYOUTS:
        S = rng.normal(size=(500, sum(dims)))
        S[:, 0] += 1.5
        expected = np.ones(len(S), dtype=bool)
        o = 0
        for q in dims:
            expected &= (S[:, o] >= 0) & (np.linalg.norm(S[:, o + 1 : o + q], axis=1) <= S[:, o])
            o += q
        np.testing.assert_array_equal(_socp.in_cones(S, np.array(dims)), expected)


def test_answers_are_fresh_arrays():
    """Changing a returned x or z does not change the next answer of the same ConeProgram."""
    rng = np.random.default_rng(9)
    P, c, G, dims = random_data(rng, 3, [3, 3, 3])
    h = random_offsets(rng, dims, 1)[0] + 5.0 * (np.arange(len(G)) % 3 == 0) * (np.arange(len(G)) < 9)
    program = _socp.ConeProgram(P, c, G, dims)
    status, x, z, _ = program.solve(h)
    assert status == _socp.OPTIMAL
    first = x.copy()
    x[:] = 7.0
    z[:] = 7.0
    np.testing.assert_array_equal(program.solve(h)[1], first)


def test_shapes_that_do_not_fit_are_refused():
    """Mismatched P, c, G or cone dimensions raise InputError naming the shapes."""
    P, c, G = np.eye(2), np.zeros(2), np.ones((3, 2))
    with pytest.raises(InputError, match="sum to 3"):
        _socp.ConeProgram(P, c, G, [2])
    with pytest.raises(InputError, match="do not fit"):
        _socp.solve_batch(np.eye(3), c, G, np.zeros((1, 3)), [3])
    with pytest.raises(InputError, match="columns"):
        _socp.solve_batch(P, c, G, np.zeros((1, 4)), [3])


def test_importing_the_friction_model_compiles_nothing():
    """`import handpose.friction.model` loads neither numba nor any other JIT compiler."""
    code = (
        "import sys, handpose.friction.model; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_stalled_clarabel_solve_is_retried():
    """On a problem where Clarabel stalls short of 1e-9 (0.11), ConeProgram still finds the optimum."""
    rng = np.random.default_rng(58)
    A = rng.normal(size=(3, 3))
    P, c, G = A @ A.T / 3 + 0.1 * np.eye(3), rng.normal(size=3), rng.normal(size=(8, 3))
    dims = np.array([5, 3])
    e = np.array([1.0, 0, 0, 0, 0, 1.0, 0, 0])
    H = rng.normal(size=(60, 8)) + rng.uniform(-2.0, 2.0, (60, 1)) * e
    ref_status, ref_value = Reference(P, c, G, dims).solve(H[15])
    status, x, _, _ = _socp.ConeProgram(P, c, G, dims).solve(H[15])
    assert ref_status == "optimal" and status == _socp.OPTIMAL
    assert value(P, c, x) == pytest.approx(ref_value, rel=VALUE_REL)


def test_single_solves_default_to_the_tolerances_object():
    """Clarabel's single solves use tol.cone_solve (tolerances.py), not a constant of their own."""
    import inspect

    from handpose.tolerances import tol

    for fn in (_socp.ConeProgram.__init__, _socp.solve_one, _socp.solve_batch):
        assert inspect.signature(fn).parameters["tol"].default == tol.cone_solve
    assert not hasattr(_socp, "TOL") and not hasattr(_socp, "SAFE_TOL")
