"""The touched surface's queries: area-uniform seeded samples, ray exits, the batched projection, tip fits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

import handpose.geometry.surface as surface_module
from handpose.core.contacts import project_contacts
from handpose.geometry.objects import load_object, object_from_mesh
from handpose.geometry.surface import Surface, TipFit


def _quiet_object(mesh: trimesh.Trimesh):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return object_from_mesh(mesh, mass=0.1)


def test_samples_are_on_the_surface_with_their_facets_normals_and_seeded():
    """Each sample lies on its facet's plane, the normal is that facet's, and one seed gives one sample."""
    surface = Surface(load_object("egg"))
    p, n = surface.sample(np.random.default_rng(5), 400)
    again, _ = surface.sample(np.random.default_rng(5), 400)
    np.testing.assert_array_equal(p, again)
    facet = np.argmax(n @ surface.normals.T, axis=1)  # the egg's hull facets have distinct normals
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", p, surface.normals[facet]), surface.offsets[facet], atol=1e-12
    )


def test_samples_are_uniform_over_the_area():
    """A 1 x 1 x 4 box: the share of samples on its four long faces is their share of the area (16/18)."""
    obj = _quiet_object(trimesh.creation.box(extents=(1.0, 1.0, 4.0)))
    _, n = Surface(obj).sample(np.random.default_rng(0), 20000)
    long_faces = np.abs(n[:, 2]) < 0.5
    assert long_faces.mean() == pytest.approx(16 / 18, abs=0.01)


def test_the_batched_projection_agrees_with_the_exact_one_inside_facets():
    """Points near the egg: the same nearest points and facet normals as project_contacts, inside a facet."""
    obj = load_object("egg")
    surface = Surface(obj)
    rng = np.random.default_rng(2)
    p, n = surface.sample(rng, 30)
    requested = p + 0.002 * n + rng.normal(scale=1e-4, size=p.shape)
    batch = surface.project(requested)
    for i in range(0, 30, 3):
        exact = project_contacts(obj, requested[i : i + 3])
        np.testing.assert_allclose(batch.positions[i : i + 3], exact.positions, atol=1e-12)
        np.testing.assert_allclose(batch.distances[i : i + 3], exact.distances, atol=1e-12)
        inside = np.einsum("ij,ij->i", batch.normals[i : i + 3], exact.normals) > 1 - 1e-9
        assert inside.sum() >= 2  # an edge's exact normal averages its facets; the batch keeps one


def test_beyond_an_edge_the_normal_points_from_the_surface_to_the_point():
    """Off a cube's edge, outside: the normal is the unit offset from the edge to the point."""
    obj = _quiet_object(trimesh.creation.box(extents=(0.1, 0.1, 0.1)))
    batch = Surface(obj).project(np.array([[0.06, 0.06, 0.0]]))
    np.testing.assert_allclose(batch.positions, [[0.05, 0.05, 0.0]], atol=1e-12)
    np.testing.assert_allclose(batch.normals, [[2**-0.5, 2**-0.5, 0.0]], atol=1e-12)


def test_a_fingertip_fits_a_slot_only_when_it_is_narrower():
    """A contact on the floor of a 10 mm slot: a 4 mm tip fits, a 12 mm one would cut into the walls."""
    base = trimesh.creation.box(extents=(0.06, 0.04, 0.02))
    walls = [trimesh.creation.box(extents=(0.025, 0.04, 0.03)) for _ in range(2)]
    walls[0].apply_translation([-0.0175, 0, 0.025])
    walls[1].apply_translation([0.0175, 0, 0.025])
    obj = _quiet_object(trimesh.util.concatenate([base, *walls]))
    floor = np.array([[0.0, 0.0, 0.01]])
    up = np.array([[0.0, 0.0, 1.0]])
    assert TipFit(obj, 0.004)(floor, up)
    assert not TipFit(obj, 0.012)(floor, up)
    side = np.array([[0.03, 0.0, 0.0]])  # the outer wall: any tip fits
    assert TipFit(obj, 0.012)(side, np.array([[1.0, 0.0, 0.0]]))


def test_rays_leave_the_object_through_touching_pieces_and_across_gaps():
    """Touching cubes: a ray leaves through the far one; across a ring's hole, the far wall if asked.

    The far wall is taken when the near one is closer than the hand can close.
    """
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = a.copy()
    a.apply_translation([-0.02, 0, 0])
    b.apply_translation([0.02, 0, 0])  # they share the face x = 0
    cubes = _quiet_object(trimesh.util.concatenate([a, b]))
    ring = _quiet_object(trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05))
    start, inward = np.array([[-0.04 + 1e-7, 0.005, 0.003]]), np.array([[1.0, 0.0, 0.0]])
    q, n = Surface(cubes).exit(start, inward)
    np.testing.assert_allclose(q, [[0.04, 0.005, 0.003]], atol=1e-12)
    np.testing.assert_allclose(n, [[1.0, 0.0, 0.0]], atol=1e-12)
    start = np.array([[-0.035 + 1e-7, 0.0, 0.0]])
    near, _ = Surface(ring).exit(start, inward)
    far, n = Surface(ring).exit(start, inward, least=0.03)
    assert near[0, 0] == pytest.approx(-0.02, abs=1e-3)  # the wall's inner face
    assert far[0, 0] == pytest.approx(0.035, abs=1e-3) and n[0, 0] > 0.9  # the far outer wall


def test_rays_are_cast_in_blocks_with_the_answer_of_one(monkeypatch):
    """Ray exits in blocks of EXIT_BLOCK ray-facet pairs (memory bounded) equal the one-block answer."""
    surface = Surface(load_object("egg"))
    p, n = surface.sample(np.random.default_rng(3), 500)
    whole = surface.exit(p, -n)
    monkeypatch.setattr(surface_module, "EXIT_BLOCK", 7 * len(surface.normals))  # 7 rays a block
    blocked = surface.exit(p, -n)
    np.testing.assert_allclose(blocked[0], whole[0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(blocked[1], whole[1])


def test_lines_enter_the_hull_where_a_finger_pushing_along_them_touches():
    """Lines through the box along its axes enter at the faces they point away from; a miss is NaN."""
    from handpose.geometry.objects import load_object
    from handpose.geometry.surface import Surface

    surface = Surface(load_object("box"))  # 60 x 80 x 100 mm about the origin
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0], [0.5, 0.5, 0.0]])
    d = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    points, normals = surface.enter(p, d)
    assert np.allclose(points[:2], [[-0.03, 0.0, 0.0], [0.0, 0.01, 0.05]])
    assert np.allclose(normals[:2], [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert np.isnan(points[2]).all() and np.isnan(normals[2]).all()


def _slotted(surface: str = "mesh"):
    """A 60 x 40 x 20 mm block with two walls leaving a 10 mm slot on top (a 12 mm tip does not fit in it)."""
    base = trimesh.creation.box(extents=(0.06, 0.04, 0.02))
    walls = [trimesh.creation.box(extents=(0.025, 0.04, 0.03)) for _ in range(2)]
    walls[0].apply_translation([-0.0175, 0, 0.025])
    walls[1].apply_translation([0.0175, 0, 0.025])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return object_from_mesh(trimesh.util.concatenate([base, *walls]), mass=0.1, surface=surface)


def test_with_a_tip_fit_samples_come_only_from_facets_where_the_tip_fits():
    """On the slotted block, a 12 mm tip: no sample in the slot, every sample's facet fits at its centroid.

    The facet of each sample is found by trimesh's own nearest-point query, and the fit at
    its centroid by the exact per-contact test (TipFit), independently of the cache.
    """
    obj = _slotted()
    fits = TipFit(obj, 0.012)
    surface = Surface(obj, fits)
    p, n = surface.sample(np.random.default_rng(3), 300)
    assert p.shape == (300, 3) and n.shape == (300, 3)
    _, _, facets = trimesh.proximity.closest_point(surface.mesh, p)
    for f in np.unique(facets):
        centroid = surface.vertices[surface.faces[f]].mean(axis=0)
        assert fits(centroid[None], surface.normals[f][None])

    def in_slot(q):  # its floor and its walls' inner faces
        return (np.abs(q[:, 0]) <= 0.005 + 1e-9) & (q[:, 2] >= 0.01 - 1e-9) & (q[:, 2] < 0.04 - 1e-9)

    assert not in_slot(p).any()
    plain, _ = Surface(obj).sample(np.random.default_rng(3), 3000)  # without the fit: the slot is sampled
    assert in_slot(plain).sum() > 30


def test_points_moved_onto_fitting_facets_stay_on_the_surface_within_a_tip_radius():
    """onto_fitting: projected onto the real surface, then moved by at most the tip radius inside a facet."""
    obj = _slotted()
    surface = Surface(obj, TipFit(obj, 0.004))
    rng = np.random.default_rng(4)
    p, n = surface.sample(rng, 200)
    requested = p + 0.003 * rng.normal(size=p.shape)
    moved = surface.onto_fitting(requested)
    _, distances, _ = trimesh.proximity.closest_point(surface.mesh, moved)
    assert np.max(distances) < 1e-9
    projected = surface.project(requested).positions
    assert np.max(np.linalg.norm(moved - projected, axis=1)) <= 0.004 + 1e-12
