"""Collision geometry: fcl models of a mesh, checked against trimesh's own queries."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from handpose.geometry.collision import MeshGeometry, fcl_transform, point_distance

# [m] fcl's GJK distances stop at its default tolerance (1e-6): ~1e-7 m off at these sizes
# (measured); the projection refines the nearest facet exactly (core.contacts)
FCL_ACCURACY = 1e-6


def _pose(seed: int) -> np.ndarray:
    """A seeded random placement."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    pose[:3, 3] = np.random.default_rng(seed).uniform(-0.1, 0.1, size=3)
    return pose


def _points_around(mesh: trimesh.Trimesh, count: int, seed: int) -> np.ndarray:
    """Points inside and outside a mesh, within about its size of it."""
    rng = np.random.default_rng(seed)
    centre = mesh.bounds.mean(axis=0)
    return centre + rng.normal(size=(count, 3)) * mesh.extents.max() / 2


@pytest.mark.parametrize("seed", [0, 1])
def test_point_distances_to_the_placed_bvh_match_trimesh(seed):
    """The distance to the placed BVH (fcl) is trimesh's closest-point distance to the moved mesh."""
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)  # not convex
    geometry = MeshGeometry(mesh.vertices, mesh.faces)
    pose = _pose(seed)
    moved = mesh.copy()
    moved.apply_transform(pose)
    placed = geometry.placed(pose)
    points = _points_around(moved, 200, seed)
    _, expected, _ = trimesh.proximity.closest_point(moved, points)
    found = np.array([point_distance(placed, p)[0] for p in points])
    np.testing.assert_allclose(found, expected, atol=FCL_ACCURACY)


def test_the_nearest_facet_is_one_at_the_distance():
    """point_distance's facet index names a nearest triangle of the mesh (trimesh's closest point)."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    geometry = MeshGeometry(mesh.vertices, mesh.faces)
    placed = geometry.placed()
    points = _points_around(mesh, 100, 3)
    _, nearest, _ = trimesh.proximity.closest_point(mesh, points)
    for p, exact in zip(points, nearest):
        d, facet = point_distance(placed, p)
        assert 0 <= facet < len(mesh.faces)
        q = trimesh.triangles.closest_point(geometry.triangles[facet : facet + 1], p[None])[0]
        assert np.linalg.norm(q - p) == pytest.approx(exact, abs=FCL_ACCURACY)
        assert d == pytest.approx(exact, abs=FCL_ACCURACY)


def test_convex_polytope_distances_match_the_bvh_outside():
    """The fcl.Convex of a convex mesh gives the BVH's distances to outside objects, and collides inside."""
    mesh = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    geometry = MeshGeometry(mesh.vertices, mesh.faces)
    pose = _pose(4)
    probe_at = [np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.07, 0.05]), np.array([-0.06, -0.05, -0.09])]
    for local in probe_at:
        centre = pose[:3, :3] @ local + pose[:3, 3]
        probe = fcl.CollisionObject(fcl.Sphere(0.005), fcl.Transform(centre))
        exact = np.linalg.norm(np.maximum(np.abs(local) - np.array([0.02, 0.03, 0.04]), 0.0)) - 0.005
        for convex in (False, True):
            d = fcl.distance(
                geometry.placed(pose, convex=convex), probe, fcl.DistanceRequest(), fcl.DistanceResult()
            )
            assert d == pytest.approx(exact, abs=FCL_ACCURACY)
    inside = fcl.CollisionObject(fcl.Sphere(0.005), fcl.Transform(pose[:3, 3]))
    assert fcl.collide(
        geometry.placed(pose, convex=True), inside, fcl.CollisionRequest(), fcl.CollisionResult()
    )


def test_the_vertex_face_index_is_trimeshs():
    """The faces around each vertex are those of Trimesh.vertex_faces, in ascending order."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    faces, start = MeshGeometry(mesh.vertices, mesh.faces).vertex_faces
    assert start[0] == 0 and start[-1] == 3 * len(mesh.faces)
    for v, row in enumerate(mesh.vertex_faces):
        around = faces[start[v] : start[v + 1]]
        assert list(around) == sorted(row[row >= 0].tolist())


def test_an_unused_vertex_has_no_faces():
    """A vertex no face uses gets an empty range (the index covers every vertex)."""
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    faces, start = MeshGeometry(vertices, [[0, 1, 2]]).vertex_faces
    assert len(start) == 5
    assert list(faces[start[3] : start[4]]) == []
    assert [list(faces[start[v] : start[v + 1]]) for v in range(3)] == [[0], [0], [0]]


def test_fcl_transform_places_points_like_the_matrix():
    """fcl_transform(pose) moves the origin to the pose's translation; None is the identity."""
    pose = _pose(5)
    mesh = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    geometry = MeshGeometry(mesh.vertices, mesh.faces)
    target = pose[:3, :3] @ np.array([0.1, 0.0, 0.0]) + pose[:3, 3]
    # the box placed at pose is 0.1 - 0.005 from a point 0.1 along its own x axis
    assert point_distance(geometry.placed(pose), target)[0] == pytest.approx(0.095, abs=1e-9)
    identity = fcl_transform(None)
    np.testing.assert_array_equal(identity.getTranslation(), np.zeros(3))
    np.testing.assert_array_equal(identity.getRotation(), np.eye(3))
