"""Benchmark grasp planning: speed per stage and quality against exhaustive and random search.

Run: ``make bench`` or ``.venv/bin/python bench/bench_plan.py [--quick] [--no-exhaustive] [--hand
NAME] [--objects A,B,PATH@SCALE] [--seed N | --seeds 0,1,2]``. On the shipped objects, with the pipeline's
defaults (mu 0.5, S = inputs.DEFAULT_MARGIN, FN = 0, pushes 0.3 Mg; the plan at seed N, default the
planner's), it prints

0. with ``--speed [PYBULLET_DATA]``: the plan against one solve of the same scene (the
   plan's top-1 contacts), with the Allegro hand and without, in one warm process (each
   object planned once before it is timed; the plan and three solves alternate, ratios
   from the same run), on the shipped objects and, given pybullet's data folder, real
   meshes (random objects 000-002 at their URDFs' scale 0.015, and the mug). It uses the
   public API only (``handpose.plan``, ``handpose.solve``), so the same command measures
   an older checkout (``PYTHONPATH=/old/src``). Wall seconds and process (CPU) seconds
   both: on a loaded machine the CPU ratio is the steadier one. Where the planner has the
   push-free bound (``planner.BOUND_SCREEN``), the plan is also timed without it ("before",
   every candidate screened with the pushes), alternating, in the same run. Then

1. speed: a whole plan with the Allegro hand and without, and candidates per second of
   each stage (screen; exact: the global posture optimization, with the hand the whole
   pipeline with IK and torques; realize: the pipeline solve of the kept grasps);
2. quality:
   - exhaustive: every screened candidate of the plan optimized exactly (and, with the
     hand, realized): the plan's top-1 must be the best of its own set (ratio ~1);
   - random: a plain uniform-random sampler (three points uniform over the hull's area,
     no opposition, no refinement) given 10x the candidates, screened, optimized and
     realized the same way: the plan's top-1 must be no worse (ratio <= 1);
   - with ``--seeds``: only the random ratio, at each plan seed (the random search run
     once), with its median and how many seeds meet it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

SHIPPED = ["box", "sphere", "cylinder", "egg", "bottle"]
MU = 0.5


def realized_cost(obj, scene, positions):
    """The pipeline's cost for these contacts, or inf when the hand cannot hold them."""
    from handpose.pipeline import solve_object

    sol = solve_object(obj, dataclasses.replace(scene, contacts=np.asarray(positions)))
    return sol.posture.cost if sol.realized else math.inf


def best_of(obj, scene, sets, exhaustive):
    """The least realized cost over contact sets: all of them (exhaustive) or the screened best."""
    from handpose.friction.directions import fibonacci_sphere
    from handpose.friction.model import FrictionModel
    from handpose.friction.search import least_costs, optimize_posture
    from handpose.pipeline import planning_margins
    from handpose.planning.planner import COARSE_DIRECTIONS, EXACT_WITHIN, candidate_grasp

    g = float(scene.gravity)
    margin, fn, push = planning_margins(scene, obj.mass * g)
    fits = None
    if not obj.on_hull:  # on a real surface, as the planner: only where a fingertip fits
        from handpose.geometry.surface import TipFit
        from handpose.hand.reach import hand_reach
        from handpose.planning.planner import POINT_FINGER_RADIUS

        hand = scene.hand not in (None, "none")
        fits = TipFit(obj, hand_reach(scene.hand).tip_radius if hand else POINT_FINGER_RADIUS)
    grasps = [x for x in (candidate_grasp(obj, p, fits) for p in sets) if x is not None]
    models = [FrictionModel(gr, MU, g, margin=margin, min_normal=fn, push=push) for gr in grasps]
    screened, _ = least_costs(models, fibonacci_sphere(COARSE_DIRECTIONS))
    order = np.argsort(screened, kind="stable")
    exact = []
    best = math.inf
    for k in order:
        if not math.isfinite(screened[k]) or (not exhaustive and screened[k] > EXACT_WITHIN * best):
            break
        found = optimize_posture(models[k])
        if found.feasible:
            exact.append((found.cost, k))
            best = min(best, found.cost)
    exact.sort()
    hand = scene.hand not in (None, "none")
    for cost, k in exact:  # realize best first: the first that holds is the best realizable
        value = realized_cost(obj, scene, np.asarray(grasps[k].contacts.positions)) if hand else cost
        if math.isfinite(value):
            return value, len(grasps)
    return math.inf, len(grasps)


def random_sets(obj, n, seed):
    from handpose.geometry.surface import Surface

    rng = np.random.default_rng(seed)
    p, _ = Surface(obj).sample(rng, 3 * n)
    return list(p.reshape(n, 3, 3))


def speed_objects(data: str | None) -> list[tuple[str, float | None]]:
    """(object, scale) of the speed table: the shipped objects, then real meshes from pybullet's data."""
    out: list[tuple[str, float | None]] = [(name, None) for name in SHIPPED]
    if data:
        out += [(f"{data}/random_urdfs/{k:03d}/{k:03d}.obj", 0.015) for k in range(3)]
        out.append((f"{data}/objects/mug.obj", 1.0))
    return out


def _timed_plan(handpose, scene, bound: bool | None):
    """(plan, wall s, cpu s) with the push-free bound on or off (None: the planner's default)."""
    import handpose.planning.planner as planner

    old = getattr(planner, "BOUND_SCREEN", None)
    if bound is not None and old is not None:
        planner.BOUND_SCREEN = bound
    try:
        wall, cpu = time.perf_counter(), time.process_time()
        result = handpose.plan(scene)
        return result, time.perf_counter() - wall, time.process_time() - cpu
    finally:
        if old is not None:
            planner.BOUND_SCREEN = old


def speed(data: str | None) -> None:
    """Print the plan's seconds and its ratio to one solve, per object, with the hand and without."""
    import handpose
    import handpose.planning.planner as planner

    compare = hasattr(planner, "BOUND_SCREEN")
    print(
        f"{'object':<12} {'hand':<14} {'plan s':>7} {'cpu s':>7} {'solve s':>8} {'ratio':>6} {'cpu ratio':>9}"
        + (f" {'before s':>8} {'cpu ratio':>9}" if compare else "")
        + "  stages"
    )
    worst = {"none": 0.0, "allegro_right": 0.0}
    for source, scale in speed_objects(data):
        label = source.rsplit("/", 1)[-1]
        for hand in ("none", "allegro_right"):
            scene = handpose.Scene(object=source, scale=scale, hand=hand, mu=MU, mass=0.1 if scale else None)
            first = handpose.plan(scene)  # warm: the object, the hand, the decomposition caches
            if not first.grasps:
                print(f"{label:<12} {hand:<14} no grasp: {first.reason}")
                continue
            solve_scene = dataclasses.replace(scene, contacts=np.asarray(first.grasps[0].contacts.requested))
            handpose.solve(solve_scene)
            before = _timed_plan(handpose, scene, False) if compare else None
            result, wall, cpu = _timed_plan(handpose, scene, None)
            solves_wall, solves_cpu = [], []
            for _ in range(3):
                w, c = time.perf_counter(), time.process_time()
                handpose.solve(solve_scene)
                solves_wall.append(time.perf_counter() - w)
                solves_cpu.append(time.process_time() - c)
            s_wall, s_cpu = float(np.median(solves_wall)), float(np.median(solves_cpu))
            worst[hand] = max(worst[hand], cpu / s_cpu)
            st = result.stages
            old = f" {before[1]:8.2f} {before[2] / s_cpu:9.1f}" if before is not None else ""
            print(
                f"{label:<12} {hand:<14} {wall:7.2f} {cpu:7.2f} {s_wall:8.3f} {wall / s_wall:6.1f} "
                f"{cpu / s_cpu:9.1f}{old}  sampled {st['sampled']} feasible {st['feasible']} "
                f"exact {st['exact']} reachable {st['reachable']}"
            )
    print(
        f"worst cpu ratios: without a hand {worst['none']:.1f}, with the hand {worst['allegro_right']:.1f} "
        "(target 25)"
    )


def seeds_quality() -> None:
    """``--seeds 0,1,2 [--objects ...] [--hand H]``: top-1 / random 10x at each plan seed.

    The random search (seed 1, as in the table) is run once per object and hand; the plan
    at every seed. Prints the ratios, their median and how many are at most 1.
    """
    from handpose.io.scene import Scene
    from handpose.planning.planner import default_candidates, plan

    seeds = [int(x) for x in sys.argv[sys.argv.index("--seeds") + 1].split(",")]
    objects = list(SHIPPED)
    if "--objects" in sys.argv:
        objects = sys.argv[sys.argv.index("--objects") + 1].split(",")
    hands = ("none", "allegro_right")
    if "--hand" in sys.argv:
        hands = (sys.argv[sys.argv.index("--hand") + 1],)
    print(f"top-1 / random 10x at plan seeds {seeds} (<= 1: met)")
    met = total = 0
    for name in objects:
        for hand in hands:
            path, _, scale = name.partition("@")
            scene = Scene(object=path, scale=float(scale) if scale else None, hand=hand, mu=MU)
            ratios, times, rand = [], [], None
            for seed in seeds:
                t = time.perf_counter()
                result = plan(scene, seed=seed)
                times.append(time.perf_counter() - t)
                if rand is None:
                    obj = result.object
                    rand = best_of(obj, scene, random_sets(obj, 10 * default_candidates(hand), 1), False)[0]
                top1 = result.grasps[0].posture.cost if result.grasps else math.inf
                ratios.append(
                    top1 / rand if math.isfinite(rand) else (0.0 if math.isfinite(top1) else math.inf)
                )
            ok = sum(r <= 1 for r in ratios)
            met, total = met + ok, total + len(ratios)
            median, seconds = float(np.median(ratios)), float(np.median(times))
            print(
                f"{Path(path).name:<12} {hand:<14} "
                + " ".join(f"{r:6.3f}" for r in ratios)
                + f"   median {median:.3f}  met {ok}/{len(ratios)}  plan {seconds:.2f} s",
                flush=True,
            )
    print(f"met {met}/{total}")


def main() -> None:
    """Run and print the figures."""
    if "-h" in sys.argv or "--help" in sys.argv:
        print(__doc__)
        return
    warnings.simplefilter("ignore")
    if "--speed" in sys.argv:
        rest = sys.argv[sys.argv.index("--speed") + 1 :]
        speed(rest[0] if rest and not rest[0].startswith("-") else None)
        return
    from handpose.io.scene import Scene
    from handpose.planning.planner import default_candidates, plan

    if "--seeds" in sys.argv:
        seeds_quality()
        return
    quick = "--quick" in sys.argv
    exhaustive = "--no-exhaustive" not in sys.argv  # every screened candidate exact: minutes per object
    objects = SHIPPED[:2] if quick else SHIPPED
    if "--objects" in sys.argv:  # a comma-separated list: names or mesh paths
        objects = sys.argv[sys.argv.index("--objects") + 1].split(",")
    from handpose import inputs

    defaults = (
        f"S = {inputs.DEFAULT_MARGIN:g}, FN = {inputs.DEFAULT_MIN_NORMAL_WEIGHTS:g} Mg, "
        f"pushes {inputs.DEFAULT_PUSH:g} Mg"
    )
    print(f"plans with the defaults (mu {MU}, {defaults}; 400 candidates, 1000 with the hand), 2 cores")
    head = f"{'object':<9} {'hand':<14} {'total':>7} {'screen':>12} {'exact':>11} {'realize':>11}"
    print(head + f"  {'top-1 V':>9} {'exhaustive':>10} {'random 10x':>10}")
    worst_exh, worst_rand = 0.0, 0.0
    seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else None  # the plan's
    hands = ("none", "allegro_right")
    if "--hand" in sys.argv:
        hands = (sys.argv[sys.argv.index("--hand") + 1],)
    for name in objects:
        for hand in hands:
            path, _, scale = name.partition("@")  # a mesh path may carry its scale: PATH@0.015
            scene = Scene(object=path, scale=float(scale) if scale else None, hand=hand, mu=MU)
            t = time.perf_counter()
            result = plan(scene, seed=seed)
            total = time.perf_counter() - t
            tm, st = result.timings, result.stages
            top1 = result.grasps[0].posture.cost if result.grasps else math.inf
            obj = result.object
            sets, _ = result.screened
            t = time.perf_counter()
            exh = best_of(obj, scene, list(sets), exhaustive=True)[0] if exhaustive else math.nan
            t_exh = time.perf_counter() - t
            n = 10 * default_candidates(hand)
            rand, n_rand = best_of(obj, scene, random_sets(obj, n, 1), exhaustive=False)
            worst_exh = worst_exh if math.isnan(exh) else max(worst_exh, top1 / exh)
            worst_rand = max(worst_rand, top1 / rand)
            rate = lambda n, s: f"{n / max(s, 1e-9):6.0f}/s"  # noqa: E731
            print(
                f"{name:<9} {hand:<14} {total:6.2f}s {rate(st['sampled'], tm['screen']):>12} "
                f"{rate(st['exact'], tm['exact']):>11} "
                f"{(rate(max(1, len(result.grasps)), tm['realize']) if hand == 'none' else 'in exact'):>11}"
                f"  {top1:9.4f} {top1 / exh:10.4f} {top1 / rand:10.4f}   (exhaustive {t_exh:.0f} s)"
            )
    print(
        f"worst ratios: top-1 / exhaustive best {f'{worst_exh:.4f}' if exhaustive else 'n/a'} (target 1), "
        f"top-1 / random 10x {worst_rand:.4f} (<= 1)"
    )


if __name__ == "__main__":
    main()
