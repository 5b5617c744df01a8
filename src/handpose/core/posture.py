"""The object posture: which way gravity points in the object frame.

The paper's theorem (Sec. 5): with contacts that push or pull in any direction, the least
``V = ||F||^2`` is reached when the COM and the contact centroid lie on one vertical line,
the centroid above the COM. For n contacts it is ``V* = (Mg)^2 / n`` with every contact
carrying ``Mg u / n``. This module gives that closed form, an independent numeric
minimizer over the paper's angles (phi, theta), and the evaluation at a given posture.

Conventions: u is the direction the contacts push the object (opposite to gravity) in the
mesh frame, ``u = (cos(theta) sin(phi), sin(theta) sin(phi), cos(phi))`` with phi in
[0, pi] and theta in (-pi, pi]. The world has gravity along -Z; the rotation taking the
mesh frame to the world is the smallest one taking u to +Z (so the mesh as loaded, u = +Z,
is not turned at all; for u = -Z it is a half turn about the mesh's X axis). Any further
turn about the vertical gives the same forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from handpose._util import readonly, require_finite
from handpose.core.grasp import Grasp, rotation_between, rotational_stiffness_matrix
from handpose.exceptions import InputError
from handpose.inputs import DEFAULT_GRAVITY, check_angles, check_gravity
from handpose.tolerances import tol

UP = np.array([0.0, 0.0, 1.0])


def direction_from_angles(phi: float, theta: float) -> np.ndarray:
    """Return the unit push direction u for the paper's angles (eq. 8-10) [rad]."""
    return np.array([math.cos(theta) * math.sin(phi), math.sin(theta) * math.sin(phi), math.cos(phi)])


def angles_of(u: np.ndarray) -> tuple[float, float]:
    """Return (phi, theta) of a push direction: phi in [0, pi], theta in (-pi, pi].

    theta is the azimuth however close u is to the Z axis (0 only exactly on it, where it
    is undefined), so the angles always give u back.
    """
    u = np.asarray(u, dtype=float)
    u = u / np.linalg.norm(u)
    phi = math.atan2(math.hypot(u[0], u[1]), u[2])
    theta = math.atan2(u[1], u[0])
    if theta == -math.pi:
        theta = math.pi
    return phi, theta


def rotation_to_world(u: np.ndarray) -> np.ndarray:
    """Return the rotation mesh -> world for push direction u: smallest turn taking u to +Z.

    Then ``R @ (-u) = (0, 0, -1)``: gravity points down in the world.
    """
    u = np.asarray(u, dtype=float)
    return rotation_between(u / np.linalg.norm(u), UP)


@dataclass(frozen=True)
class FrictionDetails:
    """What the friction model adds to a posture.

    Attributes:
        mu: (n,) friction coefficients.
        margin: the friction safety factor S the forces were planned with.
        min_normal: the smallest normal force each contact keeps [N].
        torque_limited: whether the hand's joint torque limits were constraints.
        frictionless_cost: the paper's optimum (Mg)^2 / n [N^2].
        frictionless_direction: (3,) the paper's optimal push direction: of the two
            centroid-aligned ones (V(u) = V(-u)), the one nearer this posture.
        angle_to_frictionless: angle between this posture's u and that direction [rad]
            (None when not feasible).
        feasible_fraction: share of all gravity directions where the grasp can hold.
        normal_forces: (n,) normal force of each contact [N] (None when not feasible).
        friction_usage: (n,) ``|f_t| / (mu f_n)`` of each contact: at most 1 / S by plan,
            1 means on the point of slipping (None when not feasible).
        reason: why no posture is feasible, or None.
        push: P [Mg]: the forces were planned to hold pushes of P M g along the six world
            axes (0: no pushes).
        push_floor: delta: under each push every contact keeps ``f_n >= delta M g / n``
            (0: no floor).
        response: how a push changes the forces: ``"min_norm"`` (the minimum-norm response)
            or ``"stiffness"`` (weighted by the hand's stiffness, :func:`stiffness_response`).
        push_capacity: the largest push [Mg] the planned forces hold in the model's
            response within the real cones mu (not mu / S), every normal force above the
            push floor, and the torque limits (:meth:`FrictionModel.push_capacity`), or
            None (no push makes them slip).
        worst_usage: (n,) each contact's largest friction usage at rest and under the
            pushes, or None.
    """

    mu: np.ndarray
    margin: float
    min_normal: float
    torque_limited: bool
    frictionless_cost: float
    frictionless_direction: np.ndarray
    angle_to_frictionless: float | None
    feasible_fraction: float
    normal_forces: np.ndarray | None
    friction_usage: np.ndarray | None
    reason: str | None = None
    push: float = 0.0
    response: str = "min_norm"
    push_capacity: float | None = None
    worst_usage: np.ndarray | None = None
    push_floor: float = 0.0

    def __post_init__(self) -> None:
        require_finite(
            "friction",
            normal_forces=self.normal_forces,
            friction_usage=self.friction_usage,
            angle_to_frictionless=self.angle_to_frictionless,
            push_capacity=self.push_capacity,
            worst_usage=self.worst_usage,
        )


@dataclass(frozen=True)
class PostureResult:
    """A posture of the grasped object and the contact forces holding it there.

    Attributes:
        mode: ``"optimal"`` or ``"given"``.
        model: ``"frictionless"`` (the paper's) or ``"friction"``.
        method: how it was found: ``"closed_form"``, ``"numeric"``, ``"global"`` or ``"given"``.
        feasible: whether a force distribution holds the object there.
        gravity: gravity magnitude [m/s^2].
        gravity_direction: (3,) unit gravity direction in the mesh frame (= -u), or None
            when no posture was found (an infeasible optimum).
        phi: paper angle of u [rad], in [0, pi] (None with gravity_direction).
        theta: paper azimuth of u [rad], in (-pi, pi] (None with gravity_direction).
        rotation: (3, 3) mesh -> world, ``rotation @ gravity_direction = (0, 0, -1)``
            (None with gravity_direction).
        cost: V = ||F||^2 of the forces [N^2], or None when not feasible.
        cost_as_loaded: the same model's V with gravity along the mesh's -Z [N^2], or None
            when that posture is not feasible.
        forces: (n, 3) force each contact applies to the object, mesh axes [N], or None
            when not feasible.
        contact_forces: (n, 3) the same in the contact frames (Z = outward normal) [N], or
            None.
        note: a remark for the user (e.g. every posture is optimal), or None.
        friction: the friction model's extra results, or None.
        grasp: the grasp this posture belongs to.
    """

    mode: str
    model: str
    method: str
    feasible: bool
    gravity: float
    gravity_direction: np.ndarray | None
    phi: float | None
    theta: float | None
    rotation: np.ndarray | None
    cost: float | None
    cost_as_loaded: float | None
    forces: np.ndarray | None
    contact_forces: np.ndarray | None
    note: str | None = None
    friction: FrictionDetails | None = None
    grasp: Grasp | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        require_finite(
            "posture",
            gravity_direction=self.gravity_direction,
            phi=self.phi,
            theta=self.theta,
            rotation=self.rotation,
            cost=self.cost,
            cost_as_loaded=self.cost_as_loaded,
            forces=self.forces,
            contact_forces=self.contact_forces,
        )

    @property
    def push_direction(self) -> np.ndarray | None:
        """(3,) u = -gravity_direction, the direction the contacts push the object."""
        return None if self.gravity_direction is None else -self.gravity_direction

    @property
    def object_pose(self) -> np.ndarray | None:
        """(4, 4) world <- mesh placement at this posture: its rotation, the COM at the origin."""
        if self.rotation is None or self.grasp is None:
            return None
        R = np.asarray(self.rotation)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ np.asarray(self.grasp.object.com)
        return T

    @property
    def rotational_stiffness(self) -> float | None:
        """Smallest eigenvalue of the rotation stiffness under the planned forces [N m/rad].

        Negative when the planned forces alone, held fixed, would tip the object; 0 for a
        free turn (the paper's vertical forces leave the turn about the vertical free). See
        :func:`handpose.core.grasp.rotational_stiffness_matrix`. None when no forces hold.
        """
        if self.forces is None or self.grasp is None:
            return None
        points = np.asarray(self.grasp.contacts.positions)
        com = np.asarray(self.grasp.object.com)
        K = rotational_stiffness_matrix(points, com, self.forces)
        smallest = float(np.linalg.eigvalsh(K)[0])
        scale = float(np.abs(self.forces).sum() * np.linalg.norm(points - com, axis=1).max())
        return 0.0 if abs(smallest) <= tol.zero_stiffness * scale else smallest

    def residual(self) -> float:
        """Return the force/torque imbalance of the forces against gravity [N, N m]."""
        if self.grasp is None or self.forces is None or self.push_direction is None:
            raise InputError("this result carries no forces and grasp to check against")
        return self.grasp.residual(self.forces, self.push_direction, self.gravity)


def frictionless_result(
    grasp: Grasp, u: np.ndarray, g: float, *, mode: str, method: str, note: str | None = None
) -> PostureResult:
    """Return the paper's minimum-norm forces and cost with the object held at push dir u."""
    u = np.asarray(u, dtype=float)
    u = u / np.linalg.norm(u)
    forces = grasp.forces(u, g)
    phi, theta = angles_of(u)
    return PostureResult(
        mode=mode,
        model="frictionless",
        method=method,
        feasible=True,
        gravity=g,
        gravity_direction=readonly(-u),
        phi=phi,
        theta=theta,
        rotation=readonly(rotation_to_world(u)),
        cost=grasp.cost(u, g),
        cost_as_loaded=grasp.cost(UP, g),
        forces=readonly(forces),
        contact_forces=readonly(grasp.contact_frame_forces(forces)),
        note=note,
        grasp=grasp,
    )


def closed_form_direction(grasp: Grasp) -> tuple[np.ndarray, str | None]:
    """Return the theorem's optimal push direction u* and a note (or None).

    u* points from the COM to the contact centroid. If they coincide, every posture is
    optimal and the object is kept as loaded (u = +Z).
    """
    d = grasp.contacts.centroid - np.asarray(grasp.object.com)
    nd = float(np.linalg.norm(d))
    if nd <= tol.centroid_on_com * grasp.object.size:
        return UP.copy(), "the contact centroid is at the COM: every posture is optimal"
    return d / nd, None


def numeric_direction(grasp: Grasp, g: float = DEFAULT_GRAVITY) -> np.ndarray:
    """Return the push direction minimizing V found numerically over (phi, theta).

    Independent of the theorem: a grid over the sphere, then BFGS with the exact gradient
    from the best grid points. The sign is chosen with the centroid above the COM (V is
    even in u).
    """
    from scipy.optimize import minimize

    Q = grasp.cost_matrix(g)
    scale = float(np.trace(Q))

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        phi, theta = x
        u = direction_from_angles(phi, theta)
        du_dphi = np.array([math.cos(theta) * math.cos(phi), math.sin(theta) * math.cos(phi), -math.sin(phi)])
        du_dtheta = np.array([-math.sin(theta) * math.sin(phi), math.cos(theta) * math.sin(phi), 0.0])
        Qu = Q @ u
        return float(u @ Qu) / scale, np.array([2 * Qu @ du_dphi, 2 * Qu @ du_dtheta]) / scale

    phis = np.linspace(0.0, math.pi / 2, 7)  # V(u) = V(-u): half the sphere suffices
    thetas = np.linspace(-math.pi, math.pi, 12, endpoint=False)
    starts = sorted((f(np.array([p, t]))[0], p, t) for p in phis for t in thetas)[:4]
    found = [
        minimize(f, np.array([p, t]), jac=True, method="BFGS", options={"gtol": tol.numeric_gtol})
        for _, p, t in starts
    ]
    best = min(found, key=lambda res: res.fun)  # the first of the least
    u = direction_from_angles(*best.x)
    d = grasp.contacts.centroid - np.asarray(grasp.object.com)
    if u @ d < 0:
        u = -u
    return u / np.linalg.norm(u)


def optimal_posture(grasp: Grasp, g: float = DEFAULT_GRAVITY, method: str = "closed_form") -> PostureResult:
    """Return the posture minimizing ||F||^2 for contacts that push or pull (the paper).

    Args:
        grasp: the grasp.
        g: gravity magnitude [m/s^2].
        method: ``"closed_form"`` (the theorem) or ``"numeric"`` (independent minimizer).

    Returns:
        The optimal posture, with the minimum-norm forces there.

    Raises:
        InputError: unknown method or bad gravity.
    """
    g = check_gravity(g)
    if method == "closed_form":
        u, note = closed_form_direction(grasp)
    elif method == "numeric":
        u, note = numeric_direction(grasp, g), None
    else:
        raise InputError(f"unknown posture method '{method}'; known: closed_form, numeric")
    return frictionless_result(grasp, u, g, mode="optimal", method=method, note=note)


def evaluate_posture(grasp: Grasp, phi: float, theta: float, g: float = DEFAULT_GRAVITY) -> PostureResult:
    """Return the minimum-norm forces and cost with the object held at (phi, theta) [rad].

    Raises:
        InputError: an angle out of range, or bad gravity.
    """
    g = check_gravity(g)
    phi, theta = check_angles(phi, theta)
    u = direction_from_angles(phi, theta)
    return frictionless_result(grasp, u, g, mode="given", method="given")
