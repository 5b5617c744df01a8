"""Does the computed push capacity predict which planned grasps survive larger pushes?

Run: ``.venv/bin/python bench/bench_capacity.py [--object egg] [--top 30] [--step 0.05]
[--hand allegro_right] [--floor D]``.
Plans the object with point fingers (no hand: fast, and no torque limits; or with ``--hand``),
mu 0.5 and the default model (pushes of 0.3 M g, S = 1.75, the push floor ``--floor``),
then simulates each returned grasp in MuJoCo
(``handpose.check``) under pushes at the COM of growing size along each of the six world
axes (step, 2 step, ... up to ``--max`` M g, per axis until the first case that does not
hold). A grasp's survival is the smallest over the axes of the largest push held. Prints
per grasp the cost, the computed ``posture.push_capacity`` (real cones mu, normal forces
above the push floor) and the survival, and the Spearman rank correlation of capacity and
survival (and, for comparison, of cost, of the push at which the model first takes a normal
force to 0, and, with point fingers, of both computed with the response of the simulated
point fingers' own stiffness: a spring ``finger_stiffness`` along the normal in series with
the pad contact, the pad's stiffness across).
"""

from __future__ import annotations

import argparse
import math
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


def point_stiffness(sol) -> np.ndarray:
    """(3n, 3n) the simulated point fingers' contact stiffness [N/m], mesh axes.

    Each finger slides along its normal on a spring (``SimSettings.finger_stiffness``) in
    series with its pad contact (``M / (d_max t_c)^2``, as the pipeline's hand stiffness);
    across the normal only the pad yields.
    """
    from handpose.sim.check import SimSettings

    st = SimSettings()
    grasp = sol.posture.grasp
    pad = grasp.object.mass / (st.contact_dmax * st.contact_timeconst) ** 2
    normal = 1.0 / (1.0 / st.finger_stiffness + 1.0 / pad)
    K = np.zeros((3 * grasp.n, 3 * grasp.n))
    for i, nrm in enumerate(np.asarray(grasp.contacts.normals)):
        P = np.outer(nrm, nrm)
        K[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = normal * P + pad * (np.eye(3) - P)
    return K


def model_of(sol, g: float, stiffness=None) -> FrictionModel:
    """The posture's friction model (its own response, with the hand's; or the stiffness one given)."""
    post = sol.posture
    fr = post.friction
    if stiffness is None and sol.hand is not None:
        from handpose.hand.torques import torque_map
        from handpose.pipeline import _disturbed_model

        return _disturbed_model(post, torque_map(sol.hand, post.grasp.contacts), g)
    return FrictionModel(
        post.grasp,
        fr.mu,
        g,
        margin=fr.margin,
        min_normal=fr.min_normal,
        push=fr.push,
        push_floor=fr.push_floor,
        stiffness=stiffness,
    )


def normal_exit(sol, g: float, stiffness=None) -> float:
    """The push [M g] at which the model's response first takes a contact's normal force to 0.

    The check counts a pad below 1 % of M g as lost: a diagnostic next to the capacity.
    """
    post = sol.posture
    model = model_of(sol, g, stiffness)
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
    ap.add_argument("--hand", default="none", help="plan and simulate in this hand (default: point fingers)")
    ap.add_argument("--floor", type=float, default=None, help="the push floor delta (default: inputs')")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    scene = Scene(object=args.object, hand=args.hand, mu=MU, push_floor=args.floor)
    grasps = plan(scene, top=args.top).grasps
    elapsed = time.perf_counter() - t0
    points = args.hand == "none"
    fingers = "point fingers" if points else args.hand
    floor = grasps[0].posture.friction.push_floor if grasps else math.nan
    print(
        f"{args.object}, {fingers}, mu {MU}, push floor {floor:g}: {len(grasps)} planned grasps "
        f"({elapsed:.1f} s)"
    )
    print(
        f"{'#':>3} {'cost [N^2]':>11} {'capacity [Mg]':>14} {'fn=0 [Mg]':>11} {'cap K [Mg]':>11}"
        f" {'fn=0 K [Mg]':>12} {'survives [Mg]':>14}  first failure"
    )
    columns: dict[str, list[float]] = {k: [] for k in ("cost", "capacity", "fn=0", "capacity K", "fn=0 K")}
    held = []
    for i, sol in enumerate(grasps):
        fr = sol.posture.friction
        g = sol.scene.gravity
        cap = float("inf") if fr.push_capacity is None else fr.push_capacity
        s, why = survival(sol, args.step, args.max)
        columns["cost"].append(sol.posture.cost)
        columns["capacity"].append(cap)
        columns["fn=0"].append(normal_exit(sol, g))
        if points:  # the simulated point fingers' own stiffness as the response
            K = point_stiffness(sol)
            capK = model_of(sol, g, K).push_capacity(sol.posture.push_direction, sol.posture.forces)
            columns["capacity K"].append(math.inf if capK is None else capK)
            columns["fn=0 K"].append(normal_exit(sol, g, K))
        else:
            columns["capacity K"].append(math.nan)
            columns["fn=0 K"].append(math.nan)
        held.append(s)
        print(
            f"{i + 1:>3} {sol.posture.cost:>11.4f} {cap:>14.4f} {columns['fn=0'][-1]:>11.4f}"
            f" {columns['capacity K'][-1]:>11.4f} {columns['fn=0 K'][-1]:>12.4f} {s:>14.2f}  {why}",
            flush=True,
        )
    if len(grasps) >= 3:
        for name, values in columns.items():
            if not np.isfinite(values).any():
                continue
            rho, pval = spearmanr(values, held)
            print(f"Spearman({name}, survival) = {rho:+.3f} (p = {pval:.3g}, n = {len(grasps)})")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
