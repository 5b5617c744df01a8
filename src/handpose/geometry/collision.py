"""Collision geometry (python-fcl): built once per mesh, placed anywhere by a transform.

The object's hull is needed by three stages (projecting contacts, the IK's clearance rows,
the hand check) and each hand link by two (IK, check); a :class:`MeshGeometry` holds the
fcl models of one mesh in its own frame, and :meth:`MeshGeometry.placed` puts them in the
world without rebuilding them.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np


def fcl_transform(pose: np.ndarray | None) -> Any:
    """An fcl.Transform for a (4, 4) placement (identity when None)."""
    import fcl

    if pose is None:
        return fcl.Transform()
    pose = np.asarray(pose, dtype=float)
    return fcl.Transform(pose[:3, :3], pose[:3, 3])


class MeshGeometry:
    """A triangle mesh's fcl models: a BVH (exact, any shape) and a convex polytope.

    Attributes:
        vertices: (v, 3) vertices in the mesh's frame [m].
        faces: (f, 3) triangles.
    """

    def __init__(self, vertices: Any, faces: Any):
        self.vertices = np.ascontiguousarray(vertices, dtype=float)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)

    @functools.cached_property
    def triangles(self) -> np.ndarray:
        """(f, 3, 3) the triangles' corners."""
        return self.vertices[self.faces]

    @functools.cached_property
    def bvh(self) -> Any:
        """The mesh as an fcl.BVHModel (distances to its surface, collisions)."""
        import fcl

        model = fcl.BVHModel()
        model.beginModel(len(self.vertices), len(self.faces))
        model.addSubModel(self.vertices, self.faces)
        model.endModel()
        return model

    @functools.cached_property
    def convex(self) -> Any:
        """The mesh as an fcl.Convex (fast GJK / EPA signed distances; the mesh must be convex)."""
        import fcl

        flat = np.hstack([np.full((len(self.faces), 1), 3), self.faces]).ravel()
        return fcl.Convex(self.vertices, len(self.faces), flat)

    def placed(self, pose: np.ndarray | None = None, convex: bool = False) -> Any:
        """An fcl.CollisionObject of the BVH (or the convex polytope) at a placement."""
        import fcl

        return fcl.CollisionObject(self.convex if convex else self.bvh, fcl_transform(pose))

    @functools.cached_property
    def vertex_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """(faces, start): the faces around vertex v are ``faces[start[v]:start[v + 1]]``."""
        order = np.argsort(self.faces.ravel(), kind="stable")
        start = np.searchsorted(self.faces.ravel()[order], np.arange(len(self.vertices) + 1))
        return order // 3, start


def point_distance(geometry: Any, point: np.ndarray) -> tuple[float, int]:
    """Distance from a point to a placed fcl object, and the index of the nearest primitive."""
    import fcl

    request = fcl.DistanceRequest(enable_nearest_points=True)
    result = fcl.DistanceResult()
    probe = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform(np.asarray(point, dtype=float)))
    d = fcl.distance(geometry, probe, request, result)
    return float(d), int(result.b1)
