"""The small second-order-cone solver against cvxpy + Clarabel."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from handpose import _socp


def reference(P, c, G, h, dims):
    """The same problem in cvxpy, solved by Clarabel: (status, value)."""
    x = cp.Variable(G.shape[1])
    s = h - G @ x
    cons, o = [], 0
    for q in dims:
        cons.append(s[o] >= 0 if q == 1 else cp.SOC(s[o], s[o + 1 : o + q]))
        o += q
    obj = 0.5 * cp.quad_form(x, cp.psd_wrap(P)) + c @ x
    prob = cp.Problem(cp.Minimize(obj), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:  # Clarabel gives up on some random near-degenerate problems
        return "error", None
    return prob.status, prob.value


def random_problem(rng, d, dims, scale=1.0):
    m = int(sum(dims))
    A = rng.normal(size=(d, d))
    P = A @ A.T / d + 0.1 * np.eye(d)
    return P, rng.normal(size=d), rng.normal(size=(m, d)), scale * rng.normal(size=m), np.array(dims)


@pytest.mark.parametrize("dims", [[3, 3, 3], [3, 1, 4], [1, 1, 1, 1, 3], [5, 3]])
def test_matches_clarabel_on_random_problems(dims):
    """Optimal value within 1e-6 relative and the same feasibility verdict as Clarabel."""
    rng = np.random.default_rng(sum(dims))
    verdicts = {"optimal": 0, "infeasible": 0}
    for _ in range(60):
        P, c, G, h, d = random_problem(rng, 3, dims)
        status, x, z, _ = _socp.solve_one(P, c, G, h, d)
        ref_status, ref_value = reference(P, c, G, h, d)
        if ref_status == "error":
            continue
        if ref_status == "infeasible":
            assert status == _socp.INFEASIBLE
            # the certificate: z in K, G^T z = 0, h.z = -1
            assert np.abs(G.T @ z).max() < 1e-6 and h @ z == pytest.approx(-1.0)
            verdicts["infeasible"] += 1
            continue
        assert ref_status == "optimal" and status == _socp.OPTIMAL
        value = 0.5 * x @ P @ x + c @ x
        assert value == pytest.approx(ref_value, rel=1e-6, abs=1e-9)
        s = h - G @ x
        o = 0
        for q in d:  # x is feasible
            assert s[o] >= -1e-8 and np.linalg.norm(s[o + 1 : o + q]) <= s[o] + 1e-8
            o += q
        verdicts["optimal"] += 1
    assert verdicts["optimal"] > 5  # both kinds were exercised
    if dims != [1, 1, 1, 1, 3]:
        assert verdicts["infeasible"] > 5


def test_linear_objective_margin_problem():
    """P = 0 (a linear objective) works when the cones bound the problem."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        G = rng.normal(size=(9, 2))
        # maximize t such that (1 - t, G x) in SOC... : x = (y, t), bounded by a ball
        Gb = np.zeros((9 + 3, 3))
        Gb[:9, :2] = -G
        Gb[0:9:3, 2] = 1.0  # the margin t shifts each cone's axis
        hb = np.zeros(12)
        hb[:9] = rng.normal(size=9)
        hb[9] = 1.0
        Gb[10:, :2] = -np.eye(2)
        c = np.array([0.0, 0.0, -1.0])
        dims = np.array([3, 3, 3, 3])
        status, x, _, _ = _socp.solve_one(np.zeros((3, 3)), c, Gb, hb, dims)
        ref_status, ref_value = reference(np.zeros((3, 3)), c, Gb, hb, dims)
        assert ref_status == "optimal" and status == _socp.OPTIMAL
        assert c @ x == pytest.approx(ref_value, rel=1e-6, abs=1e-9)


def test_batch_equals_one_by_one():
    """solve_batch gives the same answers as solve_one, row by row."""
    rng = np.random.default_rng(5)
    P, c, G, _, dims = random_problem(rng, 3, [3, 3, 3])
    H = rng.normal(size=(50, 9))
    status, X = _socp.solve_batch(P, c, G, H, dims)
    for b in range(50):
        st, x, _, _ = _socp.solve_one(P, c, G, H[b], dims)
        assert st == status[b]
        if st == _socp.OPTIMAL:
            np.testing.assert_allclose(X[b], x, atol=1e-12)


def test_badly_scaled_problem_is_still_solved():
    """Constraint offsets a thousand times larger: still within 1e-6 of Clarabel."""
    rng = np.random.default_rng(11)
    done = 0
    for _ in range(40):
        P, c, G, h, dims = random_problem(rng, 3, [3, 3, 3], scale=1000.0)
        ref_status, ref_value = reference(P, c, G, h, dims)
        status, x, _, _ = _socp.solve_one(P, c, G, h, dims)
        if ref_status == "optimal":
            assert status == _socp.OPTIMAL
            assert 0.5 * x @ P @ x + c @ x == pytest.approx(ref_value, rel=1e-6)
            done += 1
    assert done > 3
