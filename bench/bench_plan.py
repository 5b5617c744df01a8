"""Benchmark grasp planning: speed per stage and quality against exhaustive and random search.

Run: ``make bench`` or ``.venv/bin/python bench/bench_plan.py [--quick]``. On the shipped
objects, with the pipeline's defaults (mu 0.5, S = 2, FN = Mg), it prints

1. speed: a whole plan with the Allegro hand and without, and candidates per second of
   each stage (screen; exact: the global posture optimization, with the hand the whole
   pipeline with IK and torques; realize: the pipeline solve of the kept grasps);
2. quality:
   - exhaustive: every screened candidate of the plan optimized exactly (and, with the
     hand, realized): the plan's top-1 must be the best of its own set (ratio ~1);
   - random: a plain uniform-random sampler (three points uniform over the hull's area,
     no opposition, no refinement) given 10x the candidates, screened, optimized and
     realized the same way: the plan's top-1 must be no worse (ratio <= 1).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings

import numpy as np

from handpose.friction.model import FrictionModel, fibonacci_sphere, least_costs, optimize_posture
from handpose.geometry.surface import Surface
from handpose.io.scene import Scene
from handpose.pipeline import planning_margins, solve_object
from handpose.planning.planner import (
    COARSE_DIRECTIONS,
    EXACT_WITHIN,
    candidate_grasp,
    default_candidates,
    plan,
)

SHIPPED = ["box", "sphere", "cylinder", "egg", "bottle"]
MU = 0.5


def realized_cost(obj, scene, positions):
    """The pipeline's cost for these contacts, or inf when the hand cannot hold them."""
    sol = solve_object(obj, dataclasses.replace(scene, contacts=np.asarray(positions)))
    return sol.posture.cost if sol.realized else math.inf


def best_of(obj, scene, sets, exhaustive):
    """The least realized cost over contact sets: all of them (exhaustive) or the screened best."""
    g = float(scene.gravity)
    margin, fn, push = planning_margins(scene, obj.mass * g)
    grasps = [x for x in (candidate_grasp(obj, p) for p in sets) if x is not None]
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
    rng = np.random.default_rng(seed)
    p, _ = Surface(obj).sample(rng, 3 * n)
    return list(p.reshape(n, 3, 3))


def main() -> None:
    """Run and print the figures."""
    warnings.simplefilter("ignore")
    quick = "--quick" in sys.argv
    objects = SHIPPED[:2] if quick else SHIPPED
    print(f"plans with the defaults (mu {MU}, S = 2, FN = Mg; 400 candidates, 1000 with the hand), 2 cores")
    head = f"{'object':<9} {'hand':<14} {'total':>7} {'screen':>12} {'exact':>11} {'realize':>11}"
    print(head + f"  {'top-1 V':>9} {'exhaustive':>10} {'random 10x':>10}")
    worst_exh, worst_rand = 0.0, 0.0
    for name in objects:
        for hand in ("none", "allegro_right"):
            scene = Scene(object=name, hand=hand, mu=MU)
            t = time.perf_counter()
            result = plan(scene)
            total = time.perf_counter() - t
            tm, st = result.timings, result.stages
            top1 = result.grasps[0].posture.cost if result.grasps else math.inf
            obj = result.object
            sets, _ = result.screened
            t = time.perf_counter()
            exh, _ = best_of(obj, scene, list(sets), exhaustive=True)
            t_exh = time.perf_counter() - t
            n = 10 * default_candidates(hand)
            rand, n_rand = best_of(obj, scene, random_sets(obj, n, 1), exhaustive=False)
            worst_exh = max(worst_exh, top1 / exh)
            worst_rand = max(worst_rand, top1 / rand)
            rate = lambda n, s: f"{n / max(s, 1e-9):6.0f}/s"  # noqa: E731
            print(
                f"{name:<9} {hand:<14} {total:6.2f}s {rate(st['sampled'], tm['screen']):>12} "
                f"{rate(st['exact'], tm['exact']):>11} "
                f"{(rate(max(1, len(result.grasps)), tm['realize']) if hand == 'none' else 'in exact'):>11}"
                f"  {top1:9.4f} {top1 / exh:10.4f} {top1 / rand:10.4f}   (exhaustive {t_exh:.0f} s)"
            )
    print(
        f"worst ratios: top-1 / exhaustive best {worst_exh:.4f} (target 1), "
        f"top-1 / random 10x {worst_rand:.4f} (<= 1)"
    )


if __name__ == "__main__":
    main()
