"""Benchmark the MuJoCo physics check: time and verdicts before and after the fast run; the postures.

Run: ``make bench`` or ``.venv/bin/python bench/bench_check.py [--grid shipped,plans,least-force]
[--timestep 0.001]``. In one process it prints

1. seconds per check (the nine cases, the model's build included) of the shipped objects
   planned with ``--mu 0.5``, in the Allegro hand and with three point fingers: *before*
   (every case run on its own to the schedule's end, as the check did up to 0.x:
   ``Schedule(settle_window=0)`` and :func:`handpose.sim.run.run_case` per case) and
   *after* (:func:`handpose.sim.check.run_check`: the pushed cases forked from the
   unpushed run, a settled case stopped), the best of three, and their ratio;
2. the verdict of every case before and after on a grid of grasps, and whether they are
   the same: ``shipped`` (the five plans of part 3 for each shipped object, hand and point
   fingers), ``plans`` (the top-3 grasps ``handpose plan`` returns for each shipped object,
   hand and point fingers), ``least-force`` (the grid of ``bench/bench_least_force.py``:
   S in 1.25-2 and the previous default, the nine cases and the 12 harder ones; slow);
   ``--timestep`` also runs *after* at that timestep (a candidate) against *before*;
3. the comparison a user asks for: how many of the nine cases hold, and the squared force
   sum |f|^2 the plan needs, for
   - the paper's optimum (push or pull: two fingers would have to pull),
   - the paper's posture with the friction model and the default margins,
   - the friction optimum without margins (S = 1, FN = 0),
   - the previous default: a squeeze of one weight per finger, S = 2, no pushes,
   - the friction optimum with the default margins (what ``handpose solve --mu`` plans:
     pushes of 0.3 M g, S = inputs.DEFAULT_MARGIN, no fixed squeeze).

The machine is shared: the seconds vary with its load (the ratios, measured alternately in
the same process, less so).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

from handpose.exceptions import InputError
from handpose.inputs import DEFAULT_MARGIN, DEFAULT_MIN_NORMAL_WEIGHTS, DEFAULT_PUSH
from handpose.io.scene import Scene
from handpose.pipeline import check, simulation_input, solve
from handpose.sim.cases import Case, Schedule, default_cases
from handpose.sim.check import SimGrasp, SimModel, SimSettings, run_check
from handpose.sim.run import run_case

sys.path.insert(0, str(Path(__file__).parent))

SHIPPED = ("box", "sphere", "cylinder", "egg", "bottle")
HANDS = ("allegro_right", "none")
MU = 0.5
BEFORE = Schedule(settle_window=0.0)  # every case to the end, as up to 0.x


def before(sim: SimGrasp, cases: Sequence[Case]) -> tuple[tuple[bool, ...], float]:
    """The verdicts and seconds of the check as it was: each case on its own, to the end."""
    t = time.perf_counter()
    model = SimModel(sim)
    held = tuple(run_case(model, c, BEFORE).held for c in cases)
    return held, time.perf_counter() - t


def after(
    sim: SimGrasp, cases: Sequence[Case], settings: SimSettings | None = None
) -> tuple[tuple[bool, ...], float]:
    """The verdicts and seconds of the check now."""
    t = time.perf_counter()
    result = run_check(sim, cases, settings)
    return tuple(c.held for c in result.cases), time.perf_counter() - t


def _solve(obj: str, hand: str, **scene) -> object:
    return solve(Scene(object=obj, hand=hand, **scene))


def timings(repeat: int = 3) -> None:
    print("== seconds per check: nine cases, the model's build included (best of 3, alternating)")
    print(f"{'object':<9} {'fingers':<8} {'before':>7} {'after':>7} {'ratio':>6}  verdicts")
    cases = default_cases()
    sums = {hand: [0.0, 0.0] for hand in HANDS}
    for hand in HANDS:
        for obj in SHIPPED:
            sim = simulation_input(_solve(obj, hand, mu=MU))
            SimModel(sim)  # the first build in the process reads the hand's meshes
            tb, ta = math.inf, math.inf
            for _ in range(repeat):
                vb, t = before(sim, cases)
                tb = min(tb, t)
                va, t = after(sim, cases)
                ta = min(ta, t)
            sums[hand][0] += tb
            sums[hand][1] += ta
            same = "same" if va == vb else f"DIFFER: {vb} -> {va}"
            print(f"{obj:<9} {hand[:7]:<8} {tb:7.3f} {ta:7.3f} {tb / ta:6.1f}  {sum(va)}/9 held, {same}")
    for hand, (tb, ta) in sums.items():
        n = len(SHIPPED)
        print(f"{'mean':<9} {hand[:7]:<8} {tb / n:7.3f} {ta / n:7.3f} {tb / ta:6.1f}")


def _rows() -> list[tuple[str, dict]]:
    return [
        ("paper's optimum (fingers pull)", {}),
        ("paper's posture, friction + margins", {"mu": MU, "posture": "paper"}),
        ("friction optimum, no margins", {"mu": MU, "margin": 1.0, "min_normal": 0.0, "push": 0.0}),
        ("squeeze FN = M g, S 2, no pushes", {"mu": MU, "margin": 2.0, "min_normal": "weight", "push": 0}),
        ("friction optimum + margins (default)", {"mu": MU}),
    ]


def _scene(obj: str, scene: dict) -> dict:
    paper = _solve(obj, "none")
    out = dict(scene)
    if out.get("posture") == "paper":
        out["posture"] = (math.degrees(paper.posture.phi), math.degrees(paper.posture.theta))
    if out.get("min_normal") == "weight":
        out["min_normal"] = paper.object.mass * 9.81
    return out


def grid_shipped() -> list[tuple[str, object, tuple[Case, ...]]]:
    out = []
    for obj in SHIPPED:
        for label, scene in _rows():
            for hand in HANDS:
                out.append(
                    (f"{obj} {hand[:7]} {label}", _solve(obj, hand, **_scene(obj, scene)), default_cases())
                )
    return out


def grid_plans(top: int = 3) -> list[tuple[str, object, tuple[Case, ...]]]:
    from handpose.planning.planner import plan

    out = []
    for obj in SHIPPED:
        for hand in HANDS:
            result = plan(Scene(object=obj, hand=hand, mu=MU), top=top)
            for rank, sol in enumerate(result.grasps, 1):
                out.append((f"{obj} {hand[:7]} plan #{rank}", sol, default_cases()))
    return out


def grid_least_force() -> list[tuple[str, object, tuple[Case, ...]]]:
    from bench_least_force import harder_cases, settings_of

    from handpose.geometry.objects import load_object

    out = []
    for label, margin in [("previous default", None)] + [(f"S {m:g}", m) for m in (1.25, 1.5, 1.75, 2.0)]:
        for obj in SHIPPED:
            for hand in HANDS:
                extra = settings_of(margin)
                if margin is None:
                    extra["min_normal"] = load_object(obj).mass * 9.81
                sol = _solve(obj, hand, **extra)
                out.append((f"{obj} {hand[:7]} {label}", sol, default_cases() + harder_cases()))
    return out


def _marks(held: Sequence[bool]) -> str:
    return "".join("." if h else "x" for h in held)


GRIDS = {"shipped": grid_shipped, "plans": grid_plans, "least-force": grid_least_force}


def verdicts(grids: Sequence[str], timestep: float | None) -> None:
    candidate = None if timestep is None else SimSettings(timestep=timestep)
    print("\n== verdicts before and after, case by case ('.' held, 'x' failed)")
    head = f"{'grasp':<52} {'before':<22} {'after':<22} {'same':<5} {'t before':>8} {'t after':>8}"
    print(head + (f" {'dt ' + str(timestep):<22} {'same':<5}" if candidate else ""))
    total = {"grasps": 0, "cases": 0, "same": 0, "tb": 0.0, "ta": 0.0, "same_dt": 0}
    for grid in grids:
        for label, sol, cases in GRIDS[grid]():
            try:
                sim = simulation_input(sol)
            except InputError as err:  # nothing to simulate: no posture, or the hand cannot hold it
                print(f"{label:<52} n/a: {str(err)[:60]}")
                continue
            vb, tb = before(sim, cases)
            va, ta = after(sim, cases)
            same = "yes" if va == vb else "NO"
            line = f"{label:<52} {_marks(vb):<22} {_marks(va):<22} {same:<5} {tb:8.3f} {ta:8.3f}"
            total["grasps"] += 1
            total["cases"] += len(cases)
            total["same"] += sum(a == b for a, b in zip(va, vb))
            total["tb"] += tb
            total["ta"] += ta
            if candidate is not None:
                vc, _ = after(sim, cases, candidate)
                total["same_dt"] += sum(a == b for a, b in zip(vc, vb))
                line += f" {_marks(vc):<22} {'yes' if vc == vb else 'NO':<5}"
            print(line, flush=True)
    print(
        f"totals: {total['grasps']} grasps, {total['cases']} cases; verdicts the same after: "
        f"{total['same']}/{total['cases']}"
        + (f", at timestep {timestep}: {total['same_dt']}/{total['cases']}" if candidate else "")
        + f"; seconds before {total['tb']:.1f}, after {total['ta']:.1f}, "
        f"ratio {total['tb'] / max(total['ta'], 1e-9):.1f}"
    )


def _held(sol) -> str:
    if not sol.realized:
        return "  n/a"
    result = check(sol).check
    return f"{sum(c.held for c in result.cases):>3}/9"


def comparison() -> None:
    print(
        f"\n== paper's posture vs the friction posture, mu {MU}; defaults S = {DEFAULT_MARGIN:g}, "
        f"FN = {DEFAULT_MIN_NORMAL_WEIGHTS:g} Mg, pushes {DEFAULT_PUSH:g} Mg"
    )
    print("   cases holding of 9 (Allegro | point fingers); V = sum |f|^2 of the plan [N^2]")
    print(f"{'object':<9} {'plan':<34} {'V':>8} {'Allegro':>8} {'points':>7}")
    totals: dict[str, list[int]] = {}
    for obj in SHIPPED:
        for label, scene in _rows():
            scene = _scene(obj, scene)
            with_hand, points = _solve(obj, "allegro_right", **scene), _solve(obj, "none", **scene)
            V = with_hand.posture.cost
            a, b = _held(with_hand), _held(points)
            for key, value in ((f"{label} hand", a), (f"{label} points", b)):
                if value.strip() != "n/a":
                    totals.setdefault(key, []).append(int(value.split("/")[0]))
            v = f"{V:8.2f}" if V is not None else "    none"
            print(f"{obj:<9} {label:<34} {v} {a:>8} {b:>7}")
    print("totals (cases holding of all run):")
    for key, values in totals.items():
        print(f"  {key:<46} {sum(values):>3}/{9 * len(values)}")


def main() -> None:
    """Run and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default="shipped", help="comma-separated: shipped, plans, least-force")
    parser.add_argument("--timestep", type=float, default=None, help="also check at this timestep [s]")
    parser.add_argument("--no-comparison", action="store_true", help="skip part 3")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    timings()
    verdicts([g for g in args.grid.split(",") if g], args.timestep)
    if not args.no_comparison:
        comparison()


if __name__ == "__main__":
    main()
