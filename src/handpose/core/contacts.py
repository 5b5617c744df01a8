"""Contacts on the object's surface: projection, outward normals and contact frames.

A requested point is moved to the nearest point of the surface the fingers touch (the
object's real surface, or its convex hull with ``surface="hull"``; see
:attr:`handpose.geometry.objects.RigidObject.on_hull`), found with python-fcl's BVH and made exact
on the nearest triangles. The outward normal there defines the paper's contact frame T_i
(eq. 3): inside a triangle its normal; off the surface beyond an edge or a vertex, the
direction from the surface to the point; on an edge, the mean of the normals of the
triangles that share it; on a vertex of the real mesh, the mean of its triangles' normals
weighted by their angles at the vertex (the hull keeps the plain mean, as before).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from handpose._util import readonly, require_finite
from handpose.exceptions import ContactError, HandposeWarning, InputError
from handpose.geometry.collision import point_distance
from handpose.geometry.objects import RigidObject
from handpose.inputs import check_contact_count, parse_points
from handpose.tolerances import tol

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

    Exact and robust to degenerate triangles (zero area, coincident corners): the nearest
    of the point's projection inside the triangle (when it falls inside a triangle that has
    an area; Ericson, Real-Time Collision Detection, sec. 5.1.5) and the nearest points of
    its three edges, vectorized over triangles and edges. Kept rather than
    ``trimesh.triangles.closest_point``: 1.8x faster on the ~13 facets around a vertex the
    projection queries, and its weights stay finite on zero-area triangles, where
    ``trimesh.triangles.points_to_barycentric`` gives NaN (``bench/bench_numerics.py``).

    Args:
        p: (3,) query point.
        tri: (m, 3, 3) triangles, vertices along axis 1.

    Returns:
        (m, 3) closest points and (m, 3) barycentric weights (summing to 1).
    """
    p = np.asarray(p, dtype=float)
    m = len(tri)
    # the three edges as segments a -> b, all at once: (m, 3 edges, 3 coordinates)
    ab = tri[:, [1, 2, 0]] - tri
    pa = p - tri
    length2 = np.einsum("ijk,ijk->ij", ab, ab)
    t = np.einsum("ijk,ijk->ij", pa, ab) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.where(length2 > 0, t, 0.0), 0.0, 1.0)
    points = np.empty((m, 4, 3))
    points[:, :3] = tri + t[:, :, None] * ab
    weights = np.zeros((m, 4, 3))
    edge = np.arange(3)
    weights[:, edge, edge] = 1 - t
    weights[:, edge, (edge + 1) % 3] = t
    # the projection inside the triangle (Ericson's d1..d6 with p - a, p - b, p - c)
    ac = tri[:, 2] - tri[:, 0]
    d1, d3, d5 = np.einsum("ik,ijk->ji", ab[:, 0], pa)
    d2, d4, d6 = np.einsum("ik,ijk->ji", ac, pa)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = va + vb + vc
    inside = (va >= 0) & (vb >= 0) & (vc >= 0) & (denom > 0)
    w = np.stack([va, vb, vc], axis=1) / np.where(denom > 0, denom, 1.0)[:, None]
    points[:, 3] = np.einsum("ij,ijk->ik", w, tri)
    weights[:, 3] = w
    offsets = points - p
    d2s = np.einsum("ijk,ijk->ij", offsets, offsets)
    d2s[:, 3] = np.where(inside, d2s[:, 3], np.inf)
    best = np.argmin(d2s, axis=1)
    rows = np.arange(m)
    return points[rows, best], weights[rows, best]


@dataclass(frozen=True)
class ContactSet:
    """Contacts projected onto an object's hull.

    Attributes:
        requested: (n, 3) points as given, mesh frame [m].
        positions: (n, 3) nearest points on the hull surface [m] (a requested point within
            ``tol.on_surface * size`` of it is kept as given).
        normals: (n, 3) outward unit normals at ``positions``.
        distances: (n,) distance from each requested point to the surface [m].
        frames: (n, 3, 3) contact frames T_i (eq. 3), columns X_i, Y_i, Z_i = normal.
        facets: (n,) index of the facet each contact lies on (of the touched surface).
        surface: the surface model the contacts were projected on (``"mesh"`` or ``"hull"``).
        surface_distances: (n,) distance of each contact from the object's real surface [m]
            (0 on the mesh; over a concavity, how far a contact on the hull is from it).
    """

    requested: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    distances: np.ndarray
    frames: np.ndarray
    facets: np.ndarray
    surface: str = "mesh"
    surface_distances: np.ndarray | None = None

    def __post_init__(self) -> None:
        require_finite("contacts", positions=self.positions, normals=self.normals, frames=self.frames)
        if self.surface_distances is None:
            object.__setattr__(self, "surface_distances", readonly(np.zeros(len(self.positions))))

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
    """Nearest-point queries on the touched surface: fcl finds the facet, exact geometry refines it."""

    def __init__(self, obj: RigidObject):
        geometry = obj.touched_geometry
        self.on_hull = obj.on_hull
        self.faces = geometry.faces
        self.face_normals = np.asarray(obj.touched_normals, dtype=float)
        self.triangles = geometry.triangles
        self._object = geometry.placed()
        self._size = obj.size
        # facets around each vertex, for refining near edges and vertices
        self._vf_faces, self._vf_start = geometry.vertex_faces  # built once per hull

    def _around(self, facet: int) -> np.ndarray:
        ids = [self._vf_faces[self._vf_start[v] : self._vf_start[v + 1]] for v in self.faces[facet]]
        return np.unique(np.concatenate(ids))

    def nearest(self, p: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
        """Return (closest point, facet index, barycentric weights) for one point."""
        _, facet = point_distance(self._object, p)
        if 0 <= facet < len(self.faces):
            candidates = self._around(facet)
        else:  # fcl found no facet (should not happen): search them all
            candidates = np.arange(len(self.faces))
        q, w = closest_points_on_triangles(p, self.triangles[candidates])
        k = int(np.argmin(np.einsum("ij,ij->i", q - p, q - p)))
        return q[k], int(candidates[k]), w[k]

    def normal(self, p: np.ndarray, q: np.ndarray, facet: int, w: np.ndarray) -> np.ndarray:
        """Outward unit normal of the hull at surface point q (closest to p) on ``facet``."""
        n_face = self.face_normals[facet]
        if (w > tol.on_edge).all():
            return n_face.copy()  # inside a facet: its normal
        offset = p - q
        dist = float(np.linalg.norm(offset))
        if dist > tol.off_surface * self._size and offset @ n_face > 0:
            return offset / dist  # outside, off an edge or vertex: the normal-cone direction
        # on an edge or a vertex: mean of the normals of the facets that touch it
        on = self.faces[facet][w > tol.on_edge]
        touching = [f for f in self._around(facet) if np.isin(on, self.faces[f]).all()]
        if self.on_hull or len(on) != 1:
            n = self.face_normals[touching].sum(axis=0)
        else:  # a vertex of the real mesh: angle-weighted, so its triangulation does not tilt it
            n = sum(self._angle(f, int(on[0])) * self.face_normals[f] for f in touching)
        return n / np.linalg.norm(n)

    def _angle(self, facet: int, vertex: int) -> float:
        """The interior angle of a triangle at one of its vertices [rad]."""
        corners = self.triangles[facet]
        k = int(np.flatnonzero(self.faces[facet] == vertex)[0])
        a, b = corners[(k + 1) % 3] - corners[k], corners[(k + 2) % 3] - corners[k]
        return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))


def project_contacts(obj: RigidObject, points: Any) -> ContactSet:
    """Project requested contact points onto the object's surface and build contact frames.

    The surface is the one the object's ``surface`` model touches: the real mesh (open
    meshes included) or the convex hull.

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
    try:
        check_contact_count(len(requested))
    except InputError as err:
        raise ContactError(str(err)) from err
    projector = _Projector(obj)
    positions, normals, facets, distances = [], [], [], []
    limit = tol.contact_distance * obj.size
    on = tol.on_surface * obj.size
    for i, p in enumerate(requested):
        q, facet, w = projector.nearest(p)
        d = float(np.linalg.norm(p - q))
        if d <= on:  # on the surface already: kept bit for bit, so re-projecting changes nothing
            q, d = p.copy(), 0.0
        if d > limit:
            raise ContactError(
                f"contact {i + 1} {_fmt(p)} is {d * 1000:.3g} mm from the surface of "
                f"'{obj.name}' (limit {limit * 1000:.3g} mm, 10% of its {obj.size * 1000:.3g} mm "
                "size): contacts are in metres, in the mesh frame after scaling",
                (i,),
            )
        positions.append(q)
        normals.append(projector.normal(p, q, facet, w))
        facets.append(facet)
        distances.append(d)
    positions_a = np.array(positions)
    check_contact_geometry(positions_a, obj.size)
    gaps = np.zeros(len(positions_a))
    if not obj.convex and obj.on_hull:
        gaps = _warn_air(obj, positions_a)
    return ContactSet(
        requested=readonly(requested),
        positions=readonly(positions_a),
        normals=readonly(normals),
        distances=readonly(distances),
        frames=readonly([contact_frame(nv) for nv in normals]),
        facets=np.array(facets, dtype=np.int64),
        surface="hull" if obj.surface == "hull" else "mesh",
        surface_distances=readonly(gaps),
    )


def _warn_air(obj: RigidObject, positions: np.ndarray) -> np.ndarray:
    """Warn (once) when contacts on the hull of a non-convex mesh are away from its surface.

    Returns:
        (n,) each contact's distance from the mesh's surface [m].
    """
    mesh = obj.mesh_geometry.placed()
    gaps = np.array([point_distance(mesh, p)[0] for p in positions])
    far = np.flatnonzero(gaps > tol.air * obj.size)
    if len(far):
        which = ", ".join(str(i + 1) for i in far)
        subject = f"contacts {which} lie" if len(far) > 1 else f"contact {which} lies"
        warnings.warn(
            f"{subject} on the convex hull of '{obj.name}' up to {gaps[far].max() * 1000:.3g} mm from the "
            "mesh's surface: a finger there would touch air (over a concavity or a hole)",
            HandposeWarning,
            stacklevel=3,
        )
    return gaps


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
