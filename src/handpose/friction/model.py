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
world axes) on the posture. The squeeze FN is kept at rest; the push floor
``f_n >= delta M g / n`` (``push_floor``) in the pushed states only: a guard against the
failure pushes cause in simulation, a finger losing its contact.

Force problem at a fixed posture (gravity direction -u): minimize ``sum |f_i|^2`` subject
to force and torque balance against gravity and the constraints above. Balance leaves the
forces ``f = Mg (Phi u + N a)``: the paper's minimum-norm part ``Phi u = L^+ w(u) / Mg``
and the internal (squeezing) forces ``N a``, N an orthonormal basis of the grasp matrix's
null space (three variables for three contacts). Because the two parts are orthogonal,

    V(u) = (Mg)^2 (|Phi u|^2 + min { |a|^2 : Phi u + N a within the constraints })

a second-order-cone program in a alone (:mod:`handpose.friction.socp`).

Contacts with mu = 0 carry no tangential force: those equalities are eliminated exactly
(:mod:`handpose.friction.program`), which may restrict the feasible directions to a plane, a
line, or nothing. Each contact's cone is scaled so that the solver's tolerance is relative to
its normal force, whatever mu. The posture minimizing V over all gravity directions is
:mod:`handpose.friction.search`'s.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from handpose._util import readonly
from handpose.core.grasp import Grasp
from handpose.friction import diagnostics, socp
from handpose.friction.capacity import push_capacity
from handpose.friction.cones import inside
from handpose.friction.feasibility import (
    Certificate,
    certified_solution,
    posture_certificate,
    squeeze_certificate,
)
from handpose.friction.program import ReducedProgram
from handpose.friction.solution import ForceBatch, ForceSolution
from handpose.friction.tangent import TangentProgram
from handpose.hand.torques import TorqueMap
from handpose.inputs import DEFAULT_GRAVITY
from handpose.tolerances import tol


class FrictionModel:
    """A grasp with Coulomb contacts: the reduced cone program, solved at many postures.

    The program (:class:`handpose.friction.program.ReducedProgram`) is built once; this
    class solves it at one posture or many, and answers the questions about the forces
    found (normal forces, friction usage, pushes, margins).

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
            stiffness-weighted response (:func:`handpose.friction.response.stiffness_response`),
            not the minimum-norm one.
        push_floor: delta: under each push every contact keeps ``f_n >= delta M g / n``
            (none at rest: the weight alone is planned as without it); None:
            ``inputs.DEFAULT_PUSH_FLOOR``, as the pipeline. Only with pushes.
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
        push_floor: float | None = None,
    ):
        p = ReducedProgram(
            grasp,
            mu,
            g,
            margin=margin,
            min_normal=min_normal,
            torques=torques,
            push=push,
            stiffness=stiffness,
            push_floor=push_floor,
        )
        self.program = p
        # the checked inputs
        self.grasp, self.g, self.n, self.mu, self.Mg = p.grasp, p.g, p.n, p.mu, p.Mg
        self.margin, self.min_normal, self.push = p.margin, p.min_normal, p.push
        self.torques, self.response, self.push_floor = p.torques, p.response, p.push_floor

    # ---- fixed posture ----
    def evaluate(self, U: np.ndarray, accuracy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(feasible (B,), cost (B,) [N^2] with inf where infeasible, y (B, k)) at unit U (B, 3).

        To the batch solver's ``accuracy``; no test of the allowed directions (the caller
        samples them). Directions where the minimum-norm forces already hold need no solve.
        """
        p = self.program
        U = np.atleast_2d(np.asarray(U, dtype=float))
        B = len(U)
        if p.push_unheld():
            return np.zeros(B, dtype=bool), np.full(B, np.inf), np.zeros((B, p.free_dims))
        H = p.rows.h(U)
        held = socp.in_cones(H, p.rows.dims)  # the minimum-norm forces already hold
        Y = np.zeros((B, p.free_dims))
        feasible = held.copy()
        rest = np.flatnonzero(~held)
        if p.free_dims and len(rest):
            status, Yr = socp.solve_batch(p.P, p.c, p.G, H[rest], p.rows.dims, accuracy)
            for j in np.flatnonzero((status != socp.OPTIMAL) & (status != socp.INFEASIBLE)):
                # the batch solver gave up (narrow cones, badly scaled): Clarabel decides
                status[j], Yr[j], _, _ = p.fixed_program.solve(H[rest[j]])
            feasible[rest] = status == socp.OPTIMAL
            Y[rest] = np.where(feasible[rest, None], Yr, 0.0)
        cost = np.where(feasible, (p.base_cost(U) + (Y * Y).sum(axis=1)) * p.Mg**2, np.inf)
        return feasible, cost, Y

    def solve_many(self, U: np.ndarray) -> ForceBatch:
        """Optimal costs for many push directions at once (unit, mesh frame, (B, 3)).

        Directions where the paper's minimum-norm forces already satisfy every constraint
        need no internal force; the others go to the batched cone solver.
        """
        U = np.atleast_2d(np.asarray(U, dtype=float))
        U = U / np.linalg.norm(U, axis=1, keepdims=True)
        allowed = self.program.allowed(U)
        feasible, cost, _ = self.evaluate(U, tol.cone_solve)
        feasible &= allowed
        return ForceBatch(feasible, np.ma.masked_array(np.where(feasible, cost, 0.0), mask=~feasible))

    def solve(self, u: np.ndarray) -> ForceSolution:
        """Optimal forces at one push direction u (unit, mesh frame)."""
        p = self.program
        u = np.asarray(u, dtype=float)
        u = u / math.sqrt(float(u @ u))
        if p.push_unheld():
            return ForceSolution(False, readonly(u), None, None, None)
        if p.restricted and np.linalg.norm(u - p.Qu @ (p.Qu.T @ u)) > tol.allowed_direction:
            return ForceSolution(False, readonly(u), None, None, None)
        h = p.offsets(u)
        held = inside(h, p.cone_slices)
        if p.free_dims == 0 or held:
            ok, y = held, np.zeros(p.free_dims)
        else:
            status, y, _, _ = p.fixed_program.solve(h)
            ok = status == socp.OPTIMAL
        if not ok:
            return ForceSolution(False, readonly(u), None, None, None)
        return p.solution(u, y)

    @functools.cached_property
    def tangent(self) -> TangentProgram:
        """The posture refinement's tangent-plane program, set up on first use."""
        return TangentProgram(self.program)

    def tangent_step(self, omega: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The least cost over the tangent plane at omega (:meth:`TangentProgram.step`)."""
        return self.tangent.step(omega)

    # ---- feasibility over all postures ----
    @functools.cached_property
    def squeeze(self) -> Certificate | None:
        """The squeeze with the largest margin, or None when its program did not converge."""
        return squeeze_certificate(self.program)

    @functools.cached_property
    def best_posture(self) -> Certificate | None:
        """The (u, y) with the largest margin, or None when its program did not converge."""
        return posture_certificate(self.program)

    def squeeze_margin(self) -> float:
        """Largest cone margin internal forces alone reach with |a| <= 1 (units of Mg).

        Positive: squeezing alone puts every contact strictly inside its cone, so every
        posture is feasible (squeeze harder; a minimum normal force only needs more). The
        value is the margin of the squeeze found, evaluated from the rows
        (:func:`handpose.friction.feasibility.margin_program`). NaN when the program did
        not converge.
        """
        found = self.squeeze
        return math.nan if found is None else found.margin

    def posture_margin(self) -> tuple[float, np.ndarray | None]:
        """Largest margin over all (u, a) with |(u, a)| <= 1, and its direction.

        Positive: some postures are strictly feasible, the squeeze included (the direction
        is one of them). The value is the margin of the point found, evaluated from the
        rows. NaN when the program did not converge (cones so narrow that it is badly
        conditioned): then the sweep decides.
        """
        found = self.best_posture
        if found is None:
            return math.nan, None
        return found.margin, found.u

    def certified_solution(self, found: Certificate, u: np.ndarray) -> ForceSolution | None:
        """Forces from a margin certificate, feasible by construction, not optimal (or None)."""
        return certified_solution(self.program, found, u)

    # ---- per-contact quantities (:mod:`handpose.friction.diagnostics`) ----
    def normal_forces(self, forces: np.ndarray) -> np.ndarray:
        """(n,) normal force f . (-n) of each contact [N]."""
        return diagnostics.normal_forces(self.program, forces)

    def friction_usage(self, forces: np.ndarray) -> np.ndarray:
        """(n,) |f_t| / (mu f_n) of each contact, relative to its real mu (0: no tangential force)."""
        return diagnostics.friction_usage(self.program, forces)

    def disturbed_forces(self, u: np.ndarray, forces: np.ndarray, push: float | None = None) -> np.ndarray:
        """(6, n, 3) the forces under each push ``+-P M g`` along the world axes [N] (P: the model's)."""
        return diagnostics.disturbed_forces(self.program, u, forces, push)

    def worst_usage(self, u: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """(n,) the largest friction usage at rest and under each push."""
        return diagnostics.worst_usage(self.program, u, forces)

    def violation(self, forces: np.ndarray) -> float:
        """Largest violation of a planned constraint by the forces, relative to the weight (0 if none)."""
        return diagnostics.violation(self.program, forces)

    def push_capacity(self, u: np.ndarray, forces: np.ndarray) -> float | None:
        """The largest push P [Mg] the forces hold in the real cones (:mod:`handpose.friction.capacity`)."""
        return push_capacity(self.program, u, forces)
