"""Hand descriptions (robots/*.toml) and their Pinocchio models."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.exceptions import InputError, UnknownName
from handpose.hand.model import load_hand, load_hand_spec, shipped_hands
from tests.conftest import ROOT


def test_shipped_hands():
    """Both Allegro hands are described in robots/."""
    assert shipped_hands() == ["allegro_left", "allegro_right"]


def test_unknown_hand_lists_the_known_ones():
    """An unknown name says which hands exist (and 'none')."""
    with pytest.raises(UnknownName, match="known: allegro_left, allegro_right, none"):
        load_hand_spec("alegro")


def test_spec_reads_frames_tip_and_pregrasps():
    """The description gives the tip frames, the tip radius, the pad and pre-grasps."""
    spec = load_hand_spec("allegro_right")
    assert spec.fingers["thumb"].frame == "link_15.0_tip"
    assert spec.fingers["index"].frame == "link_3.0_tip"
    assert spec.tip_radius == 0.012
    assert np.linalg.norm(spec.pad_axis) == pytest.approx(1.0)
    assert len(spec.pregrasps) >= 1 and "ring" in spec.idle


def _variant(tmp_path, old: str, new: str):
    text = (ROOT / "robots" / "allegro_right.toml").read_text()
    assert old in text
    p = tmp_path / "hand.toml"
    p.write_text(text.replace(old, new))
    return p


def test_a_new_hand_is_a_new_file(tmp_path):
    """A description file outside robots/ loads by path, with no code change."""
    p = _variant(tmp_path, 'name = "allegro_right"', 'name = "my_allegro"')
    assert load_hand_spec(p).name == "my_allegro"
    assert load_hand(str(p)).spec.name == "my_allegro"


@pytest.mark.parametrize(
    "old, new, match",
    [
        ('frame = "link_15.0_tip"', 'frame = "no_such_frame"', "not in the URDF"),
        ('distribution = "example-robot-data"', 'distribution = "no-such-dist"', "pip install"),
        ("radius = 0.012", "", "lacks the key"),
        ('"joint_12.0", "joint_13.0"', '"joint_99.0", "joint_13.0"', "not in the URDF"),
    ],
)
def test_broken_descriptions_say_what_is_wrong(tmp_path, old, new, match):
    """A wrong frame, distribution, missing key or joint gives an InputError naming it."""
    p = _variant(tmp_path, old, new)
    with pytest.raises(InputError, match=match):
        load_hand(str(p)) if "URDF" in match else load_hand_spec(p)


def test_visual_geometry_marks_fingertips():
    """Visual meshes are attached to joints; the four tips are flagged as fingertips."""
    hand = load_hand("allegro_right")
    tips = [g.link for g in hand.geometry if g.fingertip]
    assert sorted(tips) == ["link_11.0_tip", "link_15.0_tip", "link_3.0_tip", "link_7.0_tip"]
    assert all(len(g.hull.faces) > 0 and g.radius > 0 and g.reach > 0 for g in hand.geometry)
