"""Exact feasibility over all postures: margin programs and the points that certify them.

A margin SOCP tells whether squeezing alone makes every direction feasible, else finds
the most feasible direction, or proves that none is. The verdict is one test, the least
cone slack of the program's point evaluated from the rows against ``tol.cone_margin``, so it
does not move with the solver's last digits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handpose.friction import socp
from handpose.friction.cones import inside, least_slack
from handpose.friction.program import ReducedProgram, homogeneous_rows
from handpose.friction.solution import ForceSolution
from handpose.tolerances import tol

DOUBLINGS = 64  # a squeeze certificate is doubled at most this often until its rows hold


@dataclass(frozen=True)
class Certificate:
    """A point of a margin program: its evaluated margin [Mg], unit direction (or None) and y."""

    margin: float
    u: np.ndarray | None
    y: np.ndarray


def margin_program(Cy: np.ndarray, Cw: np.ndarray, dims: np.ndarray) -> tuple[float, np.ndarray] | None:
    """Max tau s.t. Cw w + Cy y - tau e in K, |(w, y)| <= 1; returns (margin, (w, y)).

    e is the cones' identity (1 on each cone's axis). Always feasible and bounded, with
    tau >= 0 at (w, y) = 0. The margin returned is not the solver's tau but the least cone
    slack ``t - |v|`` of its point (w, y), evaluated from the rows: a lower bound on the
    optimum that holds whatever the solver's accuracy. Where no point is strictly feasible
    (the optimum is 0, the common degenerate case) it is at most a rounding error, on any
    machine, where the solver's tau is off by up to its tolerance. None when the solver
    does not converge (cones of mu ~1e-6 make it badly conditioned).
    """
    nw, ny = Cw.shape[1], Cy.shape[1]
    nv = nw + ny
    m = len(Cy)
    identity = np.zeros(m)
    identity[np.concatenate([[0], np.cumsum(dims)[:-1]])] = 1.0
    # x = (w, y, tau); cones: the rows, then the ball (1, w, y)
    G = np.zeros((m + 1 + nv, nv + 1))
    h = np.zeros(m + 1 + nv)
    G[:m, :nw] = -Cw
    G[:m, nw:nv] = -Cy
    G[:m, nv] = identity
    h[m] = 1.0
    G[m + 1 :, :nv] = -np.eye(nv)
    c = np.zeros(nv + 1)
    c[nv] = -1.0
    cone_dims = np.concatenate([dims, [1 + nv]]).astype(np.int64)
    status, x, _, _ = socp.solve_one(np.zeros((nv + 1, nv + 1)), c, G, h, cone_dims, tol.cone_solve)
    if status != socp.OPTIMAL:
        return None
    point = x[:nv] / max(1.0, float(np.linalg.norm(x[:nv])))  # into the ball, exactly
    return least_slack(Cw @ point[:nw] + Cy @ point[nw:], dims), point


def squeeze_certificate(p: ReducedProgram) -> Certificate | None:
    """The squeeze with the largest margin (u None), or None when the program did not converge."""
    if p.free_dims == 0:
        return Certificate(-math.inf, None, np.zeros(0))
    C, dims = p.cone_block()
    found = margin_program(C @ p.Fy, np.zeros((len(C), 0)), np.array(dims, dtype=np.int64))
    return None if found is None else Certificate(found[0], None, found[1])


def posture_certificate(p: ReducedProgram) -> Certificate | None:
    """The (u, y) with the largest margin, scaled to |u| = 1, or None (no convergence).

    The rows are homogeneous, so dividing (omega, y) by |omega| keeps every cone (the
    squeeze row then reads f_n >= FN) and multiplies the margin by 1 / |omega| >= 1.
    """
    ru = p.Qu.shape[1]
    if ru == 0:
        return Certificate(-math.inf, None, np.zeros(p.free_dims))
    Sw, Sy, dims = homogeneous_rows(p)
    found = margin_program(Sy, Sw, dims)
    if found is None:
        return None
    margin, wy = found
    omega, y = wy[:ru], wy[ru:]
    norm = float(np.linalg.norm(omega))
    if norm < tol.rank:  # the margin comes from the squeeze alone (y)
        return Certificate(margin, None, y)
    return Certificate(margin, p.Qu @ (omega / norm), y / norm)


def certified_solution(p: ReducedProgram, found: Certificate, u: np.ndarray) -> ForceSolution | None:
    """Forces from a margin certificate: feasible by construction, not optimal.

    A posture certificate gives the forces at its own direction; a squeeze certificate
    holds at any allowed direction u once it is scaled up (doubled until the rows hold).
    Returns None when the rows do not hold (only rounding could do that).
    """
    if found.u is not None:
        u, y = found.u, found.y
        candidates = [y]
    else:
        u = np.asarray(u, dtype=float)
        u = u / np.linalg.norm(u)
        candidates = [found.y * 2.0**k for k in range(DOUBLINGS)]
    h = p.rows.h(u[None])[0]
    for y in candidates:
        if inside(h + p.rows.Sy @ y, p.cone_slices):
            return p.solution(u, y)
    return None
