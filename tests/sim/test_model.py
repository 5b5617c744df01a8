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
        assert sim.pieces is not None and geoms == len(sim.pieces) >= 3
        axis = np.array([0.0, 0.0, 0.0])  # the hole's centre: inside the hull, outside every piece
        from scipy.spatial import ConvexHull

        for v, _ in sim.pieces:
            eq = ConvexHull(v).equations
            assert (axis @ eq[:, :3].T + eq[:, 3] > 0).any()
        done = hsim.run_check(sim, ["nominal"])
        assert done.ok, done.cases[0].reasons
