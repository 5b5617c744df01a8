"""The pipeline's own functions: the solve in two steps, the scene checks, the margins, the check's input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handpose.exceptions import ContactError, HandposeWarning, InputError, UnknownName
from handpose.geometry.objects import load_object
from handpose.inputs import DEFAULT_MARGIN, margins
from handpose.io.scene import Scene
from handpose.pipeline import (
    add_hand,
    check_hand,
    check_scene,
    planning_margins,
    planning_response,
    simulation_input,
    solve,
    solve_contacts,
    solve_object,
)


@pytest.fixture(scope="module")
def egg():
    return load_object("egg")


def test_solve_object_is_the_posture_then_the_hand(egg):
    """solve_contacts then add_hand gives solve_object's posture, forces and hand, number for number."""
    scene = Scene(object="egg", hand="allegro_right", mu=0.5)
    whole = solve_object(egg, scene)
    first = solve_contacts(egg, scene)
    assert first.hand is None and first.posture.feasible
    both = add_hand(first)
    assert both.hand is not None and both.hand.ok == whole.hand.ok
    assert both.posture.cost == whole.posture.cost
    np.testing.assert_array_equal(both.posture.forces, whole.posture.forces)
    assert dict(both.hand.joints) == dict(whole.hand.joints)
    assert add_hand(both) is both  # the hand is on already: nothing is done again


def test_without_a_hand_add_hand_changes_nothing(egg):
    """No hand asked for: the posture solution is the whole solution (the same object)."""
    sol = solve_contacts(egg, Scene(object="egg", mu=0.5))
    assert add_hand(sol) is sol
    assert sol.posture.cost == solve(Scene(object="egg", mu=0.5)).posture.cost


def test_an_object_without_default_contacts_needs_contacts(egg):
    """No contacts given and none in the object's file: a ContactError naming --contacts."""
    bare = dataclasses.replace(egg, default_contacts=None)
    with pytest.raises(ContactError, match="--contacts"):
        solve_contacts(bare, Scene(object="egg", mu=0.5))


def test_check_hand_names_a_known_hand_or_none():
    """'none' and None give None; a known hand its name; an unknown one UnknownName naming the known."""
    assert check_hand(None) is None and check_hand("none") is None
    assert check_hand("allegro_right") == "allegro_right"
    with pytest.raises(UnknownName, match="allegro_right"):
        check_hand("alegro")


@pytest.mark.parametrize(
    "change, match",
    [
        ({"method": "magic"}, "unknown posture method"),
        ({"hand": "alegro"}, "unknown hand"),
        ({"margin": -1.0}, r"margin must be in \[1, 100\], got -1.0"),
    ],
)
def test_check_scene_refuses_bad_values_before_loading(change, match):
    """Bad method, hand or margin: a HandposeError before any mesh is read (the object does not exist)."""
    from handpose.exceptions import HandposeError

    with pytest.raises(HandposeError, match=match):
        check_scene(Scene(object="/no/such/mesh.stl", mu=0.5, **change))


def test_planning_margins_and_response_are_the_rules_modules():
    """The scene's margins, else the rules module's; the response: stiffness with a hand, else min_norm."""
    assert planning_margins(Scene(object="egg"), 2.0) == margins(None, None, 2.0, None)
    assert planning_margins(Scene(object="egg"), 2.0)[0] == DEFAULT_MARGIN
    assert planning_margins(Scene(object="egg", margin=3.0, min_normal=0.5), 2.0)[:2] == (3.0, 0.5)
    assert planning_response(Scene(object="egg", hand="allegro_right")) == "stiffness"
    assert planning_response(Scene(object="egg")) == "min_norm"


def test_simulation_input_places_the_solution_in_the_world(egg):
    """The check's input: contacts and forces turned by the posture, the object's mass, the scene's mu."""
    sol = solve(Scene(object="egg", mu=0.5))
    sim = simulation_input(sol)
    R = np.asarray(sol.posture.object_pose)[:3, :3]
    np.testing.assert_allclose(sim.forces, np.asarray(sol.posture.forces) @ R.T)
    np.testing.assert_allclose(sim.normals, np.asarray(sol.contacts.normals) @ R.T)
    assert sim.mass == egg.mass and sim.hand is None and np.all(sim.mu == 0.5)


def test_simulation_input_refuses_what_holds_nothing(egg):
    """An infeasible posture (frictionless, squeezed): InputError 'nothing to check', not a simulation."""
    sol = solve(Scene(object="egg", mu=0.0, margin=2.0, min_normal=1.0))
    assert not sol.posture.feasible
    with pytest.raises(InputError, match="nothing to check"):
        simulation_input(sol)


def test_a_stiffness_search_that_finds_nothing_warns_and_reports_min_norm():
    """The shipped box in the hand at S 2: no stiffness posture within the torque limits under pushes.

    The min_norm posture is kept: a HandposeWarning says why, and the JSON's response names it.
    """
    scene = Scene(object="box", hand="allegro_right", mu=0.5, margin=2.0)
    with pytest.warns(HandposeWarning, match="stiffness response .* found no posture .* min_norm"):
        sol = solve(scene)
    assert planning_response(scene) == "stiffness"
    assert sol.posture.friction.response == "min_norm"
    assert sol.to_dict()["posture"]["response"] == "min_norm"
