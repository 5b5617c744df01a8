"""Regenerate the shipped object meshes (deterministic): ``python objects/generate.py``.

Each mesh is written in a different format so every loader path is exercised. Sizes are in
metres, chosen for a hand to hold.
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


if __name__ == "__main__":
    main()
