"""Benchmark handpose's own small numerics against the library routines that could replace them.

Run: ``.venv/bin/python bench/bench_numerics.py``. Each routine is timed on the case the code
runs (median of repeated calls, same process) next to the library call made directly, and
the largest difference of their results is printed:

- the closest point on triangles (``core.contacts.closest_points_on_triangles``), on the
  facets around one vertex as the projection calls it, against
  ``trimesh.triangles.closest_point`` (+ ``points_to_barycentric`` for the weights the normal
  needs) and against python-fcl's distance to the BVH;
- the smallest rotation between two unit vectors (``core.grasp.rotation_between``, now
  scipy's ``Rotation.align_vectors`` with an explicit pi-turn for opposite vectors), against
  ``pinocchio.Quaternion.FromTwoVectors`` and ``align_vectors`` called directly, also at
  nearly opposite vectors;
- the vertex-face index (``geometry.collision.MeshGeometry.vertex_faces``) of a hull,
  against ``trimesh.geometry.vertex_face_indices`` / ``Trimesh.vertex_faces``.

Measured (2026-12, a loaded 2-core machine; medians, same process) and what was decided:

- closest point, 13 facets per query: ours 52-57 us; trimesh's closest_point + barycentric
  ~97 us (1.7-1.8x; 203 vs 350 us at load 12), its points alone ~130 us (1.3-1.4x); the same
  points to 7e-18 m, weights to 2e-15; trimesh's weights are NaN on zero-area triangles,
  ours exact. Kept (vectorized over the three edges, bit-identical to the former loop).
- rotation_between: the former axis-angle code (scipy from_rotvec) took 74 us,
  align_vectors 80 us. Pinocchio's FromTwoVectors is ~70x faster (1 us) but off by 3e-9 at
  vectors 1e-4 from opposite and 1e-8 at 1e-8 (scipy: 1e-16); it runs once per posture,
  where a push near straight down is the case that matters. Replaced by align_vectors
  (differs from the former code by <= 8e-15), keeping the documented pi-turn for exactly
  opposite vectors.
- vertex-face index: ours 0.14 ms on the egg hull, 25-30 ms on an 82k-face mesh;
  Trimesh.vertex_faces 1.9-3.4x and vertex_face_indices 1.3-2.5x that, and their padded
  (vertices, max degree) array grows with the largest vertex fan of a scan. Kept.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh

from handpose.core.contacts import _Projector, closest_points_on_triangles
from handpose.core.grasp import rotation_between
from handpose.geometry.collision import MeshGeometry, point_distance
from handpose.geometry.objects import load_object


def timed(fn: Callable[[], Any], repeat: int = 2000) -> tuple[float, Any]:
    """Median wall time [s] of fn() over repeat runs, and its last result."""
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def row(name: str, t: float, ref: float | None = None) -> None:
    """Print one timing, and its ratio to the home-made routine's time ``ref``."""
    ratio = "" if ref is None else f"   {t / ref:6.1f}x the home-made time"
    print(f"  {name:<44} {t * 1e6:9.1f} us{ratio}")


def closest_point() -> None:
    """The closest point on the facets around the fcl-nearest facet, one query point."""
    obj = load_object("egg")
    projector = _Projector(obj)
    rng = np.random.default_rng(0)
    centre = np.asarray(obj.hull.bounds).mean(axis=0)
    points = centre + rng.normal(size=(200, 3)) * obj.size / 2
    facets = [point_distance(projector._object, p)[1] for p in points]
    batches = [(p, projector.triangles[projector._around(f)]) for p, f in zip(points, facets)]
    sizes = [len(tri) for _, tri in batches]
    print(f"closest point: egg hull ({len(obj.hull.faces)} faces), {np.median(sizes):.0f} facets per query")

    def ours() -> list[Any]:
        return [closest_points_on_triangles(p, tri) for p, tri in batches]

    def theirs() -> list[Any]:
        out = []
        for p, tri in batches:
            q = trimesh.triangles.closest_point(tri, np.broadcast_to(p, (len(tri), 3)))
            out.append((q, trimesh.triangles.points_to_barycentric(tri, q)))
        return out

    def theirs_points() -> list[Any]:
        return [trimesh.triangles.closest_point(tri, np.broadcast_to(p, (len(tri), 3))) for p, tri in batches]

    n = len(batches)
    t_ours, r_ours = timed(ours, repeat=30)
    t_tm, r_tm = timed(theirs, repeat=30)
    t_tmp, _ = timed(theirs_points, repeat=30)
    t_fcl, _ = timed(lambda: [point_distance(projector._object, p) for p in points], repeat=30)
    t_prox, _ = timed(lambda: trimesh.proximity.closest_point(obj.hull, points), repeat=10)
    dq = max(float(np.abs(a[0] - b[0]).max()) for a, b in zip(r_ours, r_tm))
    dw = max(float(np.abs(a[1] - b[1]).max()) for a, b in zip(r_ours, r_tm))
    row("closest_points_on_triangles (points, weights)", t_ours / n)
    row("trimesh.triangles.closest_point + barycentric", t_tm / n, t_ours / n)
    row("trimesh.triangles.closest_point (points only)", t_tmp / n, t_ours / n)
    row("fcl distance to the BVH (finds the facet)", t_fcl / n, t_ours / n)
    row("trimesh.proximity.closest_point (whole query)", t_prox / n, t_ours / n)
    print(f"  largest difference: points {dq:.1e} m, weights {dw:.1e}")

    degenerate = np.array([[[0.0, 0, 0], [0.0, 0, 0], [1, 0, 0]], [[0.0, 0, 0], [0.5, 0, 0], [1, 0, 0]]])
    p = np.array([0.5, 1.0, 0.0])
    q_tm = trimesh.triangles.closest_point(degenerate, np.broadcast_to(p, (2, 3)))
    with np.errstate(all="ignore"):
        w_tm = trimesh.triangles.points_to_barycentric(degenerate, q_tm)
    q, w = closest_points_on_triangles(p, degenerate)
    print(
        f"  zero-area triangles: ours {q.tolist()} weights finite {np.isfinite(w).all()}; "
        f"trimesh {q_tm.tolist()} weights finite {np.isfinite(w_tm).all()}"
    )


def rotation() -> None:
    """The smallest rotation taking one unit vector to another (centroid frame, push, view)."""
    import pinocchio as pin
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    pairs = rng.normal(size=(500, 2, 3))
    pairs /= np.linalg.norm(pairs, axis=2, keepdims=True)
    print("rotation between two unit vectors (500 random pairs)")

    def ours() -> list[np.ndarray]:
        return [rotation_between(a, b) for a, b in pairs]

    def pinocchio() -> list[np.ndarray]:
        return [pin.Quaternion.FromTwoVectors(a, b).matrix() for a, b in pairs]

    def scipy() -> list[np.ndarray]:
        return [Rotation.align_vectors(b[None], a[None])[0].as_matrix() for a, b in pairs]

    n = len(pairs)
    t_ours, r_ours = timed(ours, repeat=20)
    t_pin, r_pin = timed(pinocchio, repeat=20)
    t_sp, r_sp = timed(scipy, repeat=20)
    row("rotation_between (align_vectors + pi-turn)", t_ours / n)
    row("pinocchio Quaternion.FromTwoVectors", t_pin / n, t_ours / n)
    row("scipy Rotation.align_vectors", t_sp / n, t_ours / n)
    d_pin = max(float(np.abs(a - b).max()) for a, b in zip(r_ours, r_pin))
    d_sp = max(float(np.abs(a - b).max()) for a, b in zip(r_ours, r_sp))
    print(f"  largest difference from ours: pinocchio {d_pin:.1e}, scipy {d_sp:.1e}")
    a = np.array([0.0, 0.0, 1.0])
    for eps in (1e-4, 1e-8, 0.0):
        b = np.array([eps, 0.0, -1.0])
        b /= np.linalg.norm(b)
        errors = []
        for R in (
            rotation_between(a, b),
            pin.Quaternion.FromTwoVectors(a, b).matrix(),
            Rotation.align_vectors(b[None], a[None])[0].as_matrix(),
        ):
            errors.append(float(np.linalg.norm(R @ a - b)))
        print(
            f"  opposite vectors, off by {eps:.0e}: |R a - b| ours {errors[0]:.1e}, "
            f"pinocchio {errors[1]:.1e}, scipy {errors[2]:.1e}"
        )


def vertex_faces() -> None:
    """The index of the faces around each vertex, built once per touched surface."""
    hull = load_object("egg").hull
    sphere = trimesh.creation.icosphere(subdivisions=6)
    print("vertex-face index (built once per object; the real mesh is the touched surface by default)")
    for label, mesh in (("egg hull", hull), ("81920-face sphere", sphere)):
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        repeat = 200 if len(faces) < 10000 else 10

        def ours(vertices: np.ndarray = vertices, faces: np.ndarray = faces) -> Any:
            return MeshGeometry(vertices, faces).vertex_faces

        def theirs(vertices: np.ndarray = vertices, faces: np.ndarray = faces) -> Any:
            return trimesh.Trimesh(vertices, faces, process=False).vertex_faces

        def function(vertices: np.ndarray = vertices, faces: np.ndarray = faces) -> Any:
            sparse = trimesh.geometry.index_sparse(len(vertices), faces)
            return trimesh.geometry.vertex_face_indices(len(vertices), faces, sparse)

        t_ours, (around, start) = timed(ours, repeat=repeat)
        t_tm, padded = timed(theirs, repeat=repeat)
        t_fn, _ = timed(function, repeat=repeat)
        print(f"  {label}: {len(vertices)} vertices, {len(faces)} faces")
        row("MeshGeometry.vertex_faces", t_ours)
        row("Trimesh.vertex_faces", t_tm, t_ours)
        row("trimesh.geometry.vertex_face_indices", t_fn, t_ours)
        same = all(
            sorted(around[start[v] : start[v + 1]].tolist()) == sorted(r[r >= 0].tolist())
            for v, r in enumerate(padded)
        )
        print(f"  same faces around every vertex: {same}")


def main() -> None:
    """Run the three comparisons and print the figures."""
    closest_point()
    rotation()
    vertex_faces()


if __name__ == "__main__":
    main()
