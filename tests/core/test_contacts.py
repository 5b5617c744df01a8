"""Contact projection, normals and the paper's contact frames (eq. 3)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st

from handpose.core.contacts import (
    check_contact_geometry,
    closest_points_on_triangles,
    contact_frame,
    project_contacts,
)
from handpose.exceptions import ContactError, InputError
from handpose.geometry.objects import load_object, object_from_mesh
from handpose.tolerances import tol
from tests.conftest import SHIPPED

unit_vectors = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)


def paper_T(xi: float, eta: float) -> np.ndarray:
    """Eq. (3) as the product of elementary rotations rot(Z, eta + pi/2) rot(X, xi)."""
    a = eta + math.pi / 2
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, math.cos(xi), -math.sin(xi)], [0, math.sin(xi), math.cos(xi)]])
    return rz @ rx


@given(unit_vectors)
def test_contact_frame_is_a_rotation_with_the_normal_as_third_column(v):
    """T_i is orthonormal with det +1, its third column is n and its first is horizontal.

    (Within tol.vertical of n for normals that tol.vertical snaps to +-Z.)
    """
    n = np.array(v) / np.linalg.norm(v)
    T = contact_frame(n)
    np.testing.assert_allclose(T.T @ T, np.eye(3), atol=1e-14)
    assert np.linalg.det(T) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(T[:, 2], n, atol=1e-15 + tol.vertical)
    assert abs(T[2, 0]) < 1e-15


@given(st.floats(1e-3, math.pi - 1e-3), st.floats(-math.pi, math.pi))
def test_contact_frame_matches_the_product_of_elementary_rotations(xi, eta):
    """T_i equals rot(Z, eta + pi/2) rot(X, xi) for the normal of angles (xi, eta)."""
    n = np.array([math.cos(eta) * math.sin(xi), math.sin(eta) * math.sin(xi), math.cos(xi)])
    np.testing.assert_allclose(contact_frame(n), paper_T(xi, eta), atol=1e-14)


def test_contact_frame_convention_when_the_normal_is_vertical():
    """For n = +-Z, eta is taken as 0: X_i = +Y; Y_i = -X (n = +Z) or +X (n = -Z)."""
    np.testing.assert_allclose(contact_frame([0, 0, 1]), paper_T(0.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(contact_frame([0, 0, -1]), paper_T(math.pi, 0.0), atol=1e-15)
    np.testing.assert_allclose(contact_frame([0, 0, 1])[:, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(contact_frame([0, 0, 1])[:, 1], [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(contact_frame([0, 0, -1])[:, 1], [1, 0, 0], atol=1e-15)


def test_contact_frame_is_the_limit_of_normals_tilting_towards_x():
    """The vertical convention is the limit of eq. (3) as the normal tilts towards +X."""
    for nz in (1.0, -1.0):
        tilted = np.array([1e-7, 0.0, nz])
        np.testing.assert_allclose(contact_frame(tilted), contact_frame([0, 0, nz]), atol=2e-7)


def brute_force_closest(p, hull):
    """Closest point on the hull's surface by checking every facet (no BVH, no fcl).

    (trimesh.proximity.closest_point is not used here: for points inside a mesh it can
    miss the nearest facet by up to micrometres.)
    """
    tri = np.asarray(hull.vertices)[np.asarray(hull.faces)]
    q, _ = closest_points_on_triangles(p, tri)
    d = np.linalg.norm(q - p, axis=1)
    k = int(np.argmin(d))
    return q[k], d[k]


@pytest.mark.parametrize("name", SHIPPED)
def test_projection_agrees_with_a_search_over_all_facets(name):
    """Fcl + exact refinement finds the nearest surface point of all facets, inside and out."""
    obj = load_object(name)
    rng = np.random.default_rng(7)
    centre = np.asarray(obj.hull.bounds).mean(axis=0)
    for _ in range(100):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        # a point on the surface along the ray, then moved in or out by up to 5 % of the size
        locations, _, _ = obj.hull.ray.intersects_location([centre], [direction])
        far = locations[np.argmax(np.linalg.norm(locations - centre, axis=1))]
        p = far + direction * rng.uniform(-0.05, 0.05) * obj.size
        contacts = _project_one(obj, p)
        q_ref, d_ref = brute_force_closest(p, obj.hull)
        assert contacts[1] == pytest.approx(d_ref, abs=1e-12)
        np.testing.assert_allclose(contacts[0], q_ref, atol=1e-9)


def _project_one(obj, p):
    """Project one point with the fcl-based projector, return (q, d)."""
    from handpose.core.contacts import _Projector

    proj = _Projector(obj)
    q, facet, w = proj.nearest(np.asarray(p, dtype=float))
    return q, float(np.linalg.norm(q - p))


def test_closest_points_on_triangles_regions():
    """The exact closest point is right in the face, edge and vertex regions."""
    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    cases = {
        (0.2, 0.2, 1.0): (0.2, 0.2, 0.0),  # face
        (-1.0, -1.0, 0.5): (0.0, 0.0, 0.0),  # vertex a
        (2.0, -0.5, 0.0): (1.0, 0.0, 0.0),  # vertex b
        (0.5, -1.0, 0.0): (0.5, 0.0, 0.0),  # edge ab
        (-1.0, 0.5, 0.0): (0.0, 0.5, 0.0),  # edge ac
        (1.0, 1.0, 0.0): (0.5, 0.5, 0.0),  # edge bc
    }
    for p, expected in cases.items():
        q, w = closest_points_on_triangles(np.array(p), tri)
        np.testing.assert_allclose(q[0], expected, atol=1e-15)
        assert w[0].sum() == pytest.approx(1.0)


def test_closest_points_on_degenerate_triangles_are_finite_and_exact():
    """Zero-area triangles (coincident corners, collinear corners) give the exact nearest point."""
    tri = np.array(
        [
            [[0.0, 0, 0], [0.0, 0, 0], [1, 0, 0]],  # two corners coincide: a segment
            [[0.0, 0, 0], [0.5, 0, 0], [1, 0, 0]],  # collinear corners: a segment
            [[0.3, 0.2, 0], [0.3, 0.2, 0], [0.3, 0.2, 0]],  # a point
        ]
    )
    p = np.array([0.4, 0.3, 0.2])
    q, w = closest_points_on_triangles(p, tri)
    assert np.isfinite(q).all() and np.isfinite(w).all()
    np.testing.assert_allclose(q[0], [0.4, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(q[1], [0.4, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(q[2], [0.3, 0.2, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ijk->ik", w, tri), q, atol=1e-15)


def test_a_hull_with_degenerate_facets_projects_exactly():
    """A cylinder whose trimesh hull has zero-area facets and near-duplicate corners.

    At a 100 m scale, trimesh's hull of the cylinder's corners, edge midpoints and copies
    of its corners 1e-10 m away has 128 zero-area facets (once a NaN, then an SVD
    traceback). handpose cleans them; projections are finite and agree with a search over
    every facet of the clean hull.
    """
    rng = np.random.default_rng(3)
    m = trimesh.creation.cylinder(radius=30.0, height=100.0, sections=64)
    v = np.asarray(m.vertices)
    mid = 0.5 * (v[m.edges_unique[:, 0]] + v[m.edges_unique[:, 1]])
    raw = trimesh.convex.convex_hull(np.vstack([v, v + 1e-10 * rng.normal(size=v.shape), mid]))
    assert (raw.area_faces < 1e-12).sum() > 10  # the defect is there
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its winding is trimesh's business; not checked here
        obj = object_from_mesh(raw, scale=0.001, mass=0.2)
    assert (obj.hull.area_faces > tol.degenerate_facet * obj.size**2).all()
    for p in rng.normal(size=(40, 3)) * [0.03, 0.03, 0.05]:
        contacts_q, d = _project_one(obj, p)
        q_ref, d_ref = brute_force_closest(p, obj.hull)
        assert np.isfinite(contacts_q).all()
        assert d == pytest.approx(d_ref, abs=1e-12)
    pts = [[-0.031, 0.0, 0.01], [0.03, 0.01, 0.02], [0.03, -0.01, 0.0]]
    c = project_contacts(obj, pts)
    assert np.isfinite(c.normals).all() and np.isfinite(c.frames).all()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_default_contacts_lie_on_the_surface_with_outward_unit_normals(name):
    """Projected contacts are on the hull, normals are unit and point out of the object."""
    obj = load_object(name)
    c = project_contacts(obj, obj.default_contacts)
    _, dist, _ = trimesh.proximity.closest_point(obj.hull, np.asarray(c.positions))
    assert np.all(dist < 1e-12)
    np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-14)
    eps = 1e-4 * obj.size
    assert not obj.hull.contains(c.positions + eps * c.normals).any()
    assert obj.hull.contains(c.positions - eps * c.normals).all()
    for T, n in zip(c.frames, c.normals):
        np.testing.assert_allclose(T[:, 2], n, atol=1e-15)


def test_normal_on_an_edge_and_at_a_corner_of_a_box():
    """Off an edge or a corner the normal points from the surface to the requested point."""
    obj = load_object("box")  # extents 0.06 x 0.08 x 0.10, centred
    pts = [[0.032, 0.0, 0.052], [0.031, 0.041, 0.051], [-0.03, 0.0, 0.0]]
    c = project_contacts(obj, pts)
    np.testing.assert_allclose(c.positions[0], [0.03, 0.0, 0.05], atol=1e-15)
    np.testing.assert_allclose(c.normals[0], np.array([1, 0, 1]) / math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(c.positions[1], [0.03, 0.04, 0.05], atol=1e-15)
    np.testing.assert_allclose(c.normals[1], np.array([1, 1, 1]) / math.sqrt(3), atol=1e-12)
    np.testing.assert_allclose(c.normals[2], [-1, 0, 0], atol=1e-15)


def test_normal_exactly_on_an_edge_is_the_mean_of_the_two_facets():
    """A contact exactly on an edge gets the normalized mean of the two facet normals."""
    obj = load_object("box")
    c = project_contacts(obj, [[0.03, 0.0, 0.05], [-0.03, 0.01, 0.0], [0.0, -0.04, 0.0]])
    np.testing.assert_allclose(c.normals[0], np.array([1, 0, 1]) / math.sqrt(2), atol=1e-12)


def test_projection_reports_the_distance_moved():
    """A point 2 mm outside a face is moved onto it and the distance is reported."""
    obj = load_object("box")
    c = project_contacts(obj, [[-0.032, 0.0, 0.0], [0.03, 0.02, 0.01], [0.03, -0.02, 0.01]])
    assert c.distances[0] == pytest.approx(0.002, abs=1e-15)
    np.testing.assert_allclose(c.positions[0], [-0.03, 0.0, 0.0], atol=1e-15)


def test_contact_arrays_are_read_only():
    """The arrays of a ContactSet cannot be modified in place."""
    obj = load_object("box")
    c = project_contacts(obj, obj.default_contacts)
    for a in (c.requested, c.positions, c.normals, c.distances, c.frames):
        with pytest.raises(ValueError):
            a[0] = 0.0


@pytest.mark.parametrize(
    "points, match",
    [
        ([[-0.03, 0, 0], [0.03, 0, 0]], "at least 3"),
        ([[-0.03, 0, 0], [0.03, 0.01, 0], [0.03, 0.01, 0]], "coincide"),
        ([[0.03, -0.02, 0], [0.03, 0, 0], [0.03, 0.02, 0]], "collinear"),
        ([[-0.03, 0, 0], [0.03, 0.01, 0], [0.2, 0, 0]], "from the surface"),
    ],
)
def test_bad_contact_sets_are_refused(points, match):
    """Too few, coincident, collinear and far-away contacts raise ContactError."""
    obj = load_object("box")
    with pytest.raises(ContactError, match=match):
        project_contacts(obj, points)


def test_far_limit_is_ten_percent_of_the_size():
    """A contact 9 % of the size away is accepted, one 11 % away is refused."""
    obj = load_object("box")
    base = [[0.03, 0.02, 0.01], [0.03, -0.02, 0.01]]
    ok = project_contacts(obj, [[-0.03 - 0.09 * obj.size, 0, 0], *base])
    assert ok.distances[0] == pytest.approx(0.09 * obj.size)
    with pytest.raises(ContactError):
        project_contacts(obj, [[-0.03 - 0.11 * obj.size, 0, 0], *base])
    assert tol.contact_distance == 0.10


def test_points_inside_the_object_move_out_to_the_surface():
    """Points inside project to the nearest facet (distance = depth below it)."""
    obj = load_object("box")
    c = project_contacts(obj, [[-0.025, 0, 0], [0.028, 0.02, 0.01], [0.028, -0.02, 0.01]])
    np.testing.assert_allclose(c.distances, [0.005, 0.002, 0.002], atol=1e-15)
    np.testing.assert_allclose(c.positions[:, 0], [-0.03, 0.03, 0.03], atol=1e-15)


def test_nonfinite_and_malformed_points_are_input_errors():
    """NaN coordinates and wrong shapes raise InputError with a clear message."""
    obj = load_object("box")
    with pytest.raises(InputError, match="finite"):
        project_contacts(obj, [[np.nan, 0, 0], [0.03, 0.01, 0], [0.03, -0.01, 0]])
    with pytest.raises(InputError, match="3 coordinates"):
        project_contacts(obj, "0.03,0;0.03,0.01,0;0,0,0.05")


def test_check_contact_geometry_scales_with_the_object_size():
    """Coincidence is judged relative to the object size, not in absolute metres."""
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1.0, 0]])
    check_contact_geometry(pts * 1e-3, size=1e-3)  # a 1 mm object with 1 mm spacing: fine
    with pytest.raises(ContactError):
        check_contact_geometry(pts * 1e-3, size=10.0)


def test_a_contact_over_a_concavity_warns_that_it_touches_air(tmp_path):
    """A thick ring: a contact on its hull's top disc over the hole is ~2 cm from the real surface."""
    import warnings as w

    from handpose.exceptions import HandposeWarning

    ring = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    path = tmp_path / "ring.obj"
    ring.export(path)
    with w.catch_warnings():
        w.simplefilter("ignore")
        obj = load_object(path, mass=0.1, surface="hull")
    with pytest.warns(
        HandposeWarning, match=r"contact 1 lies on the convex hull of 'ring' up to \d+(\.\d+)? mm"
    ):
        project_contacts(obj, [[0.0, 0.0, 0.025], [0.035, 0.0, 0.0], [-0.03, 0.018, 0.0]])
    with w.catch_warnings():  # contacts on the ring's own outer wall: no warning
        w.simplefilter("error")
        project_contacts(obj, [[0.0, 0.035, 0.0], [0.035, 0.0, 0.0], [-0.03, 0.018, 0.0]])


@pytest.mark.parametrize("name", SHIPPED)
def test_projecting_projected_contacts_changes_no_bit(name):
    """Contacts already on the hull come back bit for bit: a grasp re-solved from its JSON is the same.

    (A point off an edge gets the normal-cone direction, its projection onto the edge the
    facets' mean normal: the fixed point is reached after the first projection.)
    """
    obj = load_object(name)
    rng = np.random.default_rng(3)
    points, _ = trimesh.sample.sample_surface(obj.hull, 60, seed=3)
    points = points + rng.normal(scale=0.01 * obj.size, size=points.shape)  # near, on either side
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for triple in points.reshape(20, 3, 3):
            first = project_contacts(obj, triple)
            on = project_contacts(obj, np.asarray(first.positions))
            again = project_contacts(obj, np.asarray(on.positions))
            assert np.array_equal(on.positions, first.positions)
            assert np.array_equal(again.positions, on.positions)
            assert np.array_equal(again.normals, on.normals)
            assert np.array_equal(again.frames, on.frames)
            assert np.array_equal(again.distances, np.zeros(3))


# ---- the real surface (surface="mesh") ----
def two_cubes(gap: float = 0.02, side: float = 0.04) -> trimesh.Trimesh:
    """Two disjoint cubes in one mesh, ``gap`` apart along x (a closed, non-convex body)."""
    a = trimesh.creation.box(extents=(side, side, side))
    b = a.copy()
    a.apply_translation([-(side + gap) / 2, 0, 0])
    b.apply_translation([(side + gap) / 2, 0, 0])
    return trimesh.util.concatenate([a, b])


def ring_object(surface: str):
    ring = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return object_from_mesh(ring, mass=0.1, name="ring", surface=surface)


def test_a_contact_over_a_concavity_lands_on_the_real_surface():
    """On the mesh model a point over the ring's hole goes to the ring itself, with its face normal."""
    obj = ring_object("mesh")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing touches air
        c = project_contacts(obj, [[0.0, 0.016, 0.025], [0.035, 0.0, 0.0], [-0.03, 0.018, 0.0]])
    mesh = trimesh.Trimesh(obj.mesh.vertices, obj.mesh.faces, process=False)
    _, dist, tri = trimesh.proximity.closest_point(mesh, np.asarray(c.positions))
    np.testing.assert_allclose(dist, 0.0, atol=1e-12)
    # the first contact: on the ring's inner rim (2 cm from the axis), 4 mm from the point
    assert c.positions[0][2] == pytest.approx(0.025, abs=1e-12)
    assert np.hypot(*c.positions[0][:2]) == pytest.approx(0.02, rel=0.01)
    assert c.distances[0] == pytest.approx(0.004, rel=0.05)
    np.testing.assert_allclose(c.normals[1], [1.0, 0.0, 0.0], atol=0.05)  # the outer wall's face
    assert c.surface == "mesh" and np.all(c.surface_distances == 0.0)


def test_the_hull_model_reports_each_contacts_distance_from_the_real_surface():
    """surface="hull" keeps the hull's contact over the hole and says it is ~2 cm from the ring."""
    obj = ring_object("hull")
    with pytest.warns(Warning, match="touch air"):
        c = project_contacts(obj, [[0.0, 0.0, 0.025], [0.035, 0.0, 0.0], [-0.03, 0.018, 0.0]])
    np.testing.assert_allclose(c.positions[0], [0.0, 0.0, 0.025], atol=1e-12)
    assert c.surface == "hull"
    assert c.surface_distances[0] == pytest.approx(0.02, rel=0.01)
    assert c.surface_distances[1] < 1e-9


@pytest.mark.parametrize("name", SHIPPED)
def test_convex_objects_give_the_same_contacts_on_both_surface_models(name):
    """A closed convex mesh is its own hull: mesh and hull models agree bit for bit."""
    mesh, hull = load_object(name), load_object(name, surface="hull")
    rng = np.random.default_rng(3)
    pts = trimesh.sample.sample_surface(mesh.mesh, 5, seed=3)[0] + rng.normal(size=(5, 3)) * 0.02 * mesh.size
    a, b = project_contacts(mesh, pts), project_contacts(hull, pts)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.normals, b.normals)


def test_a_point_between_two_cubes_goes_onto_a_cube():
    """The gap between two cubes is no surface: a point there moves onto the nearer cube's face."""
    obj = object_from_mesh(two_cubes(), mass=0.2, name="cubes")
    c = project_contacts(obj, [[-0.008, 0.0, 0.0], [-0.03, 0.021, 0.0], [-0.03, -0.021, 0.005]])
    np.testing.assert_allclose(c.positions[0], [-0.01, 0.0, 0.0], atol=1e-12)  # the left cube's face
    np.testing.assert_allclose(c.normals[0], [1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(ContactError, match="contact 1 .* is 20 mm from the surface"):  # the hull's top
        points = [[-0.008, 0.0, 0.0], [-0.03, 0.021, 0.0], [-0.03, -0.021, 0.005]]
        project_contacts(obj.with_surface("hull"), points)


def test_a_vertex_normal_of_the_real_mesh_is_angle_weighted():
    """At a corner of a dented box met by faces of 1 and 2 triangles, the normal is the diagonal.

    The plain mean of the 5 triangles' normals would be tilted to (1, 2, 2)/3.
    """
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04)).subdivide().subdivide()
    v = np.array(box.vertices)
    v[np.argmin(np.linalg.norm(v - [-0.02, 0, 0], axis=1)), 0] += 0.005  # a dent: not convex
    obj = object_from_mesh(trimesh.Trimesh(v, box.faces, process=False), mass=0.1, name="dented")
    assert not obj.on_hull
    c = project_contacts(obj, [[0.02, 0.02, 0.02], [-0.02, 0.01, 0.01], [0.0, -0.02, 0.01]])
    np.testing.assert_allclose(c.positions[0], [0.02, 0.02, 0.02], atol=1e-15)
    np.testing.assert_allclose(c.normals[0], np.ones(3) / math.sqrt(3), atol=1e-12)


def test_an_open_mesh_has_a_surface_to_touch_with_outward_normals():
    """A box without its top: contacts on its walls, normals outward however it is wound."""
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    box.update_faces(box.face_normals[:, 2] < 0.5)
    for mesh in (box, box.copy()):
        if mesh is not box:
            mesh.invert()
        with pytest.warns(Warning, match="not a closed volume"):
            obj = object_from_mesh(mesh, mass=0.2)
        c = project_contacts(obj, [[0.035, 0.0, 0.0], [-0.035, 0.01, 0.0], [0.0, 0.0, -0.06]])
        np.testing.assert_allclose(c.normals, [[1, 0, 0], [-1, 0, 0], [0, 0, -1]], atol=1e-12)
        assert obj.mass_from == "hull"


def test_an_unknown_surface_model_is_refused():
    """Surface must be mesh or hull; the error names both."""
    with pytest.raises(InputError, match="unknown surface 'convex'; known: mesh, hull"):
        load_object("box", surface="convex")


def test_an_inconsistently_wound_open_mesh_gets_consistent_outward_normals():
    """An open box with every other face flipped: each wall's normals point out."""
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    box.update_faces(box.face_normals[:, 2] < 0.5)
    faces = np.array(box.faces)
    faces[::2] = faces[::2, ::-1]
    mesh = trimesh.Trimesh(box.vertices, faces, process=False)
    with pytest.warns(Warning, match="not a closed volume"):
        obj = object_from_mesh(mesh, mass=0.2)
    centres = obj.mesh_geometry.triangles.mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", obj.touched_normals, centres) > 0)
