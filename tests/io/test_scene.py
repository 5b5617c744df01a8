"""Scene files and the override rules the CLI relies on."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.inputs import parse_mu, parse_posture
from handpose.io.scene import Scene, load_scene
from tests.conftest import ROOT


def test_scene_keys_are_read(tmp_path):
    """Every key of a scene TOML lands in the Scene; a relative mesh path is resolved."""
    p = tmp_path / "s.toml"
    p.write_text(
        'object = "meshes/part.stl"\nscale = 0.001\nmass = 0.2\n'
        "contacts = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]\n"
        'posture = [10, -20]\ngravity = 9.8\nhand = "none"\nmu = [0.5, 0.6, 0.7]\nmethod = "numeric"\n'
    )
    s = load_scene(p)
    assert s.object == str(tmp_path / "meshes/part.stl")
    assert (s.scale, s.mass, s.density, s.gravity) == (0.001, 0.2, None, 9.8)
    np.testing.assert_array_equal(s.contacts, np.eye(3)[[2, 0, 1]])
    assert s.posture == (10.0, -20.0) and s.mu == (0.5, 0.6, 0.7) and s.method == "numeric"
    assert s.title == "s"


def test_shipped_names_stay_names(tmp_path):
    """A scene's object = "box" is a shipped name, not a path."""
    p = tmp_path / "s.toml"
    p.write_text('object = "box"\n')
    assert load_scene(p).object == "box"


def test_override_mass_clears_density_and_vice_versa():
    """A flag's mass replaces the scene's density (and the other way round); None is ignored."""
    s = Scene(object="box", density=800.0)
    assert s.override(mass=0.3).density is None and s.override(mass=0.3).mass == 0.3
    t = Scene(object="box", mass=0.3).override(density=500.0)
    assert t.mass is None and t.density == 500.0
    assert s.override(mass=None) == s
    with pytest.raises(InputError):
        s.override(mass=1.0, density=2.0)


@pytest.mark.parametrize(
    "text, match",
    [
        ('object = "box"\nmass = 1\ndensity = 2\n', "both mass and density"),
        ('object = "box"\nmass = "heavy"\n', "must be a number"),
        ("object = 3\n", "must be a name or a path"),
        ('object = "box"\nposture = [1, 2, 3]\n', "PHI,THETA"),
        ('object = "box"\nmu = -0.5\n', r"mu must be in \[0, 10\]"),
        ('object = "box"\nmu = true\n', "must be a number"),
        ('object = "box"\nposture = [true, 0]\n', "must be a number"),
        ('object = "box"\ncontacts = [[true, 0, 0], [0, 1, 0], [0, 0, 1]]\n', "must be numbers"),
        ('object = "box"\nmass = true\n', "must be a number"),
        ('object = "box"\nhand = 1\n', "must be a string"),
        ('object = "box"\nwhatever = 1\n', "unknown key 'whatever'"),
        ('object = "box"\nsurface = "convex"\n', "scene key 'surface': unknown surface 'convex'"),
        ('object = "box"\ncontacts = [[1, 2], [3, 4]]\n', "points"),
    ],
)
def test_bad_scenes_are_refused(tmp_path, text, match):
    """Malformed values and unknown keys raise InputError naming the key."""
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        load_scene(p)


def test_parse_helpers():
    """Posture and mu parse from strings and lists and refuse bad values."""
    assert parse_posture("10,-20") == (10.0, -20.0)
    assert parse_posture([1, 2]) == (1.0, 2.0)
    with pytest.raises(InputError):
        parse_posture("nan,1")
    assert parse_mu("0.5") == 0.5
    assert parse_mu("0.5,0.6,0.7") == (0.5, 0.6, 0.7)
    with pytest.raises(InputError):
        parse_mu("inf")


def test_a_scene_that_is_not_text_or_is_a_mesh_says_so(tmp_path):
    """A binary file as the scene, or a mesh passed where the scene goes: one clear InputError."""
    binary = tmp_path / "s.toml"
    binary.write_bytes(b"\xff\xfe\x00\x01 binary")
    with pytest.raises(InputError, match="not UTF-8"):
        load_scene(binary)
    with pytest.raises(InputError, match="is a mesh, not a scene file: pass it as --object"):
        load_scene(ROOT / "objects" / "box.stl")


def test_the_surface_model_is_a_scene_key(tmp_path):
    """Surface = "hull" in a scene selects the hull model; the default is the real mesh."""
    p = tmp_path / "s.toml"
    p.write_text('object = "box"\nsurface = "hull"\n')
    assert load_scene(p).surface == "hull"
    p.write_text('object = "box"\n')
    assert load_scene(p).surface == "mesh"
