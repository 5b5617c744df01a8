"""Does the computed push capacity predict which planned grasps survive larger pushes?

Run: ``.venv/bin/python bench/bench_capacity.py [--object egg] [--top 30] [--step 0.05]``.
Plans the object with point fingers (no hand: fast, and no torque limits), mu 0.5 and the
default model (pushes of 0.3 M g, S = 1.75), then simulates each returned grasp in MuJoCo
(``handpose.check``) under pushes at the COM of growing size along each of the six world
axes (step, 2 step, ... up to ``--max`` M g, per axis until the first case that does not
hold). A grasp's survival is the smallest over the axes of the largest push held. Prints
per grasp the cost, the computed ``posture.push_capacity`` (real cones mu) and the survival,
and the Spearman rank correlation of capacity and survival (and, for comparison, of cost
and of the push at which the model first takes a normal force to 0).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.stats import spearmanr

from handpose.friction.model import FrictionModel
from handpose.io.scene import Scene
from handpose.pipeline import check
from handpose.planning.planner import plan
from handpose.sim.check import Case

MU = 0.5


def survival(sol, step: float, top: float) -> tuple[float, str]:
    """The largest push [M g] held along every world axis, and why the next one failed.

    The push grows per axis in multiples of step; the reason is the first failure of the
    push beyond it on the binding axis.
    """
    worst, why = top, "held up to --max"
    for k, axis in enumerate("xyz"):
        for sign in (1.0, -1.0):
            held, p, failed = 0.0, step, None
            while p <= worst + 1e-12:
                push = [0.0, 0.0, 0.0]
                push[k] = sign * p
                result = check(sol, [Case(f"push{sign * p:+.2f}{axis}", push=(push[0], push[1], push[2]))])
                case = result.check.cases[0]
                if not case.held:
                    failed = f"{'+' if sign > 0 else '-'}{axis}: {'; '.join(case.reasons)}"
                    break
                held, p = p, p + step
            if failed is not None and held < worst:  # a later axis can only lower the minimum
                worst, why = held, failed
    return worst, why


def normal_exit(sol, g: float) -> float:
    """The push [M g] at which the model's response first takes a contact's normal force to 0.

    The check counts a pad below 1 % of M g as lost: a diagnostic next to the capacity.
    """
    post = sol.posture
    fr = post.friction
    model = FrictionModel(post.grasp, fr.mu, g, margin=fr.margin, min_normal=fr.min_normal, push=fr.push)
    u = post.push_direction
    fn0 = model.normal_forces(post.forces)
    dfn = np.array([model.normal_forces(f) for f in model.disturbed_forces(u, post.forces, 1.0)]) - fn0
    falling = dfn < 0
    return float(np.min(-fn0[None] / np.where(falling, dfn, -np.inf), initial=np.inf, where=falling))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="egg")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--step", type=float, default=0.05, help="push increment [M g]")
    ap.add_argument("--max", type=float, default=2.0, help="largest push tried [M g]")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    grasps = plan(Scene(object=args.object, hand="none", mu=MU), top=args.top).grasps
    elapsed = time.perf_counter() - t0
    print(f"{args.object}, point fingers, mu {MU}: {len(grasps)} planned grasps ({elapsed:.1f} s)")
    print(
        f"{'#':>3} {'cost [N^2]':>11} {'capacity [Mg]':>14} {'fn=0 [Mg]':>11} {'survives [Mg]':>14}"
        "  first failure"
    )
    costs, caps, exits, held = [], [], [], []
    for i, sol in enumerate(grasps):
        fr = sol.posture.friction
        cap = float("inf") if fr.push_capacity is None else fr.push_capacity
        s, why = survival(sol, args.step, args.max)
        costs.append(sol.posture.cost)
        caps.append(cap)
        exits.append(normal_exit(sol, sol.scene.gravity))
        held.append(s)
        print(f"{i + 1:>3} {sol.posture.cost:>11.4f} {cap:>14.4f} {exits[-1]:>11.4f} {s:>14.2f}  {why}")
    if len(grasps) >= 3:
        rho, pval = spearmanr(caps, held)
        rho_c, pval_c = spearmanr(costs, held)
        print(f"Spearman(capacity, survival) = {rho:+.3f} (p = {pval:.3g}, n = {len(grasps)})")
        rho_n, pval_n = spearmanr(exits, held)
        print(f"Spearman(cost, survival)     = {rho_c:+.3f} (p = {pval_c:.3g})")
        print(f"Spearman(fn=0 push, survival) = {rho_n:+.3f} (p = {pval_n:.3g})")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
