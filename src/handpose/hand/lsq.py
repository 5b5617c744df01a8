"""Prioritized damped least squares with joint limits: one IK step, in numpy.

Each level (A_k, e_k) is solved in the null space of the levels before it. Joints at a limit
whose step would push them further out are frozen (their columns removed) and the step is
solved again, so clipping never undoes a level's progress. The step is shortened to
``max_step`` per coordinate at the expense of the lower levels only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handpose.tolerances import tol

FREEZE_ROUNDS = 4  # re-solves after freezing joints that a step pushes past a limit


@dataclass(frozen=True)
class Level:
    """One task of the prioritized step: rows A (r, nv), error e (r,), its damping and gain."""

    A: np.ndarray
    e: np.ndarray
    damping: float
    gain: float = 1.0


def _solve_level(
    level: Level, N: np.ndarray, dq: np.ndarray, max_step: float, first: bool, last: bool
) -> np.ndarray:
    """Add one level's step to dq (in place); return the null-space projector left for the next."""
    A = level.A
    B = A @ N
    BBt = B @ B.T
    floor = tol.lsq_floor * np.trace(BBt) + np.finfo(float).tiny  # > 0 also for a zero level
    M = BBt + max(level.damping, floor) * np.eye(len(BBt))
    X = np.linalg.solve(M, B)  # (B B^T + d I)^-1 B
    inc = level.gain * (N @ (X.T @ (level.e - A @ dq)))
    room = max_step - np.abs(dq).max(initial=0.0)
    size = np.abs(inc).max(initial=0.0)
    if size > room:
        inc *= (max_step / size) if first else (max(room, 0.0) / size)
    dq += inc
    if last:
        return N
    if level.damping <= floor:
        return N - B.T @ X
    return N - B.T @ np.linalg.solve(BBt + floor * np.eye(len(BBt)), B)


def prioritized_step(
    levels: list[Level],
    qv: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    frozen: np.ndarray,
    max_step: float,
) -> np.ndarray:
    """One step dq for the levels, highest priority first; ``frozen`` is updated in place.

    Args:
        levels: the tasks, highest priority first; a level with no rows is skipped.
        qv: (nv,) joint values laid out like velocities (0 for the free-flyer).
        lower: (nv,) lower limits of qv (-inf for the free-flyer).
        upper: (nv,) upper limits.
        frozen: (nv,) bool, joints kept still (carried over between steps, updated).
        max_step: largest change of one coordinate.

    Returns:
        (nv,) the step.
    """
    nv = len(qv)
    at_lower = qv <= lower + tol.joint_limit
    at_upper = qv >= upper - tol.joint_limit
    frozen &= at_lower | at_upper
    active = [lv for lv in levels if len(lv.e)]
    dq = np.zeros(nv)
    for _ in range(FREEZE_ROUNDS):
        N = np.diag((~frozen).astype(float))
        dq[:] = 0.0
        for k, level in enumerate(active):
            N = _solve_level(level, N, dq, max_step, first=k == 0, last=k == len(active) - 1)
        blocked = ~frozen & ((at_lower & (dq < 0)) | (at_upper & (dq > 0)))
        if not blocked.any():
            break
        frozen |= blocked
    return dq
