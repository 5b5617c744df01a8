"""The reduced cone program of a grasp with Coulomb contacts, margins, pushes and torque limits.

Balance leaves the forces ``f = Mg (Phi u + N a)`` (:mod:`handpose.friction.model`);
frictionless contacts' tangential equalities are eliminated exactly, leaving the allowed
directions ``u = Qu w`` and ``a = Ap u + Z y`` with free variables y. Every constraint is then
a row ``s = Su u + Sy y + s0 (+ Sd d_k(u))`` in a product of cones, and the fixed-posture
program reads ``min |y|^2  s.t.  h(u) + Sy y in K``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from handpose._util import readonly
from handpose.core.grasp import Grasp, internal_force_basis
from handpose.exceptions import NumericalError
from handpose.friction import socp
from handpose.friction.cones import cone_block, cone_slices, normal_block
from handpose.friction.response import push_response, push_vectors
from handpose.friction.solution import ForceSolution
from handpose.hand.torques import TorqueMap
from handpose.inputs import check_gravity, check_mu, check_push_floor, margins
from handpose.tolerances import tol


@dataclass(frozen=True)
class Rows:
    """Constraint rows ``s = Su u + Sy y + s0 + Sd d_k(u)`` in a product of cones ``dims``.

    ``d_k(u)`` is the push of the row's disturbed state (``slot`` k, 0-5), P times a world
    axis in the mesh frame (:func:`handpose.friction.response.push_vectors`); rest rows have
    ``Sd = 0``.
    """

    Su: np.ndarray
    Sy: np.ndarray
    s0: np.ndarray
    dims: np.ndarray
    Sd: np.ndarray | None = None
    slot: np.ndarray | None = None
    push: float = 0.0
    rest: int = 0  # rows of the rest state (the first ones); the disturbed states follow
    rest_cones: int = 0  # cones of the rest state

    def disturbed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The disturbed states' rows (Su, Sy, s0, dims), without their pushes."""
        r = self.rest
        return self.Su[r:], self.Sy[r:], self.s0[r:], self.dims[self.rest_cones :]

    def push_offsets(self, u: np.ndarray) -> np.ndarray:
        """(m - rest,) the pushes' share of the disturbed rows at one push direction u."""
        r = self.rest
        if self.Sd is None or self.slot is None:
            return np.zeros(len(self.Su) - r)
        D = push_vectors(u[None], self.push)[0]
        return np.einsum("mj,mj->m", D[self.slot[r:]], self.Sd[r:])

    def h(self, U: np.ndarray) -> np.ndarray:
        """(B, m) the rows' values at y = 0 for push directions U (B, 3)."""
        H = U @ self.Su.T + self.s0
        if self.Sd is not None and self.slot is not None:
            D = push_vectors(U, self.push)  # (B, 6, 3)
            H += np.einsum("bmj,mj->bm", D[:, self.slot], self.Sd)
        return H


def eliminate(E_f: np.ndarray, Phi: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve the equalities E_f (Phi u + N a) = 0 for the allowed u and a = Ap u + Z y.

    Rank decisions are relative to the largest singular value (``tol.rank``); the
    pseudo-inverse and the null space of ``E_f N`` must make the same one, so that a
    direction is never half inverted.

    Returns:
        (Qu (3, ru) orthonormal allowed directions, Ap (k, 3), Z (k, free) orthonormal).

    Raises:
        NumericalError: the pseudo-inverse and the null space disagree on the rank.
    """
    import scipy.linalg as la  # loaded on first use: `import handpose` stays light

    k = N.shape[1]
    if len(E_f) == 0:
        return np.eye(3), np.zeros((k, 3)), np.eye(k)
    basis = la.null_space(np.hstack([E_f @ Phi, E_f @ N]), rcond=tol.rank)  # (3 + k, r)
    uu, su, _ = np.linalg.svd(basis[:3], full_matrices=False)
    Qu = uu[:, su > tol.rank]  # basis is orthonormal: an absolute threshold on its projection
    if Qu.shape[1] == 0:
        return Qu, np.zeros((k, 3)), np.zeros((k, 0))
    E = E_f @ N
    pinv, rank = la.pinv(E, atol=0.0, rtol=tol.rank, return_rank=True)
    Z = la.null_space(E, rcond=tol.rank)
    if rank + Z.shape[1] != k:
        raise NumericalError("numerical failure: the frictionless contacts' equalities have no clear rank")
    return Qu, -pinv @ (E_f @ Phi), Z


def frictionless_rows(frames: np.ndarray, which: np.ndarray) -> np.ndarray:
    """(2 |which|, 3n) the tangential forces of the contacts ``which`` (bool (n,)), to be 0."""
    n = len(frames)
    rows = []
    for i in np.flatnonzero(which):
        row = np.zeros((2, 3 * n))
        row[:, 3 * i : 3 * i + 3] = frames[i][:, :2].T
        rows.append(row)
    return np.vstack(rows) if rows else np.zeros((0, 3 * n))


class ReducedProgram:
    """The checked inputs of a grasp with Coulomb contacts and its reduced cone program.

    Arguments as :class:`handpose.friction.model.FrictionModel`. Forces per unit Mg are
    ``f = Fu u + Fy y``, the cost ``|Phi_e u|^2 + |y|^2``; ``rows`` hold every constraint of
    the fixed-posture program ``min 1/2 y.P y + c.y  s.t.  h(u) - G y in K``.
    """

    def __init__(
        self,
        grasp: Grasp,
        mu: Any,
        g: float,
        *,
        margin: float | None,
        min_normal: float | None,
        torques: TorqueMap | None,
        push: float | None,
        stiffness: np.ndarray | None,
        push_floor: float | None = None,
    ):
        self.grasp = grasp
        self.g = check_gravity(g)
        self.n = n = grasp.n
        self.mu = check_mu(mu, n)
        self.Mg = grasp.weight(self.g)
        self.margin, self.min_normal, self.push = margins(margin, min_normal, self.Mg, push)
        self.fn = self.min_normal / self.Mg  # the squeeze in units of Mg
        self.push_floor = check_push_floor(push_floor)
        self.floor = self.push_floor / n  # each contact's f_n under a push, in units of Mg
        self.torques = torques
        self.response = "min_norm" if stiffness is None else "stiffness"
        self.mu_plan = self.mu / self.margin  # the cones the forces are planned in
        self.N = internal_force_basis(np.asarray(grasp.L))  # (3n, k)
        self.Phi = np.asarray(grasp.force_map)  # (3n, 3): forces per unit Mg u
        self.inward = -np.asarray(grasp.contacts.normals)
        self.Phi_d, self.push_balanced = push_response(grasp, self.Phi, self.mu_plan, stiffness)
        frames = np.asarray(grasp.contacts.frames)
        self.tangents = frames[:, :, :2]
        E_f = frictionless_rows(frames, self.mu_plan == 0)
        self.Qu, self.Ap, self.Z = eliminate(E_f, self.Phi, self.N)
        self.free_dims = self.Z.shape[1]
        self.Fu = self.Phi + self.N @ self.Ap
        self.Fy = self.N @ self.Z
        self.Phi_e = np.vstack([self.Phi, self.Ap])  # cost: |Phi_e u|^2 + |y|^2
        self.rows = fixed_rows(self)
        self.restricted = self.Qu.shape[1] < 3
        self.cone_slices = cone_slices(self.rows.dims)
        k = self.free_dims
        self.P = 2.0 * np.eye(k)
        self.c = np.zeros(k)
        self.G = np.ascontiguousarray(-self.rows.Sy)

    def push_unheld(self) -> bool:
        """Whether the pushes cannot be balanced at all (frictionless contacts)."""
        return self.push > 0 and not self.push_balanced

    def cone_block(self, mu: np.ndarray | None = None) -> tuple[np.ndarray, list[int]]:
        """(m, 3n) cone coordinates of the forces and the cone dims, for ``mu`` or the planned mu / S."""
        return cone_block(self.inward, self.tangents, self.mu_plan if mu is None else mu)

    def torque_rows(self, tm: TorqueMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows ``limit -+ tau(u, y) >= 0`` of every joint, in units of Mg times the object size.

        tau = gravity (-g u) + contact Mg (Fu u + Fy y): linear in (u, y).
        """
        scale = self.Mg * self.grasp.object.size
        tau_u = (-self.g * tm.gravity + self.Mg * tm.contact @ self.Fu) / scale
        tau_y = self.Mg * tm.contact @ self.Fy / scale
        limit = tm.limits / scale
        return np.vstack([-tau_u, tau_u]), np.vstack([-tau_y, tau_y]), np.concatenate([limit, limit])

    def torque_push_rows(self, tm: TorqueMap) -> np.ndarray:
        """Rows ``-+ tau`` of the response ``-Phi d`` to a unit push d (units as :meth:`torque_rows`)."""
        tau_d = -self.Mg * tm.contact @ self.Phi_d / (self.Mg * self.grasp.object.size)
        return np.vstack([-tau_d, tau_d])

    def base_cost(self, U: np.ndarray) -> np.ndarray:
        """(B,) the cost ``|Phi_e u|^2`` [(Mg)^2] at y = 0 of push directions U (B, 3)."""
        return ((U @ self.Phi_e.T) ** 2).sum(axis=1)

    def allowed(self, U: np.ndarray) -> np.ndarray:
        """(B,) whether each unit direction of U (B, 3) lies in the allowed directions."""
        return np.linalg.norm(U - (U @ self.Qu) @ self.Qu.T, axis=1) <= tol.allowed_direction

    def offsets(self, u: np.ndarray) -> np.ndarray:
        """(m,) the rows' values h(u) at y = 0 for one unit direction u."""
        h = self.rows.Su @ u + self.rows.s0
        if self.push > 0:
            h[self.rows.rest :] += self.rows.push_offsets(u)
        return h

    def solution(self, u: np.ndarray, y: np.ndarray) -> ForceSolution:
        """The feasible forces, cost and internal forces at (u, y)."""
        a = self.Ap @ u + self.Z @ y
        f = (self.Fu @ u + self.Fy @ y) * self.Mg
        base = self.Phi_e @ u
        cost = float(base @ base + y @ y) * self.Mg**2
        return ForceSolution(True, readonly(u), cost, readonly(f.reshape(-1, 3)), readonly(a))

    @functools.cached_property
    def fixed_program(self) -> socp.ConeProgram:
        """Clarabel set up once for the fixed-posture program: only h(u) changes."""
        return socp.ConeProgram(self.P, self.c, self.G, self.rows.dims, tol.cone_solve)


def fixed_rows(p: ReducedProgram) -> Rows:
    """Rows of the fixed-posture program: cones, f_n >= FN (when FN > 0), torque limits.

    With pushes, the cones, the push floor ``f_n >= delta / n`` (when delta > 0) and the
    torque limits again for each of the six disturbed states ``f0 - P Phi d`` (the squeeze
    is kept at rest only, the floor under the pushes only).
    """
    C, dims = p.cone_block()
    s0 = np.zeros(len(C))
    if p.fn > 0:
        C = np.vstack([C, normal_block(p.inward)])
        s0 = np.concatenate([s0, np.full(p.n, -p.fn)])
        dims += [1] * p.n
    Su, Sy = C @ p.Fu, C @ p.Fy
    if p.torques is not None:
        Tu, Ty, t0 = p.torque_rows(p.torques)
        Su, Sy, s0 = np.vstack([Su, Tu]), np.vstack([Sy, Ty]), np.concatenate([s0, t0])
        dims += [1] * len(t0)
    if p.push == 0:
        return Rows(Su, Sy, s0, np.array(dims, dtype=np.int64), rest=len(Su), rest_cones=len(dims))
    Cd, ddims = p.cone_block()
    Du, Dy, D0, Dd = Cd @ p.Fu, Cd @ p.Fy, np.zeros(len(Cd)), -Cd @ p.Phi_d
    if p.floor > 0:  # the same unknowns: f_n(f0 - P Phi_d d) >= delta / n, one half-line per contact
        Sn = normal_block(p.inward)
        Du, Dy, Dd = np.vstack([Du, Sn @ p.Fu]), np.vstack([Dy, Sn @ p.Fy]), np.vstack([Dd, -Sn @ p.Phi_d])
        D0 = np.concatenate([D0, np.full(p.n, -p.floor)])
        ddims += [1] * p.n
    if p.torques is not None:
        Tu, Ty, t0 = p.torque_rows(p.torques)
        Td = p.torque_push_rows(p.torques)
        Du, Dy, Dd = np.vstack([Du, Tu]), np.vstack([Dy, Ty]), np.vstack([Dd, Td])
        D0 = np.concatenate([D0, t0])
        ddims += [1] * len(t0)
    k = 6
    slot = np.concatenate([np.zeros(len(Su), dtype=np.int64), np.repeat(np.arange(k), len(Du))])
    return Rows(
        np.vstack([Su] + [Du] * k),
        np.vstack([Sy] + [Dy] * k),
        np.concatenate([s0] + [D0] * k),
        np.array(dims + ddims * k, dtype=np.int64),
        np.vstack([np.zeros((len(Su), 3))] + [Dd] * k),
        slot,
        p.push,
        len(Su),
        len(dims),
    )


def homogeneous_rows(p: ReducedProgram) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows in (w, y), w the allowed-direction coordinates: cones and f_n >= FN |w|.

    The squeeze becomes the second-order cone ``(f_n / FN, w)``: homogeneous in (w, y),
    convex, and equal to f_n >= FN on the unit sphere. (Torque limits are not homogeneous;
    the tangent step adds them with their constant offsets.)

    Returns:
        (Sw (m, ru), Sy (m, k), dims).
    """
    C, dims = p.cone_block()
    Sw = C @ p.Fu @ p.Qu
    Sy = C @ p.Fy
    if p.fn > 0:
        Sn = normal_block(p.inward)
        ru = p.Qu.shape[1]
        for i in range(p.n):
            block_w = np.zeros((1 + ru, ru))
            block_w[0] = Sn[i] @ p.Fu @ p.Qu / p.fn
            block_w[1:] = np.eye(ru)
            block_y = np.zeros((1 + ru, p.free_dims))
            block_y[0] = Sn[i] @ p.Fy / p.fn
            Sw, Sy = np.vstack([Sw, block_w]), np.vstack([Sy, block_y])
            dims.append(1 + ru)
    return Sw, Sy, np.array(dims, dtype=np.int64)
