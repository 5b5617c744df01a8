"""Benchmark the Allegro grasp IK on random thumb-opposing grasps (seeded).

Run: ``make bench`` or ``.venv/bin/python bench/bench_hand.py [N_PER_KIND]``. Prints the
success rate per shape and size band, and the IK time per grasp (median, worst), with
the posture solve as the in-process baseline.
"""

from __future__ import annotations

import statistics
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from grasps import grasp_set  # noqa: E402

from handpose.core.contacts import project_contacts  # noqa: E402
from handpose.core.grasp import build_grasp  # noqa: E402
from handpose.core.posture import optimal_posture  # noqa: E402
from handpose.geometry.objects import object_from_mesh  # noqa: E402
from handpose.hand.ik import GraspIK, solve_hand  # noqa: E402
from handpose.hand.model import load_hand  # noqa: E402


def run(n_per_kind: int = 40, seed: int = 0, verbose: bool = False) -> dict:
    """Solve the random set; return per-grasp records."""
    warnings.simplefilter("ignore")
    hand = load_hand("allegro_right")
    ik = GraspIK(hand)
    records = []
    grasps = grasp_set(n_per_kind, seed)
    for g in grasps:
        obj = object_from_mesh(g.mesh, name=g.kind, mass=0.2)
        contacts = project_contacts(obj, g.points)
        t = time.perf_counter()
        posture = optimal_posture(build_grasp(obj, contacts))
        t_post = time.perf_counter() - t
        t = time.perf_counter()
        res = solve_hand(hand, obj, contacts, posture.object_pose, solver=ik)
        dt = time.perf_counter() - t
        records.append(
            {
                "kind": g.kind,
                "size": g.size,
                "ok": res.ok,
                "time": dt,
                "reason": res.reason,
                "posture_time": t_post,
                "attempts": res.attempts,
                "iterations": res.iterations,
            }
        )
        if verbose and not res.ok:
            print(f"  {g.kind} {g.size * 100:.1f} cm: {res.reason}")
    return {"records": records}


def main() -> None:
    """Run and print the figures."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    out = run(n, verbose="-v" in sys.argv)
    rec = out["records"]
    bands = defaultdict(list)
    for r in rec:
        lo = int(r["size"] * 100)
        bands[(r["kind"], lo)].append(r["ok"])
    print("success by shape and size [cm]:")
    for (kind, lo), oks in sorted(bands.items()):
        print(f"  {kind:<9} {lo}-{lo + 1} cm: {sum(oks)}/{len(oks)}")
    times = [r["time"] for r in rec]
    ok_times = [r["time"] for r in rec if r["ok"]]
    print(f"success: {sum(r['ok'] for r in rec)}/{len(rec)}")
    print(
        f"IK time per grasp: median {statistics.median(times) * 1e3:.1f} ms, worst {max(times) * 1e3:.1f} ms"
        f" (successful: median {statistics.median(ok_times) * 1e3:.1f} ms)"
    )
    base = statistics.median(r["posture_time"] for r in rec)
    print(
        f"baseline, closed-form posture: median {base * 1e3:.2f} ms "
        f"(IK / posture = {statistics.median(times) / base:.0f}x)"
    )


if __name__ == "__main__":
    main()
