"""Prioritized damped least squares with joint limits: one IK step, compiled with numba.

Each level (A_k, e_k) is solved in the null space of the levels before it. Joints at a limit
whose step would push them further out are frozen (their columns removed) and the step is
solved again, so clipping never undoes a level's progress. The step is shortened to
``max_step`` per coordinate at the expense of the lower levels only.
"""

from __future__ import annotations

import numpy as np

from ._socp import njit


@njit(cache=True, error_model="numpy")
def _level(A, e, damping, gain, N, dq, max_step, first, last):
    """Add one level's step to dq (in place) and return the updated null-space projector."""
    nv = N.shape[0]
    B = A @ N
    BBt = B @ B.T
    m = BBt.shape[0]
    tiny = 1e-12 * np.trace(BBt) + 1e-300
    M = BBt + max(damping, tiny) * np.eye(m)
    X = np.linalg.solve(M, B)  # (B B^T + d I)^-1 B
    r = e - A @ dq
    inc = gain * (N @ (X.T @ r))
    room = max_step - np.abs(dq).max()
    size = np.abs(inc).max()
    if size > room:
        inc *= (max_step / size) if first else (max(room, 0.0) / size)
    for i in range(nv):
        dq[i] += inc[i]
    if last:
        return N
    Y = X if damping <= tiny else np.linalg.solve(BBt + tiny * np.eye(m), B)
    return N - B.T @ Y


@njit(cache=True, error_model="numpy")
def prioritized_step(A1, e1, A2, e2, A3, e3, d1, d2, d3, g3, qv, lower, upper, frozen, max_step):
    """One step dq for the levels (A1, e1) > (A2, e2) > (A3, e3); ``frozen`` is updated.

    Args:
        A1: (r1, nv) Jacobian of level 1, the fingertip targets.
        e1: (r1,) its error.
        A2: (r2, nv) level 2, the clearance rows (may have no rows).
        e2: (r2,) its error.
        A3: (r3, nv) level 3, pads and rest posture (may have no rows).
        e3: (r3,) its error.
        d1: damping of level 1.
        d2: damping of level 2.
        d3: damping of level 3.
        g3: gain of level 3 (levels 1 and 2 take full steps).
        qv: (nv,) joint values laid out like velocities (0 for the free-flyer).
        lower: (nv,) lower limits of qv (-inf for the free-flyer).
        upper: (nv,) upper limits.
        frozen: (nv,) bool, joints kept still (carried over between steps, updated).
        max_step: largest change of one coordinate.
    """
    nv = qv.shape[0]
    at_lower = qv <= lower + 1e-12
    at_upper = qv >= upper - 1e-12
    for i in range(nv):
        frozen[i] = frozen[i] and (at_lower[i] or at_upper[i])
    last2 = A3.shape[0] == 0
    last1 = last2 and A2.shape[0] == 0
    dq = np.zeros(nv)
    for _ in range(4):
        N = np.zeros((nv, nv))
        for i in range(nv):
            N[i, i] = 0.0 if frozen[i] else 1.0
        dq[:] = 0.0
        N = _level(A1, e1, d1, 1.0, N, dq, max_step, True, last1)
        if A2.shape[0]:
            N = _level(A2, e2, d2, 1.0, N, dq, max_step, False, last2)
        if A3.shape[0]:
            _level(A3, e3, d3, g3, N, dq, max_step, False, True)
        blocked = False
        for i in range(nv):
            if not frozen[i] and ((at_lower[i] and dq[i] < 0) or (at_upper[i] and dq[i] > 0)):
                frozen[i] = True
                blocked = True
        if not blocked:
            break
    return dq
