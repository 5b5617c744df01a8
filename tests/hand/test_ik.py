"""Allegro grasp IK, checked from the JSON with an independent URDF forward kinematics."""

from __future__ import annotations

import json
import math
import sys
import warnings

import numpy as np
import pytest
import trimesh

from handpose.hand.model import load_hand, load_hand_spec
from handpose.io.scene import Scene
from handpose.pipeline import solve
from tests.conftest import ROOT, SHIPPED, run_cli
from tests.urdf_fk import URDF

HANDS = ["allegro_right", "allegro_left"]


def solve_json(**scene) -> dict:
    """The schema-1 JSON document of a solve, through a JSON round trip."""
    sol = solve(Scene(**scene))
    return json.loads(json.dumps(sol.to_dict(), allow_nan=False))


def check_hand_independently(doc: dict, hand_name: str) -> None:
    """Check a JSON 'hand' against the URDF (own FK), the object and the contacts."""
    spec = load_hand_spec(hand_name)
    urdf = URDF(spec.urdf, spec.package_dir)
    hand = doc["hand"]
    assert hand["ok"] is True and hand["reason"] is None
    # every actuated joint, by URDF name, within its limits exactly
    revolute = {n: j for n, j in urdf.joints.items() if j.kind == "revolute"}
    assert set(hand["joints"]) == set(revolute)
    for name, angle in hand["joints"].items():
        assert revolute[name].lower <= angle <= revolute[name].upper, name
    # the object pose is the posture's rotation
    To = np.array(hand["object_pose"])
    np.testing.assert_allclose(To[:3, :3], doc["posture"]["rotation"], atol=1e-12)
    links = urdf.placements(np.array(hand["base_pose"]), hand["joints"])
    r = hand["tip_radius"]
    assert r == spec.tip_radius
    contacts = doc["contacts"]
    assert sorted(f["contact"] for f in hand["fingertips"]) == [0, 1, 2]
    for tip in hand["fingertips"]:
        c = contacts[tip["contact"]]
        p = To[:3, :3] @ np.array(c["position"]) + To[:3, 3]
        n = To[:3, :3] @ np.array(c["normal"])
        T = links[tip["frame"]]
        error = np.linalg.norm(T[:3, 3] - (p + r * n))
        assert error < 1e-4, (tip, error)  # 0.1 mm
        assert error == pytest.approx(tip["error"], abs=1e-9)
        # the contact is on the pad: within the cone around the pad axis, on the dome
        d = T[:3, :3].T @ -n
        assert math.degrees(math.acos(min(1.0, d @ spec.pad_axis))) <= math.degrees(spec.pad_cone) + 1e-9
        assert d @ spec.dome_axis >= -1e-9
        # the tip sphere touches the surface and does not enter it
        assert np.linalg.norm(T[:3, 3] - p) == pytest.approx(r, abs=1e-4)
    # clearance of every non-fingertip link, with trimesh's collision manager
    obj = trimesh.load(doc["object"]["source"], force="mesh").convex_hull
    obj.apply_scale(doc["object"]["scale"])
    obj.apply_transform(To)
    manager = trimesh.collision.CollisionManager()
    tips = {f.frame for f in spec.fingers.values()} | {f.frame for f in spec.idle.values()}
    for link, visuals in urdf.visuals.items():
        if link in tips:
            continue
        for k, (path, Tv) in enumerate(visuals):
            mesh = trimesh.load(path, force="mesh")
            manager.add_object(f"{link}_{k}", mesh, transform=links[link] @ Tv)
    distance = manager.min_distance_single(obj)
    assert distance >= 0.0
    assert hand["min_clearance"] == pytest.approx(distance, abs=1e-6)
    assert not manager.in_collision_single(obj)


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("hand", HANDS)
def test_shipped_objects_are_grasped(name, hand):
    """Default contacts of every shipped object: ok, < 0.1 mm, within limits, pads, clearance."""
    doc = solve_json(object=name, hand=hand)
    check_hand_independently(doc, hand)


def test_hand_is_deterministic():
    """Solving the same grasp twice gives the same configuration, to the last bit."""
    a = solve_json(object="egg", hand="allegro_right")["hand"]
    b = solve_json(object="egg", hand="allegro_right")["hand"]
    assert a["joints"] == b["joints"] and a["base_pose"] == b["base_pose"]


def test_given_posture_is_held_too():
    """A given (non-optimal) posture also gets a hand configuration at that posture."""
    doc = solve_json(object="cylinder", hand="allegro_right", posture=(30.0, 60.0))
    check_hand_independently(doc, "allegro_right")


def test_unreachable_large_object_says_why(tmp_path):
    """A 40 cm box held across: exit 3, the contacts are too far apart; JSON still written."""
    box = trimesh.creation.box(extents=(0.4, 0.3, 0.3))
    box.export(tmp_path / "big.stl")
    out = tmp_path / "r.json"
    r = run_cli(
        "solve",
        "--object",
        str(tmp_path / "big.stl"),
        "--mass",
        "1",
        "--contacts=-0.2,0,0;0.2,0.03,0.02;0.2,-0.03,0.02",
        "--hand",
        "allegro_right",
        "--json",
        str(out),
    )
    assert r.returncode == 3, r.stderr
    doc = json.loads(out.read_text())
    assert doc["hand"]["ok"] is False
    assert "too far apart" in doc["hand"]["reason"]
    assert doc["posture"]["cost"] > 0 and doc["realized"] is False
    assert "too far apart" in r.stderr and r.stderr.count("\n") == 1


def test_index_and_middle_too_close_says_why():
    """Index and middle contacts 1 cm apart on one face cannot both be touched: exit 3."""
    r = run_cli(
        "solve",
        "--object",
        "box",
        "--contacts=-0.03,0,0.02;0.03,0.005,0.03;0.03,-0.005,0.03",
        "--hand",
        "allegro_right",
        "--json",
        "-",
    )
    assert r.returncode == 3
    doc = json.loads(r.stdout)
    assert "too close" in doc["hand"]["reason"] and "24 mm" in doc["hand"]["reason"]


def test_four_contacts_cannot_be_held_by_three_fingers():
    """The hand uses three fingertips: four contacts are not realizable (exit 3)."""
    doc = solve_json(
        object="box",
        hand="allegro_right",
        contacts=np.array([[-0.03, 0, 0.02], [0.03, 0.02, 0.035], [0.03, -0.02, 0.03], [0, 0.04, 0]]),
    )
    assert doc["hand"]["ok"] is False and "3 fingertips" in doc["hand"]["reason"]
    assert doc["realized"] is False


def test_summary_shows_assignment_errors_and_clearance():
    """The readable summary names each finger's contact, its error and the clearance."""
    r = run_cli("solve", "--object", "box", "--hand", "allegro_right")
    assert r.returncode == 0, r.stderr
    assert "thumb   -> contact 1" in r.stdout and "clearance" in r.stdout


def test_hand_model_is_located_in_the_installed_distribution():
    """The URDF comes from example-robot-data's installed files, not a hard-coded path."""
    spec = load_hand_spec("allegro_right")
    assert spec.urdf.is_file() and "example-robot-data" in str(spec.urdf)
    hand = load_hand("allegro_right")
    assert hand.nq == 23 and hand.nv == 22 and len(hand.actuated) == 16
    for name, q in [(n, hand.set_joints(hand.neutral(), j)) for n, j in spec.pregrasps]:
        assert (q[7:] >= hand.lower[7:]).all() and (q[7:] <= hand.upper[7:]).all(), name


@pytest.mark.slow
def test_random_grasps_success_floor():
    """Random thumb-opposing grasps on spheres, boxes, cylinders: at least 95 % succeed.

    The floor is below the rate measured by bench/bench_hand.py (98 % on 180 grasps); every
    success is also checked to be valid by the solver's own exact checks.
    """
    sys.path.insert(0, str(ROOT / "bench"))
    from grasps import grasp_set

    from handpose.core.contacts import project_contacts
    from handpose.core.grasp import build_grasp
    from handpose.core.posture import optimal_posture
    from handpose.geometry.objects import object_from_mesh
    from handpose.hand.ik import GraspIK, solve_hand

    hand = load_hand("allegro_right")
    ik = GraspIK(hand)
    ok = 0
    grasps = grasp_set(20, seed=7)
    for g in grasps:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = object_from_mesh(g.mesh, name=g.kind, mass=0.2)
        contacts = project_contacts(obj, g.points)
        post = optimal_posture(build_grasp(obj, contacts))
        res = solve_hand(hand, obj, contacts, post.object_pose, solver=ik)
        if res.ok:
            ok += 1
            assert max(f.error for f in res.fingertips) < 1e-4 and res.min_clearance >= 0
    assert ok / len(grasps) >= 0.95, f"{ok}/{len(grasps)}"


@pytest.fixture(scope="module")
def egg_hand():
    """The egg's default grasp with the Allegro hand (valid, within the torque limits)."""
    sol = solve(Scene(object="egg", hand="allegro_right", mu=0.5))
    assert sol.hand.holds and sol.hand.margin_reason() is None
    return sol.hand


@pytest.mark.parametrize("field", ["min_clearance", "finger_clearance", "error", "pad_angle"])
def test_half_the_planning_margin_passes_solve_but_is_not_planned(egg_hand, field):
    """A configuration half the planning margin from a limit is accepted by a solve, not by a plan."""
    import dataclasses

    from handpose.planning.planner import _kept
    from handpose.tolerances import tol

    clear = tol.plan_clearance * egg_hand.tip_radius
    if field in ("min_clearance", "finger_clearance"):
        hand = dataclasses.replace(egg_hand, **{field: clear / 2})
    else:
        limit = tol.ik_position if field == "error" else egg_hand.model.spec.pad_cone
        margin = tol.plan_reach if field == "error" else tol.plan_pad
        tips = list(egg_hand.fingertips)
        tips[1] = dataclasses.replace(tips[1], **{field: limit - margin / 2})
        hand = dataclasses.replace(egg_hand, fingertips=tuple(tips))
    assert hand.holds  # what solve and check accept
    assert "planning" in hand.margin_reason()
    assert not _kept(stand_in_solution(hand))
    at_margin = dataclasses.replace(
        hand, min_clearance=clear, finger_clearance=clear, fingertips=egg_hand.fingertips
    )
    assert at_margin.margin_reason() is None and _kept(stand_in_solution(at_margin))


@pytest.mark.parametrize("field", ["min_clearance", "finger_clearance", "error", "pad_angle"])
def test_a_margin_reason_tells_its_number_from_its_limit(egg_hand, field):
    """Just past a planning margin, the message's two numbers differ (not "0.12 mm, less than 0.12 mm")."""
    import dataclasses
    import re

    from handpose.tolerances import tol

    clear = tol.plan_clearance * egg_hand.tip_radius
    if field in ("min_clearance", "finger_clearance"):
        hand = dataclasses.replace(egg_hand, **{field: clear * (1 - 1e-5)})
    else:
        if field == "error":
            limit = tol.ik_position - tol.plan_reach
        else:
            limit = egg_hand.model.spec.pad_cone - tol.plan_pad
        tips = list(egg_hand.fingertips)
        tips[1] = dataclasses.replace(tips[1], **{field: limit * (1 + 1e-5)})
        hand = dataclasses.replace(egg_hand, fingertips=tuple(tips))
    found, limit_text = re.findall(r"(\d[\d.e+-]*) (?:mm|deg)", hand.margin_reason())
    assert found != limit_text, hand.margin_reason()


def stand_in_solution(hand):
    """A stand-in solution carrying only what the plan's keep rule reads."""
    from types import SimpleNamespace

    return SimpleNamespace(realized=hand.holds, hand=hand)


def test_the_check_measures_finger_gaps_within_the_planning_margin():
    """measure() reports the fingers' smallest gap when it is below the near distance, else None."""
    from handpose.geometry.objects import load_object
    from handpose.hand.clearance import PlacedObject, measure

    sol = solve(Scene(object="egg", hand="allegro_right", mu=0.5))
    hand = load_hand("allegro_right")
    data = hand.model.createData()
    hand.forward(data, sol.hand.q)
    world = PlacedObject(load_object("egg"), np.asarray(sol.hand.object_pose))
    far = measure(hand, data, world, near=0.0)
    assert far.finger_distance is None and not far.collisions
    wide = measure(hand, data, world, near=1.0)  # every pair of fingers is measured
    assert wide.finger_distance is not None and 0.0 < wide.finger_distance < 1.0
    assert wide.distance == far.distance


@pytest.mark.parametrize("wobble", [0.0, 1e-15, -1e-15])
def test_tied_thumbs_are_not_decided_by_rounding(wobble):
    """Two contacts that oppose the others alike tie for the thumb whatever the last bit says."""
    from handpose.hand.ik import thumb_first_orders

    # a domino held on -x, on its bottom and on +x: contacts 1 and 3 both score 0.5
    normals = np.array([[-1.0, 0.0, wobble], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = np.array([[-0.0127, 0.0, -0.01], [-0.01, 0.0, -0.0254], [0.0127, 0.0, 0.0]])
    assert thumb_first_orders(normals, points)[0] == (2, 0, 1)


def test_the_clearance_is_measured_against_the_real_mesh():
    """A ring on its real surface: a link in its hole is 2 cm from the object (the hull says inside)."""
    import warnings

    import fcl

    from handpose.geometry.objects import object_from_mesh
    from handpose.hand.clearance import PlacedObject

    ring = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        real = PlacedObject(object_from_mesh(ring, mass=0.1), np.eye(4))
        hull = PlacedObject(object_from_mesh(ring, mass=0.1, surface="hull"), np.eye(4))
    probe = fcl.CollisionObject(fcl.Sphere(0.005), fcl.Transform())  # a 5 mm link in the hole
    assert real.real and not hull.real
    d_real = fcl.distance(real.bvh, probe, fcl.DistanceRequest(), fcl.DistanceResult())
    assert d_real == pytest.approx(0.015, abs=1e-4)
    assert fcl.collide(hull.convex, probe, fcl.CollisionRequest(), fcl.CollisionResult())


def test_an_unreached_contact_names_its_error_beyond_the_limit():
    """An error just over the limit prints with the digits that show it is over, and the limit."""
    import re
    from types import SimpleNamespace

    from handpose.hand.ik import _reason
    from handpose.tolerances import tol

    check = SimpleNamespace(errors=np.array([0.0, tol.ik_position * 1.0004, 0.0]))
    text = _reason(SimpleNamespace(check=check, order=(2, 0, 1)))
    stated = r"the index tip stays ([\d.]+) mm from contact 1, more than the ([\d.]+) mm allowed"
    found = re.search(stated, text)
    assert found, text
    error, limit = float(found.group(1)), float(found.group(2))
    assert error > limit == pytest.approx(tol.ik_position * 1000)
