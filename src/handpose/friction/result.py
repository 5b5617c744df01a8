"""The friction model's answer as a posture result: optimal over the sphere, or at a given posture."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from handpose._util import readonly
from handpose.core.grasp import Grasp
from handpose.core.posture import (
    FrictionDetails,
    PostureResult,
    angles_of,
    closed_form_direction,
    direction_from_angles,
    rotation_to_world,
)
from handpose.friction.directions import subspace_directions
from handpose.friction.model import FrictionModel
from handpose.friction.search import SWEEP_DIRECTIONS, feasible_share, optimize_posture, unheld_push_reason
from handpose.hand.torques import TorqueMap
from handpose.inputs import DEFAULT_GRAVITY, check_angles
from handpose.tolerances import tol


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
    push_floor: float | None = None,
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
        push_floor: delta, the least normal force under a push in shares of M g / n, or
            None for the default (as :class:`FrictionModel`).

    Returns:
        A PostureResult with ``model="friction"`` and ``friction`` details; ``feasible``
        False (with a reason) when no force distribution can hold the object.
    """
    model = FrictionModel(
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
    return model_result(model, posture, starts)


def restriction_note(model: FrictionModel) -> str | None:
    """A remark when frictionless contacts restrict the possible gravity directions."""
    ru = model.program.Qu.shape[1]
    if ru in (0, 3):
        return None
    where = {2: "one plane", 1: "one line"}[ru]
    return f"contacts with mu = 0 restrict gravity to directions in {where}"


def model_result(
    model: FrictionModel, posture: tuple[float, float] | None, starts: Any = None
) -> PostureResult:
    """The posture result of a friction model: optimized (posture None) or at the paper's (phi, theta)."""
    grasp = model.grasp
    if posture is None:
        found = optimize_posture(model, starts)
        u, forces, cost = found.u, found.forces, found.cost
        fraction, reason, mode, method = found.feasible_fraction, found.reason, "optimal", "global"
    else:
        phi, theta = check_angles(*posture)
        sol = model.solve(direction_from_angles(phi, theta))
        u, forces, cost = sol.u, sol.forces, sol.cost
        sweep = subspace_directions(model.program.Qu, SWEEP_DIRECTIONS)
        fraction = feasible_share(model, model.evaluate(sweep, tol.cone_sweep)[0])
        reason = None
        if not sol.feasible:
            reason = (
                unheld_push_reason(model)
                if model.program.push_unheld()
                else "no force distribution within the friction cones holds the object there"
            )
        mode, method = "given", "given"
    held = u is not None and forces is not None and cost is not None
    frames = np.asarray(grasp.contacts.frames)
    angles = None if u is None else angles_of(u)
    return PostureResult(
        mode=mode,
        model="friction",
        method=method,
        feasible=held,
        gravity=model.g,
        gravity_direction=None if u is None else readonly(-u),
        phi=None if angles is None else angles[0],
        theta=None if angles is None else angles[1],
        rotation=None if u is None else readonly(rotation_to_world(u)),
        cost=float(cost) if held and cost is not None else None,
        cost_as_loaded=model.solve(np.array([0.0, 0.0, 1.0])).cost,
        forces=readonly(forces) if held and forces is not None else None,
        contact_forces=(
            readonly(np.einsum("nji,nj->ni", frames, forces)) if held and forces is not None else None
        ),
        note=restriction_note(model),
        friction=_details(model, u, forces if held else None, fraction, reason),
        grasp=grasp,
    )


def _details(
    model: FrictionModel, u: np.ndarray | None, forces: np.ndarray | None, fraction: float, reason: str | None
) -> FrictionDetails:
    """The friction details of a posture result (forces None: nothing holds at u)."""
    u_paper, _ = closed_form_direction(model.grasp)
    paper_cost = model.grasp.cost(u_paper, model.g)
    if u is not None and float(u @ u_paper) < 0:
        u_paper = -u_paper  # V(u) = V(-u): compare with the nearer centroid-aligned posture
    held = u is not None and forces is not None
    return FrictionDetails(
        mu=readonly(model.mu),
        margin=model.margin,
        min_normal=model.min_normal,
        torque_limited=model.torques is not None,
        frictionless_cost=float(paper_cost),
        frictionless_direction=readonly(u_paper),
        angle_to_frictionless=(
            float(math.acos(max(-1.0, min(1.0, float(u @ u_paper))))) if u is not None and held else None
        ),
        feasible_fraction=fraction,
        normal_forces=readonly(model.normal_forces(forces)) if forces is not None and held else None,
        friction_usage=readonly(model.friction_usage(forces)) if forces is not None and held else None,
        reason=reason,
        push=model.push,
        push_floor=model.push_floor,
        response=model.response,
        push_capacity=model.push_capacity(u, forces) if u is not None and forces is not None else None,
        worst_usage=readonly(model.worst_usage(u, forces)) if u is not None and forces is not None else None,
    )
