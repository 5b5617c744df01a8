"""Objects from meshes: hulls, mass properties, messy inputs and bad files."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from handpose.exceptions import HandposeWarning, InputError, MeshError, UnknownName
from handpose.geometry.objects import load_object, object_from_mesh, shipped_objects
from handpose.inputs import DEFAULT_DENSITY
from tests.conftest import ROOT, SHIPPED


def test_shipped_objects_are_listed():
    """Every shipped object has a TOML and a mesh and is listed by name."""
    assert shipped_objects() == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_mass_properties_agree_with_trimesh(name):
    """Volume, COM and inertia about the COM equal trimesh's own values for the closed mesh."""
    obj = load_object(name)
    ref = trimesh.load(obj.source, force="mesh")
    ref.apply_scale(obj.scale)
    ref.density = obj.mass / ref.volume
    assert obj.mass_from == "mesh" and obj.convex and obj.watertight
    assert obj.volume == pytest.approx(ref.volume, rel=1e-12)
    np.testing.assert_allclose(obj.com, ref.center_mass, atol=1e-10 * obj.size)
    scale = np.abs(ref.moment_inertia).max()
    np.testing.assert_allclose(obj.inertia, ref.moment_inertia, rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(obj.spatial_inertia.inertia, obj.inertia, atol=1e-18)
    assert obj.spatial_inertia.mass == obj.mass


def test_box_mass_properties_are_analytic():
    """The 6 x 8 x 10 cm box: volume abc, COM at 0, I = m/12 (b^2 + c^2, ...)."""
    obj = load_object("box")
    a, b, c = 0.06, 0.08, 0.10
    m = obj.mass
    assert obj.volume == pytest.approx(a * b * c, rel=1e-14)
    np.testing.assert_allclose(obj.com, 0.0, atol=1e-17)
    expected = m / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    np.testing.assert_allclose(obj.inertia, expected, rtol=1e-12, atol=1e-18)


def test_cylinder_mass_properties_are_those_of_its_48_gon_prism():
    """The cylinder is a regular 48-gon prism: its volume, I_zz, I_xx from its section.

    The PLY stores float32 coordinates, hence the 1e-6 tolerance.
    """
    obj = load_object("cylinder")
    n, r, h, m = 48, 0.03, 0.12, obj.mass
    area = 0.5 * n * r**2 * math.sin(2 * math.pi / n)
    assert obj.volume == pytest.approx(area * h, rel=1e-6)
    # polar second moment of area of a regular n-gon with circumradius r
    J = n * r**4 * math.sin(2 * math.pi / n) * (2 + math.cos(2 * math.pi / n)) / 12
    Izz = m * J / area
    Ixx = m * (J / 2 / area + h**2 / 12)
    np.testing.assert_allclose(np.diag(obj.inertia), [Ixx, Ixx, Izz], rtol=1e-6)


def test_sphere_is_close_to_the_analytic_ball():
    """The icosphere's inertia is within 1 % of the ball's 2/5 m r^2."""
    obj = load_object("sphere")
    np.testing.assert_allclose(np.diag(obj.inertia), 0.4 * obj.mass * 0.035**2, rtol=0.01)


def test_density_default_and_mass_override():
    """Without mass or density: 1000 kg/m^3, reported; a mass overrides the TOML's."""
    obj = load_object(Path(load_object("box").source))
    assert obj.mass_source == "default density"
    assert obj.density == DEFAULT_DENSITY
    assert obj.mass == pytest.approx(1000 * 0.06 * 0.08 * 0.10)
    heavy = load_object("box", mass=2.0)
    assert heavy.mass == 2.0 and heavy.mass_source == "mass"
    dense = load_object("box", density=500.0)
    assert dense.mass == pytest.approx(500 * 0.06 * 0.08 * 0.10) and dense.mass_source == "density"
    egg = load_object("egg")
    assert egg.mass_source == "density" and egg.density == pytest.approx(1030.0)


def test_scale_turns_millimetres_into_metres(tmp_meshes):
    """A millimetre box with scale 0.001 has the same size and inertia as a metre box."""
    obj = load_object(tmp_meshes["mm"], scale=0.001, mass=0.3)
    assert obj.size == pytest.approx(0.10)
    ref = load_object("box")
    np.testing.assert_allclose(obj.inertia, ref.inertia, rtol=1e-12)


def test_unscaled_millimetre_file_warns_about_the_scale(tmp_meshes):
    """A 100 'm' box is usable but suspicious: a warning names the scale.

    Without a mass, water's density would make it 4.8e8 kg, outside the accepted masses: an
    error that names the density, the volume and the scale.
    """
    with pytest.warns(HandposeWarning, match="scale"):
        load_object(tmp_meshes["mm"], mass=1.0)
    with pytest.warns(HandposeWarning, match="scale"), pytest.raises(InputError, match="check the scale"):
        load_object(tmp_meshes["mm"])


def test_scale_does_not_change_the_shape_until_the_size_limit(tmp_meshes):
    """A 10 cm box at scale 1e-3 is a 0.1 mm box, not 'flat'; below the size range it is refused."""
    box = ROOT / "objects" / "box.stl"
    with pytest.warns(HandposeWarning, match="scale"):
        small = load_object(box, scale=1e-3, mass=1e-6)
    ref = load_object(box, mass=1e-6)
    assert small.size == pytest.approx(1e-3 * ref.size, rel=1e-12)
    np.testing.assert_allclose(small.inertia, 1e-6 * ref.inertia, rtol=1e-9)
    with pytest.raises(InputError, match="from 0.1 mm to 1000 m across"):
        load_object(box, scale=1e-6, mass=1.0)


def test_noisy_scan_is_accepted_with_a_warning(tmp_meshes):
    """A scanned-looking noisy sphere is not convex: on its hull model, with a warning."""
    with pytest.warns(HandposeWarning, match="not convex"):
        obj = load_object(tmp_meshes["noisy"], mass=0.2, surface="hull")
    assert not obj.convex and obj.watertight and obj.mass_from == "mesh"
    assert len(obj.mesh.faces) > 10000
    assert obj.hull.is_convex and obj.hull.volume >= obj.mesh.volume
    assert obj.volume == pytest.approx(obj.mesh.volume, rel=1e-12)


def test_open_mesh_is_accepted_with_a_warning(tmp_meshes):
    """A box without its top face is not watertight: the hull closes it, with a warning."""
    with pytest.warns(HandposeWarning, match="not watertight"):
        obj = load_object(tmp_meshes["open"], mass=0.3)
    assert not obj.watertight and obj.mass_from == "hull"
    assert obj.volume == pytest.approx(0.06 * 0.08 * 0.10, rel=1e-6)  # binary STL: float32


def test_non_convex_ring_has_its_own_mass_properties(tmp_meshes):
    """A closed thick ring keeps its own volume and inertia (its hull is 1.48x its volume).

    Density-based mass is then right (with the hull's volume it was 48 % too high), and the
    warning states the ratio.
    """
    stated = r"not convex \(its convex hull's volume is 4\d(\.\d+)? % larger than its own"
    with pytest.warns(HandposeWarning, match=stated):
        obj = load_object(tmp_meshes["ring"], density=1000.0, surface="hull")
    r1, r2, h = 0.02, 0.035, 0.05
    np.testing.assert_allclose(obj.com, 0.0, atol=1e-12)
    assert obj.mass_from == "mesh"
    assert obj.volume == pytest.approx(math.pi * (r2**2 - r1**2) * h, rel=0.02)
    assert obj.mass == pytest.approx(1000.0 * obj.volume, rel=1e-12)
    # a thick-walled tube about its axis: m (r1^2 + r2^2) / 2
    assert obj.inertia[2, 2] == pytest.approx(obj.mass * (r1**2 + r2**2) / 2, rel=0.02)


def t_junctions(mesh: trimesh.Trimesh, count: int) -> trimesh.Trimesh:
    """The mesh with ``count`` edges split at their midpoint on one side only (T-junctions).

    Face (a, b, c) becomes (a, m, c) and (m, b, c); its neighbour across a-b stays, and the
    zero-area filler (a, b, m) closes the seam, as exporters write it: still watertight and
    consistently wound, with ``count`` zero-area faces.
    """
    vertices = [np.asarray(v, dtype=float) for v in mesh.vertices]
    faces = [list(f) for f in mesh.faces]
    for k in range(count):
        a, b, c = faces[7 * k]
        vertices.append(0.5 * (vertices[a] + vertices[b]))
        m = len(vertices) - 1
        faces[7 * k] = [a, m, c]
        faces += [[m, b, c], [a, b, m]]
    return trimesh.Trimesh(np.array(vertices), np.array(faces), process=False)


@pytest.mark.parametrize("fmt", ["stl", "obj", "ply"])
def test_zero_area_faces_keep_a_closed_mesh_closed(tmp_path, fmt):
    """A watertight ring with T-junction fillers is still closed: its own mass properties, to 1e-12.

    Removing the zero-area fillers before the closedness test opened it, and the mass
    properties were its hull's (1.48 x its volume).
    """
    ring = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    ring.apply_translation([0.01, -0.02, 0.03])
    seamed = t_junctions(ring, 5)
    assert seamed.is_watertight and seamed.is_winding_consistent
    assert (seamed.area_faces < 1e-15).sum() == 5
    seamed.export(tmp_path / f"seamed.{fmt}")
    with pytest.warns(HandposeWarning, match="not convex"):
        plain = object_from_mesh(ring, density=1000.0, surface="hull")
        obj = object_from_mesh(seamed, density=1000.0, surface="hull")
        read = load_object(tmp_path / f"seamed.{fmt}", density=1000.0, surface="hull")  # merged again
    for o, rel in ((obj, 1e-12), (read, 1e-6)):  # files store 6 to 8 digits (binary STL float32)
        assert o.watertight and o.mass_from == "mesh"
        assert len(o.mesh.faces) == len(ring.faces) + 10  # the fillers are kept
        assert o.volume == pytest.approx(plain.volume, rel=rel)
        np.testing.assert_allclose(o.com, plain.com, atol=rel * plain.size)
        np.testing.assert_allclose(o.inertia, plain.inertia, atol=rel * np.abs(plain.inertia).max())
        assert o.mass == pytest.approx(1000.0 * o.volume, rel=1e-12)


def test_a_box_with_t_junctions_is_a_closed_convex_box():
    """Zero-area faces neither open a box nor make it non-convex; fingers touch facets with normals."""
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    obj = object_from_mesh(t_junctions(box, 1), mass=0.5)  # no warning: closed and convex
    assert obj.watertight and obj.convex and obj.mass_from == "mesh"
    assert (obj.hull.area_faces > 1e-12).all()
    a, b, c = 0.06, 0.08, 0.10
    np.testing.assert_allclose(obj.com, 0.0, atol=1e-15)
    np.testing.assert_allclose(
        obj.inertia, np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * 0.5 / 12, rtol=1e-12, atol=1e-18
    )


def test_an_open_box_has_the_mass_properties_of_its_closed_hull():
    """An open box off the origin, with T-junction points: the hull's COM, volume and inertia are analytic."""
    a, b, c = 0.06, 0.08, 0.10
    centre = np.array([0.3, -0.2, 0.1])
    box = t_junctions(trimesh.creation.box(extents=(a, b, c)), 1)
    box.update_faces(np.asarray(box.face_normals)[:, 2] < 0.5)  # no top
    box.apply_translation(centre)
    with pytest.warns(HandposeWarning, match="not watertight"):
        obj = object_from_mesh(box, mass=0.5)
    assert obj.mass_from == "hull"
    assert obj.volume == pytest.approx(a * b * c, rel=1e-12)
    np.testing.assert_allclose(obj.com, centre, atol=1e-13 * obj.size)
    expected = np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * 0.5 / 12
    np.testing.assert_allclose(obj.inertia, expected, rtol=1e-12, atol=1e-12 * expected.max())


def test_inverted_and_boxy_convex_meshes_are_convex(tmp_path):
    """A box wound inside out, and a box whose faces are split in many triangles: convex, no warning."""
    import trimesh

    box = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    inverted.export(tmp_path / "inverted.stl")
    boxy = box.subdivide().subdivide()
    boxy.export(tmp_path / "boxy.obj")
    for name in ("inverted.stl", "boxy.obj"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            obj = load_object(tmp_path / name, mass=0.3)
        assert obj.convex and obj.mass_from == "mesh"
        assert obj.volume == pytest.approx(0.06 * 0.08 * 0.10, rel=1e-6)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "maker, match",
    [
        (lambda d: d / "missing.stl", "not found"),
        (lambda d: write(d / "empty.stl", ""), "empty"),
        (lambda d: write(d / "garbage.ply", "this is not a mesh\n"), "cannot read|no triangles"),
        (lambda d: write(d / "mesh.xyzw", "1 2 3\n"), "unsupported mesh format"),
        (
            lambda d: write(d / "flat.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n"),
            "flat",
        ),
        (
            lambda d: write(
                d / "nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n"
            ),
            "non-finite",
        ),
        (lambda d: d, "directory"),
    ],
)
def test_bad_mesh_files_raise_mesh_error(tmp_path, maker, match):
    """Missing, empty, unreadable, unsupported, flat, non-finite meshes raise MeshError."""
    with pytest.raises(MeshError, match=match):
        load_object(maker(tmp_path))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass": 0},
        {"mass": -1},
        {"mass": math.nan},
        {"density": 0},
        {"density": math.inf},
        {"scale": 0},
        {"scale": -0.001},
        {"scale": math.nan},
        {"mass": "heavy"},
    ],
)
def test_bad_mass_density_scale_raise_input_error(kwargs):
    """mass, density and scale must be positive and finite numbers."""
    with pytest.raises(InputError):
        load_object("box", **kwargs)


def test_mass_and_density_together_are_refused():
    """Giving both mass and density is ambiguous and refused."""
    with pytest.raises(InputError, match="either mass or density"):
        load_object("box", mass=1.0, density=1000.0)


def test_unknown_object_name_lists_the_known_ones():
    """An unknown shipped name says which names exist."""
    with pytest.raises(UnknownName, match="known: bottle, box, cylinder, egg, sphere"):
        load_object("boxx")


def test_object_toml_path_and_all_formats_load():
    """A shipped object loads by name and by its TOML path; STL/OBJ/PLY/OFF/GLB all read."""
    from handpose._resources import data_dir

    by_name = load_object("bottle")
    by_path = load_object(data_dir("objects") / "bottle.toml")
    assert by_name.mass == by_path.mass and by_name.volume == by_path.volume
    suffixes = {Path(load_object(n).source).suffix for n in SHIPPED}
    assert suffixes == {".stl", ".obj", ".ply", ".off", ".glb"}


def test_object_arrays_are_read_only():
    """COM and inertia handed out by a RigidObject cannot be modified."""
    obj = load_object("box")
    for a in (obj.com, obj.inertia):
        with pytest.raises(ValueError):
            a[0] = 1.0


def test_a_nearly_convex_mesh_states_how_much_larger_its_hull_is(tmp_path):
    """A 10 cm box with a 1.2 mm dent: its hull is 0.4 % larger, not "1 x" its volume."""
    import re

    v = [[x, y, z] for x in (-0.05, 0.05) for y in (-0.05, 0.05) for z in (-0.05, 0.05)]
    v.append([0.0, 0.0, 0.05 - 0.0012])  # the centre of the top face, pushed in
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    faces = [f for f in box.faces.tolist() if not all(box.vertices[i][2] > 0 for i in f)]
    index = {tuple(np.round(p, 9)): i for i, p in enumerate(np.array(v))}
    faces = [[index[tuple(np.round(box.vertices[i], 9))] for i in f] for f in faces]
    top = [index[(x, y, 0.05)] for x, y in ((-0.05, -0.05), (0.05, -0.05), (0.05, 0.05), (-0.05, 0.05))]
    faces += [[top[k], top[(k + 1) % 4], 8] for k in range(4)]
    mesh = trimesh.Trimesh(v, faces, process=False)
    trimesh.repair.fix_normals(mesh)
    assert mesh.is_watertight and mesh.volume > 0
    mesh.export(tmp_path / "dented.stl")
    with pytest.warns(HandposeWarning, match="not convex") as caught:
        load_object(tmp_path / "dented.stl", density=1000.0, surface="hull")
    text = " ".join(str(w.message) for w in caught)
    expected = (mesh.convex_hull.volume / mesh.volume - 1) * 100
    stated = float(re.search(r"its convex hull's volume is ([\d.e+-]+) % larger than its own", text).group(1))
    assert stated == pytest.approx(expected, rel=2e-3) and 0.3 < stated < 0.5
