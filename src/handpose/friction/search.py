"""The global posture search: the gravity direction that minimizes the contact forces.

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
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from handpose._util import FRICTIONLESS_NOTE, frictionless, mu_text
from handpose.exceptions import HandposeWarning, NumericalError
from handpose.friction import socp
from handpose.friction.directions import (
    cap_directions,
    frictionless_limit_directions,
    local_minima,
    subspace_directions,
)
from handpose.friction.feasibility import Certificate
from handpose.friction.model import FrictionModel
from handpose.friction.solution import ForceSolution
from handpose.tolerances import tol

SWEEP_DIRECTIONS = 800  # Fibonacci directions of the global sweep
CAP_DIRECTIONS = 400  # extra directions in the feasible cap when it is small
SMALL_CAP = 0.05  # below this feasible share of the sweep, the cap is sampled densely
STARTS = 8  # local minima of the sweep refined, at most
PRUNE = 1.25  # a local minimum of the sweep this many times the best refined value is not refined
MM_ITERATIONS = 60
EXTRAPOLATIONS = 6  # doublings of a refinement step tried along itself
BACKTRACKS = 8  # with pushes: halvings of a refinement step tried until the exact cost falls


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


@dataclass(frozen=True)
class _Verdict:
    """What the exact feasibility test (stage 1) leaves to the sweep.

    Attributes:
        proven: the margin proved that some posture holds (so the search must find one).
        everywhere: squeezing alone holds every posture.
        seed: the most feasible direction, or None.
        certificate: the margin program's point, or None.
        evaluations: margin programs solved.
    """

    proven: bool
    everywhere: bool
    seed: np.ndarray | None
    certificate: Certificate | None
    evaluations: int


def feasible_share(model: FrictionModel, feasible: np.ndarray) -> float:
    """Share of the sphere of directions that can hold, from a sweep's verdicts.

    When mu = 0 contacts restrict gravity to a plane or a line, that share is 0.
    """
    return float(feasible.mean()) if model.program.Qu.shape[1] == 3 else 0.0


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
    if model.program.push_unheld():
        return FrictionPosture(False, None, None, None, 0.0, 0, unheld_push_reason(model))
    verdict = _feasibility(model)
    if isinstance(verdict, FrictionPosture):
        return verdict
    U, cost, fraction, swept = _sweep(model, verdict, starts)
    candidates, refined = _refined(model, U, cost)
    if verdict.seed is not None:
        candidates.append(verdict.seed)  # the margin's own direction holds by construction
    best = _least(model, candidates)
    evaluations = verdict.evaluations + swept + refined + len(candidates)
    if best is None:
        return _without_optimum(model, verdict, U[0], fraction, evaluations)
    return FrictionPosture(True, best.u, best.cost, best.forces, fraction, evaluations, None)


def _feasibility(model: FrictionModel) -> _Verdict | FrictionPosture:
    """Stage 1, the exact feasibility test: its verdict, or the answer when no posture holds."""
    evaluations = 0
    seed = None
    proven = model.torques is None  # the exact test applies (torque limits bound the squeeze)
    certificate = model.squeeze if proven else None
    if proven and not model.squeeze_margin() > tol.cone_margin:
        evaluations += 2
        margin, seed = model.posture_margin()  # of the rest state: pushes only need more
        certificate = model.best_posture
        if math.isnan(margin):
            proven = False  # the exact test did not converge: the sweep decides
        elif margin <= tol.cone_margin:
            return FrictionPosture(
                False, None, None, None, 0.0, evaluations, _infeasible_reason(model, margin)
            )
    # squeezing alone holds every posture, at rest and (it holds any push) disturbed
    everywhere = proven and seed is None
    if seed is not None and model.push > 0:
        proven = False  # the seed holds at rest; whether it holds the pushes, the sweep decides
    return _Verdict(proven, everywhere, seed, certificate, evaluations)


def _sweep(
    model: FrictionModel, verdict: _Verdict, starts: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Stage 2, the batch sweep: (directions, costs [N^2] (inf: infeasible), feasible share, solves)."""
    Qu = model.program.Qu
    U = subspace_directions(Qu, SWEEP_DIRECTIONS)
    feasible, cost, _ = model.evaluate(U, tol.cone_sweep)
    evaluations = len(U)
    if verdict.everywhere and not feasible.all():  # the batch solver contradicts the proof: ask Clarabel
        for i in np.flatnonzero(~feasible):
            sol = model.solve(U[i])
            feasible[i], cost[i] = sol.feasible, sol.cost if sol.feasible else math.inf
            evaluations += 1
    fraction = feasible_share(model, feasible)
    extra = [frictionless_limit_directions(model.program)]
    if starts is not None:
        extra.append(np.atleast_2d(np.asarray(starts, dtype=float)))
    if verdict.seed is not None:
        extra.append(verdict.seed[None])
        if fraction < SMALL_CAP and Qu.shape[1] == 3:
            extra.append(cap_directions(verdict.seed, CAP_DIRECTIONS))
    extra_u = np.vstack(extra)
    if len(extra_u):
        _, c2, _ = model.evaluate(extra_u, tol.cone_sweep)
        evaluations += len(extra_u)
        U, cost = np.vstack([U, extra_u]), np.concatenate([cost, c2])
    return U, cost, fraction, evaluations


def _refined(model: FrictionModel, U: np.ndarray, cost: np.ndarray) -> tuple[list[np.ndarray], int]:
    """Stage 3, refinement from the sweep's best local minima: (candidate directions, solves)."""
    candidates: list[np.ndarray] = []
    refined = math.inf
    evaluations = 0
    for i in local_minima(U, cost, STARTS):  # best first
        if cost[i] > PRUNE * refined:
            break  # a basin this much worse on the sweep does not reach the best one
        u, value, solves = refine(model, U[i], float(cost[i]))
        evaluations += solves
        refined = min(refined, value)
        candidates.extend([u, U[i]])
    return candidates, evaluations


def _least(model: FrictionModel, candidates: list[np.ndarray]) -> ForceSolution | None:
    """The candidate with the least exact cost (the refinement's own value is not trusted)."""
    best, least = None, math.inf
    for u in candidates:
        sol = model.solve(u)
        if sol.feasible and sol.cost is not None and (best is None or sol.cost < least):
            best, least = sol, sol.cost
    return best


def _without_optimum(
    model: FrictionModel, verdict: _Verdict, u: np.ndarray, fraction: float, evaluations: int
) -> FrictionPosture:
    """The answer when no candidate holds: infeasible, or the certificate's own forces."""
    if model.torques is not None:
        reason = (
            "no posture keeps every joint torque within its limit: the forces this grasp needs "
            "are more than the hand can deliver"
        )
        return FrictionPosture(False, None, None, None, fraction, evaluations, reason)
    found = verdict.certificate
    if not verdict.proven or found is None:
        pushed = f" against pushes of {model.push:g} M g" if model.push > 0 else ""
        reason = (
            f"no gravity direction of the search can be held with mu = {mu_text(model.mu)}{pushed}: the "
            "friction is too small to hold this grasp"
        )
        return FrictionPosture(False, None, None, None, fraction, evaluations, reason)
    best = model.certified_solution(found, u)  # the margin proved feasibility: its point holds
    if best is None:  # not even the certificate holds: a bug
        raise NumericalError(
            "numerical failure: no feasible direction found although the feasibility margin is "
            "positive; this is a bug in handpose, please report it with the input"
        )
    warnings.warn(
        f"the posture search found no feasible direction although the grasp can hold "
        f"(friction-cone margin {found.margin:.3g} x Mg): the forces returned are the "
        "margin program's own, feasible but not the least",
        HandposeWarning,
        stacklevel=3,
    )
    return FrictionPosture(True, best.u, best.cost, best.forces, fraction, evaluations, None)


def refine(model: FrictionModel, u0: np.ndarray, cost0: float) -> tuple[np.ndarray, float, int]:
    """Majorize-minimize on the sphere from u0: tangent-plane SOCPs, then normalize.

    Along a narrow valley (a kink where a contact's force vanishes) the steps get short
    and alike; each step is then extrapolated along itself, doubling while the exact
    fixed-posture cost keeps falling (as SQUAREM accelerates EM). Extrapolated points
    are accepted only when they lower V, so V still never increases.

    With pushes the world axes turn with the posture; a step freezes them at its start,
    and is accepted only when the exact cost at its end is lower.

    Returns (u, cost [N^2] as the refinement measured it, cone programs solved).
    """
    Q = model.program.Qu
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
            w, value, tried = _backtrack(model, omega, w, cost)
            solves += tried
        if w is None or value > cost * (1 + tol.refine):
            break  # no feasible step, or no descent (numerical floor)
        new, value, tried = _extrapolate(model, omega, w / np.linalg.norm(w), value)
        solves += tried
        decrease = cost - value
        moved = float(np.linalg.norm(new - omega))
        omega, cost = new, value
        if decrease <= tol.refine * cost or moved < tol.refine:
            break
    u = Q @ omega
    return u / np.linalg.norm(u), cost * model.Mg**2, solves


def _backtrack(
    model: FrictionModel, omega: np.ndarray, w: np.ndarray, cost: float
) -> tuple[np.ndarray, float, int]:
    """A step that froze the pushes at omega's axes, shortened until its exact cost falls below cost.

    Only the exact cost counts (the frozen axes are right to first order). Returns (w, its
    cost [(Mg)^2], solves); w is the step itself when no shortening falls.
    """
    Q = model.program.Qu
    target = w / np.linalg.norm(w)
    value = math.inf
    for k in range(BACKTRACKS):
        sol = model.solve(Q @ target)
        value = math.inf if sol.cost is None else sol.cost / model.Mg**2
        if value < cost:
            return target, value, k + 1
        target = omega + 0.5 * (target - omega)
        target /= np.linalg.norm(target)
    return w, value, BACKTRACKS


def _extrapolate(
    model: FrictionModel, omega: np.ndarray, new: np.ndarray, value: float
) -> tuple[np.ndarray, float, int]:
    """The step omega -> new, doubled while the exact cost keeps falling: (point, cost, solves)."""
    Q = model.program.Qu
    step = new - omega
    beta = 1.0
    solves = 0
    for _ in range(EXTRAPOLATIONS):
        trial = new + beta * step
        trial /= np.linalg.norm(trial)
        sol = model.solve(Q @ trial)
        solves += 1
        if sol.cost is None or sol.cost / model.Mg**2 >= value:
            break
        new, value, beta = trial, sol.cost / model.Mg**2, 2.0 * beta
    return new, value, solves


def least_costs(models: list[FrictionModel], U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least cost of each model over the same push directions, all in one batch.

    A coarse screen for many grasps at once (the planner's): every (model, direction)
    problem goes to the batch solver together, each with its own constraint matrix.

    Args:
        models: friction models of the grasps.
        U: (D, 3) unit push directions, or (n, D, 3): each model's own.

    Returns:
        (cost (n,) [N^2], inf where no direction holds; u (n, 3), the best direction).
    """
    U = _directions(U)
    V = cost_matrix(models, U)
    j = np.argmin(V, axis=1) if len(models) else np.zeros(0, dtype=np.int64)
    best = U[np.arange(len(models)), j] if U.ndim == 3 else U[j]
    return V[np.arange(len(models)), j], best


def cost_matrix(models: list[FrictionModel], U: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(n, D) each model's optimal cost at each push direction [N^2] (inf: it does not hold), one batch.

    Args:
        models: friction models of the grasps.
        U: (D, 3) unit push directions, or (n, D, 3): each model's own.
        mask: (n, D) bool, the pairs to solve (the others are inf); None: all.
    """
    return _cost_matrix(models, U, rest_only=False, mask=mask)


def push_free_costs(models: list[FrictionModel], U: np.ndarray) -> np.ndarray:
    """(n, D) a lower bound of :func:`cost_matrix`: the same programs without their pushed states [N^2].

    The fixed-posture program is ``min |Phi_e u|^2 + |y|^2`` subject to rows ``h(u) + Sy y``
    in a product of cones; with pushes those rows are the rest state's (the first
    ``rows.rest``: the cones, the squeeze, torque limits) followed by six pushed copies
    (cones and torque limits under ``+-P M g``). Dropping the pushed copies keeps the same
    unknowns and the same cost and only removes constraints, so at every direction u the
    program without them is a relaxation: its feasible set contains the pushed program's,
    its optimum is at most the pushed optimum (and is inf only where the pushed one is
    inf too). A direction the batch solver proves infeasible counts as inf (the pushed
    program, with more rows, is infeasible there too); one it fails to solve otherwise
    counts as its ``|Phi_e u|^2`` (the cost at y = 0, a lower bound whatever y is), so a
    solver failure never raises the bound. The rest state has 3-7 cones where the pushed
    program has 21-49, so this costs a fraction of the pushed screen.

    Args:
        models: friction models of the grasps.
        U: (D, 3) unit push directions, or (n, D, 3): each model's own.
    """
    return _cost_matrix(models, U, rest_only=True, mask=None)


def _directions(U: np.ndarray) -> np.ndarray:
    """Push directions as given: (D, 3) shared by every model, or (n, D, 3) one set per model."""
    U = np.asarray(U, dtype=float)
    return U if U.ndim == 3 else np.atleast_2d(U)


def _cost_matrix(
    models: list[FrictionModel], U: np.ndarray, rest_only: bool, mask: np.ndarray | None
) -> np.ndarray:
    """:func:`cost_matrix` (every row) or :func:`push_free_costs` (the rest state's rows only)."""
    U = _directions(U)
    D = U.shape[-2]
    own = U.ndim == 3

    def at(i: int) -> np.ndarray:  # model i's directions
        return U[i] if own else U

    out = np.full((len(models), D), math.inf)
    programs = [m.program for m in models]
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, p in enumerate(programs):
        dims = p.rows.dims[: p.rows.rest_cones] if rest_only else p.rows.dims
        groups.setdefault((tuple(dims.tolist()), p.free_dims), []).append(i)
    for (dims_key, k), idx in groups.items():
        dims = np.array(dims_key, dtype=np.int64)
        if rest_only:
            r = [programs[i].rows.rest for i in idx]
            H = np.concatenate(
                [at(i) @ programs[i].rows.Su[:n].T + programs[i].rows.s0[:n] for i, n in zip(idx, r)]
            )
        else:
            H = np.concatenate([programs[i].rows.h(at(i)) for i in idx])
        V = np.concatenate([programs[i].base_cost(at(i)) for i in idx])
        allowed = np.concatenate([programs[i].allowed(at(i)) for i in idx])
        if mask is not None:
            allowed &= np.asarray(mask, dtype=bool)[idx].ravel()
        feasible = socp.in_cones(H, dims) & allowed
        rest = np.flatnonzero(~feasible & allowed)
        if k and len(rest):
            if rest_only:
                G = np.stack([programs[i].G[:n] for i, n in zip(idx, r)])[rest // D]
            else:
                G = np.stack([programs[i].G for i in idx])[rest // D]
            first = programs[idx[0]]  # P and c depend on the free dimension k alone
            status, Y = socp.solve_batch(first.P, first.c, G, H[rest], dims, tol.cone_sweep)
            ok = status == socp.OPTIMAL
            feasible[rest[ok]] = True
            V[rest[ok]] += (Y[ok] ** 2).sum(axis=1)
            if rest_only:  # not solved, not proved infeasible: |Phi_e u|^2 still bounds the cost
                feasible[rest[~ok & (status != socp.INFEASIBLE)]] = True
        Mg2 = np.array([programs[i].Mg ** 2 for i in idx])
        out[idx] = np.where(feasible, V, math.inf).reshape(len(idx), D) * Mg2[:, None]
    return out


def unheld_push_reason(model: FrictionModel) -> str:
    """Why no posture holds the pushes when frictionless contacts cannot balance them."""
    slippery = int((model.program.mu_plan == 0).sum())
    return (
        f"no gravity direction can be held against pushes of {model.push:g} M g: {slippery} of the "
        f"{model.n} contacts are frictionless (mu = {mu_text(model.mu)}) and can only push along "
        "their normals, which cannot balance a push in every direction; --push 0 plans for the "
        "weight alone"
    )


def _infeasible_reason(model: FrictionModel, margin: float) -> str:
    """Why no posture can hold the object, in words."""
    if model.program.Qu.shape[1] == 0:
        return (
            "no gravity direction can be held: contacts with mu = 0 transmit only normal forces, "
            "and those cannot balance both the weight and its torque here"
        )
    none = frictionless(model.mu)
    asked = [f"margin {model.margin:g}"] if model.margin > 1 and not none else []
    asked += [f"min_normal {model.min_normal:g} N"] if model.program.fn > 0 else []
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
