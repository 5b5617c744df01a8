"""Contacts on the object's surface: projection, outward normals and contact frames.

A requested point is moved to the nearest point of the convex hull's surface (found with
python-fcl, then made exact on the nearest facets), where the outward normal defines the
paper's contact frame T_i (eq. 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._util import readonly
from .exceptions import ContactError
from .objects import RigidObject, parse_points
from .tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio


def contact_frame(normal: np.ndarray) -> np.ndarray:
    """Return the paper's contact frame T_i for an outward unit normal (eq. 3).

    With xi the angle between Z and the normal and eta its azimuth,
    ``T = rot(Z, eta + pi/2) @ rot(X, xi)``: the third column is the normal and the first
    column is horizontal. When the normal is parallel to Z (``hypot(n_x, n_y)`` below
    ``tol.vertical``) eta is undefined and taken as 0, which gives X_i = +Y, Y_i = -X for
    n = +Z and X_i = +Y, Y_i = +X for n = -Z (the limits of eq. 3 as the normal tilts
    towards +X).

    Args:
        normal: (3,) outward unit normal in the object frame.

    Returns:
        (3, 3) rotation whose columns are X_i, Y_i, Z_i in the object frame.
    """
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    sin_xi = math.hypot(n[0], n[1])
    cos_xi = n[2]
    if sin_xi <= tol.vertical:
        cos_eta, sin_eta = 1.0, 0.0
        sin_xi = 0.0
        cos_xi = 1.0 if n[2] > 0 else -1.0
    else:
        cos_eta, sin_eta = n[0] / sin_xi, n[1] / sin_xi
    return np.array(
        [
            [-sin_eta, -cos_eta * cos_xi, cos_eta * sin_xi],
            [cos_eta, -sin_eta * cos_xi, sin_eta * sin_xi],
            [0.0, sin_xi, cos_xi],
        ]
    )


def closest_points_on_triangles(p: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the closest point to ``p`` on each triangle, and its barycentric weights.

    Exact (Ericson, Real-Time Collision Detection, sec. 5.1.5), vectorized over triangles.

    Args:
        p: (3,) query point.
        tri: (m, 3, 3) triangles, vertices along axis 1.

    Returns:
        (m, 3) closest points and (m, 3) barycentric weights (summing to 1).
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    m = len(tri)
    w = np.zeros((m, 3))
    done = np.zeros(m, dtype=bool)

    def take(mask: np.ndarray, weights: np.ndarray) -> None:
        sel = mask & ~done
        w[sel] = weights[sel]
        done[sel] = True

    with np.errstate(divide="ignore", invalid="ignore"):
        one, zero = np.ones(m), np.zeros(m)
        take((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], 1))  # vertex a
        take((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], 1))  # vertex b
        take((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], 1))  # vertex c
        t = d1 / (d1 - d3)
        take((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t, t, zero], 1))  # edge ab
        t = d2 / (d2 - d6)
        take((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t, zero, t], 1))  # edge ac
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        take((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zero, 1 - t, t], 1))  # bc
        denom = va + vb + vc
        take(np.ones(m, dtype=bool), np.stack([va, vb, vc], 1) / denom[:, None])  # face
    q = np.einsum("ij,ijk->ik", w, tri)
    return q, w


@dataclass(frozen=True)
class ContactSet:
    """Contacts projected onto an object's hull.

    Attributes:
        requested: (n, 3) points as given, mesh frame [m].
        positions: (n, 3) nearest points on the hull surface [m].
        normals: (n, 3) outward unit normals at ``positions``.
        distances: (n,) distance from each requested point to the surface [m].
        frames: (n, 3, 3) contact frames T_i (eq. 3), columns X_i, Y_i, Z_i = normal.
        facets: (n,) index of the hull facet each contact lies on.
    """

    requested: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    distances: np.ndarray
    frames: np.ndarray
    facets: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) mean of the contact positions [m]."""
        return self.positions.mean(axis=0)

    def placements(self) -> list[pinocchio.SE3]:
        """Return each contact frame's placement in the object frame (``oMc``) as SE3."""
        import pinocchio as pin

        return [pin.SE3(np.array(T), np.array(p)) for T, p in zip(self.frames, self.positions)]


class _Projector:
    """Nearest-point queries on a hull: fcl finds the facet, exact geometry refines it."""

    def __init__(self, hull: Any):
        import fcl

        self._fcl = fcl
        self.vertices = np.asarray(hull.vertices, dtype=float)
        self.faces = np.asarray(hull.faces, dtype=np.int64)
        self.face_normals = np.asarray(hull.face_normals, dtype=float)
        self.triangles = self.vertices[self.faces]
        model = fcl.BVHModel()
        model.beginModel(len(self.vertices), len(self.faces))
        model.addSubModel(self.vertices, self.faces)
        model.endModel()
        self._object = fcl.CollisionObject(model, fcl.Transform())
        self._point = fcl.Sphere(0.0)
        # facets around each vertex, for refining near edges and vertices
        order = np.argsort(self.faces.ravel(), kind="stable")
        self._vf_faces = order // 3
        self._vf_start = np.searchsorted(self.faces.ravel()[order], np.arange(len(self.vertices) + 1))

    def _around(self, facet: int) -> np.ndarray:
        ids = [self._vf_faces[self._vf_start[v] : self._vf_start[v + 1]] for v in self.faces[facet]]
        return np.unique(np.concatenate(ids))

    def nearest(self, p: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
        """Return (closest point, facet index, barycentric weights) for one point."""
        fcl = self._fcl
        request = fcl.DistanceRequest(enable_nearest_points=True)
        result = fcl.DistanceResult()
        fcl.distance(self._object, fcl.CollisionObject(self._point, fcl.Transform(p)), request, result)
        facet = int(result.b1)
        if 0 <= facet < len(self.faces):
            candidates = self._around(facet)
        else:  # fcl found no facet (should not happen): search them all
            candidates = np.arange(len(self.faces))
        q, w = closest_points_on_triangles(p, self.triangles[candidates])
        k = int(np.argmin(np.einsum("ij,ij->i", q - p, q - p)))
        return q[k], int(candidates[k]), w[k]

    def normal(self, p: np.ndarray, q: np.ndarray, facet: int, w: np.ndarray, size: float) -> np.ndarray:
        """Outward unit normal of the hull at surface point q (closest to p) on ``facet``."""
        n_face = self.face_normals[facet]
        if (w > tol.on_edge).all():
            return n_face.copy()  # inside a facet: its normal
        offset = p - q
        dist = float(np.linalg.norm(offset))
        if dist > 1e-6 * size and offset @ n_face > 0:
            return offset / dist  # outside, off an edge or vertex: the normal-cone direction
        # on an edge or a vertex: mean of the normals of the facets that touch it
        on = self.faces[facet][w > tol.on_edge]
        touching = [f for f in self._around(facet) if np.isin(on, self.faces[f]).all()]
        n = self.face_normals[touching].sum(axis=0)
        return n / np.linalg.norm(n)


def project_contacts(obj: RigidObject, points: Any) -> ContactSet:
    """Project requested contact points onto the object's hull and build contact frames.

    Args:
        obj: the object.
        points: (n, 3) requested contacts in the mesh frame after scaling [m] (or a string
            ``"x,y,z;x,y,z;..."``), n >= 3.

    Returns:
        The contacts, with read-only arrays.

    Raises:
        ContactError: fewer than 3 contacts, a contact farther from the surface than
            ``tol.contact_distance * obj.size``, coincident or collinear contacts.
        InputError: malformed or non-finite coordinates.
    """
    requested = parse_points(points)
    n = len(requested)
    if n < 3:
        raise ContactError(f"a grasp needs at least 3 contacts, got {n}")
    projector = _Projector(obj.hull)
    positions, normals, facets, distances = [], [], [], []
    limit = tol.contact_distance * obj.size
    for i, p in enumerate(requested):
        q, facet, w = projector.nearest(p)
        d = float(np.linalg.norm(p - q))
        if d > limit:
            raise ContactError(
                f"contact {i + 1} {_fmt(p)} is {d * 1000:.3g} mm from the surface of "
                f"'{obj.name}' (limit {limit * 1000:.3g} mm, 10% of its {obj.size * 1000:.3g} mm "
                "size): contacts are in metres, in the mesh frame after scaling",
                (i,),
            )
        positions.append(q)
        normals.append(projector.normal(p, q, facet, w, obj.size))
        facets.append(facet)
        distances.append(d)
    positions_a = np.array(positions)
    check_contact_geometry(positions_a, obj.size)
    return ContactSet(
        requested=readonly(requested),
        positions=readonly(positions_a),
        normals=readonly(normals),
        distances=readonly(distances),
        frames=readonly([contact_frame(nv) for nv in normals]),
        facets=np.array(facets, dtype=np.int64),
    )


def check_contact_geometry(positions: np.ndarray, size: float) -> None:
    """Refuse coincident or collinear contacts.

    Args:
        positions: (n, 3) contact positions [m].
        size: object size [m], the length scale of the tolerances.

    Raises:
        ContactError: fewer than 3 contacts, two contacts closer than
            ``tol.contact_separation * size``, or all within ``tol.collinear * size`` of one
            line (the grasp matrix would be rank-deficient).
    """
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    if n < 3:
        raise ContactError(f"a grasp needs at least 3 contacts, got {n}")
    sep = tol.contact_separation * size
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(positions[i] - positions[j]) < sep:
                raise ContactError(
                    f"contacts {i + 1} and {j + 1} coincide on the surface (both at "
                    f"{_fmt(positions[i])}): give distinct contact points",
                    (i, j),
                )
    centred = positions - positions.mean(axis=0)
    direction = np.linalg.svd(centred)[2][0]
    off_line = centred - np.outer(centred @ direction, direction)
    if np.linalg.norm(off_line, axis=1).max() < tol.collinear * size:
        raise ContactError(
            "the contacts are collinear: they cannot resist a torque about their common line; "
            "move one of them off the line",
            tuple(range(n)),
        )


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in p) + ")"
