"""What a force distribution means per contact: normal forces, friction usage, the pushed states."""

from __future__ import annotations

import numpy as np

from handpose.friction.program import ReducedProgram
from handpose.friction.response import push_vectors
from handpose.tolerances import tol


def normal_forces(p: ReducedProgram, forces: np.ndarray) -> np.ndarray:
    """(n,) normal force f . (-n) of each contact [N]."""
    return np.einsum("ij,ij->i", np.asarray(forces), p.inward)


def friction_usage(p: ReducedProgram, forces: np.ndarray) -> np.ndarray:
    """(n,) |f_t| / (mu f_n): 1 on the point of slipping, 0 with no tangential force.

    Relative to the contact's real mu, not the planned mu / S: a plan keeps it <= 1 / S.
    A contact without friction, or without normal force, has usage 0 (it carries no
    tangential force).
    """
    f = np.asarray(forces)
    fn = normal_forces(p, f)
    ft = np.linalg.norm(f - fn[:, None] * p.inward, axis=1)
    limit = p.mu * np.maximum(fn, 0.0)
    floor = tol.no_tangential * max(float(np.abs(f).max(initial=0.0)), p.Mg)
    return np.where(limit > floor, ft / np.where(limit > floor, limit, 1.0), 0.0)


def disturbed_forces(
    p: ReducedProgram, u: np.ndarray, forces: np.ndarray, push: float | None = None
) -> np.ndarray:
    """(6, n, 3) the forces under each push (``+-P M g`` along the world axes x, y, z) [N].

    The model's response: ``f - P M g Phi_d d`` for the push P M g d on the object.

    Args:
        p: the program.
        u: (3,) push direction of the posture (its world axes).
        forces: (n, 3) the forces at rest [N].
        push: P [Mg], or None for the program's.
    """
    P = p.push if push is None else push
    D = push_vectors(np.asarray(u, dtype=float)[None], P)[0]  # (6, 3)
    response = -(D @ p.Phi_d.T) * p.Mg
    return (np.ravel(forces)[None] + response).reshape(6, p.n, 3)


def worst_usage(p: ReducedProgram, u: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """(n,) the largest friction usage ``|f_t| / (mu f_n)`` at rest and under each push."""
    usage = friction_usage(p, forces)
    if p.push > 0:
        for f in disturbed_forces(p, u, forces):
            usage = np.maximum(usage, friction_usage(p, f))
    return usage


def violation(p: ReducedProgram, forces: np.ndarray) -> float:
    """Largest violation of a planned constraint by the forces, relative to the weight (0 if none)."""
    C, dims = p.cone_block()
    values = C @ np.ravel(forces) / p.Mg
    worst, o = 0.0, 0
    for q in dims:
        t, v = values[o], values[o + 1 : o + q]
        worst = max(worst, float(np.linalg.norm(v) - t), float(-t))
        o += q
    if p.fn > 0:
        worst = max(worst, float((p.fn - normal_forces(p, forces) / p.Mg).max()))
    return worst
