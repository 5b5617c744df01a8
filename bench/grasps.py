"""Random thumb-opposing three-contact grasps on spheres, boxes and cylinders (seeded).

Shared by the hand benchmark and the hand robustness test. Each grasp puts the thumb on
one side of the object and the index and middle fingers side by side on the opposite side,
around the middle of the object, with random spread, heights and grasp direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class RandomGrasp:
    """One random grasp: the shape, its size and three requested contacts (mesh frame)."""

    kind: str
    size: float  # sphere/cylinder radius or box edge [m]
    mesh: trimesh.Trimesh
    points: np.ndarray


def random_shape(kind: str, size: float, rng: np.random.Generator) -> trimesh.Trimesh:
    """A sphere (radius), cube-ish box (edge, +-25 %) or cylinder (radius, height 3r)."""
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=size)
    if kind == "box":
        return trimesh.creation.box(extents=size * rng.uniform(0.75, 1.25, 3))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=size, height=3 * size, sections=48)
    raise ValueError(kind)


def random_grasp(kind: str, size: float, rng: np.random.Generator) -> RandomGrasp:
    """A thumb-opposing grasp on a random shape of the given kind and size."""
    mesh = random_shape(kind, size, rng)
    half = np.asarray(mesh.extents) / 2
    # grasp across x (box: its x extent; cylinder: radial), around the middle
    spread = rng.uniform(0.028, 0.045)  # index-middle distance [m]
    z = rng.uniform(-0.3, 0.3) * min(half[2], 0.03)
    dz = rng.uniform(-0.01, 0.01)
    y_off = rng.uniform(-0.25, 0.25) * spread
    if kind == "box":
        y_lim = half[1] - 0.004
        spread = min(spread, 2 * y_lim)
        y_off = float(np.clip(y_off, -y_lim + spread / 2, y_lim - spread / 2))
        pts = np.array(
            [
                [-half[0], y_off * 0.5, z],
                [half[0], y_off + spread / 2, z + dz],
                [half[0], y_off - spread / 2, z - dz],
            ]
        )
    else:
        r = size
        a = min(0.95, spread / 2 / r)
        ang = math.asin(a)
        pts = np.array(
            [
                [-r, y_off * 0.3, z],
                [r * math.cos(ang), r * math.sin(ang), z + dz],
                [r * math.cos(ang), -r * math.sin(ang), z - dz],
            ]
        )
        if kind == "sphere":
            pts = pts / np.linalg.norm(pts, axis=1, keepdims=True) * r
    # a random turn of the whole grasp about the object's vertical axis
    t = rng.uniform(-math.pi, math.pi) if kind != "box" else 0.0  # box faces stay axis-aligned
    Rz = np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])
    return RandomGrasp(kind, size, mesh, pts @ Rz.T)


SIZES = {  # the ranges of the hand issue: sphere r 3-8 cm, box 4-10 cm, cylinder r 2-5 cm
    "sphere": (0.03, 0.08),
    "box": (0.04, 0.10),
    "cylinder": (0.02, 0.05),
}


def grasp_set(n_per_kind: int, seed: int = 0, sizes: dict | None = None) -> list[RandomGrasp]:
    """N random grasps per shape kind, sizes uniform in each kind's range."""
    rng = np.random.default_rng(seed)
    out = []
    for kind, (lo, hi) in (sizes or SIZES).items():
        for _ in range(n_per_kind):
            out.append(random_grasp(kind, rng.uniform(lo, hi), rng))
    return out
