"""Fingers that push and rely on friction: Coulomb contacts, forces and the best posture.

Contact model: point contacts with Coulomb friction, unilateral, planned with margins. The
force f_i a contact applies to the object has a normal part ``f_in = f_i . (-n_i)`` and a
tangential part f_it; a plan keeps

    |f_it| <= (mu_i / S) f_in     (S >= 1: the friction safety factor, ``margin``)
    f_in >= FN                    (FN >= 0: the squeeze every finger keeps, ``min_normal``)

so that the grasp still holds when the real friction is S times lower than mu, and no
finger is planned at 0 N. S = 1 and FN = 0 give the plain Coulomb model.

Disturbances (``push`` P): the cones (and a hand's torque limits) must also hold under
each of six pushes ``+-P M g`` at the COM along the world axes at the posture, the forces
answering a push by the minimum-norm change ``-L^+ w`` or, given the contacts' stiffness,
by the stiffness-weighted one. Each pushed state adds cone rows in the same unknowns: the
program stays a cone program; only the rows' offsets depend (nonlinearly, through the
world axes) on the posture. The squeeze FN is kept at rest.

Force problem at a fixed posture (gravity direction -u): minimize ``sum |f_i|^2`` subject
to force and torque balance against gravity and the constraints above. Balance leaves the
forces ``f = Mg (Phi u + N a)``: the paper's minimum-norm part ``Phi u = L^+ w(u) / Mg``
and the internal (squeezing) forces ``N a``, N an orthonormal basis of the grasp matrix's
null space (three variables for three contacts). Because the two parts are orthogonal,

    V(u) = (Mg)^2 (|Phi u|^2 + min { |a|^2 : Phi u + N a within the constraints })

a second-order-cone program in a alone (:mod:`handpose.friction.socp`).

Posture problem: minimize V over all gravity directions. With FN = 0 the feasible push
directions form a convex cone and V is convex and 2-homogeneous in u; the squeeze FN |u|
(a second-order cone in (f_n, u)) keeps both properties and equals FN on the unit sphere.
Minimizing V on the sphere is still not convex: several local minima, kinks where a
contact's force vanishes (notes/friction.md). The search is global and deterministic:

1. exact feasibility: a margin SOCP tells whether squeezing alone makes every direction
   feasible, else finds the most feasible direction, or proves that none is. The verdict
   is one test, the least cone slack of the program's point evaluated from the rows
   against ``tol.cone_margin``, so it does not move with the solver's last digits; when
   it says feasible, that point's forces hold even if every later solve fails;
2. a dense batch sweep (Fibonacci directions, plus a dense cap around the most feasible
   direction when the feasible region is small, plus the directions that would hold if
   the contacts with little friction had none, so that mu -> 0 meets the mu = 0 answer);
3. refinement from the best local minima of the sweep by a majorize-minimize iteration:
   at u_k, minimize V over the tangent plane u = u_k + B t (a convex SOCP in (t, a),
   solved exactly even at kinks), then normalize; each step cannot increase V on the sphere
   (V(u/|u|) = V(u)/|u|^2 <= V(u) since |u| >= 1).

Contacts with mu = 0 carry no tangential force: those equalities are eliminated exactly,
which may restrict the feasible directions to a plane, a line, or nothing. Each contact's
cone is scaled so that the solver's tolerance is relative to its normal force, whatever mu.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from handpose._util import FRICTIONLESS_NOTE, frictionless, mu_text, readonly
from handpose.core.grasp import Grasp, internal_force_basis
from handpose.core.posture import (
    FrictionDetails,
    PostureResult,
    angles_of,
    closed_form_direction,
    direction_from_angles,
    rotation_to_world,
)
from handpose.exceptions import HandposeWarning, NumericalError
from handpose.friction import socp as _socp
from handpose.inputs import DEFAULT_GRAVITY, check_angles, check_gravity, check_mu, margins
from handpose.tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    from handpose.hand.torques import TorqueMap

SWEEP_DIRECTIONS = 800  # Fibonacci directions of the global sweep
CAP_DIRECTIONS = 400  # extra directions in the feasible cap when it is small
SMALL_CAP = 0.05  # below this feasible share of the sweep, the cap is sampled densely
LITTLE_FRICTION = 0.1  # contacts below this mu also get the frictionless limit's directions
LIMIT_DIRECTIONS = 360  # directions of that limit when it is a plane
STARTS = 8  # local minima of the sweep refined, at most
PRUNE = 1.25  # a local minimum of the sweep this many times the best refined value is not refined
MM_ITERATIONS = 60
EXTRAPOLATIONS = 6  # doublings of a refinement step tried along itself
BACKTRACKS = 8  # with pushes: halvings of a refinement step tried until the exact cost falls


@dataclass(frozen=True)
class ForceSolution:
    """The optimal contact forces at one posture.

    Attributes:
        feasible: whether any force distribution within the constraints holds the object.
        u: (3,) push direction (opposite to gravity), mesh frame.
        cost: V = sum |f_i|^2 [N^2], or None when infeasible.
        forces: (n, 3) force each contact applies to the object, mesh axes [N], or None.
        internal: the internal-force coordinates a (units of Mg), or None.
    """

    feasible: bool
    u: np.ndarray
    cost: float | None
    forces: np.ndarray | None
    internal: np.ndarray | None


@dataclass(frozen=True)
class ForceBatch:
    """Optimal costs at many postures.

    Attributes:
        feasible: (B,) whether each posture can hold.
        cost: (B,) V [N^2] as a masked array, masked where the posture cannot hold (so
            ``cost.min()`` is the best feasible one).
    """

    feasible: np.ndarray
    cost: np.ma.MaskedArray


@dataclass(frozen=True)
class _Rows:
    """Constraint rows ``s = Su u + Sy y + s0 + Sd d_k(u)`` in a product of cones ``dims``.

    ``d_k(u)`` is the push of the row's disturbed state (``slot`` k, 0-5), P times a world
    axis in the mesh frame (:func:`push_vectors`); rest rows have ``Sd = 0``.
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
        D = push_vectors(u[None], self.push)[0]
        r = self.rest
        return np.einsum("mj,mj->m", D[self.slot[r:]], self.Sd[r:])

    def h(self, U: np.ndarray) -> np.ndarray:
        """(B, m) the rows' values at y = 0 for push directions U (B, 3)."""
        H = U @ self.Su.T + self.s0
        if self.Sd is not None:
            D = push_vectors(U, self.push)  # (B, 6, 3)
            H += np.einsum("bmj,mj->bm", D[:, self.slot], self.Sd)
        return H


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


@dataclass(frozen=True)
class _Certificate:
    """A point of a margin program: its evaluated margin [Mg], unit direction (or None) and y."""

    margin: float
    u: np.ndarray | None
    y: np.ndarray


class FrictionModel:
    """A grasp with Coulomb contacts: the reduced cone program, ready for many postures.

    Args:
        grasp: the grasp.
        mu: friction coefficient, one value or one per contact (below ``tol.mu_zero``: 0).
        g: gravity magnitude [m/s^2].
        margin: friction safety factor S >= 1: every contact keeps ``|f_t| <= mu f_n / S``;
            None: ``inputs.DEFAULT_MARGIN``, as the pipeline (1 is the plain Coulomb model).
        min_normal: every contact pushes at least this much [N]; None:
            ``inputs.DEFAULT_MIN_NORMAL_WEIGHTS`` x M g, as the pipeline (0: no squeeze).
        torques: the joint torques of a hand holding the object, as a linear map
            (:class:`handpose.hand.torques.TorqueMap`): every joint then stays within its limit.
            The hand is rigid with the object, so the map holds at every posture.
        push: P [Mg]: the forces must also hold, cones and torque limits, under a push of
            P M g at the COM along each of the six world axes at the posture (the axes of
            :func:`handpose.core.posture.rotation_to_world`, as the check applies them); each
            push is met by the minimum-norm response ``-P M g Phi d``. 0: no pushes; None:
            ``inputs.DEFAULT_PUSH``, as the pipeline.
        stiffness: (3n, 3n) the contacts' stiffness [N/m], mesh axes (a hand's,
            :func:`handpose.hand.torques.contact_stiffness`): a push is then met by the
            stiffness-weighted response (:func:`stiffness_response`), not the minimum-norm one.
    """

    def __init__(
        self,
        grasp: Grasp,
        mu: Any,
        g: float = DEFAULT_GRAVITY,
        *,
        margin: float | None = None,
        min_normal: float | None = None,
        torques: TorqueMap | None = None,
        push: float | None = None,
        stiffness: np.ndarray | None = None,
    ):
        self.grasp = grasp
        self.g = check_gravity(g)
        n = grasp.n
        self.n = n
        self.mu = check_mu(mu, n)
        self.Mg = grasp.weight(self.g)
        self.margin, self.min_normal, self.push = margins(margin, min_normal, self.Mg, push)
        self.fn = self.min_normal / self.Mg  # the squeeze in units of Mg
        self.torques = torques
        self.response = "min_norm" if stiffness is None else "stiffness"
        self.mu_plan = self.mu / self.margin  # the cones the forces are planned in
        self.N = internal_force_basis(np.asarray(grasp.L))  # (3n, k)
        self.Phi = np.asarray(grasp.force_map)  # (3n, 3): forces per unit Mg u
        self._inward = -np.asarray(grasp.contacts.normals)
        self.Phi_d, self.push_balanced = self._push_response(stiffness)  # to a push
        frames = np.asarray(grasp.contacts.frames)
        self._tangents = frames[:, :, :2]
        eq_rows = []
        for i in range(n):
            if self.mu_plan[i] == 0:
                eq = np.zeros((2, 3 * n))
                eq[:, 3 * i : 3 * i + 3] = frames[i][:, :2].T
                eq_rows.append(eq)
        self._eliminate(np.vstack(eq_rows) if eq_rows else np.zeros((0, 3 * n)))

    # ---- set-up ----
    def _push_response(self, stiffness: np.ndarray | None) -> tuple[np.ndarray, bool]:
        """(3n, 3) the forces' change per unit push, and whether it balances every push.

        Minimum-norm without ``stiffness``, stiffness-weighted with it. A frictionless
        contact can only change its normal force: its tangential stiffness is zero, so
        the response is ``K L^T (L K L^T)^+ support`` with those contacts' blocks reduced
        to their normal stiffness. When the remaining contacts cannot balance a push in
        every direction (three frictionless contacts never can), no posture holds a push.
        """
        slippery = np.flatnonzero(self.mu_plan == 0)
        if not len(slippery):
            if stiffness is None:
                return self.Phi, True
            return stiffness_response(self.grasp, stiffness), True
        K = np.eye(3 * self.n) if stiffness is None else np.array(stiffness, dtype=float)
        for i in slippery:
            s, nrm = slice(3 * i, 3 * i + 3), self._inward[i]
            k_n = float(nrm @ K[s, s] @ nrm)
            K[s, :] = 0.0
            K[:, s] = 0.0
            K[s, s] = k_n * np.outer(nrm, nrm)
        L, support = np.asarray(self.grasp.L), np.asarray(self.grasp.support)
        LKL = L @ K @ L.T
        R = K @ L.T @ np.linalg.lstsq(LKL, support, rcond=tol.rank)[0]
        balanced = bool(np.abs(L @ R - support).max() <= tol.push_balance * np.abs(support).max())
        return R, balanced

    def _push_unheld(self) -> bool:
        """Whether the model's pushes cannot be balanced at all (frictionless contacts)."""
        return self.push > 0 and not self.push_balanced

    def _eliminate(self, E_f: np.ndarray) -> None:
        """Reduce to free variables y and allowed directions u = Qu w (mu = 0 rows).

        The equalities E_f (Phi u + N a) = 0 restrict (u, a) to a subspace; directions keep
        the part of u it allows, and a = Ap u + Z y on it (Ap u orthogonal to Z y).
        """
        self.Qu, self.Ap, self.Z = eliminate(E_f, self.Phi, self.N)
        self.free_dims = self.Z.shape[1]
        # forces per unit Mg: f = Fu u + Fy y
        self.Fu = self.Phi + self.N @ self.Ap
        self.Fy = self.N @ self.Z
        self.Phi_e = np.vstack([self.Phi, self.Ap])  # cost: |Phi_e u|^2 + |y|^2
        self.rows = self._fixed_rows()
        self._restricted = self.Qu.shape[1] < 3
        starts = np.concatenate([[0], np.cumsum(self.rows.dims)[:-1]])
        self._cone_slices = [(int(o), int(o + q)) for o, q in zip(starts, self.rows.dims)]
        k = self.free_dims
        self._P = 2.0 * np.eye(k)
        self._c = np.zeros(k)
        self._G = np.ascontiguousarray(-self.rows.Sy)

    def _cone_block(self, mu: np.ndarray | None = None) -> tuple[np.ndarray, list[int]]:
        """(m, 3n) cone coordinates of the forces, and the cone dims (no squeeze).

        Contact i with friction: ``(mu f_n, f_x, f_y) / min(mu, 1)``, a second-order cone
        scaled so that the solver's absolute tolerance is relative to f_n; without
        friction: ``f_n``.

        Args:
            mu: (n,) the cones' friction coefficients; None: the planned ``mu / S``.
        """
        n = self.n
        mus = self.mu_plan if mu is None else mu
        rows, dims = [], []
        for i in range(n):
            mu = mus[i]
            if mu > 0:
                block = np.zeros((3, 3 * n))
                block[0, 3 * i : 3 * i + 3] = mu * self._inward[i]
                block[1:, 3 * i : 3 * i + 3] = self._tangents[i].T
                rows.append(block / min(mu, 1.0))
                dims.append(3)
            else:
                block = np.zeros((1, 3 * n))
                block[0, 3 * i : 3 * i + 3] = self._inward[i]
                rows.append(block)
                dims.append(1)
        return np.vstack(rows), dims

    def _normal_block(self) -> np.ndarray:
        """(n, 3n) the normal force of each contact."""
        n = self.n
        S = np.zeros((n, 3 * n))
        for i in range(n):
            S[i, 3 * i : 3 * i + 3] = self._inward[i]
        return S

    def _fixed_rows(self) -> _Rows:
        """Rows of the fixed-posture program: cones, f_n >= FN (when FN > 0), torque limits.

        With pushes, the cones and the torque limits again for each of the six disturbed
        states ``f0 - P Phi d`` (the squeeze is kept at rest only).
        """
        C, dims = self._cone_block()
        s0 = np.zeros(len(C))
        if self.fn > 0:
            Sn = self._normal_block()
            C = np.vstack([C, Sn])
            s0 = np.concatenate([s0, np.full(self.n, -self.fn)])
            dims += [1] * self.n
        Su, Sy = C @ self.Fu, C @ self.Fy
        if self.torques is not None:
            Tu, Ty, t0 = self._torque_rows()
            Su, Sy, s0 = np.vstack([Su, Tu]), np.vstack([Sy, Ty]), np.concatenate([s0, t0])
            dims += [1] * len(t0)
        if self.push == 0:
            return _Rows(Su, Sy, s0, np.array(dims, dtype=np.int64), rest=len(Su), rest_cones=len(dims))
        Cd, ddims = self._cone_block()
        Du, Dy, D0, Dd = Cd @ self.Fu, Cd @ self.Fy, np.zeros(len(Cd)), -Cd @ self.Phi_d
        if self.torques is not None:
            Tu, Ty, t0 = self._torque_rows()
            Td = self._torque_push_rows()
            Du, Dy, Dd = np.vstack([Du, Tu]), np.vstack([Dy, Ty]), np.vstack([Dd, Td])
            D0 = np.concatenate([D0, t0])
            ddims += [1] * len(t0)
        k = 6
        slot = np.concatenate([np.zeros(len(Su), dtype=np.int64), np.repeat(np.arange(k), len(Du))])
        return _Rows(
            np.vstack([Su] + [Du] * k),
            np.vstack([Sy] + [Dy] * k),
            np.concatenate([s0] + [D0] * k),
            np.array(dims + ddims * k, dtype=np.int64),
            np.vstack([np.zeros((len(Su), 3))] + [Dd] * k),
            slot,
            self.push,
            len(Su),
            len(dims),
        )

    def _torque_push_rows(self) -> np.ndarray:
        """Rows ``-+ tau`` of the response ``-Phi d`` to a unit push d (units as :meth:`_torque_rows`)."""
        tm = self.torques
        tau_d = -self.Mg * tm.contact @ self.Phi_d / (self.Mg * self.grasp.object.size)
        return np.vstack([-tau_d, tau_d])

    def _torque_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows ``limit -+ tau(u, y) >= 0`` of every joint, in units of Mg times the object size.

        tau = gravity (-g u) + contact Mg (Fu u + Fy y): linear in (u, y).
        """
        tm = self.torques
        scale = self.Mg * self.grasp.object.size
        tau_u = (-self.g * tm.gravity + self.Mg * tm.contact @ self.Fu) / scale
        tau_y = self.Mg * tm.contact @ self.Fy / scale
        limit = tm.limits / scale
        return np.vstack([-tau_u, tau_u]), np.vstack([-tau_y, tau_y]), np.concatenate([limit, limit])

    def _homogeneous_rows(self, w_dims: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows in (w, y), w the allowed-direction coordinates: cones and f_n >= FN |w|.

        The squeeze becomes the second-order cone ``(f_n / FN, w)``: homogeneous in (w, y),
        convex, and equal to f_n >= FN on the unit sphere. (Torque limits are not
        homogeneous; :meth:`tangent_step` adds them with their constant offsets.)

        Returns:
            (Sw (m, ru), Sy (m, k), dims).
        """
        C, dims = self._cone_block()
        Sw = C @ self.Fu @ self.Qu
        Sy = C @ self.Fy
        if self.fn > 0:
            Sn = self._normal_block()
            ru = self.Qu.shape[1]
            for i in range(self.n):
                block_w = np.zeros((1 + ru, ru))
                block_w[0] = Sn[i] @ self.Fu @ self.Qu / self.fn
                block_w[1:] = np.eye(ru)
                block_y = np.zeros((1 + ru, self.free_dims))
                block_y[0] = Sn[i] @ self.Fy / self.fn
                Sw, Sy = np.vstack([Sw, block_w]), np.vstack([Sy, block_y])
                dims.append(1 + ru)
        return Sw, Sy, np.array(dims, dtype=np.int64)

    @functools.cached_property
    def _program(self) -> _socp.ConeProgram:
        """Clarabel set up once for the fixed-posture program: only h(u) changes."""
        return _socp.ConeProgram(self._P, self._c, self._G, self.rows.dims)

    # ---- fixed posture ----
    def _base_cost(self, U: np.ndarray) -> np.ndarray:
        return ((U @ self.Phi_e.T) ** 2).sum(axis=1)

    def _solve_many(self, U: np.ndarray, accuracy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(feasible (B,), cost (B,) [N^2] with inf where infeasible, y (B, k)) at unit U."""
        U = np.atleast_2d(np.asarray(U, dtype=float))
        B = len(U)
        if self._push_unheld():
            return np.zeros(B, dtype=bool), np.full(B, np.inf), np.zeros((B, self.free_dims))
        H = self.rows.h(U)
        inside = _socp.in_cones(H, self.rows.dims)  # the minimum-norm forces already hold
        Y = np.zeros((B, self.free_dims))
        feasible = inside.copy()
        rest = np.flatnonzero(~inside)
        if self.free_dims and len(rest):
            status, Yr = _socp.solve_batch(self._P, self._c, self._G, H[rest], self.rows.dims, accuracy)
            for j in np.flatnonzero((status != _socp.OPTIMAL) & (status != _socp.INFEASIBLE)):
                # the batch solver gave up (narrow cones, badly scaled): Clarabel decides
                status[j], Yr[j], _, _ = self._program.solve(H[rest[j]])
            feasible[rest] = status == _socp.OPTIMAL
            Y[rest] = np.where(feasible[rest, None], Yr, 0.0)
        cost = np.where(feasible, (self._base_cost(U) + (Y * Y).sum(axis=1)) * self.Mg**2, np.inf)
        return feasible, cost, Y

    def solve_many(self, U: np.ndarray) -> ForceBatch:
        """Optimal costs for many push directions at once (unit, mesh frame, (B, 3)).

        Directions where the paper's minimum-norm forces already satisfy every constraint
        need no internal force; the others go to the batched cone solver.
        """
        U = np.atleast_2d(np.asarray(U, dtype=float))
        U = U / np.linalg.norm(U, axis=1, keepdims=True)
        allowed = np.linalg.norm(U - (U @ self.Qu) @ self.Qu.T, axis=1) <= tol.cone_solve
        feasible, cost, _ = self._solve_many(U, tol.cone_solve)
        feasible &= allowed
        return ForceBatch(feasible, np.ma.masked_array(np.where(feasible, cost, 0.0), mask=~feasible))

    def solve(self, u: np.ndarray) -> ForceSolution:
        """Optimal forces at one push direction u (unit, mesh frame)."""
        u = np.asarray(u, dtype=float)
        u = u / math.sqrt(float(u @ u))
        if self._push_unheld():
            return ForceSolution(False, readonly(u), None, None, None)
        if self._restricted and np.linalg.norm(u - self.Qu @ (self.Qu.T @ u)) > tol.cone_solve:
            return ForceSolution(False, readonly(u), None, None, None)
        h = self.rows.Su @ u + self.rows.s0
        if self.push > 0:
            h[self.rows.rest :] += self.rows.push_offsets(u)
        inside = _inside(h, self._cone_slices)
        if self.free_dims == 0 or inside:
            ok, y = inside, np.zeros(self.free_dims)
        else:
            status, y, _, _ = self._program.solve(h)
            ok = status == _socp.OPTIMAL
        if not ok:
            return ForceSolution(False, readonly(u), None, None, None)
        a = self.Ap @ u + self.Z @ y
        f = (self.Fu @ u + self.Fy @ y) * self.Mg
        base = self.Phi_e @ u
        cost = float(base @ base + y @ y) * self.Mg**2
        return ForceSolution(True, readonly(u), cost, readonly(f.reshape(-1, 3)), readonly(a))

    @functools.cached_property
    def _tangent(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, _socp.ConeProgram]:
        """The tangent-plane program's fixed parts: cost map, rows, offsets, a set-up solver.

        With torque limits, on the plane omega . w = 1 the limits hold as constants, and a
        point w that keeps them keeps them at w / |w| too (its torques shrink by 1 / |w| <= 1
        with gravity's share), so each step still cannot increase V.
        """
        A_u = self.Phi_e @ self.Qu  # cost = |A_u w|^2 + |y|^2
        Sw, Sy, dims = self._homogeneous_rows(self.Qu.shape[1])
        s0 = np.zeros(len(Sw))
        if self.torques is not None:
            Tu, Ty, t0 = self._torque_rows()
            Sw, Sy = np.vstack([Sw, Tu @ self.Qu]), np.vstack([Sy, Ty])
            s0 = np.concatenate([s0, t0])
            dims = np.concatenate([dims, np.ones(len(t0), dtype=np.int64)])
        if self.push > 0:  # the disturbed states' rows; their pushes are set per step
            Du, Dy, D0, ddims = self.rows.disturbed()
            Sw, Sy = np.vstack([Sw, Du @ self.Qu]), np.vstack([Sy, Dy])
            s0, dims = np.concatenate([s0, D0]), np.concatenate([dims, ddims])
        n = Sw.shape[1] - 1 + self.free_dims  # (t, y)
        program = _socp.ConeProgram(np.eye(n), np.zeros(n), np.ones((len(Sw), n)), dims)
        return A_u, Sw, Sy, s0, program

    def tangent_step(self, omega: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Minimize V over the tangent plane at omega (allowed-direction coordinates).

        Solves min |A (omega + B t)|^2 + |y|^2 s.t. the homogeneous rows at (omega + B t, y),
        a convex SOCP in (t, y). Returns the minimizer w = omega + B t and
        V(w / |w|) = V(w) / |w|^2 in units of (Mg)^2, or (None, inf) when the plane holds
        no feasible point.
        """
        A_u, Sw, Sy, s0, program = self._tangent
        B = _tangent_basis(omega)
        nt, k = B.shape[1], self.free_dims
        AB = A_u @ B
        P = np.zeros((nt + k, nt + k))
        P[:nt, :nt] = 2.0 * AB.T @ AB
        P[nt:, nt:] = 2.0 * np.eye(k)
        c = np.zeros(nt + k)
        c[:nt] = 2.0 * AB.T @ (A_u @ omega)
        G = -np.hstack([Sw @ B, Sy])
        h = Sw @ omega + s0
        if self.push > 0:  # the pushes at omega's posture, as constant offsets on the plane
            extra = self.rows.push_offsets(self.Qu @ omega)
            h[len(h) - len(extra) :] += extra
        status, x, _, _ = program.solve(h, P, c, G)
        if status != _socp.OPTIMAL:
            return None, math.inf
        w = omega + B @ x[:nt]
        y = x[nt:]
        return w, (float(np.sum((A_u @ w) ** 2)) + float(y @ y)) / float(w @ w)

    # ---- per-contact quantities ----
    def normal_forces(self, forces: np.ndarray) -> np.ndarray:
        """(n,) normal force f . (-n) of each contact [N]."""
        return np.einsum("ij,ij->i", np.asarray(forces), self._inward)

    def friction_usage(self, forces: np.ndarray) -> np.ndarray:
        """(n,) |f_t| / (mu f_n): 1 on the point of slipping, 0 with no tangential force.

        Relative to the contact's real mu, not the planned mu / S: a plan keeps it <= 1 / S.
        A contact without friction, or without normal force, has usage 0 (it carries no
        tangential force).
        """
        f = np.asarray(forces)
        fn = self.normal_forces(f)
        ft = np.linalg.norm(f - fn[:, None] * self._inward, axis=1)
        limit = self.mu * np.maximum(fn, 0.0)
        floor = tol.cone_solve * max(float(np.abs(f).max(initial=0.0)), self.Mg)
        return np.where(limit > floor, ft / np.where(limit > floor, limit, 1.0), 0.0)

    def disturbed_forces(self, u: np.ndarray, forces: np.ndarray, push: float | None = None) -> np.ndarray:
        """(6, n, 3) the forces under each push (``+-P M g`` along the world axes x, y, z) [N].

        The minimum-norm response: ``f - P M g Phi d`` for the push P M g d on the object.

        Args:
            u: (3,) push direction of the posture (its world axes).
            forces: (n, 3) the forces at rest [N].
            push: P [Mg], or None for the model's.
        """
        P = self.push if push is None else push
        D = push_vectors(np.asarray(u, dtype=float)[None], P)[0]  # (6, 3)
        response = -(D @ self.Phi_d.T) * self.Mg
        return (np.ravel(forces)[None] + response).reshape(6, self.n, 3)

    def worst_usage(self, u: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """(n,) the largest friction usage ``|f_t| / (mu f_n)`` at rest and under each push."""
        usage = self.friction_usage(forces)
        if self.push > 0:
            for f in self.disturbed_forces(u, forces):
                usage = np.maximum(usage, self.friction_usage(f))
        return usage

    def push_capacity(self, u: np.ndarray, forces: np.ndarray) -> float | None:
        """The largest push P [Mg] the planned forces hold in the real friction cones.

        The rest forces fixed, each push ``+-P M g`` along a world axis answered by the
        model's response (``Phi_d``) must keep every contact in its real cone (mu, not the
        planned mu / S: the margin is reserve, and this measures it) and, with a hand,
        every joint within its torque limit: per state a ray ``x0 + P x1`` in a product of
        cones, whose exit is exact (:func:`_ray_exit`). So at a least-force optimum with
        S > 1 it exceeds the planned P unless a torque limit binds; with S = 1 it is the
        planned P. 0 when the rest forces already sit on a cone's edge and a push moves
        them out; None when no push makes anything slip; 0 when frictionless contacts
        cannot balance a push at all.
        """
        if not self.push_balanced:
            return 0.0
        u = np.asarray(u, dtype=float)
        f = np.ravel(forces) / self.Mg
        C, dims = self._cone_block(self.mu)
        units = push_vectors(u[None], 1.0)[0]  # (6, 3)
        x0, x1 = C @ f, -(C @ self.Phi_d) @ units.T  # (m,), (m, 6): rows per unit P
        if self.torques is not None:
            scale = self.Mg * self.grasp.object.size
            tau = self.torques.torques(u, self.g, forces) / scale
            limit = self.torques.limits / scale
            x0 = np.concatenate([x0, limit - tau, limit + tau])
            x1 = np.vstack([x1, self._torque_push_rows() @ units.T])
            dims = dims + [1] * (2 * len(limit))
        found = min(_ray_exit(x0, x1[:, k], dims) for k in range(6))
        return None if math.isinf(found) else found

    def violation(self, forces: np.ndarray) -> float:
        """Largest violation of a planned constraint by the forces, relative to the weight (0 if none)."""
        C, dims = self._cone_block()
        values = C @ np.ravel(forces) / self.Mg
        worst, o = 0.0, 0
        for q in dims:
            t, v = values[o], values[o + 1 : o + q]
            worst = max(worst, float(np.linalg.norm(v) - t), float(-t))
            o += q
        if self.fn > 0:
            worst = max(worst, float((self.fn - self.normal_forces(forces) / self.Mg).max()))
        return worst

    # ---- feasibility over all postures ----
    def squeeze_margin(self) -> float:
        """Largest cone margin internal forces alone reach with |a| <= 1 (units of Mg).

        Positive: squeezing alone puts every contact strictly inside its cone, so every
        posture is feasible (squeeze harder; a minimum normal force only needs more). The
        value is the margin of the squeeze found, evaluated from the rows (see
        :func:`_margin`). NaN when the program did not converge.
        """
        found = self._squeeze
        return math.nan if found is None else found.margin

    def posture_margin(self) -> tuple[float, np.ndarray | None]:
        """Largest margin over all (u, a) with |(u, a)| <= 1, and its direction.

        Positive: some postures are strictly feasible, the squeeze included (the direction
        is one of them). The value is the margin of the point found, evaluated from the
        rows (see :func:`_margin`). NaN when the program did not converge (cones so narrow
        that it is badly conditioned): then the sweep decides.
        """
        found = self._posture
        if found is None:
            return math.nan, None
        return found.margin, found.u

    @functools.cached_property
    def _squeeze(self) -> _Certificate | None:
        """The squeeze with the largest margin (u None), or None when the program did not converge."""
        if self.free_dims == 0:
            return _Certificate(-math.inf, None, np.zeros(0))
        C, dims = self._cone_block()
        found = _margin(C @ self.Fy, np.zeros((len(C), 0)), np.array(dims, dtype=np.int64))
        return None if found is None else _Certificate(found[0], None, found[1])

    @functools.cached_property
    def _posture(self) -> _Certificate | None:
        """The (u, y) with the largest margin, scaled to |u| = 1, or None (no convergence).

        The rows are homogeneous, so dividing (omega, y) by |omega| keeps every cone (the
        squeeze row then reads f_n >= FN) and multiplies the margin by 1 / |omega| >= 1.
        """
        ru = self.Qu.shape[1]
        if ru == 0:
            return _Certificate(-math.inf, None, np.zeros(self.free_dims))
        Sw, Sy, dims = self._homogeneous_rows(ru)
        found = _margin(Sy, Sw, dims)
        if found is None:
            return None
        margin, wy = found
        omega, y = wy[:ru], wy[ru:]
        norm = float(np.linalg.norm(omega))
        if norm < tol.rank:  # the margin comes from the squeeze alone (y)
            return _Certificate(margin, None, y)
        return _Certificate(margin, self.Qu @ (omega / norm), y / norm)

    def _certified_solution(self, found: _Certificate, u: np.ndarray | None = None) -> ForceSolution | None:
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
            candidates = [found.y * 2.0**k for k in range(64)]
        h = self.rows.h(u[None])[0]
        for y in candidates:
            if _inside(h + self.rows.Sy @ y, self._cone_slices):
                f = (self.Fu @ u + self.Fy @ y) * self.Mg
                base = self.Phi_e @ u
                cost = float(base @ base + y @ y) * self.Mg**2
                a = self.Ap @ u + self.Z @ y
                return ForceSolution(True, readonly(u), cost, readonly(f.reshape(-1, 3)), readonly(a))
        return None


def least_costs(models: list[FrictionModel], U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least cost of each model over the same push directions, all in one batch.

    A coarse screen for many grasps at once (the planner's): every (model, direction)
    problem goes to the batch solver together, each with its own constraint matrix.

    Args:
        models: friction models of the grasps.
        U: (D, 3) unit push directions.

    Returns:
        (cost (n,) [N^2], inf where no direction holds; u (n, 3), the best direction).
    """
    U = np.atleast_2d(np.asarray(U, dtype=float))
    D = len(U)
    cost = np.full(len(models), math.inf)
    best = np.zeros((len(models), 3))
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, m in enumerate(models):
        groups.setdefault((tuple(m.rows.dims.tolist()), m.free_dims), []).append(i)
    for (dims_key, k), idx in groups.items():
        dims = np.array(dims_key, dtype=np.int64)
        H = np.concatenate([models[i].rows.h(U) for i in idx])
        V = np.concatenate([models[i]._base_cost(U) for i in idx])
        allowed = np.concatenate(
            [np.linalg.norm(U - (U @ models[i].Qu) @ models[i].Qu.T, axis=1) <= tol.cone_solve for i in idx]
        )
        feasible = _socp.in_cones(H, dims) & allowed
        rest = np.flatnonzero(~feasible & allowed)
        if k and len(rest):
            G = np.stack([models[i]._G for i in idx])[rest // D]
            status, Y = _socp.solve_batch(
                models[idx[0]]._P, models[idx[0]]._c, G, H[rest], dims, tol.cone_sweep
            )
            ok = status == _socp.OPTIMAL
            feasible[rest[ok]] = True
            V[rest[ok]] += (Y[ok] ** 2).sum(axis=1)
        V = np.where(feasible, V, math.inf).reshape(len(idx), D)
        j = np.argmin(V, axis=1)
        for row, i in enumerate(idx):
            cost[i] = V[row, j[row]] * models[i].Mg ** 2
            best[i] = U[j[row]]
    return cost, best


def _ray_exit(x0: np.ndarray, x1: np.ndarray, dims: list[int]) -> float:
    """The largest s >= 0 with ``x0 + s x1`` in every cone (inf: the whole ray; 0: none beyond 0).

    Per second-order cone, ``phi(s) = t(s) - |v(s)|`` is concave, so the feasible s form an
    interval and its right end is the largest root of ``t^2 - |v|^2`` (a quadratic) where
    t >= 0; a half-line ends where its linear row reaches 0.
    """
    end, o = math.inf, 0
    for q in dims:
        t0, t1 = float(x0[o]), float(x1[o])
        block = np.concatenate([x0[o : o + q], x1[o : o + q]])
        size = tol.cone_solve * max(1.0, float(np.abs(block).max()))
        if q == 1:
            if t0 < -size:
                end = 0.0  # already outside at s = 0 (e.g. a joint over its limit at rest)
            elif t1 < 0:
                end = min(end, max(0.0, -t0 / t1))
        else:
            v0, v1 = x0[o + 1 : o + q], x1[o + 1 : o + q]
            a = t1 * t1 - float(v1 @ v1)
            b = 2.0 * (t0 * t1 - float(v0 @ v1))
            c = t0 * t0 - float(v0 @ v0)
            roots = _quadratic_roots(a, b, c, size)
            inside = [r for r in roots if r >= 0.0 and t0 + r * t1 >= -size]
            if inside:
                end = min(end, max(inside))
            elif not t1 >= math.sqrt(max(0.0, float(v1 @ v1))) - size:
                end = 0.0  # neither a root ahead nor a ray inside: x0 itself is outside
        o += q
    return end


def _quadratic_roots(a: float, b: float, c: float, small: float) -> list[float]:
    """Real roots of ``a s^2 + b s + c`` (the numerically stable formula; linear when a ~ 0)."""
    if abs(a) <= small * small:
        return [] if abs(b) <= small * small else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0:
        return []
    r = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    roots = [r / a]
    if r != 0.0:
        roots.append(c / r)
    return roots


def _inside(h: np.ndarray, slices: list[tuple[int, int]]) -> bool:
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


def eliminate(E_f: np.ndarray, Phi: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve the equalities E_f (Phi u + N a) = 0 for the allowed u and a = Ap u + Z y.

    One rank decision (``tol.rank`` relative to the largest singular value) serves both
    the pseudo-inverse and the null space, so a direction is never half inverted.

    Returns:
        (Qu (3, ru) orthonormal allowed directions, Ap (k, 3), Z (k, free) orthonormal).
    """
    k = N.shape[1]
    if len(E_f) == 0:
        return np.eye(3), np.zeros((k, 3)), np.eye(k)
    M = np.hstack([E_f @ Phi, E_f @ N])  # (e, 3 + k)
    basis = _null_space(M)  # (3 + k, r)
    uu, su, _ = np.linalg.svd(basis[:3], full_matrices=False)
    Qu = uu[:, su > tol.rank]
    if Qu.shape[1] == 0:
        return Qu, np.zeros((k, 3)), np.zeros((k, 0))
    E = E_f @ N
    U, S, Vt = np.linalg.svd(E)
    r = int((S > tol.rank * max(S.max(initial=0.0), 1.0)).sum())
    pinv = Vt[:r].T @ np.diag(1.0 / S[:r]) @ U[:, :r].T
    return Qu, -pinv @ (E_f @ Phi), Vt[r:].T


def _null_space(M: np.ndarray) -> np.ndarray:
    _, sv, vt = np.linalg.svd(M)
    rank = int((sv > tol.rank * max(1.0, sv.max(initial=0.0))).sum())
    return vt[rank:].T


def _margin(Cy: np.ndarray, Cw: np.ndarray, dims: np.ndarray) -> tuple[float, np.ndarray] | None:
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
    status, x, _, _ = _socp.solve_one(np.zeros((nv + 1, nv + 1)), c, G, h, cone_dims)
    if status != _socp.OPTIMAL:
        return None
    point = x[:nv] / max(1.0, float(np.linalg.norm(x[:nv])))  # into the ball, exactly
    return _least_slack(Cw @ point[:nw] + Cy @ point[nw:], dims), point


def _least_slack(s: np.ndarray, dims: np.ndarray) -> float:
    """The least slack of s in the cones: min over cones of t (half-lines) and t - |v|."""
    worst, o = math.inf, 0
    for q in np.asarray(dims).tolist():
        slack = s[o] if q == 1 else s[o] - math.sqrt(float(s[o + 1 : o + q] @ s[o + 1 : o + q]))
        worst = min(worst, float(slack))
        o += q
    return worst


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (golden-angle spiral), deterministic."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _tangent_basis(omega: np.ndarray) -> np.ndarray:
    """Orthonormal basis (r, r - 1) of the complement of a unit vector omega."""
    q, _ = np.linalg.qr(np.column_stack([omega, np.eye(len(omega))]))
    return q[:, 1 : len(omega)]


@dataclass(frozen=True)
class FrictionPosture:
    """The best posture under friction and what the search found.

    Attributes:
        feasible: whether any posture can hold the object.
        u: (3,) optimal push direction, or None when infeasible.
        cost: V at the optimum [N^2], or None.
        forces: (n, 3) forces at the optimum, mesh axes [N], or None.
        feasible_fraction: share of the sweep's directions that can hold.
        evaluations: fixed-posture problems solved.
        reason: why no posture is feasible, or None.
    """

    feasible: bool
    u: np.ndarray | None
    cost: float | None
    forces: np.ndarray | None
    feasible_fraction: float
    evaluations: int
    reason: str | None


def feasible_share(model: FrictionModel, feasible: np.ndarray) -> float:
    """Share of the sphere of directions that can hold, from a sweep's verdicts.

    When mu = 0 contacts restrict gravity to a plane or a line, that share is 0.
    """
    return float(feasible.mean()) if model.Qu.shape[1] == 3 else 0.0


def restriction_note(model: FrictionModel) -> str | None:
    """A remark when frictionless contacts restrict the possible gravity directions."""
    ru = model.Qu.shape[1]
    if ru in (0, 3):
        return None
    where = {2: "one plane", 1: "one line"}[ru]
    return f"contacts with mu = 0 restrict gravity to directions in {where}"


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


def _cap_directions(center: np.ndarray, n: int) -> np.ndarray:
    """Directions in growing caps around a feasible direction, densest near it."""
    B = _tangent_basis(center)
    k = np.arange(n) + 0.5
    radius = 0.5 * np.sqrt(k / n)  # [rad] up to ~29 deg, uniform in area
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    return (
        center[None, :] * np.cos(radius)[:, None]
        + (np.cos(phi)[:, None] * B[:, 0] + np.sin(phi)[:, None] * B[:, 1]) * np.sin(radius)[:, None]
    )


def _frictionless_limit_directions(model: FrictionModel) -> np.ndarray:
    """Directions that would hold if the contacts with little friction had none.

    As mu -> 0 the feasible set shrinks onto the frictionless one (a plane or a line of
    directions), too thin for the sweep: sampling it directly makes the answer meet the
    mu = 0 one.
    """
    small = (model.mu_plan > 0) & (model.mu_plan < LITTLE_FRICTION)
    if not small.any():
        return np.zeros((0, 3))
    frames = np.asarray(model.grasp.contacts.frames)
    eq = []
    for i in np.flatnonzero((model.mu_plan == 0) | small):
        row = np.zeros((2, 3 * model.n))
        row[:, 3 * i : 3 * i + 3] = frames[i][:, :2].T
        eq.append(row)
    Qu, _, _ = eliminate(np.vstack(eq), model.Phi, model.N)
    if Qu.shape[1] == 3:
        return np.zeros((0, 3))
    return subspace_directions(Qu, LIMIT_DIRECTIONS)


def _local_minima(U: np.ndarray, cost: np.ndarray, count: int) -> list[int]:
    """Indices of the best sweep points that are minima among their 8 nearest neighbours."""
    from scipy.spatial import cKDTree

    finite = np.flatnonzero(np.isfinite(cost))
    if len(finite) == 0:
        return []
    order = finite[np.argsort(cost[finite], kind="stable")]
    cand = order[: max(64, 8 * count)]
    _, neighbours = cKDTree(U).query(U[cand], k=min(9, len(U)))
    picked = [int(i) for i, nb in zip(cand, neighbours) if cost[i] <= cost[nb[1:]].min()][:count]
    return picked or [int(order[0])]


def _refine(model: FrictionModel, u0: np.ndarray, cost0: float) -> tuple[np.ndarray, float, int]:
    """Majorize-minimize on the sphere from u0: tangent-plane SOCPs, then normalize.

    Along a narrow valley (a kink where a contact's force vanishes) the steps get short
    and alike; each step is then extrapolated along itself, doubling while the exact
    fixed-posture cost keeps falling (as SQUAREM accelerates EM). Extrapolated points
    are accepted only when they lower V, so V still never increases.

    With pushes the world axes turn with the posture; a step freezes them at its start,
    and is accepted only when the exact cost at its end is lower.

    Returns (u, cost [N^2] as the refinement measured it, cone programs solved).
    """
    Q = model.Qu
    if Q.shape[1] < 2:
        return u0, cost0, 0
    omega = Q.T @ u0
    omega /= np.linalg.norm(omega)
    cost = cost0 / model.Mg**2 * (1 + 10 * tol.cone_sweep)  # cost0 came from the looser sweep
    solves = 0
    for _ in range(MM_ITERATIONS):
        w, value = model.tangent_step(omega)
        solves += 1
        if w is not None and model.push > 0:
            # the step froze the pushes at omega's axes: only the exact cost counts, along
            # the step shortened until it falls (the frozen axes are right to first order)
            target = w / np.linalg.norm(w)
            for _ in range(BACKTRACKS):
                sol = model.solve(Q @ target)
                solves += 1
                value = math.inf if sol.cost is None else sol.cost / model.Mg**2
                if value < cost:
                    w = target
                    break
                target = omega + 0.5 * (target - omega)
                target /= np.linalg.norm(target)
        if w is None or value > cost * (1 + tol.refine):
            break  # no feasible step, or no descent (numerical floor)
        new = w / np.linalg.norm(w)
        step = new - omega
        beta = 1.0
        for _ in range(EXTRAPOLATIONS):
            trial = new + beta * step
            trial /= np.linalg.norm(trial)
            sol = model.solve(Q @ trial)
            solves += 1
            if sol.cost is None or sol.cost / model.Mg**2 >= value:
                break
            new, value, beta = trial, sol.cost / model.Mg**2, 2.0 * beta
        decrease = cost - value
        moved = float(np.linalg.norm(new - omega))
        omega, cost = new, value
        if decrease <= tol.refine * cost or moved < tol.refine:
            break
    u = Q @ omega
    return u / np.linalg.norm(u), cost * model.Mg**2, solves


def optimize_posture(model: FrictionModel, starts: np.ndarray | None = None) -> FrictionPosture:
    """The posture minimizing sum |f_i|^2 under friction, over every gravity direction.

    Deterministic: an exact feasibility test, a dense batch sweep and tangent-plane
    refinement from the best local minima (see the module docstring). With torque limits
    the feasibility test does not apply (a squeeze is bounded by the joints), and the
    sweep decides: a posture it does not find is reported infeasible, not proven so.

    Args:
        model: the friction model.
        starts: (k, 3) extra directions to try (e.g. the optimum without torque limits).
    """
    if model._push_unheld():
        return FrictionPosture(False, None, None, None, 0.0, 0, _unheld_push_reason(model))
    evaluations = 0
    seed_u = None
    proven = model.torques is None  # the exact test applies (torque limits bound the squeeze)
    certificate = model._squeeze if proven else None
    if proven and not model.squeeze_margin() > tol.cone_margin:
        evaluations += 2
        margin, seed_u = model.posture_margin()  # of the rest state: pushes only need more
        certificate = model._posture
        if math.isnan(margin):
            proven = False  # the exact test did not converge: the sweep decides
        elif margin <= tol.cone_margin:
            return FrictionPosture(
                False, None, None, None, 0.0, evaluations, _infeasible_reason(model, margin)
            )
    # squeezing alone holds every posture, at rest and (it holds any push) disturbed
    everywhere = proven and seed_u is None
    if seed_u is not None and model.push > 0:
        proven = False  # the seed holds at rest; whether it holds the pushes, the sweep decides
    U = subspace_directions(model.Qu, SWEEP_DIRECTIONS)
    feasible, cost, _ = model._solve_many(U, tol.cone_sweep)
    evaluations += len(U)
    if everywhere and not feasible.all():  # the batch solver contradicts the proof: ask Clarabel
        for i in np.flatnonzero(~feasible):
            sol = model.solve(U[i])
            feasible[i], cost[i] = sol.feasible, sol.cost if sol.feasible else math.inf
            evaluations += 1
    fraction = feasible_share(model, feasible)
    extra = [_frictionless_limit_directions(model)]
    if starts is not None:
        extra.append(np.atleast_2d(np.asarray(starts, dtype=float)))
    if seed_u is not None:
        extra.append(seed_u[None])
        if fraction < SMALL_CAP and model.Qu.shape[1] == 3:
            extra.append(_cap_directions(seed_u, CAP_DIRECTIONS))
    extra_u = np.vstack(extra)
    if len(extra_u):
        f2, c2, _ = model._solve_many(extra_u, tol.cone_sweep)
        evaluations += len(extra_u)
        U, feasible, cost = (
            np.vstack([U, extra_u]),
            np.concatenate([feasible, f2]),
            np.concatenate([cost, c2]),
        )
    candidates = []
    refined = math.inf
    for i in _local_minima(U, cost, STARTS):  # best first
        if cost[i] > PRUNE * refined:
            break  # a basin this much worse on the sweep does not reach the best one
        u, value, solves = _refine(model, U[i], float(cost[i]))
        evaluations += solves
        refined = min(refined, value)
        candidates.extend([u, U[i]])
    if seed_u is not None:
        candidates.append(seed_u)  # the margin's own direction holds by construction
    best = None
    for u in candidates:  # each candidate evaluated exactly; the refinement's own value is not trusted
        sol = model.solve(u)
        evaluations += 1
        if sol.feasible and (best is None or sol.cost < best.cost):
            best = sol
    if best is None and model.torques is not None:
        reason = (
            "no posture keeps every joint torque within its limit: the forces this grasp needs "
            "are more than the hand can deliver"
        )
        return FrictionPosture(False, None, None, None, fraction, evaluations, reason)
    if best is None and not proven:
        pushed = f" against pushes of {model.push:g} M g" if model.push > 0 else ""
        reason = (
            f"no gravity direction of the search can be held with mu = {mu_text(model.mu)}{pushed}: the "
            "friction is too small to hold this grasp"
        )
        return FrictionPosture(False, None, None, None, fraction, evaluations, reason)
    if best is None:  # the margin proved feasibility: its own point holds, not optimized
        best = model._certified_solution(certificate, U[0])
        if best is not None:
            warnings.warn(
                f"the posture search found no feasible direction although the grasp can hold "
                f"(friction-cone margin {certificate.margin:.3g} x Mg): the forces returned are the "
                "margin program's own, feasible but not the least",
                HandposeWarning,
                stacklevel=2,
            )
            return FrictionPosture(True, best.u, best.cost, best.forces, fraction, evaluations, None)
    if best is None:  # not even the certificate holds: a bug
        raise NumericalError(
            "numerical failure: no feasible direction found although the feasibility margin is "
            "positive; this is a bug in handpose, please report it with the input"
        )
    return FrictionPosture(True, best.u, best.cost, best.forces, fraction, evaluations, None)


def _unheld_push_reason(model: FrictionModel) -> str:
    """Why no posture holds the pushes when frictionless contacts cannot balance them."""
    slippery = int((model.mu_plan == 0).sum())
    return (
        f"no gravity direction can be held against pushes of {model.push:g} M g: {slippery} of the "
        f"{model.n} contacts are frictionless (mu = {mu_text(model.mu)}) and can only push along "
        "their normals, which cannot balance a push in every direction; --push 0 plans for the "
        "weight alone"
    )


def _infeasible_reason(model: FrictionModel, margin: float) -> str:
    """Why no posture can hold the object, in words."""
    if model.Qu.shape[1] == 0:
        return (
            "no gravity direction can be held: contacts with mu = 0 transmit only normal forces, "
            "and those cannot balance both the weight and its torque here"
        )
    none = frictionless(model.mu)
    asked = [f"margin {model.margin:g}"] if model.margin > 1 and not none else []
    asked += [f"min_normal {model.min_normal:g} N"] if model.fn > 0 else []
    planned = f" planned with {' and '.join(asked)}" if asked else ""
    what = "pull" if none else "pull or slip"
    text = (
        f"no gravity direction can be held with mu = {mu_text(model.mu)}{planned}: at every posture some "
        f"contact would have to {what} (best friction-cone margin {max(margin, 0.0):.3g} x Mg, it must "
        f"exceed {tol.cone_margin:g})"
    )
    if none:  # a frictionless question is a fair one: the answer is information, not advice
        return f"{text}; {FRICTIONLESS_NOTE}"
    return text + "; more friction, a smaller margin or other contacts are needed"


def friction_result(
    grasp: Grasp,
    mu: Any,
    g: float = DEFAULT_GRAVITY,
    posture: tuple[float, float] | None = None,
    *,
    margin: float | None = None,
    min_normal: float | None = None,
    torques: TorqueMap | None = None,
    starts: np.ndarray | None = None,
    push: float | None = None,
    stiffness: np.ndarray | None = None,
) -> PostureResult:
    """The friction model's posture result: optimal over the sphere, or at a given posture.

    Args:
        grasp: the grasp.
        mu: friction coefficient (one, or one per contact).
        g: gravity [m/s^2].
        posture: the paper's (phi, theta) [rad] to evaluate at, or None to optimize.
        margin: friction safety factor S >= 1, or None for the default (as :class:`FrictionModel`).
        min_normal: smallest normal force of every contact [N], or None for the default.
        torques: a hand's joint torques as a linear map, to keep within their limits.
        starts: (k, 3) extra push directions for the search to try.
        push: P [Mg]: hold pushes of P M g along the six world axes too (0: none), or
            None for the default (as :class:`FrictionModel`).
        stiffness: (3n, 3n) the contacts' stiffness (a hand's), for the stiffness-weighted
            response to the pushes; None: the minimum-norm response.

    Returns:
        A PostureResult with ``model="friction"`` and ``friction`` details; ``feasible``
        False (with a reason) when no force distribution can hold the object.
    """
    model = FrictionModel(
        grasp, mu, g, margin=margin, min_normal=min_normal, torques=torques, push=push, stiffness=stiffness
    )
    return _result(model, posture, starts)


def _result(model: FrictionModel, posture: tuple[float, float] | None, starts: Any = None) -> PostureResult:
    grasp = model.grasp
    u_paper, _ = closed_form_direction(grasp)
    paper_cost = grasp.cost(u_paper, model.g)
    if posture is None:
        found = optimize_posture(model, starts)
        u, feasible, forces, cost = found.u, found.feasible, found.forces, found.cost
        fraction, reason, mode, method = found.feasible_fraction, found.reason, "optimal", "global"
    else:
        phi, theta = check_angles(*posture)
        sol = model.solve(direction_from_angles(phi, theta))
        u, feasible, forces, cost = sol.u, sol.feasible, sol.forces, sol.cost
        fraction = feasible_share(
            model, model._solve_many(subspace_directions(model.Qu, SWEEP_DIRECTIONS), tol.cone_sweep)[0]
        )
        reason = None
        if not feasible:
            reason = (
                _unheld_push_reason(model)
                if model._push_unheld()
                else "no force distribution within the friction cones holds the object there"
            )
        mode, method = "given", "given"
    loaded = model.solve(np.array([0.0, 0.0, 1.0]))
    if u is not None and float(u @ u_paper) < 0:
        u_paper = -u_paper  # V(u) = V(-u): compare with the nearer centroid-aligned posture
    details = FrictionDetails(
        mu=readonly(model.mu),
        margin=model.margin,
        min_normal=model.min_normal,
        torque_limited=model.torques is not None,
        frictionless_cost=float(paper_cost),
        frictionless_direction=readonly(u_paper),
        angle_to_frictionless=(
            float(math.acos(max(-1.0, min(1.0, float(u @ u_paper))))) if feasible and u is not None else None
        ),
        feasible_fraction=fraction,
        normal_forces=readonly(model.normal_forces(forces)) if feasible else None,
        friction_usage=readonly(model.friction_usage(forces)) if feasible else None,
        reason=reason,
        push=model.push,
        response=model.response,
        push_capacity=model.push_capacity(u, forces) if feasible else None,
        worst_usage=readonly(model.worst_usage(u, forces)) if feasible else None,
    )
    frames = np.asarray(grasp.contacts.frames)
    phi, theta = angles_of(u) if u is not None else (None, None)
    return PostureResult(
        mode=mode,
        model="friction",
        method=method,
        feasible=bool(feasible),
        gravity=model.g,
        gravity_direction=None if u is None else readonly(-u),
        phi=phi,
        theta=theta,
        rotation=None if u is None else readonly(rotation_to_world(u)),
        cost=float(cost) if feasible else None,
        cost_as_loaded=loaded.cost,
        forces=readonly(forces) if feasible else None,
        contact_forces=readonly(np.einsum("nji,nj->ni", frames, forces)) if feasible else None,
        note=restriction_note(model),
        friction=details,
        grasp=grasp,
    )
