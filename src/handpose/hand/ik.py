"""Grasp inverse kinematics: put the thumb, index and middle fingertips on the contacts.

The object is held at its posture in the world (gravity -Z, COM at the world origin); the
hand's wrist is free (a free-flyer root). For each assignment of fingers to contacts:

1. the wrist is fitted from a pre-grasp posture: a weighted best-fit rigid transform of its
   fingertip centres onto the targets ``p_i + r n_i`` and of its pads onto ``-n_i``;
2. prioritized damped least squares (:mod:`handpose.hand.lsq`) moves all joints (the wrist
   with ``pin.integrate``): (1) reach the targets, (2) keep the links out of the object
   (:class:`handpose.hand.clearance.ClearanceRows`), (3) turn the pads towards the contacts and
   the idle fingers towards their rest posture. Joints at a limit that a step would push
   further out are frozen, so limits hold exactly;
3. the result is checked exactly: position errors, limits, pads facing the contacts, and the
   clearance of every non-fingertip link from the object (:func:`handpose.hand.clearance.measure`).

The thumb takes the contact that opposes the other two; index and middle are tried both
ways, then the other assignments if neither works; the best valid one is kept.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from handpose._util import distinct, require_finite
from handpose.core.contacts import ContactSet
from handpose.core.grasp import skew
from handpose.geometry.objects import RigidObject
from handpose.hand.clearance import MARGIN, Clearance, ClearanceRows, PlacedObject, measure
from handpose.hand.lsq import Level, prioritized_step
from handpose.hand.model import GRASP_FINGERS, HandModel
from handpose.tolerances import tol

PAD_FIT_LENGTH = 0.03  # [m] lever arm that weighs pad directions in the wrist fit
PAD_FIT_WEIGHT = 0.5  # weight of a pad direction in the wrist fit, relative to a fingertip's
MAX_ITERATIONS = 100  # per finger assignment
TOTAL_ITERATIONS = 130  # for all assignments of one grasp (bounds the time of a failure)
MIN_ITERATIONS = 20  # an assignment is not started with fewer iterations left
ABORT_AFTER = 30  # iterations after which a start still tol.ik_abort away is given up
DAMPING = 0.0  # [m^2] of the level-1 least squares (undamped: MAX_STEP bounds its steps)
MAX_STEP = 0.1  # [rad or m] largest change of one coordinate per iteration
SECONDARY_GAIN = 0.3  # fraction of the level-3 (pads, rest posture) step taken per iteration
SECONDARY_DAMPING = 1e-2  # of the pad / rest-posture level
CLEARANCE_DAMPING = 1e-5  # of the clearance level
UNFREEZE_EVERY = 8  # iterations after which joints frozen at a limit may leave it again
GOOD_PAD = 0.6  # a pad within this fraction of its cone needs no more turning
SETTLED_CLEARANCE = 0.5 * MARGIN  # [m] unless polishing, the IK stops only once every link clears this
CLEARANCE_BONUS = 0.1  # [rad] of pad angle, that a configuration's clearance can earn in its score
CLEARANCE_BONUS_RANGE = 0.01  # [m] clearance at which the bonus is full


def rigid_fit(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (R, t) minimizing sum w_k |R src_k + t - dst_k|^2 (weighted Kabsch, scipy)."""
    from scipy.spatial.transform import Rotation

    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    R = Rotation.align_vectors(dst - cd, src - cs, weights=w)[0].as_matrix()
    return R, cd - R @ cs


@dataclass(frozen=True)
class Fingertip:
    """One fingertip of the grasp.

    Attributes:
        finger: ``thumb``, ``index`` or ``middle``.
        frame: the tip frame's URDF name.
        contact: index of the contact it touches.
        error: distance of the tip frame from its target ``p + r n`` [m].
        pad_angle: angle between the contact direction and the pad axis [rad].
    """

    finger: str
    frame: str
    contact: int
    error: float
    pad_angle: float


@dataclass(frozen=True)
class HandResult:
    """A hand configuration holding the object at its posture, or why there is none.

    Attributes:
        name: the hand's name.
        ok: whether every check passed.
        reason: why not, in words a person can act on, or None.
        tip_radius: fingertip radius [m].
        base_pose: (4, 4) world <- the URDF's root link (the free-flyer placement).
        object_pose: (4, 4) world <- mesh frame.
        joints: {joint name: angle [rad]} for every actuated joint.
        fingertips: the three fingertips.
        min_clearance: smallest distance between a non-fingertip link and the object [m]
            (negative: penetration depth), or None when no IK was tried.
        pregrasp: the pre-grasp posture the wrist was fitted from.
        iterations: IK iterations of the kept solution.
        attempts: assignments tried.
        q: (nq,) the Pinocchio configuration.
        model: the hand model the configuration belongs to (views and checks use it; no
            later stage looks the hand up by name again).
        torques: {joint: torque [N m]} each joint must apply to hold the planned forces
            and the fingers' own weight (:mod:`handpose.hand.torques`), or None before they are known.
        torque_ok: whether every joint stays within its limit (None before).
        finger_clearance: smallest distance between two fingers [m] where it is below the
            planning margin (:meth:`margin_reason`), else None.
    """

    name: str
    ok: bool
    reason: str | None
    tip_radius: float
    base_pose: np.ndarray
    object_pose: np.ndarray
    joints: dict[str, float]
    fingertips: tuple[Fingertip, ...]
    min_clearance: float | None
    pregrasp: str
    iterations: int
    attempts: int
    q: np.ndarray = field(repr=False)
    model: HandModel = field(repr=False, compare=False)
    torques: dict[str, float] | None = None
    torque_ok: bool | None = None
    finger_clearance: float | None = None

    def __post_init__(self) -> None:
        require_finite(
            "hand",
            base_pose=self.base_pose,
            object_pose=self.object_pose,
            joints=list(self.joints.values()),
            min_clearance=self.min_clearance,
            finger_clearance=self.finger_clearance,
            q=self.q,
            torques=None if self.torques is None else list(self.torques.values()),
        )

    @property
    def torque_limits(self) -> dict[str, float]:
        """{joint: limit [N m]} from the hand's description."""
        return dict(self.model.spec.torque_limits)

    @property
    def holds(self) -> bool:
        """Whether the hand realizes the grasp: a valid configuration within the torque limits."""
        return self.ok and self.torque_ok is not False

    def moved(self, object_pose: np.ndarray) -> HandResult:
        """The same grasp with object and hand turned together to a new object placement.

        The fingers keep their joint angles; the wrist moves rigidly with the object, so
        every check of the configuration (errors, pads, clearance) still holds.
        """
        import pinocchio as pin

        T = np.asarray(object_pose, dtype=float) @ np.linalg.inv(np.asarray(self.object_pose))
        base = T @ np.asarray(self.base_pose)
        q = np.array(self.q)
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3(base[:3, :3], base[:3, 3]))
        return dataclasses.replace(self, base_pose=base, object_pose=np.array(object_pose), q=q, torques=None)

    def with_torques(self, torques: dict[str, float], scale_tol: float) -> HandResult:
        """This result with its joint torques and their verdict (a limit is kept to scale_tol)."""
        limits = self.torque_limits
        ok = all(abs(t) <= limits[j] * (1 + scale_tol) for j, t in torques.items())
        reason = self.reason
        if not ok and self.ok:
            j = max(torques, key=lambda name: abs(torques[name]) / limits[name])
            reason = (
                f"joint {j} would have to apply {abs(torques[j]):.3g} N m, over its {limits[j]:.3g} N m "
                "limit: the grasp needs more force than the hand can deliver"
            )
        return dataclasses.replace(self, torques=dict(torques), torque_ok=ok, reason=reason)

    def margin_reason(self) -> str | None:
        """Why a valid configuration is too close to a limit for a plan to keep, or None.

        A solve accepts a configuration whose links clear the object (>= 0), whose fingers do
        not intersect, whose tips are within ``tol.ik_position`` of their targets and whose
        contacts are within the pad cone. A plan keeps a grasp only when it holds with
        margins (:mod:`handpose.tolerances`): links at least ``tol.plan_clearance`` tip
        radii from the object and from the other fingers, tip errors ``tol.plan_reach``
        below the limit, contacts ``tol.plan_pad`` inside the cone. Re-solving a planned
        grasp from its contacts rounded or perturbed (1e-9) then gives the same verdict.
        """
        if not self.ok:
            return self.reason
        clear = tol.plan_clearance * self.tip_radius
        if self.min_clearance is not None and self.min_clearance < clear:
            found, limit = distinct(self.min_clearance * 1000, clear * 1000)
            return f"a link is {found} mm from the object, less than the planning margin {limit} mm"
        if self.finger_clearance is not None and self.finger_clearance < clear:
            found, limit = distinct(self.finger_clearance * 1000, clear * 1000)
            return f"two fingers are {found} mm apart, less than the planning margin {limit} mm"
        reach = tol.ik_position - tol.plan_reach
        worst = max((f.error for f in self.fingertips), default=0.0)
        if worst > reach:
            found, limit = distinct(worst * 1000, reach * 1000)
            return f"a fingertip is {found} mm from its contact, more than the planning limit {limit} mm"
        cone = self.model.spec.pad_cone - tol.plan_pad
        pad = max((f.pad_angle for f in self.fingertips), default=0.0)
        if pad > cone:
            found, limit = distinct(math.degrees(pad), math.degrees(cone))
            return f"a contact is {found} deg off its pad's axis, more than the planning limit {limit} deg"
        return None

    @property
    def contact_fingers(self) -> dict[int, Fingertip]:
        """{contact index: the fingertip on it}."""
        return {f.contact: f for f in self.fingertips}

    def summary_lines(self) -> list[str]:
        """Return the lines the CLI summary shows for the hand."""
        head = "ok" if self.holds else f"FAILED: {self.reason}"
        lines = [f"hand      {self.name}: {head}"]
        for f in self.fingertips:
            lines.append(
                f"  {f.finger:<7} -> contact {f.contact + 1}: error {f.error * 1000:.2e} mm, "
                f"pad {math.degrees(f.pad_angle):.1f} deg off its axis"
            )
        if self.min_clearance is not None:
            lines.append(f"  smallest clearance of the other links: {self.min_clearance * 1000:.2f} mm")
        torques = self.torques
        if torques is not None:
            limits = self.torque_limits
            j = max(torques, key=lambda name: abs(torques[name]) / limits[name])
            lines.append(
                f"  largest joint torque: {j} {abs(torques[j]):.3f} N m "
                f"({abs(torques[j]) / limits[j] * 100:.0f} % of its limit)"
            )
        return lines


@dataclass(frozen=True)
class Check:
    """The exact checks of one hand configuration.

    Attributes:
        errors: (3,) fingertip position errors [m].
        pad_angles: (3,) angle of each contact direction from its pad axis [rad].
        pad_ok: (3,) whether each contact is on its pad (within the cone, on the dome).
        clearance: the links' clearance from the object and the fingers' collisions.
    """

    errors: np.ndarray
    pad_angles: np.ndarray
    pad_ok: np.ndarray
    clearance: Clearance

    @property
    def valid(self) -> bool:
        """Whether the configuration passes every check."""
        return bool(
            (self.errors < tol.ik_position).all()
            and self.pad_ok.all()
            and self.clearance.distance >= 0
            and not self.clearance.collisions
        )


@dataclass
class _Attempt:
    q: np.ndarray
    order: tuple[int, int, int]
    pregrasp: str
    iterations: int
    check: Check

    @property
    def score(self) -> float:
        """Lower is better: the worst pad angle, with a bonus for clearance up to 1 cm."""
        clear = min(self.check.clearance.distance, CLEARANCE_BONUS_RANGE)
        bonus = CLEARANCE_BONUS * clear / CLEARANCE_BONUS_RANGE
        return float(self.check.pad_angles.max()) - bonus


class GraspIK:
    """Fingertip IK for one hand, reusable across grasps."""

    def __init__(self, hand: HandModel):
        self.hand = hand
        self.data = hand.model.createData()
        spec = hand.spec
        self.r = spec.tip_radius
        self.frame_names = [spec.fingers[f].frame for f in GRASP_FINGERS]
        self.rest_rows = np.eye(hand.nv)[hand.rest_mask_v]
        self.pregrasps = hand.pregrasp_configurations()
        self.pad_cos_good = math.cos(GOOD_PAD * spec.pad_cone)

    def impossible(self, targets: np.ndarray) -> str | None:
        """Why tip centres (thumb, index, middle) cannot be reached by any posture, or None.

        Index and middle tips closer than two radii would overlap; a thumb farther from the
        other tips than the hand's kinematic chains are long cannot reach.
        """
        gap = float(np.linalg.norm(targets[1] - targets[2]))
        if gap < 2 * self.r:
            return (
                f"the index and middle contacts are too close: the fingertip centres would be "
                f"{gap * 1000:.1f} mm apart, less than two fingertip radii ({2 * self.r * 1000:.0f} mm)"
            )
        reach = float(max(np.linalg.norm(targets[1] - targets[0]), np.linalg.norm(targets[2] - targets[0])))
        if reach > self.span:
            return (
                f"the contacts are too far apart for the hand: the thumb would have to be "
                f"{reach * 1000:.0f} mm from the other fingertips; its fingers are not long enough "
                f"for more than {self.span * 1000:.0f} mm"
            )
        return None

    @functools.cached_property
    def span(self) -> float:
        """An upper bound of the thumb-to-index and thumb-to-middle tip distance [m]."""
        return chain_span(self.hand)

    def fit_wrist(
        self, q_pre: np.ndarray, targets: np.ndarray, inward: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """Place the wrist so the pre-grasp's tips and pads best fit the targets.

        Returns the configuration and the fit's RMS residual [m].
        """
        import pinocchio as pin

        hand = self.hand
        q = q_pre.copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        hand.forward(self.data, q)
        P, R = hand.grasp_tips(self.data)
        pads = np.einsum("kij,j->ki", R, hand.spec.pad_axis)
        src = np.vstack([P, P + PAD_FIT_LENGTH * pads])
        dst = np.vstack([targets, targets + PAD_FIT_LENGTH * inward])
        w = np.array([1.0, 1.0, 1.0, PAD_FIT_WEIGHT, PAD_FIT_WEIGHT, PAD_FIT_WEIGHT])
        Rw, tw = rigid_fit(src, dst, w)
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3(Rw, tw))
        res = src @ Rw.T + tw - dst
        return q, float(np.sqrt((w[:, None] * res**2).sum() / w.sum()))

    def solve_order(
        self,
        world: PlacedObject,
        targets: np.ndarray,
        inward: np.ndarray,
        pregrasp: tuple[str, np.ndarray],
        max_iterations: int = MAX_ITERATIONS,
    ) -> tuple[np.ndarray, int]:
        """Prioritized damped least squares from the fitted wrist; returns (q, iterations).

        Level 1 reaches the targets; level 2 keeps the hand's body out of the object and the
        index and middle tips apart (rows weighted smoothly by how far inside the margin
        they are, so the active set does not chatter); level 3 turns the pads towards the
        contacts and the idle fingers towards their rest posture. When the targets are
        reached and the lower levels stall, the targets are polished alone.
        """
        import pinocchio as pin

        hand, data = self.hand, self.data
        model = hand.model
        q, _ = self.fit_wrist(pregrasp[1], targets, inward)
        pad_axis = hand.spec.pad_axis
        clearance = ClearanceRows(hand, world, self.r)
        it = 0
        polish = False
        last = math.inf
        frozen = np.zeros(hand.nv, dtype=bool)
        for it in range(1, max_iterations + 1):
            hand.forward(data, q)
            P, R = hand.grasp_tips(data)
            J = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in hand.grasp_frames]
            err_pos = targets - P
            pads = np.einsum("kij,j->ki", R, pad_axis)
            qv = hand.joint_values(q)
            A2, e2, worst = clearance.rows(data, P, J, it)
            pos_err = float(np.abs(err_pos).max())
            e3 = np.concatenate([(inward - pads).ravel(), (hand.rest_v - qv)[hand.rest_mask_v]])
            secondary = float(np.linalg.norm(e3))
            if pos_err < tol.ik_converged and (polish or worst >= SETTLED_CLEARANCE):
                break
            if it >= ABORT_AFTER and pos_err > tol.ik_abort:
                break  # hopeless from this start: leave it to the other assignments
            if not polish and pos_err < tol.ik_polish:
                # the pads are good enough (well inside their cone) or no longer improve
                pad_cos = np.einsum("ki,ki->k", pads, inward)
                polish = bool((pad_cos > self.pad_cos_good).all()) or abs(last - secondary) < tol.ik_stall
            last = secondary
            levels = [
                Level(np.vstack([Jk[:3] for Jk in J]), err_pos.ravel(), DAMPING),
                Level(A2, e2, CLEARANCE_DAMPING),
            ]
            if not polish:
                A3 = np.vstack([*(-skew(pads[k]) @ J[k][3:] for k in range(3)), self.rest_rows])
                levels.append(Level(A3, e3, SECONDARY_DAMPING, SECONDARY_GAIN))
            if it % UNFREEZE_EVERY == 0:
                frozen[:] = False  # let joints leave their limits again
            dq = prioritized_step(levels, qv, hand.lower_v, hand.upper_v, frozen, MAX_STEP)
            q = hand.clip(pin.integrate(model, q, dq))
        return q, it

    def check(self, q: np.ndarray, world: PlacedObject, targets: np.ndarray, inward: np.ndarray) -> Check:
        """Exact checks: errors, pad angles, pad validity, clearance, finger collisions."""
        hand = self.hand
        hand.forward(self.data, q)
        P, R = hand.grasp_tips(self.data)
        errors = np.linalg.norm(P - targets, axis=1)
        spec = hand.spec
        local = np.einsum("kji,kj->ki", R, inward)  # contact direction in each tip frame
        pad_angles = np.arccos(np.clip(local @ spec.pad_axis, -1, 1))
        pad_ok = (pad_angles <= spec.pad_cone) & (local @ spec.dome_axis >= -tol.pad)
        near = tol.plan_clearance * self.r  # finger gaps matter up to the planning margin
        return Check(errors, pad_angles, pad_ok, measure(hand, self.data, world, near))


def chain_span(hand: HandModel) -> float:
    """An upper bound of the thumb-to-index and thumb-to-middle tip distance [m].

    The lengths of the two kinematic chains from the thumb tip to the root and from the
    root to the other tip, added: no posture can put the tips farther apart.
    """
    model = hand.model

    def chain(frame_id: int) -> float:
        f = model.frames[frame_id]
        length = float(np.linalg.norm(f.placement.translation))
        j = f.parentJoint
        while j > 1:  # up to the free-flyer
            length += float(np.linalg.norm(model.jointPlacements[j].translation))
            j = model.parents[j]
        return length

    thumb, index, middle = hand.grasp_frames
    return chain(thumb) + max(chain(index), chain(middle))


def thumb_first_orders(normals: np.ndarray, points: np.ndarray) -> list[tuple[int, int, int]]:
    """Return the six finger assignments (thumb, index, middle), best first.

    The thumb takes the contact whose normal opposes the others' most; index and middle are
    tried both ways before the rest. Scores within ``tol.opposition_tie`` tie (a box held
    across two faces and on a third: the two opposing faces score alike), and ties go to the
    higher contact index, so that rounding never decides which finger is the thumb.
    """
    n = len(points)
    score = []
    for k in range(n):
        others = [i for i in range(n) if i != k]
        score.append(-float(normals[k] @ normals[others].mean(axis=0)))
    thumbs: list[int] = []
    group: list[int] = []  # contacts tied with the group's best
    for k in sorted(range(n), key=lambda i: -score[i]):
        if group and score[group[0]] - score[k] > tol.opposition_tie:
            thumbs += sorted(group, reverse=True)
            group = []
        group.append(k)
    thumbs += sorted(group, reverse=True)
    orders = []
    for k in thumbs:
        others = [i for i in range(n) if i != k]
        for first, second in itertools.permutations(others):  # the three contacts of a grasp
            orders.append((k, first, second))
    return orders


def solve_hand(
    hand: HandModel,
    obj: RigidObject,
    contacts: ContactSet,
    pose: np.ndarray,
    *,
    solver: GraspIK | None = None,
) -> HandResult:
    """Find a hand configuration with the thumb, index and middle fingertips on the contacts.

    Args:
        hand: the hand model.
        obj: the object (its hull is what the fingers touch).
        contacts: exactly three contacts.
        pose: (4, 4) world <- mesh placement of the object at its posture
            (:attr:`handpose.core.posture.PostureResult.object_pose`).
        solver: a :class:`GraspIK` to reuse (built from ``hand`` if None).

    Returns:
        The result; ``ok`` is False with a reason when no valid configuration was found
        (the configuration is then the best attempt, for inspection).
    """
    ik = solver or GraspIK(hand)
    r = hand.spec.tip_radius
    pose = np.asarray(pose, dtype=float)
    R, t = pose[:3, :3], pose[:3, 3]
    n_world = np.asarray(contacts.normals) @ R.T
    p_world = np.asarray(contacts.positions) @ R.T + t
    if len(contacts) != 3:
        return _failure(ik, pose, f"the hand holds with 3 fingertips; got {len(contacts)} contacts")
    world = PlacedObject(obj, pose)
    centres = p_world + r * n_world  # where the tip frames must be

    best: _Attempt | None = None
    skipped: list[str] = []  # why assignments were not tried
    preferred_skipped: str | None = None  # why the thumb-opposing assignment was not
    attempts = 0
    budget = TOTAL_ITERATIONS
    # mesh-frame normals: the same for any posture (world-frame ones carry its rounding)
    orders = thumb_first_orders(np.asarray(contacts.normals), np.asarray(contacts.positions))
    for block in (orders[:2], orders[2:]):
        for order in block:
            why = ik.impossible(centres[list(order)])
            if why:
                skipped.append(why)
                if order == orders[0]:
                    preferred_skipped = why
                continue
            if budget < MIN_ITERATIONS:
                break
            attempts += 1
            idx = list(order)
            targets, inward = centres[idx], -n_world[idx]
            pre = min(ik.pregrasps, key=lambda p: ik.fit_wrist(p[1], targets, inward)[1])
            q, iters = ik.solve_order(world, targets, inward, pre, min(MAX_ITERATIONS, budget))
            budget -= iters
            att = _Attempt(q, order, pre[0], iters, ik.check(q, world, targets, inward))
            if best is None or (att.check.valid, -att.score) > (best.check.valid, -best.score):
                best = att
        if best is not None and best.check.valid:
            break
    if best is None:
        return _failure(ik, pose, skipped[0])
    import pinocchio as pin

    reason = None
    if not best.check.valid:
        reason = preferred_skipped or _reason(best)
    return HandResult(
        name=hand.spec.name,
        ok=best.check.valid,
        reason=reason,
        tip_radius=r,
        base_pose=pin.XYZQUATToSE3(best.q[:7]).homogeneous,
        object_pose=pose,
        joints=hand.joints_of(best.q),
        fingertips=tuple(
            Fingertip(
                GRASP_FINGERS[k],
                ik.frame_names[k],
                int(best.order[k]),
                float(best.check.errors[k]),
                float(best.check.pad_angles[k]),
            )
            for k in range(3)
        ),
        min_clearance=best.check.clearance.distance,
        finger_clearance=best.check.clearance.finger_distance,
        pregrasp=best.pregrasp,
        iterations=best.iterations,
        attempts=attempts,
        q=best.q,
        model=hand,
    )


def _reason(att: _Attempt) -> str:
    """Why the best attempt is not valid, in words a person can act on."""
    c = att.check
    if (c.errors >= tol.ik_position).any():
        k = int(np.argmax(c.errors))
        error, limit = distinct(float(c.errors[k]) * 1000, tol.ik_position * 1000)
        return (
            f"the fingertips cannot reach the contacts: the {GRASP_FINGERS[k]} tip stays {error} mm from "
            f"contact {att.order[k] + 1}, more than the {limit} mm allowed"
        )
    if not c.pad_ok.all():
        k = int(np.argmax(c.pad_angles))
        return f"contact {att.order[k] + 1} cannot be touched with a fingertip pad"
    if c.clearance.collisions:
        return f"the fingers collide ({c.clearance.collisions[0]})"
    return (
        f"the hand's {c.clearance.closest_link} would enter the object by "
        f"{-c.clearance.distance * 1000:.2g} mm"
    )


def _failure(ik: GraspIK, object_pose: np.ndarray, reason: str) -> HandResult:
    """A result for a request no IK was tried on: the first pre-grasp, at the origin."""
    hand = ik.hand
    name, q = ik.pregrasps[0]
    return HandResult(
        name=hand.spec.name,
        ok=False,
        reason=reason,
        tip_radius=hand.spec.tip_radius,
        base_pose=np.eye(4),
        object_pose=object_pose,
        joints=hand.joints_of(q),
        fingertips=(),
        min_clearance=None,
        pregrasp=name,
        iterations=0,
        attempts=0,
        q=q,
        model=hand,
    )
