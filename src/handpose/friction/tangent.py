"""The posture refinement's step: the least cost over the tangent plane at a direction.

At u_k, minimize V over the tangent plane u = u_k + B t, a convex SOCP in (t, a) solved
exactly even at kinks, then normalize: V(u/|u|) = V(u)/|u|^2 <= V(u) since |u| >= 1, so a
step cannot increase V on the sphere.
"""

from __future__ import annotations

import math

import numpy as np

from handpose.friction import socp
from handpose.friction.program import ReducedProgram, homogeneous_rows
from handpose.tolerances import tol


def tangent_basis(omega: np.ndarray) -> np.ndarray:
    """Orthonormal basis (r, r - 1) of the complement of a unit vector omega."""
    q, _ = np.linalg.qr(np.column_stack([omega, np.eye(len(omega))]))
    return q[:, 1 : len(omega)]


class TangentProgram:
    """The tangent-plane program's fixed parts (cost map, rows, offsets) and a set-up solver.

    With torque limits, on the plane omega . w = 1 the limits hold as constants, and a
    point w that keeps them keeps them at w / |w| too (its torques shrink by 1 / |w| <= 1
    with gravity's share), so each step still cannot increase V.
    """

    def __init__(self, program: ReducedProgram):
        p = self.program = program
        self.A_u = p.Phi_e @ p.Qu  # cost = |A_u w|^2 + |y|^2
        Sw, Sy, dims = homogeneous_rows(p)
        s0 = np.zeros(len(Sw))
        if p.torques is not None:
            Tu, Ty, t0 = p.torque_rows(p.torques)
            Sw, Sy = np.vstack([Sw, Tu @ p.Qu]), np.vstack([Sy, Ty])
            s0 = np.concatenate([s0, t0])
            dims = np.concatenate([dims, np.ones(len(t0), dtype=np.int64)])
        if p.push > 0:  # the disturbed states' rows; their pushes are set per step
            Du, Dy, D0, ddims = p.rows.disturbed()
            Sw, Sy = np.vstack([Sw, Du @ p.Qu]), np.vstack([Sy, Dy])
            s0, dims = np.concatenate([s0, D0]), np.concatenate([dims, ddims])
        self.Sw, self.Sy, self.s0 = Sw, Sy, s0
        n = Sw.shape[1] - 1 + p.free_dims  # (t, y)
        self.solver = socp.ConeProgram(np.eye(n), np.zeros(n), np.ones((len(Sw), n)), dims, tol.cone_solve)

    def step(self, omega: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Minimize V over the tangent plane at omega (allowed-direction coordinates).

        Solves min |A (omega + B t)|^2 + |y|^2 s.t. the homogeneous rows at (omega + B t, y),
        a convex SOCP in (t, y). Returns the minimizer w = omega + B t and
        V(w / |w|) = V(w) / |w|^2 in units of (Mg)^2, or (None, inf) when the plane holds
        no feasible point.
        """
        A_u, Sw, Sy = self.A_u, self.Sw, self.Sy
        B = tangent_basis(omega)
        nt, k = B.shape[1], self.program.free_dims
        AB = A_u @ B
        P = np.zeros((nt + k, nt + k))
        P[:nt, :nt] = 2.0 * AB.T @ AB
        P[nt:, nt:] = 2.0 * np.eye(k)
        c = np.zeros(nt + k)
        c[:nt] = 2.0 * AB.T @ (A_u @ omega)
        G = -np.hstack([Sw @ B, Sy])
        h = Sw @ omega + self.s0
        if self.program.push > 0:  # the pushes at omega's posture, as constant offsets on the plane
            extra = self.program.rows.push_offsets(self.program.Qu @ omega)
            h[len(h) - len(extra) :] += extra
        status, x, _, _ = self.solver.solve(h, P, c, G)
        if status != socp.OPTIMAL:
            return None, math.inf
        w = omega + B @ x[:nt]
        y = x[nt:]
        return w, (float(np.sum((A_u @ w) ** 2)) + float(y @ y)) / float(w @ w)
