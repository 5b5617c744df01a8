"""Benchmark the MuJoCo physics check and compare the paper's posture with the friction posture.

Run: ``make bench`` or ``.venv/bin/python bench/bench_check.py``. For the shipped objects
(mu 0.5, the Allegro hand and three point fingers) it prints

1. timings: building the MuJoCo model, one nominal case, all nine cases;
2. the comparison a user asks for: how many of the nine cases hold, and the squared force
   sum |f|^2 the plan needs, for
   - the paper's optimum (push or pull: two fingers would have to pull),
   - the paper's posture with the friction model and the default margins,
   - the friction optimum without margins (S = 1, FN = 0),
   - the previous default: a squeeze of one weight per finger, S = 2, no pushes,
   - the friction optimum with the default margins (what ``handpose solve --mu`` plans:
     pushes of 0.3 M g, S = 1.75, no fixed squeeze).
"""

from __future__ import annotations

import math
import time
import warnings

from handpose.inputs import DEFAULT_MARGIN, DEFAULT_MIN_NORMAL_WEIGHTS, DEFAULT_PUSH
from handpose.io.scene import Scene
from handpose.pipeline import check, solve
from handpose.sim.check import SimModel, default_cases

SHIPPED = ("box", "sphere", "cylinder", "egg", "bottle")
MU = 0.5


def _solve(obj: str, hand: str, **scene) -> object:
    return solve(Scene(object=obj, hand=hand, **scene))


def timings() -> None:
    from handpose.pipeline import simulation_input

    print("== timings [s] (the first build in the process reads the hand's meshes)")
    print(f"{'object':<9} {'fingers':<8} {'build':>7} {'nominal':>8} {'9 cases':>8}  held")
    for hand in ("allegro_right", "none"):
        for obj in SHIPPED:
            sol = _solve(obj, hand, mu=MU)
            sim = simulation_input(sol)
            t = time.perf_counter()
            model = SimModel(sim)
            built = time.perf_counter() - t
            t = time.perf_counter()
            model.run(default_cases()[0])
            nominal = time.perf_counter() - t
            result = check(sol).check
            t_all = result.seconds - result.build_seconds
            held = sum(c.held for c in result.cases)
            print(f"{obj:<9} {hand[:7]:<8} {built:7.3f} {nominal:8.3f} {t_all:8.3f}  {held}/9")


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
        paper = _solve(obj, "none")
        weight = paper.object.mass * 9.81
        angles = (math.degrees(paper.posture.phi), math.degrees(paper.posture.theta))
        rows = [
            ("paper's optimum (fingers pull)", {}),
            ("paper's posture, friction + margins", {"mu": MU, "posture": angles}),
            ("friction optimum, no margins", {"mu": MU, "margin": 1.0, "min_normal": 0.0, "push": 0.0}),
            ("squeeze FN = M g, S 2, no pushes", {"mu": MU, "margin": 2.0, "min_normal": weight, "push": 0}),
            ("friction optimum + margins (default)", {"mu": MU}),
        ]
        for label, scene in rows:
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
    warnings.simplefilter("ignore")
    timings()
    comparison()


if __name__ == "__main__":
    main()
