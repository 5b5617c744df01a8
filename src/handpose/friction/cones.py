"""The contacts' friction cones as rows on the forces, and fast tests of points against cones."""

from __future__ import annotations

import math

import numpy as np


def cone_block(inward: np.ndarray, tangents: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """(m, 3n) cone coordinates of the forces, and the cone dims (no squeeze).

    Contact i with friction: ``(mu f_n, f_x, f_y) / min(mu, 1)``, a second-order cone
    scaled so that the solver's absolute tolerance is relative to f_n; without
    friction: ``f_n``.

    Args:
        inward: (n, 3) the contacts' inward normals.
        tangents: (n, 3, 2) the contacts' tangent axes (columns).
        mus: (n,) the cones' friction coefficients.
    """
    n = len(inward)
    rows, dims = [], []
    for i in range(n):
        mu = mus[i]
        if mu > 0:
            block = np.zeros((3, 3 * n))
            block[0, 3 * i : 3 * i + 3] = mu * inward[i]
            block[1:, 3 * i : 3 * i + 3] = tangents[i].T
            rows.append(block / min(mu, 1.0))
            dims.append(3)
        else:
            block = np.zeros((1, 3 * n))
            block[0, 3 * i : 3 * i + 3] = inward[i]
            rows.append(block)
            dims.append(1)
    return np.vstack(rows), dims


def normal_block(inward: np.ndarray) -> np.ndarray:
    """(n, 3n) the normal force of each contact."""
    n = len(inward)
    S = np.zeros((n, 3 * n))
    for i in range(n):
        S[i, 3 * i : 3 * i + 3] = inward[i]
    return S


def cone_slices(dims: np.ndarray) -> list[tuple[int, int]]:
    """(first row, end) of each cone of ``dims``."""
    starts = np.concatenate([[0], np.cumsum(dims)[:-1]])
    return [(int(o), int(o + q)) for o, q in zip(starts, dims)]


def inside(h: np.ndarray, slices: list[tuple[int, int]]) -> bool:
    """Whether one row h lies in every cone (slices: each cone's rows); a fast single test."""
    for o, end in slices:
        t = h[o]
        if t < 0.0:
            return False
        if end - o > 1:
            v = h[o + 1 : end]
            if v @ v > t * t:
                return False
    return True


def least_slack(s: np.ndarray, dims: np.ndarray) -> float:
    """The least slack of s in the cones: min over cones of t (half-lines) and t - |v|."""
    worst, o = math.inf, 0
    for q in np.asarray(dims).tolist():
        slack = s[o] if q == 1 else s[o] - math.sqrt(float(s[o + 1 : o + q] @ s[o + 1 : o + q]))
        worst = min(worst, float(slack))
        o += q
    return worst
