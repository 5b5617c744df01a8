"""Real objects on their real surface vs their convex hull: contact distances and the check.

For each mesh: ``plan`` with ``surface="mesh"`` and ``surface="hull"``; every returned
contact's distance from the real surface (trimesh's exact nearest point on the mesh as
loaded, over the object's size); the rank-1 grasp of each simulated (the mesh plan in the
real shape, its CoACD pieces; the hull plan in the hull, as before); the decomposition's
time and pieces (``--decompose`` also compares V-HACD through vhacdx, and their fidelity:
the intersection over union of the pieces' union with the mesh, by sampling).

Meshes: pybullet's random objects (``pybullet_data/random_urdfs/NNN/NNN.obj``, 90-150 mm at
the URDFs' scale 0.015) and its mug, unzipped from the pybullet wheel::

    unzip -q pybullet-3.2.7-*.whl 'pybullet_data/*' -d /tmp/pbd
    python bench/bench_surface.py /tmp/pbd/pybullet_data --count 30 --check
    python bench/bench_surface.py /tmp/pbd/pybullet_data --decompose --count 4

Timings are of a shared, loaded machine: compare them with each other, not with the README.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh


def meshes(root: Path, count: int) -> list[tuple[str, float]]:
    """(path, scale) of the non-convex meshes to measure: the mug, then random objects."""
    out = [(str(root / "objects" / "mug.obj"), 1.0)]
    for path in sorted(glob.glob(str(root / "random_urdfs" / "*" / "*.obj"))):
        m = trimesh.load(path, force="mesh")
        if m.is_watertight and m.convex_hull.volume > 1.05 * m.volume:
            out.append((path, 0.015))
        if len(out) >= count:
            break
    return out


def surface_gap(path: str, scale: float, points: np.ndarray, size: float) -> float:
    """Largest distance of points from the mesh as loaded (scaled), over the size."""
    m = trimesh.load(path, force="mesh")
    m.apply_scale(scale)
    _, d, _ = trimesh.proximity.closest_point(m, points)
    return float(d.max() / size)


def plan_one(path: str, scale: float, surface: str, candidates: int, check: bool) -> dict:
    from handpose.io.scene import Scene
    from handpose.pipeline import check as run_check
    from handpose.planning.planner import plan

    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(
            Scene(object=path, scale=scale, hand="allegro_right", surface=surface), candidates=candidates
        )
    row = {"grasps": len(result.grasps), "plan_s": time.perf_counter() - t, "gap": float("nan"), "held": None}
    if result.grasps:
        pts = np.vstack([np.asarray(g.contacts.positions) for g in result.grasps])
        row["gap"] = surface_gap(path, scale, pts, result.object.size)
        row["gap1"] = surface_gap(
            path, scale, np.asarray(result.grasps[0].contacts.positions), result.object.size
        )
        if check:
            if surface == "mesh" and not result.object.on_hull:
                from handpose.geometry.decomposition import decompose

                d = decompose(result.object.mesh.vertices, result.object.mesh.faces)
                row["decompose_s"], row["pieces"], row["cached"] = d.seconds, len(d.pieces), d.cached
            t = time.perf_counter()
            done = run_check(result.grasps[0], ["nominal"])
            row["held"] = bool(done.check.ok)
            row["check_s"] = time.perf_counter() - t
    return row


def decomposition_figures(path: str) -> None:
    """Time, pieces and fidelity of CoACD and V-HACD on one mesh (unit extent)."""
    import coacd
    import vhacdx
    from scipy.spatial import ConvexHull

    coacd.set_log_level("error")
    m = trimesh.load(path, force="mesh")
    m.merge_vertices()
    m.apply_translation(-m.bounds.mean(axis=0))
    m.apply_scale(1 / np.ptp(m.vertices, axis=0).max())
    rng = np.random.default_rng(0)
    pts = rng.uniform(*m.bounds, size=(40000, 3))
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, pairs = len(m.faces), m.face_adjacency
    _, labels = connected_components(coo_matrix((np.ones(len(pairs)), pairs.T), shape=(n, n)), directed=False)
    inside = np.zeros(len(pts), dtype=bool)
    for k in np.unique(labels):  # a union of closed pieces (trimesh's split needs networkx)
        inside |= m.submesh([np.flatnonzero(labels == k)], append=True, repair=False).contains(pts)
    mode = "off" if m.is_watertight and m.is_winding_consistent else "on"  # as handpose decides
    runs = {
        "coacd 0.05": lambda: coacd.run_coacd(
            coacd.Mesh(m.vertices, m.faces), threshold=0.05, preprocess_mode=mode
        ),
        "coacd 0.1 cheap": lambda: coacd.run_coacd(
            coacd.Mesh(m.vertices, m.faces),
            threshold=0.1,
            resolution=1000,
            mcts_iterations=60,
            mcts_nodes=10,
            preprocess_mode=mode,
        ),
        "vhacd default": lambda: vhacdx.compute_vhacd(m.vertices, m.faces.astype(np.uint32)),
        "vhacd 32 hulls 1e5": lambda: vhacdx.compute_vhacd(
            m.vertices, m.faces.astype(np.uint32), maxConvexHulls=32, resolution=100000
        ),
    }
    for name, run in runs.items():
        t = time.perf_counter()
        pieces = run()
        seconds = time.perf_counter() - t
        covered = np.zeros(len(pts), dtype=bool)
        for v, _ in pieces:
            try:
                eq = ConvexHull(np.asarray(v)).equations
            except Exception:  # a flat piece covers nothing
                continue
            covered |= (pts @ eq[:, :3].T + eq[:, 3] <= 1e-12).all(axis=1)
        iou = (covered & inside).sum() / max((covered | inside).sum(), 1)
        print(
            f"{Path(path).name:>10} {len(m.faces):5d} faces  {name:>18}: {seconds:6.1f} s "
            f"{len(pieces):3d} pieces "
            f"IoU {iou:.3f} union/mesh {covered.sum() / max(inside.sum(), 1):.3f}",
            flush=True,
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="the pybullet_data folder")
    parser.add_argument("--count", type=int, default=30)
    parser.add_argument("--first", type=int, default=0, help="skip the first meshes of the list")
    parser.add_argument("--candidates", type=int, default=300)
    parser.add_argument("--check", action="store_true", help="simulate each rank-1 grasp (nominal case)")
    parser.add_argument("--decompose", action="store_true", help="compare CoACD and V-HACD instead")
    args = parser.parse_args()
    chosen = meshes(args.root, args.count)
    if args.decompose:
        for path, _ in chosen[1:] + [(str(args.root / "bunny.obj"), 1.0)]:  # closed meshes (the mug is open)
            decomposition_figures(path)
        return 0
    totals = {"mesh": [], "hull": []}
    for path, scale in chosen[args.first :]:
        rows = {s: plan_one(path, scale, s, args.candidates, args.check) for s in ("mesh", "hull")}
        for s, row in rows.items():
            totals[s].append(row)
        print(
            f"{Path(path).name:>10}  "
            + "  ".join(
                f"{s}: {r['grasps']} grasps, worst {100 * r['gap']:.3f} % of size, rank-1 held {r['held']}, "
                f"{r['plan_s']:.0f} s"
                for s, r in rows.items()
            )
            + (
                f"  decomposition {rows['mesh']['decompose_s']:.1f} s, {rows['mesh']['pieces']} pieces"
                if "pieces" in rows["mesh"]
                else ""
            ),
            flush=True,
        )
    for s, rows in totals.items():
        gaps = np.array([r["gap"] for r in rows if r["grasps"]])
        held = [r["held"] for r in rows if r["held"] is not None]
        print(
            f"{s}: {len(rows)} meshes, {sum(r['grasps'] > 0 for r in rows)} planned, "
            f"{sum(r['grasps'] for r in rows)} grasps; worst contact {100 * gaps.max():.3f} % of size, "
            f"meshes with a contact > 0.5 %: {(gaps > 0.005).sum()}; rank-1 held {sum(held)}/{len(held)}"
        )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("HANDPOSE_CACHE", "/tmp/handpose-bench-cache")
    sys.exit(main())
