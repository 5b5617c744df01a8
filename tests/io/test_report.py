"""The JSON document and the summaries, on a solved box held by the Allegro hand."""

from __future__ import annotations

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from handpose.exceptions import NumericalError
from handpose.io.report import (
    GRASP_KEYS,
    dumps,
    hand_dict,
    plan_dict,
    plan_json,
    plan_summary,
    summary,
    to_dict,
    to_json,
)
from handpose.io.scene import Scene
from handpose.pipeline import solve


@pytest.fixture(scope="module")
def box():
    """The box held with friction by the right hand."""
    return solve(Scene(object="box", hand="allegro_right", mu=0.5))


def test_the_world_forces_hold_the_weight(box):
    """The world-frame forces sum to +Mg along Z and are the posture's rotation of the mesh-frame ones."""
    doc = to_dict(box)
    world = np.array([f["world_frame"] for f in doc["forces"]])
    mesh = np.array([f["object_frame"] for f in doc["forces"]])
    R = np.array(doc["posture"]["rotation"])
    np.testing.assert_allclose(world, mesh @ R.T, atol=1e-15)
    weight = doc["object"]["mass"] * doc["gravity"]
    np.testing.assert_allclose(world.sum(axis=0), [0.0, 0.0, weight], atol=1e-9 * weight)
    for f, k in zip(doc["forces"], range(len(mesh))):
        assert f["magnitude"] == pytest.approx(float(np.linalg.norm(mesh[k])), rel=1e-15)
        assert 0 < f["friction_usage"] <= f["worst_usage"] + 1e-12
    # the contact-frame components are the mesh-frame force in each contact's frame (eq. 3)
    for f, c in zip(doc["forces"], doc["contacts"]):
        np.testing.assert_allclose(np.array(c["frame"]) @ f["contact_frame"], f["object_frame"], atol=1e-12)
        assert f["normal_force"] == pytest.approx(-f["contact_frame"][2], abs=1e-12)  # Z_i points out


def test_the_json_text_round_trips_to_the_document(box):
    """to_json is the document as strict JSON (no NaN), numeric rows on one line, read back equal."""
    text = to_json(box)
    assert json.loads(text) == to_dict(box)
    assert text.endswith("}\n")
    assert re.search(r'"com": \[[^\n\]]*\]', text)  # a vector on one line
    assert '"NaN"' not in text and "Infinity" not in text


def test_dumps_keeps_numeric_arrays_on_one_line_and_refuses_nan():
    """The writer indents objects and lists of objects; numeric (nested) lists stay on one line."""
    assert dumps({"a": [[1.0, 2.0], [3, 4]], "b": [{"c": True}]}) == (
        '{\n  "a": [[1.0, 2.0], [3, 4]],\n  "b": [\n    {\n      "c": true\n    }\n  ]\n}'
    )
    assert dumps([True, False]) == "[\n  true,\n  false\n]"  # booleans are not numbers
    with pytest.raises(ValueError):
        dumps({"x": [math.nan]})


def test_a_non_finite_value_is_a_numerical_error(box):
    """A NaN reaching the writer is refused as a NumericalError, never written."""
    # the results refuse NaN when built, so the stand-in posture is a plain namespace
    read = {n: getattr(box.posture, n) for n in dir(box.posture) if not n.startswith("_")}
    post = SimpleNamespace(**{**read, "cost": math.nan})
    broken = SimpleNamespace(**{f: getattr(box, f) for f in ("scene", "object", "contacts", "grasp", "hand")})
    broken.posture, broken.check, broken.realized, broken.reason = post, None, box.realized, box.reason
    with pytest.raises(NumericalError, match="non-finite"):
        to_json(broken)


def test_the_hand_object_is_the_hand_result(box):
    """The JSON hand reads the HandResult's own fields: joints, fingertips, clearances, torques."""
    hand = box.hand
    doc = hand_dict(hand)
    assert doc == to_dict(box)["hand"]
    assert doc["ok"] is hand.ok and doc["reason"] == hand.reason
    assert doc["joints"] == dict(hand.joints)
    assert [(f["finger"], f["contact"], f["error"]) for f in doc["fingertips"]] == [
        (f.finger, f.contact, f.error) for f in hand.fingertips
    ]
    np.testing.assert_array_equal(doc["base_pose"], hand.base_pose)
    assert doc["torques"] == hand.torques and doc["torque_limit"] == hand.torque_limits
    assert doc["min_clearance"] == hand.min_clearance > 0
    json.dumps(doc, allow_nan=False)


def test_the_summary_states_the_solution(box):
    """The summary prints the cost to 6 digits, the posture angles in degrees, one row per force, the hand."""
    text = summary(box)
    post = box.posture
    cost = float(re.search(r"V = (\S+) N\^2", text).group(1))
    assert cost == pytest.approx(post.cost, rel=5e-6)
    phi = float(re.search(r"phi (\S+) deg", text).group(1))
    assert phi == pytest.approx(math.degrees(post.phi), abs=5e-4)
    rows = [line for line in text.splitlines() if re.match(r"\s+\d+\s+\(", line)]
    assert len(rows) == len(box.contacts)
    norms = [float(r.split()[-3]) for r in rows]  # |f| then f_n and usage
    np.testing.assert_allclose(norms, np.linalg.norm(post.forces, axis=1), atol=5e-5)
    assert "hand      allegro_right: ok" in text
    assert "NOT REALIZED" not in text


def _plan(grasps, realized=True, reason=None):
    """A stand-in plan (what the writers read of a Plan) around solved grasps."""
    return SimpleNamespace(
        scene=Scene(object="box"),
        object=grasps[0].object,
        settings={
            "hand": "allegro_right",
            "mu": (0.5,),
            "margin": 1.75,
            "min_normal": 0.1,
            "push": 0.3,
            "candidates": 10,
            "top": 2,
        },
        stages={
            "sampled": 8,
            "feasible": 5,
            "exact": 4,
            "reachable": 2,
            "torque_ok": 2,
            "checked": 0,
            "held": 0,
        },
        grasps=grasps,
        realized=realized,
        reason=reason,
        notes=("a note",),
        timings={},
    )


def test_plan_summary_is_one_row_per_grasp_with_its_numbers(box):
    """The plan's table ranks grasps with cost, angles, fingers and verdict; an unrealized plan says why."""
    points = solve(Scene(object="box", mu=0.5, posture=(150.0, 30.0)))  # point fingers, a given posture
    plan = _plan([box, points])
    text = plan_summary(plan)
    assert "sampled 8 of 10 asked for, feasible 5, exact 4, reachable 2, torque ok 2" in text
    assert "note      a note" in text
    rows = [line.split() for line in text.splitlines() if re.match(r"\s+\d+ ", line)]
    assert [int(r[0]) for r in rows] == [1, 2]
    for row, sol in zip(rows, plan.grasps):
        assert float(row[1]) == pytest.approx(sol.posture.cost, rel=5e-4)
        assert float(row[2]) == pytest.approx(math.degrees(sol.posture.phi), abs=5e-3)
        assert float(row[3]) == pytest.approx(math.degrees(sol.posture.theta), abs=5e-3)
        assert row[-1] == "-"  # not checked
    assert "thumb" in " ".join(rows[0]) and rows[0][-2] == "ok"
    assert "point fingers" in " ".join(rows[1]) and rows[1][-2] == "-"
    assert "NOT REALIZED" not in text
    assert plan_summary(_plan([box], realized=False, reason="no grasp held")).endswith(
        "NOT REALIZED: no grasp held\n"
    )


def test_plan_json_carries_each_grasp_as_its_solve(box):
    """Each planned grasp in the plan's JSON is its solve's document (same keys, same values), ranked."""
    plan = _plan([box, box])
    doc = plan_dict(plan)
    assert doc["kind"] == "plan" and [g["rank"] for g in doc["grasps"]] == [1, 2]
    solo = to_dict(box)
    for g in doc["grasps"]:
        assert {k: g[k] for k in GRASP_KEYS} == {k: solo[k] for k in GRASP_KEYS}
    assert doc["settings"]["mu"] == [0.5]  # tuples become lists
    assert json.loads(plan_json(plan)) == doc
