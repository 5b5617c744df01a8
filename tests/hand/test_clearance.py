"""Clearance between the hand and the object, against independent distance computations."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from handpose.geometry.objects import load_object, object_from_mesh
from handpose.hand.clearance import PlacedObject, measure
from handpose.hand.model import load_hand
from handpose.io.scene import Scene
from handpose.pipeline import solve
from handpose.tolerances import tol


def _pose(seed: int) -> np.ndarray:
    """A seeded random placement (rotation and a few-centimetre translation)."""
    rng = np.random.default_rng(seed)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    pose[:3, 3] = rng.uniform(-0.05, 0.05, size=3)
    return pose


def _placed_box(extents=(0.04, 0.06, 0.08), seed: int = 0) -> tuple[PlacedObject, np.ndarray, np.ndarray]:
    """A box object at a random placement, its placement and its half extents."""
    box = object_from_mesh(trimesh.creation.box(extents=extents), mass=0.1)
    pose = _pose(seed)
    return PlacedObject(box, pose), pose, np.asarray(extents) / 2


def test_signed_distance_is_exact_inside_and_a_lower_bound_outside():
    """Inside a placed box: minus the distance to the nearest face; outside: at most the true distance."""
    world, pose, half = _placed_box()
    rng = np.random.default_rng(1)
    local = rng.uniform(-1.5, 1.5, size=(400, 3)) * half
    points = local @ pose[:3, :3].T + pose[:3, 3]
    d, _ = world.signed_distance(points)
    inside = (np.abs(local) < half).all(axis=1)
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(d[inside], -(half - np.abs(local[inside])).min(axis=1), atol=1e-12)
    # outside: the exact Euclidean distance to the box, from its own half extents
    true = np.linalg.norm(np.maximum(np.abs(local[~inside]) - half, 0.0), axis=1)
    assert (d[~inside] > 0).all()
    assert (d[~inside] <= true + 1e-12).all()


def test_the_proxy_never_exceeds_the_signed_distance():
    """The IK's plane subset gives a signed distance at or below the one of every facet plane."""
    obj = load_object("egg")
    world = PlacedObject(obj, _pose(2))
    assert len(world.ik_normals) < len(world.normals)  # the egg's hull has more planes than the subset
    rng = np.random.default_rng(3)
    points = world.centre + rng.normal(size=(500, 3)) * obj.size
    exact, _ = world.signed_distance(points)
    proxy, _ = world.proxy_distance(points)
    assert (proxy <= exact + 1e-15).all()
    assert (proxy < exact - 1e-6).any()  # it is a proxy, not the same planes


def test_depth_is_the_deepest_point_and_at_least_the_scaled_floor():
    """depth() is the deepest probe's distance inside; with none inside, tol.penetration times the size."""
    world, pose, half = _placed_box()
    local = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 0.0, 0.0]]) * half
    points = local @ pose[:3, :3].T + pose[:3, 3]
    assert world.depth(points) == pytest.approx(half.min(), abs=1e-12)  # the centre is deepest
    assert world.depth(points[2:]) == world.min_depth  # outside: the floor
    for scale in (1.0, 10.0):
        box = object_from_mesh(trimesh.creation.box(extents=np.array([0.04, 0.06, 0.08]) * scale), mass=0.1)
        scaled = PlacedObject(box, np.eye(4))
        assert scaled.min_depth == pytest.approx(tol.penetration * box.size, rel=1e-15)
        assert scaled.depth(np.array([[1.0, 1.0, 1.0]]) * scale) == scaled.min_depth


@pytest.fixture(scope="module")
def egg_grasp():
    """A solved egg grasp with the right hand: the hand model, its data at the solution, the object."""
    sol = solve(Scene(object="egg", hand="allegro_right", mu=0.5))
    hand = load_hand("allegro_right")
    data = hand.model.createData()
    hand.forward(data, sol.hand.q)
    return hand, data, load_object("egg"), np.asarray(sol.hand.object_pose)


def _sampled_clearance(hand, data, obj, pose) -> tuple[float, np.ndarray, np.ndarray]:
    """Smallest distance of densely sampled non-fingertip link surfaces from the placed hull.

    Returns the distance (an upper bound of the exact one, within the sampling spacing), the
    link point and the hull point that realize it (trimesh, no fcl).
    """
    hull = obj.hull.copy()
    hull.apply_transform(pose)
    best, pair = np.inf, (np.zeros(3), np.zeros(3))
    for g in hand.geometry:
        if g.fingertip:
            continue
        M = g.pose(data)
        mesh = trimesh.Trimesh(g.mesh.vertices, g.mesh.faces, process=False)
        samples, _ = trimesh.sample.sample_surface_even(mesh, 3000, seed=0)
        points = np.vstack([mesh.vertices, samples]) @ M[:3, :3].T + M[:3, 3]
        closest, distance, _ = trimesh.proximity.closest_point(hull, points)
        k = int(np.argmin(distance))
        if distance[k] < best:
            best, pair = float(distance[k]), (points[k], closest[k])
    return best, pair[0], pair[1]


def test_clearance_matches_an_independent_sampled_distance(egg_grasp):
    """measure()'s clearance is positive and within the sampling spacing below trimesh's sampled distance."""
    hand, data, obj, pose = egg_grasp
    clearance = measure(hand, data, PlacedObject(obj, pose))
    sampled, _, _ = _sampled_clearance(hand, data, obj, pose)
    assert clearance.distance > 0 and not clearance.collisions
    assert clearance.distance <= sampled + 1e-9
    assert clearance.distance >= sampled - 1e-3  # samples are about a millimetre apart on a link


def test_a_link_cut_into_the_object_has_a_negative_clearance_bounded_by_the_overlap(egg_grasp):
    """The object moved 3 mm into its nearest link: a clearance below 0, no deeper than the move allows."""
    hand, data, obj, pose = egg_grasp
    d0 = measure(hand, data, PlacedObject(obj, pose)).distance
    _, on_link, on_hull = _sampled_clearance(hand, data, obj, pose)
    direction = (on_link - on_hull) / np.linalg.norm(on_link - on_hull)
    shift = d0 + 0.003
    moved = pose.copy()
    moved[:3, 3] += shift * direction
    inside = measure(hand, data, PlacedObject(obj, moved))
    assert inside.distance < 0
    # a signed distance moves by at most the shift: no point can end deeper than shift - d0
    assert inside.distance >= -(shift - d0) - 1e-9
