"""Fingers that push and rely on friction: Coulomb contacts, forces and the best posture.

Contact model: point contacts with Coulomb friction, unilateral. The force f_i a contact
applies to the object has a normal part ``f_in = f_i . (-n_i) >= 0`` (pushes only) and a
tangential part with ``|f_it| <= mu_i f_in``.

Force problem at a fixed posture (gravity direction -u): minimize ``sum |f_i|^2`` subject
to force and torque balance against gravity and the cones. Balance leaves the forces
``f = Mg (Phi u + N a)``: the paper's minimum-norm part ``Phi u = L^+ w(u) / Mg`` and the
internal (squeezing) forces ``N a``, N an orthonormal basis of the grasp matrix's null
space (three variables for three contacts). Because the two parts are orthogonal,

    V(u) = (Mg)^2 (|Phi u|^2 + min { |a|^2 : Phi u + N a in the cones })

a second-order-cone program in a alone, solved by the small dense interior-point solver of
:mod:`handpose._socp` (exact to ~1e-9, with infeasibility certificates).

Posture problem: minimize V over all gravity directions. The set of feasible push
directions is a convex cone and V is convex and 2-homogeneous in u, but minimizing it on
the unit sphere is not convex: several local minima, kinks where a contact's force vanishes
(PAPER_NOTES; notes/friction.md). The search is global and deterministic:

1. exact feasibility: a margin SOCP tells whether squeezing alone makes every direction
   feasible, else finds the most feasible direction, or proves that none is;
2. a dense batch sweep (Fibonacci directions, plus a dense cap around the most feasible
   direction when the feasible region is small);
3. refinement from the best local minima of the sweep by a majorize-minimize iteration:
   at u_k, minimize V over the tangent plane u = u_k + B t (a convex SOCP in (t, a),
   solved exactly even at kinks), then normalize; each step cannot increase V on the sphere
   (V(u/|u|) = V(u)/|u|^2 <= V(u) since |u| >= 1).

Contacts with mu = 0 carry no tangential force: those equalities are eliminated exactly,
which may restrict the feasible directions to a plane, a line, or nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _socp
from ._util import mu_text, readonly
from .exceptions import InputError
from .grasp import Grasp, internal_force_basis
from .posture import (
    STANDARD_GRAVITY,
    UP,
    FrictionDetails,
    PostureResult,
    angles_of,
    check_gravity,
    closed_form_direction,
    rotation_to_world,
)

MARGIN_TOL = 1e-9  # a cone margin above this (in units of Mg) counts as strictly feasible
SWEEP_DIRECTIONS = 800  # Fibonacci directions of the global sweep
SWEEP_TOL = 1e-6  # the sweep only ranks directions; the refinement is solved to 1e-9
CAP_DIRECTIONS = 400  # extra directions in the feasible cap when it is small
SMALL_CAP = 0.05  # below this feasible share of the sweep, the cap is sampled densely
STARTS = 8  # local minima of the sweep refined
MM_ITERATIONS = 60
MM_TOL = 1e-12  # relative decrease of V below which the refinement stops


def check_mu(mu: Any, n: int) -> np.ndarray:
    """Return per-contact friction coefficients (n,) from a scalar or a list.

    Raises:
        InputError: not finite, negative, or a list of the wrong length.
    """
    arr = np.atleast_1d(np.asarray(mu, dtype=float))
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise InputError(f"mu: give one value or one per contact ({n}), got {arr.size}")
    if not np.isfinite(arr).all() or (arr < 0).any():
        raise InputError(f"mu must be finite and >= 0, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class ForceSolution:
    """The optimal contact forces at one posture.

    Attributes:
        feasible: whether any force distribution inside the cones holds the object.
        u: (3,) push direction (opposite to gravity), mesh frame.
        cost: V = sum |f_i|^2 [N^2] (inf when infeasible).
        forces: (n, 3) force each contact applies to the object, mesh axes [N] (NaN when
            infeasible).
        internal: the internal-force coordinates a (units of Mg).
    """

    feasible: bool
    u: np.ndarray
    cost: float
    forces: np.ndarray
    internal: np.ndarray


class FrictionModel:
    """A grasp with Coulomb contacts: the reduced cone program, ready for many postures.

    Args:
        grasp: the grasp.
        mu: friction coefficient, one value or one per contact.
        g: gravity magnitude [m/s^2].
    """

    def __init__(self, grasp: Grasp, mu: Any, g: float = STANDARD_GRAVITY):
        self.grasp = grasp
        self.g = check_gravity(g)
        n = grasp.n
        self.n = n
        self.mu = check_mu(mu, n)
        self.Mg = grasp.weight(self.g)
        L = np.asarray(grasp.L)
        self.N = internal_force_basis(L)  # (3n, k)
        # minimum-norm forces per unit Mg u: Phi = L^+ support
        q, r = np.linalg.qr(L.T)
        self.Phi = q @ np.linalg.solve(r.T, np.asarray(grasp.support))  # (3n, 3)
        frames = np.asarray(grasp.contacts.frames)
        # cone coordinates s_i = S_i f_i: (mu f_n, f_x, f_y) in the contact frame, or f_n
        rows, eq_rows, dims = [], [], []
        for i in range(n):
            T = frames[i]
            block = np.zeros((3, 3 * n))
            if self.mu[i] > 0:
                block[0, 3 * i : 3 * i + 3] = -self.mu[i] * T[:, 2]
                block[1, 3 * i : 3 * i + 3] = T[:, 0]
                block[2, 3 * i : 3 * i + 3] = T[:, 1]
                rows.append(block)
                dims.append(3)
            else:
                block[0, 3 * i : 3 * i + 3] = -T[:, 2]
                rows.append(block[:1])
                dims.append(1)
                eq = np.zeros((2, 3 * n))
                eq[0, 3 * i : 3 * i + 3] = T[:, 0]
                eq[1, 3 * i : 3 * i + 3] = T[:, 1]
                eq_rows.append(eq)
        self.S = np.vstack(rows)
        self.dims = np.array(dims, dtype=np.int64)
        self.identity = np.zeros(len(self.S))  # the cones' identity element, stacked
        o = 0
        for q_ in dims:
            self.identity[o] = 1.0
            o += q_
        self._eliminate(np.vstack(eq_rows) if eq_rows else np.zeros((0, 3 * n)))

    def _eliminate(self, E_f: np.ndarray) -> None:
        """Reduce to free variables y and allowed directions u = Qu omega (mu = 0 rows).

        The equalities E_f (Phi u + N a) = 0 restrict (u, a) to a subspace; directions keep
        the part of u it allows, and a = Ap u + Z y on it.
        """
        k = self.N.shape[1]
        M = np.hstack([E_f @ self.Phi, E_f @ self.N])  # (e, 3 + k)
        if len(M):
            _, sv, vt = np.linalg.svd(M)
            rank = int((sv > 1e-10 * max(1.0, sv.max())).sum())
            basis = vt[rank:].T  # null space of M, (3 + k, r)
        else:
            basis = np.eye(3 + k)
        # directions: the u-parts of the null space
        Bu = basis[:3]
        uu, su, _ = np.linalg.svd(Bu, full_matrices=False)
        ru = int((su > 1e-10).sum())
        self.Qu = uu[:, :ru]  # (3, ru) orthonormal basis of the allowed directions
        if ru == 0:
            self.Ap = np.zeros((k, 3))
            self.Z = np.zeros((k, 0))
            self.free_dims = 0
        else:
            # a = Ap u + Z y: least-norm a for u on the allowed subspace, Z spans the rest
            E = E_f @ self.N
            if len(E):
                self.Ap = -np.linalg.pinv(E) @ (E_f @ self.Phi)
                _, se, vte = np.linalg.svd(E)
                re = int((se > 1e-10 * max(1.0, se.max())).sum())
                self.Z = vte[re:].T
            else:
                self.Ap = np.zeros((k, 3))
                self.Z = np.eye(k)
            self.free_dims = self.Z.shape[1]
        # cone coordinates in terms of (u, y): s = Cu u + Cy y
        self.Cu = self.S @ (self.Phi + self.N @ self.Ap)
        self.Cy = self.S @ self.N @ self.Z
        self.Phi_e = np.vstack([self.Phi, self.Ap])  # |Phi u|^2 + |Ap u|^2 = |Phi_e u|^2
        # the fixed-posture program's data, ready for the solver
        k = self.free_dims
        self._P = 2.0 * np.eye(k)
        self._c = np.zeros(k)
        self._G = np.ascontiguousarray(-self.Cy)
        self._work = (np.empty(k), np.empty(len(self.S)), np.empty(len(self.S)))

    # ---- fixed posture ----
    def _base_cost(self, U: np.ndarray) -> np.ndarray:
        return np.einsum("ij,bj->bi", self.Phi_e, U) ** 2 @ np.ones(len(self.Phi_e))

    def solve_many(self, U: np.ndarray, tol: float = _socp.TOL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optimal forces for many push directions at once.

        Directions where the paper's minimum-norm forces already lie in every cone need no
        internal force (y = 0 is then optimal); the others go to the batched cone solver.

        Args:
            U: (B, 3) unit push directions in the allowed subspace.
            tol: the solver's relative tolerance.

        Returns:
            (feasible (B,), cost (B,) [N^2] with inf where infeasible, y (B, free_dims)).
        """
        U = np.atleast_2d(np.asarray(U, dtype=float))
        B = len(U)
        H = U @ self.Cu.T  # h(u) = Cu u
        base = self._base_cost(U)
        inside = _in_cones(H, self.dims)
        Y = np.zeros((B, self.free_dims))
        feasible = inside.copy()
        rest = np.flatnonzero(~inside)
        if self.free_dims and len(rest):
            status, Yr = _socp.solve_batch(self._P, self._c, self._G, H[rest], self.dims, tol)
            feasible[rest] = status == _socp.OPTIMAL
            Y[rest] = Yr
        cost = np.where(feasible, (base + (Y * Y).sum(axis=1)) * self.Mg**2, np.inf)
        return feasible, cost, Y

    def solve(self, u: np.ndarray) -> ForceSolution:
        """Optimal forces at one push direction u (unit, mesh frame)."""
        u = np.asarray(u, dtype=float)
        u = u / np.linalg.norm(u)
        u_allowed = self.Qu @ (self.Qu.T @ u)
        if np.linalg.norm(u - u_allowed) > 1e-9:
            return self._infeasible(u)
        h = self.Cu @ u
        inside = bool(_in_cones(h[None], self.dims)[0])
        if self.free_dims == 0 or inside:
            ok, y = inside, np.zeros(self.free_dims)
        else:
            x, s, z = self._work
            status, _ = _socp.solve(self._P, self._c, self._G, h, self.dims, x, s, z, _socp.TOL)
            ok, y = status == _socp.OPTIMAL, x.copy()
        if not ok:
            return self._infeasible(u)
        a = self.Ap @ u + self.Z @ y
        f = self.Mg * (self.Phi @ u + self.N @ a)
        base = self.Phi_e @ u
        cost = float(self.Mg**2 * (base @ base + y @ y))
        return ForceSolution(True, readonly(u), cost, readonly(f.reshape(-1, 3)), readonly(a))

    def _infeasible(self, u: np.ndarray) -> ForceSolution:
        nan = np.full((self.n, 3), np.nan)
        return ForceSolution(
            False, readonly(u), math.inf, readonly(nan), readonly(np.full(self.N.shape[1], np.nan))
        )

    def tangent_step(self, omega: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Minimize V over the tangent plane at omega (allowed-direction coordinates).

        Solves min |A (omega + B t)|^2 + |y|^2 s.t. C (omega + B t) + Cy y in K, a convex SOCP
        in (t, y). Returns the minimizer w = omega + B t and V(w / |w|) = V(w) / |w|^2 in
        units of (Mg)^2, or (None, inf) when the plane holds no feasible point.
        """
        A_u = self.Phi_e @ self.Qu  # cost = |A_u omega|^2 + |y|^2
        C_u = self.Cu @ self.Qu
        B = _tangent_basis(omega)
        nt, k = B.shape[1], self.free_dims
        AB = A_u @ B
        P = np.zeros((nt + k, nt + k))
        P[:nt, :nt] = 2.0 * AB.T @ AB
        P[nt:, nt:] = 2.0 * np.eye(k)
        c = np.zeros(nt + k)
        c[:nt] = 2.0 * AB.T @ (A_u @ omega)
        G = -np.hstack([C_u @ B, self.Cy])
        status, x, _, _ = _socp.solve_one(P, c, G, C_u @ omega, self.dims)
        if status != _socp.OPTIMAL:
            return None, math.inf
        w = omega + B @ x[:nt]
        y = x[nt:]
        return w, (float(np.sum((A_u @ w) ** 2)) + float(y @ y)) / float(w @ w)

    # ---- per-contact quantities ----
    def normal_forces(self, forces: np.ndarray) -> np.ndarray:
        """(n,) normal force f . (-n) of each contact [N]."""
        normals = np.asarray(self.grasp.contacts.normals)
        return -np.einsum("ij,ij->i", np.asarray(forces), normals)

    def friction_usage(self, forces: np.ndarray) -> np.ndarray:
        """(n,) |f_t| / (mu f_n): 1 on the cone's surface, 0 with no tangential force."""
        f = np.asarray(forces)
        normals = np.asarray(self.grasp.contacts.normals)
        fn = -np.einsum("ij,ij->i", f, normals)
        ft = np.linalg.norm(f + fn[:, None] * normals, axis=1)
        limit = self.mu * np.maximum(fn, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            usage = np.where(limit > 1e-12 * self.Mg, ft / limit, 0.0)
        return usage

    def cone_violation(self, forces: np.ndarray) -> float:
        """Largest violation of a cone by the forces, relative to the weight (0 if inside)."""
        s = self.S @ np.ravel(forces) / self.Mg
        worst, o = 0.0, 0
        for q in self.dims:
            t, v = s[o], s[o + 1 : o + q]
            worst = max(worst, float(np.linalg.norm(v) - t), float(-t))
            o += q
        return worst

    # ---- feasibility over all postures ----
    def squeeze_margin(self) -> float:
        """Largest cone margin internal forces alone reach with |a| <= 1 (units of Mg).

        Positive: squeezing alone puts every contact strictly inside its cone, so every
        posture is feasible (squeeze harder).
        """
        if self.free_dims == 0:
            return -math.inf
        return _margin(self.Cy, np.zeros((len(self.S), 0)), self.identity, self.dims)[0]

    def posture_margin(self) -> tuple[float, np.ndarray | None]:
        """Largest cone margin over all (u, a) with |(u, a)| <= 1, and its direction.

        Positive: some postures are strictly feasible (the direction is one of them).
        """
        ru = self.Qu.shape[1]
        if ru == 0:
            return -math.inf, None
        margin, w = _margin(self.Cy, self.Cu @ self.Qu, self.identity, self.dims)
        omega = w[:ru]
        if np.linalg.norm(omega) < 1e-12:
            return margin, None
        u = self.Qu @ omega
        return margin, u / np.linalg.norm(u)


def _in_cones(S: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """(B,) whether each row of S (B, m) lies in every cone."""
    out = np.empty(len(S), dtype=np.bool_)
    _socp.in_cones(np.ascontiguousarray(S, dtype=np.float64), dims, out)
    return out


def _margin(
    Cy: np.ndarray, Cw: np.ndarray, identity: np.ndarray, dims: np.ndarray
) -> tuple[float, np.ndarray]:
    """Max tau s.t. Cw w + Cy y - tau e in K, |(w, y)| <= 1; returns (tau, (w, y))."""
    nw, ny = Cw.shape[1], Cy.shape[1]
    nv = nw + ny
    m = len(identity)
    # x = (w, y, tau); cones: the contact cones, then the ball (1, w, y)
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
    if status != _socp.OPTIMAL:  # the margin problem is always feasible and bounded
        raise RuntimeError(f"margin problem failed ({_socp.STATUS.get(status)})")
    return float(x[nv]), x[:nv]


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
        u: (3,) optimal push direction, or the frictionless one when infeasible.
        cost: V at the optimum [N^2] (inf when infeasible).
        forces: (n, 3) forces at the optimum, mesh axes [N].
        feasible_fraction: share of the sweep's directions that can hold.
        evaluations: fixed-posture problems solved.
        reason: why no posture is feasible, or None.
    """

    feasible: bool
    u: np.ndarray
    cost: float
    forces: np.ndarray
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


def _sweep_directions(model: FrictionModel, n: int) -> np.ndarray:
    """Unit directions spread over the allowed subspace (a sphere, circle or two points)."""
    ru = model.Qu.shape[1]
    if ru == 3:
        return fibonacci_sphere(n) @ model.Qu.T
    if ru == 2:
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return np.column_stack([np.cos(t), np.sin(t)]) @ model.Qu.T
    return np.vstack([model.Qu[:, 0], -model.Qu[:, 0]])


def _cap_directions(center: np.ndarray, n: int, model: FrictionModel) -> np.ndarray:
    """Directions in growing caps around a feasible direction, densest near it."""
    ru = model.Qu.shape[1]
    if ru < 3:
        return np.zeros((0, 3))
    B = _tangent_basis(center)
    k = np.arange(n) + 0.5
    radius = 0.5 * np.sqrt(k / n)  # [rad] up to ~29 deg, uniform in area
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    d = (
        center[None, :] * np.cos(radius)[:, None]
        + (np.cos(phi)[:, None] * B[:, 0] + np.sin(phi)[:, None] * B[:, 1]) * np.sin(radius)[:, None]
    )
    return d


def _local_minima(U: np.ndarray, cost: np.ndarray, count: int) -> list[int]:
    """Indices of the best sweep points that are minima among their 8 nearest neighbours."""
    from scipy.spatial import cKDTree

    finite = np.flatnonzero(np.isfinite(cost))
    if len(finite) == 0:
        return []
    order = finite[np.argsort(cost[finite])]
    cand = order[: max(64, 8 * count)]
    _, neighbours = cKDTree(U).query(U[cand], k=min(9, len(U)))
    picked = [int(i) for i, nb in zip(cand, neighbours) if cost[i] <= cost[nb[1:]].min()][:count]
    return picked or [int(order[0])]


def _refine(model: FrictionModel, u0: np.ndarray, cost0: float) -> tuple[np.ndarray, float, int]:
    """Majorize-minimize on the sphere from u0: tangent-plane SOCPs, then normalize.

    Returns (u, cost [N^2], SOCPs solved).
    """
    Q = model.Qu
    if Q.shape[1] < 2:
        return u0, cost0, 0
    omega = Q.T @ u0
    omega /= np.linalg.norm(omega)
    cost = cost0 / model.Mg**2 * (1 + 10 * SWEEP_TOL)  # cost0 came from the looser sweep
    solves = 0
    for _ in range(MM_ITERATIONS):
        w, value = model.tangent_step(omega)
        solves += 1
        if w is None or value > cost * (1 + 1e-12):
            break  # no feasible step, or no descent (numerical floor)
        new = w / np.linalg.norm(w)
        step = float(np.linalg.norm(new - omega))
        decrease = cost - value
        omega, cost = new, value
        if decrease <= MM_TOL * max(cost, 1e-300) or step < 1e-12:
            break
    u = Q @ omega
    return u / np.linalg.norm(u), cost * model.Mg**2, solves


def optimize_posture(model: FrictionModel) -> FrictionPosture:
    """The posture minimizing sum |f_i|^2 under friction, over every gravity direction.

    Deterministic: an exact feasibility test, a dense batch sweep and tangent-plane
    refinement from the best local minima (see the module docstring).
    """
    evaluations = 0
    squeeze = model.squeeze_margin()
    evaluations += 1
    seed_u = None
    if squeeze <= MARGIN_TOL:
        margin, seed_u = model.posture_margin()
        evaluations += 1
        if margin <= MARGIN_TOL or seed_u is None:
            return FrictionPosture(
                feasible=False,
                u=UP.copy(),
                cost=math.inf,
                forces=np.full((model.n, 3), np.nan),
                feasible_fraction=0.0,
                evaluations=evaluations,
                reason=_infeasible_reason(model, margin),
            )
    U = _sweep_directions(model, SWEEP_DIRECTIONS)
    feasible, cost, _ = model.solve_many(U, SWEEP_TOL)
    evaluations += len(U)
    fraction = feasible_share(model, feasible)
    if seed_u is not None and fraction < SMALL_CAP:
        extra = _cap_directions(seed_u, CAP_DIRECTIONS, model)
        if len(extra):
            f2, c2, _ = model.solve_many(extra, SWEEP_TOL)
            evaluations += len(extra)
            U = np.vstack([U, extra, seed_u[None]])
            seed = model.solve(seed_u)
            feasible = np.concatenate([feasible, f2, [seed.feasible]])
            cost = np.concatenate([cost, c2, [seed.cost]])
            evaluations += 1
    best_u, best_cost = None, math.inf
    for i in _local_minima(U, cost, STARTS):
        u, c, solves = _refine(model, U[i], float(cost[i]))
        evaluations += solves
        if c < best_cost:
            best_u, best_cost = u, c
    if best_u is None:  # pragma: no cover - the margin proved feasibility
        raise RuntimeError("no feasible direction found although the margin is positive")
    sol = model.solve(best_u)
    evaluations += 1
    if not sol.feasible or sol.cost > best_cost * (1 + 1e-6):
        # the refined point sits on the feasibility boundary: keep the best sweep point
        i = int(np.argmin(cost))
        sol = model.solve(U[i])
    return FrictionPosture(
        feasible=True,
        u=sol.u,
        cost=sol.cost,
        forces=sol.forces,
        feasible_fraction=fraction,
        evaluations=evaluations,
        reason=None,
    )


def _infeasible_reason(model: FrictionModel, margin: float) -> str:
    """Why no posture can hold the object, in words."""
    if model.Qu.shape[1] == 0:
        return (
            "no gravity direction can be held: contacts with mu = 0 transmit only normal forces, "
            "and those cannot balance both the weight and its torque here"
        )
    return (
        f"no gravity direction can be held with mu = {mu_text(model.mu)}: at every posture some "
        f"contact would have to pull or slip (best friction-cone margin {margin:.3g} x Mg, it must "
        "be positive); more friction or other contacts are needed"
    )


def friction_result(
    grasp: Grasp, mu: Any, g: float = STANDARD_GRAVITY, posture: tuple[float, float] | None = None
) -> PostureResult:
    """The friction model's posture result: optimal over the sphere, or at a given posture.

    Args:
        grasp: the grasp.
        mu: friction coefficient (one, or one per contact).
        g: gravity [m/s^2].
        posture: the paper's (phi, theta) [rad] to evaluate at, or None to optimize.

    Returns:
        A PostureResult with ``model="friction"`` and ``friction`` details; ``feasible``
        False (with a reason) when no force distribution can hold the object.
    """
    from .posture import check_angles, direction_from_angles

    model = FrictionModel(grasp, mu, g)
    u_paper, _ = closed_form_direction(grasp)
    paper_cost = grasp.cost(u_paper, model.g)
    if posture is None:
        found = optimize_posture(model)
        u, feasible, forces, cost = found.u, found.feasible, found.forces, found.cost
        fraction, reason, mode, method = found.feasible_fraction, found.reason, "optimal", "global"
    else:
        phi, theta = check_angles(*posture)
        sol = model.solve(direction_from_angles(phi, theta))
        u, feasible, forces, cost = sol.u, sol.feasible, sol.forces, sol.cost
        U = _sweep_directions(model, SWEEP_DIRECTIONS)
        fraction = feasible_share(model, model.solve_many(U, SWEEP_TOL)[0])
        reason = (
            None if feasible else "no force distribution inside the friction cones holds the object there"
        )
        mode, method = "given", "given"
    loaded = model.solve(UP)
    phi, theta = angles_of(u)
    if feasible and float(u @ u_paper) < 0:
        u_paper = -u_paper  # V(u) = V(-u): compare with the nearer centroid-aligned posture
    forces_a = np.asarray(forces)
    details = FrictionDetails(
        mu=readonly(model.mu),
        frictionless_cost=float(paper_cost),
        frictionless_direction=readonly(u_paper),
        angle_to_frictionless=float(math.acos(max(-1.0, min(1.0, float(u @ u_paper))))) if feasible else None,
        feasible_fraction=fraction,
        normal_forces=readonly(model.normal_forces(forces_a) if feasible else np.full(model.n, np.nan)),
        friction_usage=readonly(model.friction_usage(forces_a) if feasible else np.full(model.n, np.nan)),
        reason=reason,
    )
    frames = np.asarray(grasp.contacts.frames)
    return PostureResult(
        mode=mode,
        model="friction",
        method=method,
        feasible=bool(feasible),
        gravity=model.g,
        gravity_direction=readonly(-u),
        phi=phi,
        theta=theta,
        rotation=readonly(rotation_to_world(u)),
        cost=float(cost) if feasible else None,
        cost_as_loaded=float(loaded.cost) if loaded.feasible else None,
        forces=readonly(forces_a),
        contact_forces=readonly(np.einsum("nji,nj->ni", frames, forces_a)),
        note=restriction_note(model),
        friction=details,
        grasp=grasp,
    )
