"""Benchmark the friction posture optimization against the same search on a Clarabel loop.

Run: ``make bench`` or ``.venv/bin/python bench/bench_friction.py``. On the five shipped
objects (mu 0.5), with the pipeline's default margins (S = 2, FN = Mg) and without
(S = 1, FN = 0), without pushes (the cvxpy reference has none), it prints:

- the whole posture optimization (exact feasibility test, 800-direction sweep, refinement),
  median of 5 runs, with handpose's batch solver (vectorized numpy);
- the same search with every sweep direction solved by a warm Clarabel solver called
  directly (the strongest baseline: ``clarabel.DefaultSolver`` set up once, ``update(b=)``
  per direction), measured in the same process, and the ratio;
- the cost at the optimum against an independent cvxpy + Clarabel model of the physics.
"""

from __future__ import annotations

import statistics
import time
import warnings

import cvxpy as cp
import numpy as np

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.friction import socp as _socp
from handpose.friction.model import FrictionModel
from handpose.friction.search import optimize_posture
from handpose.geometry.objects import load_object

G = 9.81
MU = 0.5
OBJECTS = ["box", "sphere", "cylinder", "egg", "bottle"]


class ClarabelLoopModel(FrictionModel):
    """The same model whose batches are a loop over a warm Clarabel solver (the baseline)."""

    def evaluate(self, U, accuracy):
        """FrictionModel.evaluate with every direction solved by the warm Clarabel solver."""
        p = self.program
        U = np.atleast_2d(np.asarray(U, dtype=float))
        H = p.rows.h(U)
        program = _socp.ConeProgram(p.P, p.c, p.G, p.rows.dims, accuracy)
        feasible = np.zeros(len(U), dtype=bool)
        Y = np.zeros((len(U), p.free_dims))
        for b, h in enumerate(H):
            status, y, _, _ = program.solve(h)
            feasible[b] = status == _socp.OPTIMAL
            if feasible[b]:
                Y[b] = y
        base = ((U @ p.Phi_e.T) ** 2).sum(axis=1)
        cost = np.where(feasible, (base + (Y * Y).sum(axis=1)) * self.Mg**2, np.inf)
        return feasible, cost, Y


def reference_cost(grasp, mu, margin, min_normal, u):
    """The fixed-posture optimum in cvxpy + Clarabel, written from the physics."""
    n = grasp.n
    f = cp.Variable(3 * n)
    normals = np.asarray(grasp.contacts.normals)
    cons = [np.asarray(grasp.L) @ f == np.asarray(grasp.wrench(u, G))]
    for i in range(n):
        fi = f[3 * i : 3 * i + 3]
        fn = -normals[i] @ fi
        cons += [fn >= min_normal, cp.SOC(mu / margin * fn, fi + fn * normals[i])]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(f)), cons)
    problem.solve(solver=cp.CLARABEL)
    return problem.value


def timed(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    """Run and print the figures."""
    warnings.simplefilter("ignore")
    print(f"whole friction posture optimization, mu = {MU}, 3 contacts (median of 5 runs)")
    head = f"{'object':<9} {'margins':<12} {'handpose':>9} {'Clarabel loop':>14} {'ratio':>6}"
    print(head + f" {'V [N^2]':>10} {'vs cvxpy':>9}")
    ours_all, ratios = [], []
    for name in OBJECTS:
        obj = load_object(name)
        grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
        Mg = obj.mass * G
        for label, margin, fn in (("S=1, FN=0", 1.0, 0.0), ("S=2, FN=Mg", 2.0, Mg)):
            ours = FrictionModel(grasp, MU, G, margin=margin, min_normal=fn, push=0.0)
            base = ClarabelLoopModel(grasp, MU, G, margin=margin, min_normal=fn, push=0.0)
            optimize_posture(ours)  # warm both (imports, set-up)
            optimize_posture(base)
            t_ours = timed(lambda m=ours: optimize_posture(m))
            t_base = timed(lambda m=base: optimize_posture(m), 3)
            res = optimize_posture(ours)
            ref = reference_cost(grasp, MU, margin, fn, res.u)
            ours_all.append(t_ours)
            ratios.append(t_base / t_ours)
            print(
                f"{name:<9} {label:<12} {t_ours * 1e3:7.1f} ms {t_base * 1e3:11.1f} ms "
                f"{t_base / t_ours:5.2f}x {res.cost:10.4f} {abs(res.cost - ref) / ref:9.1e}"
            )
    print(
        f"median: handpose {statistics.median(ours_all) * 1e3:.1f} ms (target < 50 ms), "
        f"{statistics.median(ratios):.2f}x the Clarabel-loop search"
    )


if __name__ == "__main__":
    main()
