"""Choose the friction safety factor S by measurement: the least forces that hold pushes, simulated.

Run: ``.venv/bin/python bench/bench_least_force.py [--margins 1.25,1.5,1.75,2] [--floors 0,0.2] [--plans]``.
For the shipped objects (mu 0.5) it solves each grasp with the default model (pushes of
P = 0.3 M g along the six world axes, no fixed squeeze) at each (S, push floor delta) of the
grid (delta: every contact keeps f_n >= delta M g / n under each push), and with
the previous default (S = 2, a squeeze FN = M g per finger, no pushes), and runs
``handpose.check`` (MuJoCo) in the Allegro hand and with three point fingers:

1. V = sum |f|^2 of the plan and V / the previous default's, and the model's least normal
   force under the pushes in shares of M g / n (``fn push``; the floor binds where it is delta);
2. cases holding of the check's nine (nominal, mu -20 %, mass +20 %, 0.3 M g pushes);
3. cases holding of 12 harder ones (0.45 M g pushes on the axes, 0.3 M g on the four
   horizontal diagonals, mu -30 %, mass +40 %): the reserve;
4. with ``--plans``: the top-5 grasps ``handpose plan`` returns with the hand, each checked
   in the hand (nine cases), their costs and spread;
5. with ``--bounds``: the least V with which the model holds the harder pushes (0.45 M g,
   S = 1) or the rest state under mu -30 % (S = 1 / 0.7) at all, against 0.6 x today's V;
6. with ``--responses``: how well each response model predicts the change of the pad
   forces MuJoCo measures under each of the six pushes (|predicted - measured| / |measured|),
   the minimum-norm one and the stiffness-weighted one, in the hand at the default S.

The default S is the smallest of the grid with which every shipped grasp (hand and points)
and every top-5 planned one holds 9/9. A grasp whose forces a floor leaves unchanged (it
does not bind) is not simulated again: its verdicts are the delta = 0 ones (marked ``=``).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

from handpose.io.scene import Scene
from handpose.pipeline import check, solve
from handpose.planning.planner import plan
from handpose.sim.check import Case, default_cases

SHIPPED = ("box", "sphere", "cylinder", "egg", "bottle")
MU = 0.5
PUSH = 0.3
HANDS = ("allegro_right", "none")


def harder_cases() -> tuple[Case, ...]:
    """The 12 harder cases: stronger pushes on the axes, diagonal pushes, less friction, more mass."""
    cases = []
    for k, axis in enumerate("xyz"):
        for sign, text in ((1.0, "+"), (-1.0, "-")):
            p = [0.0, 0.0, 0.0]
            p[k] = sign * 0.45
            cases.append(Case(f"push0.45{text}{axis}", push=(p[0], p[1], p[2])))
    d = PUSH / math.sqrt(2.0)
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        cases.append(Case(f"push0.3diag{sx:+d}{sy:+d}", push=(sx * d, sy * d, 0.0)))
    cases.append(Case("mu-30%", mu_factor=0.7))
    cases.append(Case("mass+40%", mass_factor=1.4))
    return tuple(cases)


def _held(sol, cases=None) -> int | None:
    if not sol.realized:
        return None
    return sum(c.held for c in check(sol, cases).check.cases)


def _text(held: int | None, total: int) -> str:
    return "  n/a" if held is None else f"{held:>2}/{total}"


def settings_of(margin: float | None, floor: float = 0.0) -> dict:
    """Scene settings: None is the previous default (S 2, FN = M g, no pushes)."""
    if margin is None:
        return {"mu": MU, "margin": 2.0, "push": 0.0}
    return {"mu": MU, "margin": margin, "min_normal": 0.0, "push": PUSH, "push_floor": floor}


def label_of(margin: float, floor: float) -> str:
    return f"S {margin:g} d {floor:g}"


def least_pushed_normal(sol) -> float | None:
    """The model's least normal force under the pushes, in shares of M g / n (None: no posture)."""
    import numpy as np

    from handpose.hand.torques import torque_map
    from handpose.pipeline import _disturbed_model

    post = sol.posture
    if not post.feasible or post.friction is None or post.friction.push == 0:
        return None
    if sol.hand is not None and sol.hand.ok:
        model = _disturbed_model(post, torque_map(sol.hand, sol.grasp.contacts), 9.81)
    else:
        from handpose.friction.model import FrictionModel

        fr = post.friction
        model = FrictionModel(
            sol.grasp, fr.mu, 9.81, margin=fr.margin, push=fr.push, push_floor=fr.push_floor
        )
    states = model.disturbed_forces(np.asarray(post.push_direction), np.asarray(post.forces))
    fn = np.array([model.normal_forces(f) for f in states])
    return float(fn.min() * sol.grasp.n / sol.grasp.weight(9.81))


def _same(a, b) -> bool:
    """Whether two solutions carry the same forces at the same posture (a floor that does not bind)."""
    import numpy as np

    pa, pb = a.posture, b.posture
    if not (pa.feasible and pb.feasible):
        return pa.feasible == pb.feasible and (a.hand is None) == (b.hand is None)
    same = np.allclose(pa.forces, pb.forces, rtol=1e-6, atol=1e-9 * a.grasp.weight(9.81))
    if a.hand is not None and b.hand is not None:
        same = same and np.allclose(np.asarray(a.hand.object_pose), np.asarray(b.hand.object_pose), atol=1e-9)
    return bool(same)


def shipped(margins: list[float], floors: list[float]) -> dict:
    """Rows per (setting, object, fingers): V, held 9, held 12, reason, fn push, reused."""
    hard = harder_cases()
    rows = {}
    grid = [("today", None, 0.0)] + [(label_of(m, d), m, d) for m in margins for d in floors]
    for label, margin, floor in grid:
        for obj in SHIPPED:
            for hand in HANDS:
                extra = settings_of(margin, floor)
                if margin is None:
                    from handpose.geometry.objects import load_object

                    extra["min_normal"] = load_object(obj).mass * 9.81
                sol = solve(Scene(object=obj, hand=hand, **extra))
                V = sol.posture.cost if sol.posture.feasible else None
                base = (
                    rows.get((label_of(margin, 0.0), obj, hand)) if margin is not None and floor > 0 else None
                )
                if base is not None and _same(sol, base[-1]):
                    rows[label, obj, hand] = (
                        V,
                        base[1],
                        base[2],
                        sol.reason,
                        least_pushed_normal(sol),
                        True,
                        sol,
                    )
                else:
                    held9, held12 = _held(sol), _held(sol, hard)
                    rows[label, obj, hand] = (
                        V,
                        held9,
                        held12,
                        sol.reason,
                        least_pushed_normal(sol),
                        False,
                        sol,
                    )
            print(f"  {label} {obj} done", flush=True)
    return rows


def print_shipped(rows: dict, margins: list[float], floors: list[float]) -> None:
    print(f"== shipped grasps, mu {MU}: V [N^2], V / today's (S 2, FN = M g, no push), cases held")
    print("   9: the check's cases; 12: the harder ones; hand: Allegro, points: three point fingers")
    print("   fn push: the model's least normal force under the pushes [M g / n], points / hand")
    print("   '=': the floor does not bind (same forces as delta 0): the delta 0 verdicts")
    head = f"{'setting':<12} {'object':<9} {'V':>8} {'ratio':>6} {'hand 9':>7} {'pts 9':>6}"
    print(head + f" {'hand 12':>8} {'pts 12':>7} {'fn push':>11}")
    labels = ["today"] + [label_of(m, d) for m in margins for d in floors]
    summary = []
    for label in labels:
        tot = [0, 0, 0, 0]
        worst = 0.0
        for obj in SHIPPED:
            Vh, h9, h12, reason, fnh, reh, _ = rows[label, obj, "allegro_right"]
            Vp, p9, p12, _, fnp, rep, _ = rows[label, obj, "none"]
            V0 = rows["today", obj, "none"][0]
            ratio = f"{Vp / V0:6.2f}" if Vp is not None and V0 else "   n/a"
            worst = max(worst, Vp / V0 if Vp is not None and V0 else float("inf"))
            for i, v in enumerate((h9, p9, h12, p12)):
                tot[i] += v or 0
            V = f"{Vp:8.3f}" if Vp is not None else "    none"
            fn = " / ".join("  - " if x is None else f"{x:4.2f}" for x in (fnp, fnh))
            line = f"{label:<12} {obj:<9} {V} {ratio} {_text(h9, 9):>7} {_text(p9, 9):>6}"
            line += f" {_text(h12, 12):>8} {_text(p12, 12):>7} {fn:>11}"
            line += "  " + ("=" if rep else " ") + ("=" if reh else " ")
            if h9 is None and reason:
                line += f"  (hand: {reason[:70]})"
            print(line)
        n = len(SHIPPED)
        print(
            f"{label:<12} {'total':<9} {'':>8} {'':>6} {tot[0]:>3}/{9 * n} {tot[1]:>3}/{9 * n} "
            f"{tot[2]:>4}/{12 * n} {tot[3]:>4}/{12 * n}"
        )
        summary.append((label, worst, tot))
    n = len(SHIPPED)
    print("\n== summary: the largest V / today's over the objects, cases held (hand, points)")
    print(f"{'setting':<12} {'max ratio':>9} {'hand 9':>7} {'pts 9':>7} {'hand 12':>8} {'pts 12':>7}")
    for label, worst, tot in summary:
        print(
            f"{label:<12} {worst:9.2f} {tot[0]:>3}/{9 * n} {tot[1]:>3}/{9 * n} "
            f"{tot[2]:>4}/{12 * n} {tot[3]:>4}/{12 * n}"
        )


def plans(margins: list[float], top: int, floor: float = 0.0) -> None:
    print(f"\n== top-{top} planned grasps with the Allegro hand (handpose plan), each checked in the hand")
    print(f"{'setting':<8} {'object':<9} {'V of the top grasps [N^2]':<44} {'spread':>7}  held of 9")
    for label, margin in [("today", None)] + [(label_of(m, floor), m) for m in margins]:
        for obj in SHIPPED:
            extra = settings_of(margin, floor)
            if margin is None:
                extra.pop("min_normal", None)  # the planner's previous default: FN = M g
                from handpose.geometry.objects import load_object

                extra["min_normal"] = load_object(obj).mass * 9.81
            t = time.perf_counter()
            result = plan(Scene(object=obj, hand="allegro_right", **extra), top=top)
            costs = [s.posture.cost for s in result.grasps]
            held = [_held(s) for s in result.grasps]
            spread = (max(costs) / min(costs) - 1) * 100 if costs else math.nan
            print(
                f"{label:<8} {obj:<9} {' '.join(f'{c:.4g}' for c in costs):<44} {spread:6.2f}%  "
                f"{' '.join(_text(h, 9) for h in held)}  ({time.perf_counter() - t:.0f} s)",
                flush=True,
            )


def responses() -> None:
    import numpy as np

    from handpose.hand.torques import torque_map
    from handpose.pipeline import _hand_stiffness

    print("\n== response to a push: |predicted - measured change of the pad forces| / |measured|, hand")
    print(f"{'object':<9} {'min_norm (median, range)':<28} {'stiffness (median, range)':<28}")
    every: dict[str, list[float]] = {"min_norm": [], "stiffness": []}
    for obj in SHIPPED:
        sol = solve(Scene(object=obj, mu=MU, hand="allegro_right"))
        if not sol.realized:
            print(f"{obj:<9} not realized: {sol.reason}")
            continue
        chk = check(sol).check
        grasp, n = sol.grasp, sol.grasp.n
        R = np.asarray(sol.hand.object_pose)[:3, :3]
        L, support = np.asarray(grasp.L), np.asarray(grasp.support)
        K = _hand_stiffness(grasp, torque_map(sol.hand, sol.contacts))
        maps = {"min_norm": np.linalg.pinv(L), "stiffness": K @ L.T @ np.linalg.inv(L @ K @ L.T)}
        F0 = np.asarray(chk.case("nominal").forces)
        errors: dict[str, list[float]] = {k: [] for k in maps}
        pushes = {c.name: np.asarray(c.push) for c in default_cases()}
        for case in chk.cases:
            if not case.name.startswith("push"):
                continue
            p_mesh = R.T @ (pushes[case.name] * grasp.weight(9.81))
            measured = np.asarray(case.forces) - F0
            for label, X in maps.items():
                predicted = -(X @ (support @ p_mesh)).reshape(n, 3) @ R.T
                errors[label].append(float(np.linalg.norm(predicted - measured) / np.linalg.norm(measured)))
        cells = []
        for label in maps:
            e = errors[label]
            every[label] += e
            cells.append(_spread(e))
        print(f"{obj:<9} {cells[0]:<28} {cells[1]:<28}")
    cells = [_spread(e) for e in every.values() if e]
    if len(cells) == 2:
        print(f"{'all':<9} {cells[0]:<28} {cells[1]:<28}")


def bounds() -> None:
    """The least V the model needs to hold the harder cases at all, against the V target.

    The least V holding pushes of 0.45 M g along the six axes with the exact friction cone
    (S = 1) is a lower bound of the V of any forces that hold those pushes in the model, at
    any margin S >= 1 and any push floor; likewise S = 1 / 0.7 with 0.3 M g pushes for the
    rest state under mu -30 %. Where it exceeds 0.6 x today's V, no setting of the model
    meets both targets (V <= 0.6 x today's, and holding the harder cases).
    """
    print("\n== lower bounds: the least V [N^2] with which the model holds the harder cases at all")
    print("   today: S 2, FN = M g, no push (points); target: 0.6 x today's")
    print(
        "   push 0.45: pushes of 0.45 M g on the six axes, S 1 (the exact cone); mu -30 %: 0.3 M g, S 1/0.7"
    )
    head = f"{'object':<9} {'fingers':<8} {'today':>8} {'target':>8} {'push 0.45':>10} {'ratio':>6}"
    print(head + f" {'mu -30 %':>9} {'ratio':>6}")
    from handpose.geometry.objects import load_object

    for obj in SHIPPED:
        today = solve(
            Scene(object=obj, hand="none", **settings_of(None), min_normal=load_object(obj).mass * 9.81)
        )
        V0 = today.posture.cost
        for hand in HANDS:
            cells = []
            for push, margin in ((0.45, 1.0), (PUSH, 1.0 / 0.7)):
                sol = solve(Scene(object=obj, hand=hand, mu=MU, margin=margin, push=push, min_normal=0.0))
                V = sol.posture.cost if sol.posture.feasible and (hand == "none" or sol.realized) else None
                cells.append(f"{V:10.3f} {V / V0:6.2f}" if V is not None else f"{'none':>10} {'':>6}")
            name = "hand" if hand != "none" else "points"
            print(f"{obj:<9} {name:<8} {V0:8.3f} {0.6 * V0:8.3f} {cells[0]} {cells[1][1:]}", flush=True)


def _spread(e: list[float]) -> str:
    import numpy as np

    return f"{100 * np.median(e):5.1f} % ({100 * min(e):4.1f}-{100 * max(e):4.1f} %)"


def main() -> None:
    """Run and print the grid."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margins", default="1.25,1.5,1.75,2", help="the grid of S")
    parser.add_argument("--floors", default="0", help="the grid of the push floor delta [M g / n]")
    parser.add_argument("--plans", action="store_true", help="also plan and check the top grasps")
    parser.add_argument("--plans-only", action="store_true", help="only plan (at each S and the first floor)")
    parser.add_argument("--top", type=int, default=5)
    parser.add_argument("--responses", action="store_true", help="only measure the response models")
    parser.add_argument("--bounds", action="store_true", help="only the model's lower bounds of V")
    args = parser.parse_args()
    margins = [float(m) for m in args.margins.split(",")]
    floors = [float(d) for d in args.floors.split(",")]
    warnings.simplefilter("ignore")
    t = time.perf_counter()
    if args.responses:
        responses()
        return
    if args.bounds:
        bounds()
        print(f"\n({time.perf_counter() - t:.0f} s)")
        return
    if not args.plans_only:
        rows = shipped(margins, floors)
        print_shipped(rows, margins, floors)
    if args.plans or args.plans_only:
        plans(margins, args.top, floors[0])
    print(f"\n({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
