"""The MuJoCo scene: the object as its hull or its convex pieces, the hand's inputs checked."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.io.scene import Scene
from handpose.pipeline import simulation_input

pytest.importorskip("mujoco")

from handpose.sim import check as hsim  # noqa: E402
from tests.sim.grasps import planned  # noqa: E402


def test_bad_hand_input():
    """A tip link the URDF lacks, or joints missing from the IK angles: InputErrors naming them."""
    hand_sim = planned("box")
    bad_tip = dataclasses.replace(hand_sim.hand, tip_links=("link_15.0_tip", "link_3.0_tip", "nope"))
    with pytest.raises(InputError, match="no link 'nope'"):
        hsim.run_check(dataclasses.replace(hand_sim, hand=bad_tip), cases=["nominal"])
    few = dataclasses.replace(hand_sim.hand, joints=dict(list(hand_sim.hand.joints.items())[:10]))
    with pytest.raises(InputError, match="lacks"):
        hsim.run_check(dataclasses.replace(hand_sim, hand=few))


def test_a_non_convex_object_is_simulated_as_its_convex_pieces(tmp_path):
    """A ring on its real surface is simulated as its convex pieces (its hole open), and holds.

    On the hull model it is simulated as the hull, as before.
    """
    import trimesh

    from handpose.planning.planner import plan

    trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05).export(tmp_path / "ring.stl")
    import warnings

    for surface in ("mesh", "hull"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the hull model warns: not convex
            scene = Scene(object=str(tmp_path / "ring.stl"), hand="allegro_right", surface=surface)
            result = plan(scene, top=1, candidates=120)
        sim = simulation_input(result.grasps[0])
        model = hsim.SimModel(sim)
        geoms = len(model.object_geoms)
        if surface == "hull":
            assert sim.pieces is None and geoms == 1
            continue
        assert sim.pieces is not None and len(sim.pieces) >= 3 and geoms >= len(sim.pieces)
        axis = np.array([0.0, 0.0, 0.0])  # the hole's centre: inside the hull, outside every piece
        from scipy.spatial import ConvexHull

        for v, _ in sim.pieces:
            eq = ConvexHull(v).equations
            assert (axis @ eq[:, :3].T + eq[:, 3] > 0).any()
        done = hsim.run_check(sim, ["nominal"])
        assert done.ok, done.cases[0].reasons


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """A box piece (vertices, faces) from its corners."""
    import trimesh

    box = trimesh.creation.box(bounds=[lo, hi])
    return np.asarray(box.vertices), np.asarray(box.faces)


def test_the_mass_properties_are_the_objects_not_the_overlapping_pieces():
    """Two overlapping pieces (their volumes double-count the overlap) weigh nothing of their own.

    The simulated body has the object's mass, COM and inertia (MuJoCo's body_mass, body_ipos
    and principal body_inertia), not those MuJoCo would infer from the pieces.
    """
    from handpose.geometry.objects import load_object

    obj = load_object("box")
    sim = planned("box")
    lo, hi = np.asarray(obj.hull.vertices).min(axis=0), np.asarray(obj.hull.vertices).max(axis=0)
    mid = 0.5 * (lo + hi)
    left = _box(lo, [mid[0] + 0.01, hi[1], hi[2]])  # the two overlap over 2 cm of the box's 6
    right = _box([mid[0] - 0.01, lo[1], lo[2]], hi)
    model = hsim.SimModel(dataclasses.replace(sim, pieces=(left, right))).model
    body = model.body("object").id
    assert model.body_mass[body] == pytest.approx(obj.mass, rel=1e-12)
    assert np.allclose(model.body_ipos[body], obj.com, atol=1e-12)
    assert np.allclose(np.sort(model.body_inertia[body]), np.linalg.eigvalsh(obj.inertia), rtol=1e-9)
    assert (model.geom_bodyid == body).sum() == 2


def test_a_piece_standing_proud_of_a_contact_leaves_the_fingertip_room():
    """A piece 0.8 mm proud of a planned contact (remeshed pieces are) is cut to the contact's plane there.

    Nothing of the pieces is left inside the box bounding the fingertip sphere resting on the
    contact; the contact lies on a part's face with the planned normal; a piece away from the
    fingertip, and everything below the tangent plane, is kept.
    """
    from scipy.spatial import ConvexHull

    from handpose.sim.model import tip_room

    r = 0.012
    proud = _box([-0.03, -0.03, -0.04], [0.03, 0.03, 0.0008])  # the contact at 0 on its top, under 0.8 mm
    away = _box([0.05, -0.01, -0.04], [0.07, 0.01, 0.01])  # beyond the tip: untouched
    p, n = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    out = tip_room((proud, away), p, n, r, 1e-12)
    assert any(v is away[0] for v, _ in out)
    parts = [v for v, _ in out if v is not away[0]]
    assert 2 <= len(parts) <= 6
    for v in parts:  # each part outside one face of the box |x|, |y| <= r, 0 <= z <= 2 r
        beyond = [v[:, 0].min() >= r, v[:, 0].max() <= -r, v[:, 1].min() >= r, v[:, 1].max() <= -r]
        beyond += [v[:, 2].max() <= 1e-12, v[:, 2].min() >= 2 * r]
        assert any(beyond)
    rng = np.random.default_rng(0)
    below = rng.uniform([-0.03, -0.03, -0.04], [0.03, 0.03, 0.0], size=(500, 3))
    covered = np.zeros(len(below), dtype=bool)
    on_face = False
    for v in parts:
        eq = ConvexHull(v).equations
        covered |= (below @ eq[:, :3].T + eq[:, 3] <= 1e-12).all(axis=1)
        top = eq[np.argmax(eq[:, 2])]
        holds_p = (eq[:, :3] @ p[0] + eq[:, 3] <= 1e-12).all()
        on_face |= bool(np.allclose(top, [0, 0, 1, 0], atol=1e-12) and holds_p)
    assert covered.all() and on_face
    flush = _box([-0.03, -0.03, -0.04], [0.03, 0.03, 0.0])  # a piece whose face holds the contact
    kept = tip_room((flush,), p, n, r, 1e-12)
    assert len(kept) == 1 and kept[0][0] is flush[0]
