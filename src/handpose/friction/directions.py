"""The push directions a posture search tries: spreads over the sphere, caps, limits, minima."""

from __future__ import annotations

import math

import numpy as np

from handpose.friction.program import ReducedProgram, eliminate, frictionless_rows
from handpose.friction.tangent import tangent_basis

LITTLE_FRICTION = 0.1  # contacts below this mu also get the frictionless limit's directions
LIMIT_DIRECTIONS = 360  # directions of that limit when it is a plane
NEIGHBOURS = 8  # a local minimum of a sweep is no higher than this many nearest directions


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (golden-angle spiral), deterministic."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def subspace_directions(Qu: np.ndarray, n: int) -> np.ndarray:
    """Unit directions spread over a subspace of directions (a sphere, circle or two points)."""
    ru = Qu.shape[1]
    if ru == 3:
        return fibonacci_sphere(n) @ Qu.T
    if ru == 2:
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return np.column_stack([np.cos(t), np.sin(t)]) @ Qu.T
    if ru == 1:
        return np.vstack([Qu[:, 0], -Qu[:, 0]])
    return np.zeros((0, 3))


def cap_directions(center: np.ndarray, n: int) -> np.ndarray:
    """Directions in growing caps around a feasible direction, densest near it."""
    B = tangent_basis(center)
    k = np.arange(n) + 0.5
    radius = 0.5 * np.sqrt(k / n)  # [rad] up to ~29 deg, uniform in area
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    return (
        center[None, :] * np.cos(radius)[:, None]
        + (np.cos(phi)[:, None] * B[:, 0] + np.sin(phi)[:, None] * B[:, 1]) * np.sin(radius)[:, None]
    )


def frictionless_limit_directions(p: ReducedProgram) -> np.ndarray:
    """Directions that would hold if the contacts with little friction had none.

    As mu -> 0 the feasible set shrinks onto the frictionless one (a plane or a line of
    directions), too thin for the sweep: sampling it directly makes the answer meet the
    mu = 0 one.
    """
    small = (p.mu_plan > 0) & (p.mu_plan < LITTLE_FRICTION)
    if not small.any():
        return np.zeros((0, 3))
    frames = np.asarray(p.grasp.contacts.frames)
    Qu, _, _ = eliminate(frictionless_rows(frames, (p.mu_plan == 0) | small), p.Phi, p.N)
    if Qu.shape[1] == 3:
        return np.zeros((0, 3))
    return subspace_directions(Qu, LIMIT_DIRECTIONS)


def local_minima(U: np.ndarray, cost: np.ndarray, count: int) -> list[int]:
    """Indices of the best sweep points that are minima among their 8 nearest neighbours."""
    from scipy.spatial import cKDTree

    finite = np.flatnonzero(np.isfinite(cost))
    if len(finite) == 0:
        return []
    order = finite[np.argsort(cost[finite], kind="stable")]
    cand = order[: max(64, NEIGHBOURS * count)]
    _, neighbours = cKDTree(U).query(U[cand], k=min(NEIGHBOURS + 1, len(U)))
    picked = [int(i) for i, nb in zip(cand, neighbours) if cost[i] <= cost[nb[1:]].min()][:count]
    return picked or [int(order[0])]
