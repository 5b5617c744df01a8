"""How the contact forces answer a push on the object: the minimum-norm or the stiffness response."""

from __future__ import annotations

import numpy as np

from handpose.core.grasp import Grasp
from handpose.core.posture import rotation_to_world
from handpose.exceptions import NumericalError
from handpose.tolerances import tol


def stiffness_response(grasp: Grasp, K: np.ndarray) -> np.ndarray:
    """(3n, 3) the forces' change per unit push (in M g, at the COM) of contacts with stiffness K.

    The object moves by a small twist x; contact i's point by ``L_i^T x`` and its force by
    ``-K_i L_i^T x`` (the classic grasp-stiffness model, Cutkosky and Kao 1989). Balance
    against the push's wrench w gives ``df = -K L^T (L K L^T)^-1 w``; with K = I it is the
    minimum-norm ``-L^+ w``.

    Raises:
        NumericalError: K is not symmetric positive definite, or the grasp is stiff in no
            direction of some twist.
    """
    L = np.asarray(grasp.L)
    K = np.asarray(K, dtype=float)
    try:
        np.linalg.cholesky(0.5 * (K + K.T))
        LKL = L @ K @ L.T
        np.linalg.cholesky(LKL)
    except np.linalg.LinAlgError as err:
        raise NumericalError("the contact stiffness is not positive definite") from err
    return K @ L.T @ np.linalg.solve(LKL, np.asarray(grasp.support))


def push_response(
    grasp: Grasp, Phi: np.ndarray, mu_plan: np.ndarray, stiffness: np.ndarray | None
) -> tuple[np.ndarray, bool]:
    """(3n, 3) the forces' change per unit push, and whether it balances every push.

    Minimum-norm (``Phi``, the grasp's force map) without ``stiffness``, stiffness-weighted
    with it. A frictionless contact (``mu_plan`` 0) can only change its normal force: its
    tangential stiffness is zero, so the response is ``K L^T (L K L^T)^+ support`` with those
    contacts' blocks reduced to their normal stiffness. When the remaining contacts cannot
    balance a push in every direction (three frictionless contacts never can), no posture
    holds a push.
    """
    slippery = np.flatnonzero(mu_plan == 0)
    if not len(slippery):
        if stiffness is None:
            return Phi, True
        return stiffness_response(grasp, stiffness), True
    inward = -np.asarray(grasp.contacts.normals)
    K = np.eye(3 * grasp.n) if stiffness is None else np.array(stiffness, dtype=float)
    for i in slippery:
        s, nrm = slice(3 * i, 3 * i + 3), inward[i]
        k_n = float(nrm @ K[s, s] @ nrm)
        K[s, :] = 0.0
        K[:, s] = 0.0
        K[s, s] = k_n * np.outer(nrm, nrm)
    L, support = np.asarray(grasp.L), np.asarray(grasp.support)
    LKL = L @ K @ L.T
    R = K @ L.T @ np.linalg.lstsq(LKL, support, rcond=tol.rank)[0]
    balanced = bool(np.abs(L @ R - support).max() <= tol.push_balance * np.abs(support).max())
    return R, balanced


def push_vectors(U: np.ndarray, push: float) -> np.ndarray:
    """(B, 6, 3) the pushes ``+-P`` times each world axis (x, y, z), in the mesh frame.

    The world axes at push direction u are the rows of :func:`rotation_to_world` (the
    smallest turn taking u to +Z, the rotation handpose reports and the check applies):
    ``R = I + [v]x + [v]x^2 / (1 + c)`` with ``v = u x Z``, ``c = u_z``. Near u = -Z, where
    that turn is undefined, the rows come from :func:`rotation_to_world` itself.
    """
    U = np.atleast_2d(np.asarray(U, dtype=float))
    U = U / np.linalg.norm(U, axis=1, keepdims=True)
    c = U[:, 2]
    v = np.column_stack([U[:, 1], -U[:, 0], np.zeros(len(U))])  # u x (0, 0, 1)
    K = np.zeros((len(U), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    near = 1.0 + c <= tol.antipodal
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.eye(3) + K + (K @ K) / np.where(near, 1.0, 1.0 + c)[:, None, None]
    for i in np.flatnonzero(near):
        R[i] = rotation_to_world(U[i])
    return push * np.concatenate([R, -R], axis=1)
