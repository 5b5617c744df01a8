"""Grasp planning: re-verified grasps, ranking, determinism, a planted best grasp, sizes, bad input."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import trimesh

from handpose.inputs import DEFAULT_MARGIN, DEFAULT_PUSH
from handpose.io.scene import Scene
from handpose.pipeline import solve
from handpose.planning.planner import plan
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def egg_plan():
    """The default plan of the egg with the Allegro hand."""
    return plan(Scene(object="egg", hand="allegro_right"), top=4, candidates=200)


@pytest.fixture(scope="module")
def box_plan():
    """The default plan of the box with point fingers."""
    return plan(Scene(object="box"), top=4, candidates=200)


@pytest.mark.parametrize("which", ["egg_plan", "box_plan"])
def test_each_grasp_is_the_solve_of_its_own_contacts(which, request):
    """Every returned grasp, solved again from its contacts, has the same posture, cost and forces."""
    result = request.getfixturevalue(which)
    assert result.grasps
    for sol in result.grasps:
        again = solve(
            Scene(
                object=result.scene.object,
                hand=result.scene.hand,
                mu=0.5,
                contacts=np.asarray(sol.contacts.requested),
            )
        )
        assert again.realized
        assert again.posture.cost == pytest.approx(sol.posture.cost, rel=1e-12)
        np.testing.assert_allclose(again.posture.gravity_direction, sol.posture.gravity_direction, atol=1e-12)
        np.testing.assert_allclose(again.posture.forces, sol.posture.forces, atol=1e-12)
        assert again.posture.friction.margin == sol.posture.friction.margin == result.settings["margin"]
        assert again.posture.friction.min_normal == sol.posture.friction.min_normal


@pytest.mark.parametrize("which", ["egg_plan", "box_plan"])
def test_ranking_is_sorted_and_stages_shrink(which, request):
    """Grasps come best first (within COST_TIE by capacity); no stage keeps more than the one before."""
    from handpose.planning.planner import COST_TIE, rank

    result = request.getfixturevalue(which)
    costs = [s.posture.cost for s in result.grasps]
    assert all(a <= b * (1 + COST_TIE) for a, b in zip(costs, costs[1:]))
    assert [id(s) for s in rank(list(result.grasps))] == [id(s) for s in result.grasps]
    st = result.stages
    assert st["sampled"] == 200 >= st["feasible"] >= st["exact"] >= len(result.grasps)
    if which == "egg_plan":  # with a hand; without one nothing reaches or has torques: null
        assert st["reachable"] >= st["torque_ok"] >= len(result.grasps)
    else:
        assert st["reachable"] is None and st["torque_ok"] is None


def test_the_hand_realizes_every_grasp(egg_plan):
    """With a hand every grasp has a valid configuration within the torque limits."""
    for sol in egg_plan.grasps:
        assert sol.hand is not None and sol.hand.ok and sol.hand.torque_ok


def test_the_same_seed_gives_the_same_plan_byte_for_byte(tmp_path):
    """Two runs with one seed write the same JSON; another seed samples other contacts."""
    outs = []
    for seed in (3, 3, 4):
        out = tmp_path / f"p{len(outs)}.json"
        r = run_cli(
            "plan", "--object", "sphere", "--candidates", "120", "--seed", str(seed), "--json", str(out)
        )
        assert r.returncode == 0, r.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]


def test_the_json_has_the_plan_fields(tmp_path):
    """The JSON: kind plan, the settings, the stages, and grasps holding a solve document's objects."""
    out = tmp_path / "p.json"
    r = run_cli(
        "plan",
        "--object",
        "egg",
        "--hand",
        "allegro_right",
        "--candidates",
        "150",
        "--top",
        "2",
        "--json",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["kind"] == "plan" and doc["schema_version"] == 3 and doc["realized"] is True
    assert set(doc["settings"]) == {
        "hand",
        "mu",
        "margin",
        "min_normal",
        "push",
        "response",
        "top",
        "candidates",
        "seed",
        "surface",
    }
    assert set(doc["stages"]) == {"sampled", "feasible", "exact", "reachable", "torque_ok", "checked", "held"}
    assert [g["rank"] for g in doc["grasps"]] == [1, 2]
    solve_doc = json.loads(run_cli("solve", "--object", "egg", "--mu", "0.5", "--json", "-").stdout)
    for g in doc["grasps"]:
        assert set(g) >= {"contacts", "posture", "forces", "hand", "check"}
        assert set(g["posture"]) == set(solve_doc["posture"])
        assert g["posture"]["margin"] == solve_doc["posture"]["margin"] == DEFAULT_MARGIN
        assert g["posture"]["push"] == solve_doc["posture"]["push"] == DEFAULT_PUSH
        assert len(g["forces"]) == 3 and g["hand"]["ok"] is True
    assert "rank" in r.stdout or doc["grasps"]


def test_a_plate_is_held_on_its_faces_and_more_cheaply_than_a_plain_pinch():
    """A 5 x 18 x 18 cm plate in the Allegro hand: every contact on a face, the thumb on a broad one.

    Only the 5 cm faces fit between the thumb and the fingers across the plate; with cradles
    (issue 18) the plate may also rest on two fingers under a narrow side face, the thumb
    on a broad face. Either way each grasp has a contact on a broad (+-X) face, every
    contact lies on a face, and the best costs less than a plain pinch across the plate
    at its centre (thumb and two fingers 4 cm apart, solved by the pipeline: 13.1 N^2).
    """
    box = trimesh.creation.box(extents=(0.05, 0.18, 0.18))
    path = "/tmp/handpose-test-plate.stl"
    box.export(path)
    scene = Scene(object=path, hand="allegro_right", mass=0.3, mu=0.5)
    result = plan(scene, top=3, candidates=200)
    assert result.grasps
    half = np.array([0.025, 0.09, 0.09])
    for sol in result.grasps:
        P = np.asarray(sol.contacts.positions)
        on_face = np.isclose(np.abs(P), half, atol=1e-9).any(axis=1)
        assert on_face.all()
        assert np.isclose(np.abs(P[:, 0]), 0.025, atol=1e-9).any()  # a broad face
    pinch = solve(
        dataclasses.replace(scene, contacts=np.array([[-0.025, 0, 0], [0.025, 0.02, 0], [0.025, -0.02, 0]]))
    )
    assert pinch.realized
    assert result.grasps[0].posture.cost <= pinch.posture.cost


@pytest.mark.parametrize(
    "extents, word",
    [((0.012, 0.012, 0.012), "too small"), ((0.4, 0.4, 0.4), "too large")],
)
def test_an_object_the_hand_cannot_span_exits_3_naming_the_size(tmp_path, extents, word):
    """A 12 mm cube or a 40 cm cube with the Allegro hand: exit 3, the reason names the sizes."""
    path = tmp_path / "cube.stl"
    trimesh.creation.box(extents=extents).export(path)
    out = tmp_path / "p.json"
    r = run_cli(
        "plan",
        "--object",
        str(path),
        "--mass",
        "0.1",
        "--hand",
        "allegro_right",
        "--candidates",
        "60",
        "--json",
        str(out),
    )
    assert r.returncode == 3, r.stderr
    assert word in r.stderr and " mm" in r.stderr and r.stderr.count("\n") <= 2
    doc = json.loads(out.read_text())
    assert doc["grasps"] == [] and word in doc["reason"]


@pytest.mark.parametrize(
    "args, text",
    [
        (["--top", "0"], "top must be a whole number in [1, 1000]"),
        (["--candidates", "0"], "candidates must be a whole number in [1, 100000]"),
        (["--candidates", "10000000"], "candidates must be a whole number in [1, 100000]"),
        (["--seed", "-1"], "seed must be a whole number in [0, "),
        (["--hand", "alegro"], "unknown hand 'alegro'"),
        (["--object", "/no/such/mesh.stl"], "mesh file not found"),
    ],
)
def test_bad_plan_input_is_one_line_exit_2(args, text):
    """Bad counts, seeds, hands and meshes: one 'error:' line, exit 2, no traceback."""
    base = ["plan", "--object", "box", "--candidates", "20"]
    r = run_cli(*base, *args)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and text in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_the_plan_page_switches_between_grasps(tmp_path, egg_plan):
    """One self-contained page with every grasp, the best shown, a control to pick another."""
    from handpose.io.viewer import export_plan_html

    path = tmp_path / "plan.html"
    export_plan_html(egg_plan, str(path))
    page = path.read_text()
    assert page.count('<option value="') == len(egg_plan.grasps)
    assert "handposeShow" in page and 'id="legend-grasp2"' in page
    assert path.stat().st_size < 8_000_000


def test_plan_summary_is_a_ranked_table(egg_plan):
    """The summary lists each grasp with its cost, posture, fingers, friction use and hand verdict."""
    from handpose.io.report import plan_summary

    text = plan_summary(egg_plan)
    rows = [line for line in text.splitlines() if line.strip()[:1].isdigit()]
    assert len(rows) == len(egg_plan.grasps)
    assert "thumb" in rows[0] and "ok" in rows[0]
    assert math.isclose(float(rows[0].split()[1]), egg_plan.grasps[0].posture.cost, rel_tol=1e-3)


def _has_sim() -> bool:
    import importlib.util

    return importlib.util.find_spec("mujoco") is not None


@pytest.fixture(scope="module")
def domino_plan_json(tmp_path_factory):
    """The JSON of `plan --hand allegro_right [--check]` of a domino (25.4 x 6.35 x 50.8 mm box)."""
    folder = tmp_path_factory.mktemp("domino")
    trimesh.creation.box(extents=(0.0254, 0.00635, 0.0508)).export(folder / "domino.stl")
    out = folder / "plan.json"
    args = ["plan", "--object", str(folder / "domino.stl"), "--hand", "allegro_right", "--top", "3"]
    args += ["--candidates", "240", "--json", str(out), "--quiet"] + (["--check"] if _has_sim() else [])
    # planned as before pushes (S 2, a squeeze of M g = 0.0804 N, no pushes), asked for: at the
    # defaults (S 1.85, 0.3 M g pushes) 240 candidates give one reachable grasp (it holds 9/9;
    # at S 1.75 two of three lost the thumb under a push), and this test wants several
    args += ["--margin", "2", "--min-normal", "0.0804", "--push", "0"]
    r = run_cli(*args, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["grasps"]) >= 2
    return doc


def _resolve(doc: dict, points, check: bool):
    """Solve (and check) a plan's object with its settings at the given contacts."""
    from handpose.pipeline import check as run_check

    st = doc["settings"]
    scene = Scene(
        object=doc["object"]["source"],
        hand=st["hand"],
        mu=st["mu"],
        margin=st["margin"],
        min_normal=st["min_normal"],
        push=st["push"],
        response=st["response"],
        contacts=np.asarray(points, dtype=float),
    )
    sol = solve(scene)
    return run_check(sol) if check and sol.realized else sol


@pytest.mark.parametrize("key", ["requested", "position"])
def test_every_planned_grasp_resolves_and_rechecks_from_its_json(domino_plan_json, key):
    """Each planned grasp, solved (and simulated) again from the contacts its JSON holds, is the same."""
    doc = domino_plan_json
    for g in doc["grasps"]:
        points = [c[key] for c in g["contacts"]]
        again = _resolve(doc, points, check=g["check"] is not None).to_dict()
        assert again["realized"] is g["realized"] is True
        assert again["hand"]["ok"] and again["hand"]["torque_ok"]
        assert [c["position"] for c in again["contacts"]] == [c["position"] for c in g["contacts"]]
        close = {"rtol": 1e-9, "atol": 1e-12}
        np.testing.assert_allclose(again["posture"]["rotation"], g["posture"]["rotation"], **close)
        assert again["posture"]["cost"] == pytest.approx(g["posture"]["cost"], rel=1e-9)
        for f, f0 in zip(again["forces"], g["forces"]):
            np.testing.assert_allclose(f["object_frame"], f0["object_frame"], **close)
        joints, joints0 = again["hand"]["joints"], g["hand"]["joints"]
        np.testing.assert_allclose([joints[j] for j in joints0], list(joints0.values()), **close)
        np.testing.assert_allclose(again["hand"]["base_pose"], g["hand"]["base_pose"], **close)
        if g["check"] is not None:
            assert again["check"]["ok"] is g["check"]["ok"] is True
            held = [(c["name"], c["held"]) for c in again["check"]["cases"]]
            assert held == [(c["name"], c["held"]) for c in g["check"]["cases"]]


def test_planned_grasps_keep_their_verdict_under_a_1e9_change(domino_plan_json):
    """Contacts moved by 1e-9 (relative) or rounded to 9 or 12 digits: the same verdict, hand included."""
    doc = domino_plan_json
    rng = np.random.default_rng(7)
    for g in doc["grasps"]:
        p = np.array([c["position"] for c in g["contacts"]])
        variants = [p * (1 + 1e-9 * rng.uniform(-1, 1, p.shape)) for _ in range(2)]
        variants += [np.vectorize(lambda x, d=d: float(f"{x:.{d}g}"))(p) for d in (9, 12)]
        for q in variants:
            sol = _resolve(doc, q, check=False)
            assert sol.realized and sol.hand.holds, sol.reason
            assert sol.hand.min_clearance >= 0 and not sol.hand.reason


# ---- the real surface ----
def _cubes(path):
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = a.copy()
    a.apply_translation([-0.03, 0, 0])
    b.apply_translation([0.03, 0, 0])
    trimesh.util.concatenate([a, b]).export(path)
    return path, (a, b)


@pytest.mark.parametrize("hand", ["none", "allegro_right"])
def test_two_cubes_are_planned_with_each_contact_on_a_cube(tmp_path, hand):
    """Two disjoint cubes in one mesh: every planned contact lies on one of the cubes, normal its face's."""
    path, cubes = _cubes(tmp_path / "cubes.stl")
    result = plan(Scene(object=str(path), hand=hand), top=3, candidates=120)
    assert result.grasps and result.settings["surface"] == "mesh"
    for sol in result.grasps:
        p = np.asarray(sol.contacts.positions)
        gaps = np.min([trimesh.proximity.closest_point(c, p)[1] for c in cubes], axis=0)
        assert gaps.max() < 1e-9  # on a cube (float32 STL coordinates are exact here)
        axis = np.abs(np.asarray(sol.contacts.normals)).max(axis=1)
        assert np.all(axis > 0.999) or hand == "none"  # a fingertip sits on a face, not an edge


def test_a_ring_is_planned_on_its_real_surface(tmp_path):
    """A thick ring (its hull closes the hole): every planned contact within 1e-9 of the real surface."""
    ring = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    ring.export(tmp_path / "ring.stl")
    result = plan(Scene(object=str(tmp_path / "ring.stl"), hand="allegro_right"), top=3, candidates=150)
    assert result.grasps
    for sol in result.grasps:
        _, d, tri = trimesh.proximity.closest_point(ring, np.asarray(sol.contacts.positions))
        assert d.max() < 1e-9 * 0.07 + 1e-7  # float32 STL
        assert np.all(np.einsum("ij,ij->i", ring.face_normals[tri], sol.contacts.normals) > 0.5)


def test_the_too_large_reason_names_the_objects_width_in_its_scaled_size(tmp_path):
    """A 1 m cube at --scale 0.5 is 500 mm across where the thumb opposes the fingers, not 0.4 mm.

    The smallest sampled width is a ray grazing an edge; the width the reason names is the
    median over the sampled thumb positions, with how many of them fit.
    """
    import re

    path = tmp_path / "cube.stl"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    result = plan(Scene(object=str(path), scale=0.5, mass=1.0, hand="allegro_right"), candidates=60)
    assert not result.grasps and "too large" in result.reason
    width = float(re.search(r"it is ([\d.]+) mm across \(the median of \d+ sampled", result.reason).group(1))
    assert 450 <= width <= 710  # face to face 500 mm, up to the diagonal of a face
    assert re.search(r"\d+ of them fit\), and the fingers open to no more than [\d.]+ mm", result.reason)
    assert "object 500 mm in size" in result.reason


def test_the_screen_runs_in_chunks_with_the_answer_of_one_batch(monkeypatch, box_plan):
    """Screened SCREEN_CHUNK candidates at a time (memory bounded by the chunk), the plan is unchanged."""
    import handpose.friction.search as friction
    import handpose.planning.planner as planner

    sizes = []
    real = friction.push_free_costs

    def spy(models, U):
        sizes.append(len(models))
        return real(models, U)

    monkeypatch.setattr(planner, "SCREEN_CHUNK", 16)
    monkeypatch.setattr(friction, "push_free_costs", spy)
    chunked = plan(Scene(object="box"), top=4, candidates=200)
    assert sizes and max(sizes) <= 16 and len(sizes) >= 200 // 16
    # the bound skips other candidates chunk by chunk (stages["feasible"] counts them): the grasps agree
    assert _grasps_json(chunked) == _grasps_json(box_plan)
    np.testing.assert_array_equal(chunked.screened[0], box_plan.screened[0])
    # a batch's interior-point steps are shared: screened costs agree to rounding where both screened
    both = np.isfinite(chunked.screened[1]) & np.isfinite(box_plan.screened[1])
    assert both.sum() >= 20
    np.testing.assert_allclose(chunked.screened[1][both], box_plan.screened[1][both], rtol=1e-9)


def test_without_a_hand_the_hand_stages_are_not_evaluated(box_plan, tmp_path):
    """Reachable and torque_ok are null without a hand (not the count returned), and not printed."""
    from handpose.io.report import plan_dict, plan_summary

    doc = plan_dict(box_plan)
    assert doc["stages"]["reachable"] is None and doc["stages"]["torque_ok"] is None
    assert "reachable" not in plan_summary(box_plan) and "torque ok" not in plan_summary(box_plan)


def test_a_frictionless_plan_says_what_it_sampled_and_why_fewer(tmp_path):
    """Mu 0: 340 of 400 sampled (280 first, then half the rest afresh since none held), and why fewer.

    The reason states what was measured (candidates, screened postures, mu, squeeze: a margin
    changes nothing at mu 0, so it is not named, as in a solve's reason) and gives no advice
    to the frictionless question.
    """
    squeeze = ["--margin", "2", "--min-normal", "2.943"]  # asked for: the reason names them
    r = run_cli("plan", "--object", "box", "--mu", "0", *squeeze, "--json", "-")
    assert r.returncode == 3, r.stderr
    doc = json.loads(r.stdout)
    assert doc["settings"]["candidates"] == 400 and doc["stages"]["sampled"] == 340
    assert doc["notes"] == [
        "60 of the 400 candidates were not sampled: the rest refine around the best grasps, and no "
        "candidate holds the object at any screened posture"
    ]
    assert (
        "none of the 340 candidate contact sets holds the object at any of the 64 screened postures "
        "with mu 0 and squeeze 2.943 N: frictionless contacts push only along their normals" in doc["reason"]
    )
    assert "larger mu" not in doc["reason"] and "frictionless contacts push only" in doc["reason"]
    text = run_cli("plan", "--object", "box", "--mu", "0", *squeeze).stdout
    assert "sampled 340 of 400 asked for" in text and "note      60 of the 400" in text


def test_with_a_hand_fewer_samples_are_explained(tmp_path):
    """Asked for 1000 with a hand and sampled fewer: the plan says how many and why."""
    path = tmp_path / "cube.stl"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    result = plan(Scene(object=str(path), scale=0.5, mass=1.0, hand="allegro_right"))
    assert result.settings["candidates"] == 1000 and result.stages["sampled"] < 1000
    (note,) = result.notes
    assert note.startswith(f"{1000 - result.stages['sampled']} of the 1000 candidates were not sampled: ")
    assert "fingers' span" in note and "were not drawn" in note  # the first samples: too few fit
    assert "the rest refine around the best grasps, and the hand 'allegro_right' holds none" in note


def test_a_first_sample_without_a_grasp_to_refine_samples_afresh():
    """No grasp in the first sample to refine around: half the refinement's budget samples afresh.

    (On pybullet's random object 028, where few contacts fit a fingertip, the first 700 held
    no grasp the hand could realize at seed 0; sampled afresh, it is planned.) Frictionless,
    nothing holds: the stage count shows the fresh samples; a plan whose first sample holds
    a grasp is not changed (the box samples its 400).
    """
    from handpose.planning.planner import Planner

    box = Planner(Scene(object="box", mu=0.5), seed=0)
    assert box.run().stages["sampled"] == 400
    frictionless = Planner(Scene(object="box", mu=0.0), seed=0)
    first = frictionless.first_count()
    result = frictionless.run()
    assert result.stages["sampled"] == first + (400 - first) // 2 and not result.grasps


def test_a_plan_with_no_grasp_says_that_it_wrote_no_page(tmp_path):
    """Exit 3 with --html: a warning says the page was not written (there is no grasp to show)."""
    page = tmp_path / "p.html"
    r = run_cli("plan", "--object", "box", "--mu", "0", "--html", str(page))
    assert r.returncode == 3 and not page.exists()
    assert f"warning: no page written to '{page}': the plan holds no grasp to show" in r.stderr


# ---- the stages' structure ----
def test_cap_directions_are_unit_within_the_cap_and_start_at_its_centre():
    """Sixteen unit directions, the first the centre, all within the half-angle, spread (none repeated)."""
    from handpose.planning.planner import cap_directions

    u = np.array([0.3, -0.4, 0.866])
    U = cap_directions(u, 16, 0.35)
    np.testing.assert_allclose(np.linalg.norm(U, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(U[0], u / np.linalg.norm(u), atol=1e-12)
    angles = np.arccos(np.clip(U @ (u / np.linalg.norm(u)), -1, 1))
    assert angles.max() == pytest.approx(0.35, abs=1e-9)
    gaps = np.linalg.norm(U[:, None] - U[None], axis=2) + np.eye(16)
    assert gaps.min() > 0.03


def test_the_candidate_table_orders_what_is_left_to_do():
    """by_screened: rows not optimized yet, cheapest first; by_exact: finite exact rows the hand may hold."""
    from handpose.planning.planner import Candidates

    table = Candidates()
    rows = table.extend(np.zeros((4, 3, 3)), np.zeros((4, 3, 3)), np.array([3.0, 1.0, np.inf, 2.0]), 0)
    assert list(rows) == [0, 1, 2, 3] and table.by_screened(rows) == [1, 3, 0]
    table.exact[1], table.exact[3] = 0.9, 1.5
    assert table.by_screened(None) == [0] and table.by_exact() == [1, 3] and table.best_exact == 0.9
    table.holds[1] = 0  # the hand does not hold row 1: it no longer sets the bound
    assert table.by_exact() == [3] and table.best_exact == 1.5


def test_the_screen_sees_each_candidate_once_and_refines_around_the_optimum(monkeypatch):
    """The first samples at 64 postures over the sphere; each refinement move once, at 16 around its seed.

    The balanced samples at the 64 and at 16 around their own posture.
    """
    import handpose.friction.search as friction
    from handpose.planning.planner import COARSE_DIRECTIONS, LOCAL_DIRECTIONS

    calls = []
    real = friction.push_free_costs

    def spy(models, U):
        U = np.asarray(U)
        calls.append((len(models), U.shape[-2], U.ndim == 3))
        return real(models, U)

    monkeypatch.setattr(friction, "push_free_costs", spy)
    result = plan(Scene(object="box"), top=2, candidates=200)
    assert calls[0][1:] == (COARSE_DIRECTIONS, False)  # shared by the first samples
    assert calls[1][1:] == (COARSE_DIRECTIONS + LOCAL_DIRECTIONS, True)  # each balanced sample its own
    assert all(d == LOCAL_DIRECTIONS and not own for _, d, own in calls[2:])
    assert sum(n for n, _, _ in calls) == len(result.screened[1]) <= result.stages["sampled"] == 200


def test_the_hand_is_put_on_few_candidates(egg_plan):
    """IK and torques run on the best exact candidates only, not on every one optimized exactly.

    The egg's plan (top 4 of 200) puts the hand on 7 candidates and optimizes 7 exactly (the
    planner before this one: 13 and 13, the whole pipeline on each).
    """
    from handpose.planning.planner import LOCAL_SEEDS, MAX_REALIZE

    st = egg_plan.stages
    assert len(egg_plan.grasps) == 4 <= st["reachable"] <= min(2 * 4 + 2, MAX_REALIZE * 4 + LOCAL_SEEDS)
    assert st["exact"] <= 3 * 4


def _grasps_json(result):
    """The plan's JSON without the stage counts (the push-free bound changes ``feasible`` only)."""
    import json

    from handpose.io.report import plan_json

    doc = json.loads(plan_json(result))
    doc.pop("stages", None)
    return json.dumps(doc, sort_keys=True)


@pytest.mark.parametrize(
    ("name", "hand", "candidates"),
    [("box", None, 400), ("cylinder", None, 400), ("egg", "allegro_right", 300)],
)
def test_the_push_free_bound_changes_no_grasp(monkeypatch, name, hand, candidates):
    """The plan's grasps with the bound are those of every candidate screened with the pushes (fixed seed).

    And the bound does skip candidates (NaN screened costs); every candidate screened with
    the pushes has the screened cost of the full screen.
    """
    import handpose.planning.planner as planner

    scene = Scene(object=name, hand=hand)
    monkeypatch.setattr(planner, "BOUND_SCREEN", False)
    full = plan(scene, top=3, candidates=candidates, seed=5)
    monkeypatch.setattr(planner, "BOUND_SCREEN", True)
    bounded = plan(scene, top=3, candidates=candidates, seed=5)
    assert full.grasps and _grasps_json(bounded) == _grasps_json(full)
    assert bounded.stages["exact"] == full.stages["exact"]
    skipped = np.isnan(bounded.screened[1])
    assert skipped.sum() >= 0.1 * len(skipped) and not np.isnan(full.screened[1]).any()
    np.testing.assert_allclose(bounded.screened[1][~skipped], full.screened[1][~skipped], rtol=1e-9)


def _random_search_best(obj, scene, n: int, seed: int) -> float:
    """The least exact cost of a plain uniform-random search (bench/bench_plan.py's), n triples."""
    from handpose.friction.directions import fibonacci_sphere
    from handpose.friction.model import FrictionModel
    from handpose.friction.search import least_costs, optimize_posture
    from handpose.geometry.surface import Surface
    from handpose.pipeline import planning_margins
    from handpose.planning.planner import COARSE_DIRECTIONS, EXACT_WITHIN, candidate_grasp

    g = float(scene.gravity)
    margin, fn, push = planning_margins(scene, obj.mass * g)
    points, _ = Surface(obj).sample(np.random.default_rng(seed), 3 * n)
    grasps = [x for x in (candidate_grasp(obj, p) for p in points.reshape(n, 3, 3)) if x is not None]
    models = [FrictionModel(x, scene.mu, g, margin=margin, min_normal=fn, push=push) for x in grasps]
    screened, _ = least_costs(models, fibonacci_sphere(COARSE_DIRECTIONS))
    best = math.inf
    for k in np.argsort(screened, kind="stable"):
        if not math.isfinite(screened[k]) or screened[k] > EXACT_WITHIN * best:
            break
        found = optimize_posture(models[k])
        if found.feasible:
            best = min(best, found.cost)
    return best


def test_the_box_plan_is_no_worse_than_a_random_search_of_its_size():
    """Issue 18: the box's cheapest grasps rest on the fingers (two on one face, one on a neighbour).

    Rare among uniform-random triples (the balance is two equations on the contacts), the
    planner's opposed samples never made one: its top-1 was 11.85 N^2, 1.85 x the best of
    400 random triples (seed 1: 6.41 N^2). The balanced samples and the moves that keep
    their balance find them.
    """
    scene = Scene(object="box", hand="none", mu=0.5)
    result = plan(scene, top=1)
    random_best = _random_search_best(result.object, result.scene, 400, seed=1)
    assert result.grasps[0].posture.cost <= 1.01 * random_best


def test_balanced_samples_hold_without_the_pushes_at_their_posture():
    """Each balanced sample is an equilibrium: its push-free program at its own posture is feasible."""
    from handpose.friction.model import FrictionModel
    from handpose.friction.search import push_free_costs
    from handpose.geometry.objects import load_object
    from handpose.geometry.surface import Surface
    from handpose.planning.planner import _balanced, _Sampled, candidate_grasp

    obj = load_object("box")
    surface, out = Surface(obj), _Sampled()
    cone = math.atan(0.5 / 1.75)
    _balanced(surface, obj.com, 400, np.random.default_rng(0), cone, None, out)
    assert 10 <= len(out.points) == len(out.postures) < 400  # about one try in ten balances
    grasps = [candidate_grasp(obj, p) for p in out.points]
    assert all(x is not None for x in grasps)
    models = [FrictionModel(x, 0.5, 9.81, margin=1.75) for x in grasps]
    costs = push_free_costs(models, np.array(out.postures)[:, None, :])
    assert np.isfinite(costs).all()


def test_balanced_samples_without_a_hand_include_cradles():
    """Two contacts on one face of the box and the third on a neighbouring one: a cradle (issue 18)."""
    from handpose.geometry.objects import load_object
    from handpose.geometry.surface import Surface
    from handpose.planning.planner import _balanced, _Sampled

    obj = load_object("box")
    surface, out = Surface(obj), _Sampled()
    _balanced(surface, obj.com, 400, np.random.default_rng(0), math.atan(0.5 / 1.75), None, out)
    normals = surface.project(np.array(out.points).reshape(-1, 3)).normals.reshape(-1, 3, 3)
    n1, n2, n3 = normals[:, 1], normals[:, 2], normals[:, 0]  # p3 is the balancing one
    same = np.einsum("ij,ij->i", n1, n2) > 0.99
    across = np.abs(np.einsum("ij,ij->i", n3, n1)) < 0.01
    assert (same & across).sum() >= 0.2 * len(out.points)


@pytest.mark.parametrize("seed", [0, 1])
def test_box_plan_without_a_hand_beats_the_random_search(seed):
    """The box without a hand: no worse than 4000 uniform-random triples (best 7.048 N^2; issue 18).

    bench/bench_plan.py --no-exhaustive --hand none --objects box measures that best (at the
    default S 1.85; 4.866 at S 1.75, where the plan found 6.16 / 6.01 at seeds 0 / 1 before
    the cradle samples).
    """
    result = plan(Scene(object="box", hand="none", mu=0.5), top=1, seed=seed)
    assert result.grasps[0].posture.cost <= 7.048
