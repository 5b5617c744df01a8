"""Regenerate the shipped object meshes (deterministic): ``python objects/generate.py``.

Each mesh is written in a different format so every loader path is exercised. Sizes are in
metres, chosen for a hand to hold.

``mug.obj`` is the one non-convex mesh here, with no TOML (not a shipped name: pass its path):
a mug for the docs' hull-or-mesh figure (``bench/figure_surfaces.py``), made here from
scratch, under the project's license.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def bottle() -> trimesh.Trimesh:
    """A convex bottle: a cylinder body, a conical shoulder and a short neck (hull)."""
    rings = [  # (radius, height) [m], bottom to top
        (0.030, -0.070),
        (0.032, -0.066),
        (0.032, 0.030),
        (0.024, 0.055),
        (0.013, 0.075),
        (0.013, 0.090),
    ]
    angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    pts = [(r * np.cos(a), r * np.sin(a), z) for r, z in rings for a in angles]
    return trimesh.convex.convex_hull(np.array(pts))


def mug() -> trimesh.Trimesh:
    """A mug: a cup of revolution (open top, 4 mm wall, 6 mm floor) and a square-section handle.

    One closed, consistently wound surface of genus 1: the handle is a square tube along a
    half circle whose end squares are two facets of the cup's 32-sided outer wall (removed),
    so no boolean operation is needed.
    """
    n = 32  # sides of the cup
    r_out, r_in, height, floor = 0.040, 0.036, 0.095, 0.006
    z_low, z_high, half = 0.025, 0.080, 0.004  # the handle's ends (centres) and half their height
    rows = [0.0, z_low - half, z_low + half, z_high - half, z_high + half, height]
    angle = 2 * np.pi * (np.arange(n) + 0.5) / n  # facet n - 1 spans -pi/n..pi/n: the handle's side

    def ring(r: float, z: float) -> np.ndarray:
        return np.column_stack([r * np.cos(angle), r * np.sin(angle), np.full(n, z)])

    rings = [ring(r_out, z) for z in rows] + [ring(r_in, height), ring(r_in, floor)]
    vertices = np.vstack([*rings, [[0.0, 0.0, 0.0], [0.0, 0.0, floor]]])
    bottom, centre = len(vertices) - 2, len(vertices) - 1
    faces = []
    for a in range(len(rings) - 1):  # the outer wall's rows, the rim, the inner wall
        for j in range(n):
            if a in (1, 3) and j == n - 1:  # the handle's two openings
                continue
            q = (a * n + j, a * n + (j + 1) % n, (a + 1) * n + (j + 1) % n, (a + 1) * n + j)
            faces += [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    inner = (len(rings) - 1) * n
    faces += [(bottom, (j + 1) % n, j) for j in range(n)]
    faces += [(centre, inner + j, inner + (j + 1) % n) for j in range(n)]
    segments, rho = 12, 0.5 * (z_high - z_low)
    w = r_out * np.sin(np.pi / n)  # half the facet's width
    base = np.array([r_out * np.cos(np.pi / n), 0.0, 0.5 * (z_low + z_high)])
    index = np.empty((segments + 1, 4), dtype=np.int64)
    extra = []
    for s, t in enumerate(np.linspace(0.0, 1.0, segments + 1)):
        centre_t = base + rho * np.array([np.sin(np.pi * t), 0.0, -np.cos(np.pi * t)])
        normal = np.array([-np.sin(np.pi * t), 0.0, np.cos(np.pi * t)])
        for c, (u, v) in enumerate([(-w, -half), (w, -half), (w, half), (-w, half)]):
            point = centre_t + np.array([0.0, u, 0.0]) + v * normal
            if s in (0, segments):  # an opening's corner: the wall's vertex
                index[s, c] = int(np.linalg.norm(vertices - point, axis=1).argmin())
            else:
                index[s, c] = len(vertices) + len(extra)
                extra.append(point)
    vertices = np.vstack([vertices, extra])
    for s in range(segments):
        for c in range(4):
            a, b = index[s, c], index[s, (c + 1) % 4]
            faces += [(a, b, index[s + 1, (c + 1) % 4]), (a, index[s + 1, (c + 1) % 4], index[s + 1, c])]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def main() -> None:
    """Write the meshes next to this script."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.035)
    sphere.export(HERE / "sphere.obj")
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    box.export(HERE / "box.stl", file_type="stl_ascii")
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)
    cyl.export(HERE / "cylinder.ply")
    egg = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    egg.apply_scale((0.032, 0.032, 0.045))
    egg.export(HERE / "egg.off")
    bottle().export(HERE / "bottle.glb")
    mug().export(HERE / "mug.obj")


if __name__ == "__main__":
    main()
