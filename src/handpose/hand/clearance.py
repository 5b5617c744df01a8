"""Clearance between a hand configuration and the object: IK rows and the exact check.

The object sits in the world at its posture. For the IK, each hand link near the object
gives one row pushing it out of a small margin (fcl signed distances between the link's
convex hull and the object's); the exact check then measures every non-fingertip visual
mesh against the object, and the fingers against each other, with python-fcl.

The object is the surface the fingers touch (:attr:`handpose.geometry.objects.RigidObject.on_hull`):
its convex hull, or, for a non-convex object on the real surface, its mesh as an fcl BVH
(fcl handles any shape that way), so that a finger may reach into a handle or a cavity the
hull would close. The hull, which contains the mesh, then only gives lower bounds (a link
farther than the margin from the hull is farther from the mesh) and, for a link that
already cuts into the mesh, the direction out of it (fcl's BVH distances are unsigned).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from handpose.tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    from handpose.geometry.objects import RigidObject
    from handpose.hand.model import HandModel

MARGIN = 0.002  # [m] clearance the IK keeps between the links' hulls and the object
FAR = 4 * MARGIN  # [m] a link this far from the object is measured only every RECHECK_FAR steps
RECHECK_FAR = 4
IK_PLANES = 160  # facet planes of the object's quick signed-distance proxy


class PlacedObject:
    """The object's hull at its posture: facet planes for fast signed distances, fcl for exact ones.

    Args:
        obj: the object.
        pose: (4, 4) world <- mesh placement.
    """

    def __init__(self, obj: RigidObject, pose: np.ndarray):
        R, t = pose[:3, :3], pose[:3, 3]
        geometry = obj.hull_geometry
        vertices = geometry.vertices @ R.T + t
        faces = geometry.faces
        normals = np.asarray(obj.hull.face_normals) @ R.T
        offsets = np.einsum("ij,ij->i", normals, vertices[faces[:, 0]])
        # coplanar facets share a plane: keep one of each
        decimals = round(-math.log10(tol.coplanar))
        key = np.round(np.column_stack([normals, (offsets - normals @ t) / obj.size]), decimals)
        _, keep = np.unique(key, axis=0, return_index=True)
        self.normals, self.offsets = normals[keep], offsets[keep]
        # the IK's fast proxy: a well-spread subset of the planes. Their intersection
        # contains the hull, so its signed distance never exceeds the true one (safe side)
        pick = _spread(self.normals, IK_PLANES)
        self.ik_normals, self.ik_offsets = self.normals[pick], self.offsets[pick]
        self.centre = vertices.mean(axis=0)
        self.radius = float(np.linalg.norm(vertices - self.centre, axis=1).max())
        self.bvh = obj.touched_geometry.placed(pose)  # exact distances: the touched surface
        self.convex = geometry.placed(pose, convex=True)
        self.real = not obj.on_hull  # the BVH is the real (non-convex) mesh
        self.min_depth = tol.penetration * obj.size  # [m] an intersection's least reported depth

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (d, plane) with d = max over facet planes of n.x - c: exact inside, <= outside."""
        s = points @ self.normals.T - self.offsets
        j = np.argmax(s, axis=1)
        return s[np.arange(len(points)), j], j

    def proxy_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like signed_distance on the IK's plane subset (never above the true value)."""
        s = points @ self.ik_normals.T - self.ik_offsets
        j = np.argmax(s, axis=1)
        return s[np.arange(len(points)), j], j

    def depth(self, points: np.ndarray) -> float:
        """Return how deep the deepest point lies inside the hull [m] (at least ``min_depth``).

        Points the plane subset already puts outside are outside; the rest are measured
        against every facet plane (exact inside a convex hull).
        """
        maybe = points[self.proxy_distance(points)[0] < 0]
        if len(maybe) == 0:
            return self.min_depth
        return max(self.min_depth, -float(self.signed_distance(maybe)[0].min()))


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


class ClearanceRows:
    """The IK's clearance level: rows that push the hand's body out of the object's margin.

    Links far from the object are skipped by a bound and re-measured only every few
    iterations; the state (last distance, when) is kept per link.
    """

    def __init__(self, hand: HandModel, world: PlacedObject, tip_radius: float):
        import fcl

        self.hand = hand
        self.world = world
        self.r = tip_radius
        self.body = [g for g in hand.geometry if not g.fingertip]
        self.body_fcl = [g.hull.placed(convex=True) for g in self.body]
        self.recent = np.full((len(self.body), 2), -np.inf)
        self.request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        self.plain = fcl.DistanceRequest(enable_nearest_points=True)

    def rows(
        self, data: Any, tips: np.ndarray, J: list[np.ndarray], it: int
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Rows (r, nv), their errors (r,), and the smallest link distance measured [m].

        For each link whose bounding sphere comes near the object, the signed distance
        between the link's convex hull and the object's (fcl GJK / EPA) and its witness
        points give one row, weighted smoothly from 0 at the margin to 1 at contact. Index
        and middle tips closer than two radii plus the margin give one more row.
        """
        import fcl
        import pinocchio as pin

        from handpose.geometry.collision import fcl_transform

        world, model = self.world, self.hand.model
        rows: list[np.ndarray] = []
        errs: list[float] = []
        worst = math.inf
        reach = world.radius + MARGIN
        for k, g in enumerate(self.body):
            M = data.oMi[g.joint]
            tm = M.translation
            c = tm - world.centre  # the link lies within its reach of its joint's origin
            if c @ c > (reach + g.reach) ** 2:
                continue
            if self.recent[k, 0] > FAR and it - self.recent[k, 1] < RECHECK_FAR:
                worst = min(worst, self.recent[k, 0])
                continue
            obj = self.body_fcl[k]
            obj.setTransform(fcl_transform(M.homogeneous @ g.placement))
            res = fcl.DistanceResult()
            d = fcl.distance(obj, world.convex, self.request, res)
            p_link, p_obj = (np.asarray(x) for x in res.nearest_points)
            if world.real and d < MARGIN:  # near the hull: how near the real mesh?
                real = fcl.DistanceResult()
                d_real = fcl.distance(world.bvh, obj, self.plain, real)  # BVH first: its point first
                if d_real > 0:
                    d = d_real
                    p_obj, p_link = (np.asarray(x) for x in real.nearest_points)
                # else cutting into the mesh: the hull's signed distance says how to get out
            self.recent[k] = d, it
            worst = min(worst, d)
            if d >= MARGIN:
                continue
            gap = p_link - p_obj if d > 0 else p_obj - p_link
            size = math.sqrt(gap @ gap)
            if size < tol.ik_converged:  # touching exactly: push along the nearest facet's normal
                n = world.ik_normals[world.proxy_distance(p_link[None])[1][0]]
            else:
                n = gap / size
            Jj = pin.getJointJacobian(model, data, g.joint, pin.LOCAL_WORLD_ALIGNED)
            arm = np.cross(n, p_link - tm)  # n . (v + w x (p - o)) = n.v - (n x (p - o)).w
            w = min(1.0, (MARGIN - d) / MARGIN)
            rows.append(w * (n @ Jj[:3] - arm @ Jj[3:]))
            errs.append(w * (MARGIN - d))
        # index and middle tips must not overlap
        d_im = tips[1] - tips[2]
        dist = float(np.linalg.norm(d_im))
        gap = 2 * self.r + MARGIN
        if dist < gap:
            u = d_im / max(dist, tol.ik_converged)
            w = min(1.0, (gap - dist) / MARGIN)
            rows.append(w * (u @ (J[1][:3] - J[2][:3])))
            errs.append(w * (gap - dist))
        A = np.vstack(rows) if rows else np.zeros((0, self.hand.nv))
        return A, np.array(errs, dtype=float), worst


@dataclass(frozen=True)
class Clearance:
    """The exact clearance of a hand configuration.

    Attributes:
        distance: smallest distance of a non-fingertip link from the object [m]
            (negative: penetration depth).
        closest_link: the link at that distance.
        collisions: pairs of links of different fingers that intersect.
        finger_distance: smallest distance between links of different fingers that do not
            intersect [m], measured up to ``near`` (None when every pair is farther).
    """

    distance: float
    closest_link: str
    collisions: list[str]
    finger_distance: float | None = None


def measure(hand: HandModel, data: Any, world: PlacedObject, near: float = 0.0) -> Clearance:
    """Exact clearance after forward kinematics into ``data``.

    Clearance is python-fcl's exact distance between each non-fingertip visual mesh and the
    object (its hull, or its real mesh), taken in order of a lower bound (the distance of the
    link's convex hull) until no remaining link can be closer. A mesh that intersects the
    object gets minus its penetration depth (its deepest vertex or face centre inside the
    hull, at least ``tol.penetration`` times the object size).
    Finger collisions are fcl collisions between visual meshes of different fingers whose
    bounding spheres overlap; pairs that do not intersect but whose convex hulls come closer
    than ``near`` [m] get their exact mesh distance (``finger_distance``).
    """
    import fcl

    geometry = hand.geometry
    poses = [g.pose(data) for g in geometry]
    centres = np.array([M[:3, :3] @ g.centre + M[:3, 3] for g, M in zip(geometry, poses)])
    hulls = [g.hull.placed(M, convex=True) for g, M in zip(geometry, poses)]
    body = [k for k, g in enumerate(geometry) if not g.fingertip]
    lower = {
        k: fcl.distance(hulls[k], world.convex, fcl.DistanceRequest(), fcl.DistanceResult()) for k in body
    }
    distance, closest = math.inf, ""
    for k in sorted(body, key=lambda k: lower[k]):
        if lower[k] >= distance:
            break
        g, M = geometry[k], poses[k]
        d = fcl.distance(g.mesh.placed(M), world.bvh, fcl.DistanceRequest(), fcl.DistanceResult())
        if d <= 0:
            d = -world.depth(g.probes @ M[:3, :3].T + M[:3, 3])
        if d < distance:
            distance, closest = d, g.link
    collisions = []
    between = math.inf
    for i, j in itertools.combinations(range(len(geometry)), 2):
        gi, gj = geometry[i], geometry[j]
        if gi.finger == gj.finger or "palm" in (gi.finger, gj.finger):
            continue
        if np.linalg.norm(centres[i] - centres[j]) > gi.radius + gj.radius + near:
            continue
        if not fcl.collide(hulls[i], hulls[j], fcl.CollisionRequest(), fcl.CollisionResult()):
            if near <= 0:
                continue
            gap = fcl.distance(hulls[i], hulls[j], fcl.DistanceRequest(), fcl.DistanceResult())
            if gap >= near:
                continue  # the meshes lie inside their hulls: at least this far apart
        a, b = gi.mesh.placed(poses[i]), gj.mesh.placed(poses[j])
        if fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()):
            collisions.append(f"{gi.link} and {gj.link}")
        elif near > 0:
            between = min(between, fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()))
    finger = float(between) if between < near else None
    return Clearance(float(distance), closest, collisions, finger)
