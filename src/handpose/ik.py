"""Grasp inverse kinematics: put the thumb, index and middle fingertips on the contacts.

The object is held at its posture in the world (gravity -Z, COM at the world origin); the
hand's wrist is free (a free-flyer root). For each assignment of fingers to contacts:

1. the wrist is fitted from a pre-grasp posture: a weighted best-fit rigid transform of its
   fingertip centres onto the targets ``p_i + r n_i`` and of its pads onto ``-n_i``;
2. prioritized damped least squares moves all joints (the wrist with ``pin.integrate``):
   (1) reach the targets, (2) keep the links out of the object (fcl signed distances between
   each link's convex hull and the object's hull, one witness row per link), (3) turn the
   pads towards the contacts and the idle fingers towards their rest posture. Joints at a
   limit that a step would push further out are frozen, so limits hold exactly;
3. the result is checked exactly: position errors, limits, pads facing the contacts, and the
   clearance of every non-fingertip link from the object with python-fcl on the visual meshes.

The thumb takes the contact that opposes the other two; index and middle are tried both
ways, then the other assignments if neither works; the best valid one is kept.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._lsq import prioritized_step
from .contacts import ContactSet
from .grasp import skew
from .hand import GRASP_FINGERS, HandModel
from .posture import object_pose

POSITION_TOL = 1e-4  # [m] largest fingertip error of a valid grasp (0.1 mm)
CONVERGED = 1e-7  # [m] the IK's own stopping threshold
MARGIN = 0.002  # [m] clearance the IK keeps between the links' hulls and the object
PAD_FIT_LENGTH = 0.03  # [m] lever arm that weighs pad directions in the wrist fit
MAX_ITERATIONS = 100  # per finger assignment
TOTAL_ITERATIONS = 130  # for all assignments of one grasp (bounds the time of a failure)
MIN_ITERATIONS = 20  # an assignment is not started with fewer iterations left
ABORT_AFTER = 30  # iterations after which a start still ABORT_ERROR away is given up
ABORT_ERROR = 0.001  # [m]
FAR = 4 * MARGIN  # [m] a link this far from the object is measured only every RECHECK_FAR steps
RECHECK_FAR = 4
IK_PLANES = 160  # facet planes of the object's quick signed-distance proxy
DAMPING = 0.0  # [m^2] of the level-1 least squares (undamped: MAX_STEP bounds its steps)
MAX_STEP = 0.1  # [rad or m] largest change of one coordinate per iteration
SECONDARY_GAIN = 0.3  # fraction of the level-3 (pads, rest posture) step taken per iteration
SECONDARY_DAMPING = 1e-2  # of the pad / rest-posture level
CLEARANCE_DAMPING = 1e-5  # of the clearance level
STALL = 1e-4  # change of the pad / rest error per iteration below which it has stalled


def rigid_fit(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (R, t) minimizing sum w_k |R src_k + t - dst_k|^2 (weighted Kabsch)."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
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
            (negative: penetration depth; NaN, null in JSON, when no IK was tried).
        pregrasp: the pre-grasp posture the wrist was fitted from.
        iterations: IK iterations of the kept solution.
        attempts: assignments tried.
        q: (nq,) the Pinocchio configuration.
    """

    name: str
    ok: bool
    reason: str | None
    tip_radius: float
    base_pose: np.ndarray
    object_pose: np.ndarray
    joints: dict[str, float]
    fingertips: tuple[Fingertip, ...]
    min_clearance: float
    pregrasp: str
    iterations: int
    attempts: int
    q: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON ``hand`` object."""
        return {
            "name": self.name,
            "ok": self.ok,
            "reason": self.reason,
            "tip_radius": self.tip_radius,
            "base_pose": np.asarray(self.base_pose).tolist(),
            "object_pose": np.asarray(self.object_pose).tolist(),
            "joints": dict(self.joints),
            "fingertips": [
                {
                    "finger": f.finger,
                    "frame": f.frame,
                    "contact": f.contact,
                    "error": f.error,
                    "pad_angle": f.pad_angle,
                }
                for f in self.fingertips
            ],
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "pregrasp": self.pregrasp,
            "iterations": self.iterations,
        }

    def summary_lines(self) -> list[str]:
        """Return the lines the CLI summary shows for the hand."""
        head = "ok" if self.ok else f"FAILED: {self.reason}"
        lines = [f"hand      {self.name}: {head}"]
        for f in self.fingertips:
            lines.append(
                f"  {f.finger:<7} -> contact {f.contact + 1}: error {f.error * 1000:.2e} mm, "
                f"pad {math.degrees(f.pad_angle):.1f} deg off its axis"
            )
        if math.isfinite(self.min_clearance):
            lines.append(f"  smallest clearance of the other links: {self.min_clearance * 1000:.2f} mm")
        return lines


@dataclass(frozen=True)
class Check:
    """The exact checks of one hand configuration.

    Attributes:
        errors: (3,) fingertip position errors [m].
        pad_angles: (3,) angle of each contact direction from its pad axis [rad].
        pad_ok: (3,) whether each contact is on its pad (within the cone, on the dome).
        clearance: smallest distance of a non-fingertip link from the object [m]
            (negative: penetration depth).
        closest_link: the link at that distance.
        collisions: pairs of links of different fingers that intersect.
    """

    errors: np.ndarray
    pad_angles: np.ndarray
    pad_ok: np.ndarray
    clearance: float
    closest_link: str
    collisions: list[str]

    @property
    def valid(self) -> bool:
        """Whether the configuration passes every check."""
        return bool(
            (self.errors < POSITION_TOL).all()
            and self.pad_ok.all()
            and self.clearance >= 0
            and not self.collisions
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
        return float(self.check.pad_angles.max()) - 0.1 * min(self.check.clearance, 0.01) / 0.01


class _World:
    """The object in the world: facet planes for fast signed distances, fcl for exact ones."""

    def __init__(self, hull: Any, object_pose: np.ndarray):
        import fcl

        R, t = object_pose[:3, :3], object_pose[:3, 3]
        self.vertices = np.asarray(hull.vertices) @ R.T + t
        self.faces = np.asarray(hull.faces)
        normals = np.asarray(hull.face_normals) @ R.T
        offsets = np.einsum("ij,ij->i", normals, self.vertices[self.faces[:, 0]])
        # coplanar facets share a plane: keep one of each
        key = np.round(np.column_stack([normals, offsets / max(1e-12, np.abs(offsets).max())]), 9)
        _, keep = np.unique(key, axis=0, return_index=True)
        self.normals, self.offsets = normals[keep], offsets[keep]
        # the IK's fast proxy: a well-spread subset of the planes. Their intersection
        # contains the hull, so its signed distance never exceeds the true one (safe side)
        pick = _spread(self.normals, IK_PLANES)
        self.ik_normals, self.ik_offsets = self.normals[pick], self.offsets[pick]
        self.centre = self.vertices.mean(axis=0)
        self.radius = float(np.linalg.norm(self.vertices - self.centre, axis=1).max())
        model = fcl.BVHModel()
        model.beginModel(len(self.vertices), len(self.faces))
        model.addSubModel(self.vertices, self.faces)
        model.endModel()
        self.fcl_object = fcl.CollisionObject(model, fcl.Transform())
        self.fcl_convex = fcl.CollisionObject(fcl_convex(self.vertices, self.faces), fcl.Transform())

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (d, plane) with d = max over facet planes of n.x - c: exact inside, <= outside."""
        s = points @ self.normals.T - self.offsets
        j = np.argmax(s, axis=1)
        return s[np.arange(len(points)), j], j

    def depth(self, points: np.ndarray) -> float:
        """Return how deep the deepest point lies inside the hull [m] (at least 1 nm).

        Points the plane subset already puts outside are outside; the rest are measured
        against every facet plane (exact inside a convex hull).
        """
        maybe = points[self.proxy_distance(points)[0] < 0]
        if len(maybe) == 0:
            return 1e-9
        return max(1e-9, -float(self.signed_distance(maybe)[0].min()))

    def proxy_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like signed_distance on the IK's plane subset (never above the true value)."""
        s = points @ self.ik_normals.T - self.ik_offsets
        j = np.argmax(s, axis=1)
        return s[np.arange(len(points)), j], j


def fcl_convex(vertices: np.ndarray, faces: np.ndarray) -> Any:
    """An fcl.Convex for a convex triangle mesh (fast GJK / EPA signed distances)."""
    import fcl

    flat = np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
    return fcl.Convex(np.asarray(vertices, dtype=float), len(faces), flat)


def _spread(normals: np.ndarray, k: int) -> np.ndarray:
    """Indices of at most k directions spread over the sphere (farthest-point order)."""
    if len(normals) <= k:
        return np.arange(len(normals))
    chosen = [0]
    d = 1.0 - normals @ normals[0]
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, 1.0 - normals @ normals[i])
    return np.array(chosen)


class GraspIK:
    """Fingertip IK for one hand, reusable across grasps."""

    def __init__(self, hand: HandModel):
        import fcl

        self.hand = hand
        self.model = hand.model
        self.data = hand.model.createData()
        spec = hand.spec
        self.r = spec.tip_radius
        self.frames = [hand.tip_frames[f] for f in GRASP_FINGERS]
        self.frame_names = [spec.fingers[f].frame for f in GRASP_FINGERS]
        # the idle fingers' rest posture, as rows of the lowest level
        self.rest = np.zeros(hand.nv)
        self.rest_mask = np.zeros(hand.nv, dtype=bool)
        for f in spec.idle.values():
            for j, a in zip(f.joints, f.posture or ()):
                self.rest[hand.idx_v[j]] = a
                self.rest_mask[hand.idx_v[j]] = True
        self.rest_rows = np.eye(hand.nv)[self.rest_mask]
        self.v_of_q_v = np.array([hand.idx_v[j] for j in hand.actuated])
        self.v_of_q_q = np.array([hand.idx_q[j] for j in hand.actuated])
        self.lower_v = np.full(hand.nv, -np.inf)
        self.upper_v = np.full(hand.nv, np.inf)
        self.lower_v[self.v_of_q_v] = hand.lower[self.v_of_q_q]
        self.upper_v[self.v_of_q_v] = hand.upper[self.v_of_q_q]
        self.pregrasps = [
            (name, hand.clip(hand.set_joints(hand.neutral(), {**self._idle_joints(), **joints})))
            for name, joints in spec.pregrasps
        ]
        self.pad_cos_good = math.cos(0.6 * spec.pad_cone)
        # every visual mesh twice: its convex hull as an fcl.Convex (fast signed distances,
        # for the IK and as a bound in the check) and the mesh itself as a BVH (exact check)
        self.hull_fcl = [
            fcl.CollisionObject(fcl_convex(g.hull_vertices, g.hull_faces), fcl.Transform())
            for g in hand.geometry
        ]
        self.fcl_links = []
        for g in hand.geometry:
            m = fcl.BVHModel()
            m.beginModel(len(g.vertices), len(g.faces))
            m.addSubModel(g.vertices, g.faces)
            m.endModel()
            self.fcl_links.append((g, m))
        self.geo_centre = [0.5 * (g.vertices.min(axis=0) + g.vertices.max(axis=0)) for g in hand.geometry]
        self.geo_radius = np.array(
            [np.linalg.norm(g.vertices - c, axis=1).max() for g, c in zip(hand.geometry, self.geo_centre)]
        )
        # the body (links that must not touch the object) and a bound of each link's reach
        # from its joint's origin, to skip links far from the object cheaply
        body = [k for k, g in enumerate(hand.geometry) if not g.fingertip]
        self.body = [hand.geometry[k] for k in body]
        self.body_fcl = [self.hull_fcl[k] for k in body]
        self.body_reach = []
        for g in self.body:
            local = g.hull_vertices @ g.placement[:3, :3].T + g.placement[:3, 3]
            self.body_reach.append(float(np.linalg.norm(local, axis=1).max()))
        self.distance_request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)

    def _idle_joints(self) -> dict[str, float]:
        out = {}
        for f in self.hand.spec.idle.values():
            out.update(dict(zip(f.joints, f.posture or ())))
        return out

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
        """An upper bound of the thumb-to-index and thumb-to-middle tip distance [m].

        The lengths of the two kinematic chains from the thumb tip to the root and from the
        root to the other tip, added: no posture can put the tips farther apart.
        """
        model = self.model

        def chain(frame_id: int) -> float:
            f = model.frames[frame_id]
            length = float(np.linalg.norm(f.placement.translation))
            j = f.parentJoint
            while j > 1:  # up to the free-flyer
                length += float(np.linalg.norm(model.jointPlacements[j].translation))
                j = model.parents[j]
            return length

        thumb = chain(self.frames[0])
        return thumb + max(chain(self.frames[1]), chain(self.frames[2]))

    # ---- kinematics helpers ----
    def _fk(self, q: np.ndarray) -> None:
        import pinocchio as pin

        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def _tips(self) -> tuple[np.ndarray, np.ndarray]:
        """Tip positions (3, 3) and rotations (3, 3, 3) after _fk."""
        P = np.array([self.data.oMf[f].translation for f in self.frames])
        R = np.array([self.data.oMf[f].rotation for f in self.frames])
        return P, R

    def _joint_values(self, q: np.ndarray) -> np.ndarray:
        """Joint angles laid out like a velocity vector (zeros for the free-flyer)."""
        qv = np.zeros(self.hand.nv)
        qv[self.v_of_q_v] = q[self.v_of_q_q]
        return qv

    # ---- the pieces of one solve ----
    def fit_wrist(
        self, q_pre: np.ndarray, targets: np.ndarray, inward: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """Place the wrist so the pre-grasp's tips and pads best fit the targets.

        Returns the configuration and the fit's RMS residual [m].
        """
        import pinocchio as pin

        q = q_pre.copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        self._fk(q)
        P, R = self._tips()
        pads = np.einsum("kij,j->ki", R, self.hand.spec.pad_axis)
        L = PAD_FIT_LENGTH
        src = np.vstack([P, P + L * pads])
        dst = np.vstack([targets, targets + L * inward])
        w = np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])
        Rw, tw = rigid_fit(src, dst, w)
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3(Rw, tw))
        res = src @ Rw.T + tw - dst
        return q, float(np.sqrt((w[:, None] * res**2).sum() / w.sum()))

    def solve_order(
        self,
        world: _World,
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

        model, data = self.model, self.data
        hand = self.hand
        q, _ = self.fit_wrist(pregrasp[1], targets, inward)
        pad_axis = hand.spec.pad_axis
        empty = np.zeros((0, hand.nv))
        it = 0
        polish = False
        last = math.inf
        frozen = np.zeros(hand.nv, dtype=bool)
        recent = np.full((len(self.body), 2), -np.inf)
        for it in range(1, max_iterations + 1):
            self._fk(q)
            P, R = self._tips()
            J = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in self.frames]
            err_pos = targets - P
            A1 = np.vstack([Jk[:3] for Jk in J])
            e1 = err_pos.ravel()
            pads = np.einsum("kij,j->ki", R, pad_axis)
            A3 = np.vstack([*(-skew(pads[k]) @ J[k][3:] for k in range(3)), self.rest_rows])
            qv = self._joint_values(q)
            e3 = np.concatenate([(inward - pads).ravel(), (self.rest - qv)[self.rest_mask]])
            rows2, errs2, worst = self._clearance_rows(world, P, J, recent, it)
            pos_err = float(np.abs(err_pos).max())
            secondary = float(np.linalg.norm(e3))
            if pos_err < CONVERGED and (polish or worst >= 0.5 * MARGIN):
                break
            if it >= ABORT_AFTER and pos_err > ABORT_ERROR:
                break  # hopeless from this start: leave it to the other assignments
            if not polish and pos_err < 1e-4:
                # the pads are good enough (well inside their cone) or no longer improve
                pad_cos = np.einsum("ki,ki->k", pads, inward)
                polish = bool((pad_cos > self.pad_cos_good).all()) or abs(last - secondary) < STALL
            last = secondary
            A2 = np.vstack(rows2) if rows2 else empty
            e2 = np.array(errs2, dtype=float)
            if polish:
                A3, e3 = empty, np.zeros(0)
            if it % 8 == 0:
                frozen[:] = False  # let joints leave their limits again
            dq = prioritized_step(
                np.ascontiguousarray(A1),
                e1,
                np.ascontiguousarray(A2),
                e2,
                np.ascontiguousarray(A3),
                e3,
                DAMPING,
                CLEARANCE_DAMPING,
                SECONDARY_DAMPING,
                SECONDARY_GAIN,
                qv,
                self.lower_v,
                self.upper_v,
                frozen,
                MAX_STEP,
            )
            q = hand.clip(pin.integrate(model, q, dq))
        return q, it

    def _clearance_rows(
        self, world: _World, P: np.ndarray, J: list[np.ndarray], recent: np.ndarray, it: int
    ) -> tuple[list[np.ndarray], list[float], float]:
        """Rows pushing the hand's links out of the object's margin; the smallest distance.

        For each link whose bounding sphere comes near the object, the signed distance
        between the link's convex hull and the object's (fcl GJK / EPA) and its witness
        points give one row, weighted smoothly from 0 at the margin to 1 at contact. A link
        found far away (``recent``: its distance and the iteration it was measured, updated
        in place) is measured again only every few iterations.
        """
        import fcl
        import pinocchio as pin

        model, data = self.model, self.data
        rows: list[np.ndarray] = []
        errs: list[float] = []
        worst = math.inf
        reach = world.radius + MARGIN
        for k, g in enumerate(self.body):
            M = data.oMi[g.joint]
            tm = M.translation
            c = tm - world.centre  # the link lies within body_reach of its joint's origin
            if c @ c > (reach + self.body_reach[k]) ** 2:
                continue
            if recent[k, 0] > FAR and it - recent[k, 1] < RECHECK_FAR:
                worst = min(worst, recent[k, 0])
                continue
            T = M.homogeneous @ g.placement
            obj = self.body_fcl[k]
            obj.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
            res = fcl.DistanceResult()
            d = fcl.distance(obj, world.fcl_convex, self.distance_request, res)
            recent[k] = d, it
            worst = min(worst, d)
            if d >= MARGIN:
                continue
            p_link, p_obj = (np.asarray(x) for x in res.nearest_points)
            gap = p_link - p_obj if d > 0 else p_obj - p_link
            size = math.sqrt(gap @ gap)
            if size < 1e-12:  # touching exactly: push along the nearest facet's normal
                n = world.ik_normals[world.proxy_distance(p_link[None])[1][0]]
            else:
                n = gap / size
            Jj = pin.getJointJacobian(model, data, g.joint, pin.LOCAL_WORLD_ALIGNED)
            a = p_link - tm
            arm = np.array([n[1] * a[2] - n[2] * a[1], n[2] * a[0] - n[0] * a[2], n[0] * a[1] - n[1] * a[0]])
            w = min(1.0, (MARGIN - d) / MARGIN)
            rows.append(w * (n @ Jj[:3] - arm @ Jj[3:]))  # n . (v + w x (p - o))
            errs.append(w * (MARGIN - d))
        # index and middle tips must not overlap
        d_im = P[1] - P[2]
        dist = float(np.linalg.norm(d_im))
        gap = 2 * self.r + MARGIN
        if dist < gap:
            u = d_im / max(dist, 1e-12)
            w = min(1.0, (gap - dist) / MARGIN)
            rows.append(w * (u @ (J[1][:3] - J[2][:3])))
            errs.append(w * (gap - dist))
        return rows, errs, worst

    def check(self, q: np.ndarray, world: _World, targets: np.ndarray, inward: np.ndarray) -> Check:
        """Exact checks: errors, pad angles, pad validity, clearance, finger collisions.

        Clearance is python-fcl's exact distance between each non-fingertip visual mesh and
        the hull, taken in order of a cheap lower bound (bounding sphere against the hull's
        planes) until no remaining link can be closer. A mesh that intersects the hull gets
        minus its penetration depth (its deepest vertex or face centre inside the hull, at
        least 1 nm). Finger collisions are fcl collisions between visual meshes of different
        fingers whose bounding spheres overlap.
        """
        import fcl

        self._fk(q)
        P, R = self._tips()
        errors = np.linalg.norm(P - targets, axis=1)
        spec = self.hand.spec
        local = np.einsum("kji,kj->ki", R, inward)  # contact direction in each tip frame
        pad_angles = np.arccos(np.clip(local @ spec.pad_axis, -1, 1))
        pad_ok = (pad_angles <= spec.pad_cone) & (local @ spec.dome_axis >= -1e-9)
        placements = [self.data.oMi[g.joint].homogeneous @ g.placement for g, _ in self.fcl_links]
        centres = np.array([M[:3, :3] @ c + M[:3, 3] for M, c in zip(placements, self.geo_centre)])

        def placed(k: int) -> Any:
            M = placements[k]
            return fcl.CollisionObject(self.fcl_links[k][1], fcl.Transform(M[:3, :3], M[:3, 3]))

        # convex hulls first: their distance is a lower bound of the meshes' distance
        hulls = []
        for k, M in enumerate(placements):
            obj = self.hull_fcl[k]
            obj.setTransform(fcl.Transform(M[:3, :3], M[:3, 3]))
            hulls.append(obj)
        body = [k for k, (g, _) in enumerate(self.fcl_links) if not g.fingertip]
        lower = {
            k: fcl.distance(hulls[k], world.fcl_convex, fcl.DistanceRequest(), fcl.DistanceResult())
            for k in body
        }
        clearance = math.inf
        closest = ""
        for k in sorted(body, key=lower.get):
            if lower[k] >= clearance:
                break
            g = self.fcl_links[k][0]
            d = fcl.distance(placed(k), world.fcl_object, fcl.DistanceRequest(), fcl.DistanceResult())
            if d <= 0:
                d = -world.depth(g.probes @ placements[k][:3, :3].T + placements[k][:3, 3])
            if d < clearance:
                clearance, closest = d, g.link
        collisions = []
        fingers = [g.finger for g, _ in self.fcl_links]
        for i, j in itertools.combinations(range(len(self.fcl_links)), 2):
            if fingers[i] == fingers[j] or "palm" in (fingers[i], fingers[j]):
                continue
            gap = np.linalg.norm(centres[i] - centres[j]) - self.geo_radius[i] - self.geo_radius[j]
            if gap > 0 or not fcl.collide(hulls[i], hulls[j], fcl.CollisionRequest(), fcl.CollisionResult()):
                continue
            if fcl.collide(placed(i), placed(j), fcl.CollisionRequest(), fcl.CollisionResult()):
                collisions.append(f"{self.fcl_links[i][0].link} and {self.fcl_links[j][0].link}")
        return Check(errors, pad_angles, pad_ok, float(clearance), closest, collisions)


def thumb_first_orders(normals: np.ndarray, points: np.ndarray) -> list[tuple[int, int, int]]:
    """Return the six finger assignments (thumb, index, middle), best first.

    The thumb takes the contact whose normal opposes the others' most (ties broken by
    the distance from the others); index and middle are tried both ways before the rest.
    """
    n = len(points)
    score = []
    for k in range(n):
        others = [i for i in range(n) if i != k]
        opposition = -float(normals[k] @ normals[others].mean(axis=0))
        score.append((opposition, k))
    thumbs = [k for _, k in sorted(score, reverse=True)]
    orders = []
    for k in thumbs:
        others = [i for i in range(n) if i != k]
        for perm in itertools.permutations(others):
            orders.append((k, *perm))
    return orders


def solve_hand(
    hand: HandModel,
    hull: Any,
    contacts: ContactSet,
    rotation: np.ndarray,
    com: np.ndarray,
    *,
    solver: GraspIK | None = None,
) -> HandResult:
    """Find a hand configuration with the thumb, index and middle fingertips on the contacts.

    Args:
        hand: the hand model.
        hull: the object's convex hull (mesh frame).
        contacts: exactly three contacts.
        rotation: (3, 3) mesh -> world rotation of the posture.
        com: (3,) the object's COM in the mesh frame; it is put at the world origin.
        solver: a :class:`GraspIK` to reuse (built from ``hand`` if None).

    Returns:
        The result; ``ok`` is False with a reason when no valid configuration was found
        (the configuration is then the best attempt, for inspection).
    """
    ik = solver or GraspIK(hand)
    r = hand.spec.tip_radius
    world_mesh = object_pose(rotation, com)
    R, t = world_mesh[:3, :3], world_mesh[:3, 3]
    n_world = np.asarray(contacts.normals) @ R.T
    p_world = np.asarray(contacts.positions) @ R.T + t
    if len(contacts) != 3:
        return _failure(ik, world_mesh, f"the hand holds with 3 fingertips; got {len(contacts)} contacts")
    world = _World(hull, world_mesh)
    centres = p_world + r * n_world  # where the tip frames must be

    best: _Attempt | None = None
    skipped: list[str] = []  # why assignments were not tried
    preferred_skipped: str | None = None  # why the thumb-opposing assignment was not
    attempts = 0
    budget = TOTAL_ITERATIONS
    orders = thumb_first_orders(n_world, p_world)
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
        return _failure(ik, world_mesh, skipped[0])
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
        object_pose=world_mesh,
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
        min_clearance=best.check.clearance,
        pregrasp=best.pregrasp,
        iterations=best.iterations,
        attempts=attempts,
        q=best.q,
    )


def _reason(att: _Attempt) -> str:
    """Why the best attempt is not valid, in words a person can act on."""
    c = att.check
    if (c.errors >= POSITION_TOL).any():
        return f"the fingertips cannot reach the contacts (largest error {c.errors.max() * 1000:.1f} mm)"
    if not c.pad_ok.all():
        k = int(np.argmax(c.pad_angles))
        return f"contact {att.order[k] + 1} cannot be touched with a fingertip pad"
    if c.collisions:
        return f"the fingers collide ({c.collisions[0]})"
    return f"the hand's {c.closest_link} would enter the object by {-c.clearance * 1000:.2g} mm"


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
        min_clearance=math.nan,
        pregrasp=name,
        iterations=0,
        attempts=0,
        q=q,
    )
