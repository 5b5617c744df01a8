"""Benchmark the friction solver against cvxpy + Clarabel, measured in the same process.

Run: ``make bench`` or ``.venv/bin/python bench/bench_friction.py``. The baseline is the
fixed-posture problem written directly in cvxpy (all contact forces as variables, balance
as equalities, one cone per contact), parametrized by the wrench and warm (built once,
solved many times). Printed:

- one fixed-posture solve: baseline vs ours (``FrictionModel.solve``), and the ratio;
- batched fixed-posture solves over many postures: per-solve time and throughput ratio;
- the whole posture optimization: ours vs the same search (sweep + tangent-plane
  refinement) run with the baseline solver, with both costs.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
import warnings

import cvxpy as cp
import numpy as np

from handpose.contacts import project_contacts
from handpose.friction import FrictionModel, fibonacci_sphere, optimize_posture
from handpose.grasp import build_grasp
from handpose.objects import load_object

G = 9.81
MU = 0.5
OBJECTS = ["box", "sphere", "cylinder", "egg", "bottle"]


class CvxpyModel(FrictionModel):
    """The same model with every cone program solved by cvxpy + Clarabel (the baseline)."""

    def __init__(self, grasp, mu, g=G):
        super().__init__(grasp, mu, g)
        n = grasp.n
        normals = np.asarray(grasp.contacts.normals)
        L = np.asarray(grasp.L)
        support = np.asarray(grasp.support)
        # fixed posture: parameter u
        self.f = cp.Variable(3 * n)
        self.u = cp.Parameter(3)
        cons = [L @ self.f == self.Mg * support @ self.u] + self._cones(self.f, normals, n)
        self.fixed = cp.Problem(cp.Minimize(cp.sum_squares(self.f) / self.Mg**2), cons)
        # tangent plane at omega: u = omega + B t (three free directions here)
        self.t = cp.Variable(2)
        self.ft = cp.Variable(3 * n)
        self.omega = cp.Parameter(3)
        self.B = cp.Parameter((3, 2))
        u = self.omega + self.B @ self.t
        cons = [L @ self.ft == self.Mg * support @ u] + self._cones(self.ft, normals, n)
        self.plane = cp.Problem(cp.Minimize(cp.sum_squares(self.ft) / self.Mg**2), cons)

    def _cones(self, f, normals, n):
        out = []
        for i in range(n):
            fi = f[3 * i : 3 * i + 3]
            fn = -normals[i] @ fi
            out += [fn >= 0, cp.SOC(self.mu[i] * fn, fi + fn * normals[i])]
        return out

    def _solve_fixed(self, u):
        self.u.value = np.asarray(u, dtype=float)
        self.fixed.solve(solver=cp.CLARABEL)
        if self.fixed.status != "optimal":
            return False, math.inf
        return True, self.fixed.value * self.Mg**2

    def solve_many(self, U, tol=None):
        """Solve each direction with cvxpy (the baseline's sweep)."""
        out = [self._solve_fixed(u) for u in np.atleast_2d(U)]
        feasible = np.array([o[0] for o in out])
        cost = np.array([o[1] for o in out])
        return feasible, cost, np.zeros((len(out), 0))

    def solve(self, u):
        """One fixed-posture solve with cvxpy."""
        from handpose.friction import ForceSolution

        u = np.asarray(u, dtype=float) / np.linalg.norm(u)
        ok, cost = self._solve_fixed(u)
        forces = self.f.value.reshape(-1, 3) if ok else np.full((self.n, 3), np.nan)
        return ForceSolution(ok, u, cost, forces, np.zeros(0))

    def tangent_step(self, omega):
        """The tangent-plane program in cvxpy."""
        from handpose.friction import _tangent_basis

        self.omega.value = np.asarray(omega, dtype=float)
        self.B.value = _tangent_basis(omega)
        self.plane.solve(solver=cp.CLARABEL)
        if self.plane.status != "optimal":
            return None, math.inf
        w = omega + self.B.value @ self.t.value
        return w, float(self.plane.value) / float(w @ w)


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    """Run the benchmark and print the figures."""
    warnings.simplefilter("ignore")
    quick = "--quick" in sys.argv
    grasps = []
    for name in OBJECTS:
        obj = load_object(name)
        grasps.append((name, build_grasp(obj, project_contacts(obj, obj.default_contacts))))
    U = fibonacci_sphere(400 if quick else 2000)
    single_ours, single_base, batch_ours, batch_base, worst = [], [], [], [], 0.0
    for _name, grasp in grasps:
        ours = FrictionModel(grasp, MU, G)
        base = CvxpyModel(grasp, MU, G)
        ours.solve(U[0])  # compile / warm both
        base.solve(U[0])
        idx = np.arange(0, len(U), max(1, len(U) // 100))
        t = time.perf_counter()
        ref = [base._solve_fixed(U[i]) for i in idx]
        single_base.append((time.perf_counter() - t) / len(idx))
        t = time.perf_counter()
        mine = [ours.solve(U[i]) for i in idx]
        single_ours.append((time.perf_counter() - t) / len(idx))
        for (ok, c), s in zip(ref, mine):
            assert ok == s.feasible
            if ok:
                worst = max(worst, abs(s.cost - c) / c)
        t = time.perf_counter()
        ours.solve_many(U)
        batch_ours.append((time.perf_counter() - t) / len(U))
        batch_base.append(single_base[-1])
    sb, so = statistics.median(single_base), statistics.median(single_ours)
    bo = statistics.median(batch_ours)
    print(f"fixed-posture solve, mu = {MU}, 3 contacts, {len(grasps)} grasps x {len(U)} postures")
    print(f"  baseline cvxpy + Clarabel (parametrized, warm): {sb * 1e3:.3f} ms per solve")
    print(f"  handpose, one solve:                          {so * 1e6:.1f} us  -> {sb / so:.0f}x faster")
    print(f"  handpose, batched:                            {bo * 1e6:.1f} us per solve", end="")
    print(f" -> {sb / bo:.0f}x the throughput")
    print(f"  largest relative difference of the optimal cost: {worst:.2e}")

    print("posture optimization (global sweep + tangent-plane refinement):")
    ratios = []
    for name, grasp in grasps[: 2 if quick else len(grasps)]:
        ours = FrictionModel(grasp, MU, G)
        optimize_posture(ours)
        t_ours = timed(lambda m=ours: optimize_posture(m), 5)
        res_ours = optimize_posture(ours)
        base = CvxpyModel(grasp, MU, G)
        t = time.perf_counter()
        res_base = optimize_posture(base)
        t_base = time.perf_counter() - t
        ratios.append(t_base / t_ours)
        print(
            f"  {name:<9} ours {t_ours * 1e3:6.1f} ms (V = {res_ours.cost:.6f} N^2)   "
            f"baseline {t_base * 1e3:7.0f} ms (V = {res_base.cost:.6f} N^2)   "
            f"{t_base / t_ours:.0f}x, cost ratio {res_ours.cost / res_base.cost:.6f}"
        )
    print(f"  median speed-up {statistics.median(ratios):.0f}x (target >= 100x; ours target < 50 ms)")


if __name__ == "__main__":
    main()
