"""Grasp planning: re-verified grasps, ranking, determinism, a planted best grasp, sizes, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from handpose.inputs import DEFAULT_MARGIN, DEFAULT_PUSH
from handpose.pipeline import solve
from handpose.planner import hand_reach, plan
from handpose.scene import Scene

from .conftest import run_cli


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
    from handpose.planner import COST_TIE, rank

    result = request.getfixturevalue(which)
    costs = [s.posture.cost for s in result.grasps]
    assert all(a <= b * (1 + COST_TIE) for a, b in zip(costs, costs[1:]))
    assert [id(s) for s in rank(list(result.grasps))] == [id(s) for s in result.grasps]
    st = result.stages
    assert st["sampled"] == 200 >= st["feasible"] >= st["exact"] >= len(result.grasps)
    assert st["reachable"] >= st["torque_ok"] >= len(result.grasps)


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
    assert set(doc["settings"]) == {"hand", "mu", "margin", "min_normal", "push", "top", "candidates", "seed"}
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


def test_a_planted_best_face_pair_is_found():
    """A 5 x 18 x 18 cm box: only the 5 cm faces fit between the Allegro's thumb and fingers.

    Every grasp found holds it across that pair (thumb on one face, fingers on the other).
    """
    box = trimesh.creation.box(extents=(0.05, 0.18, 0.18))
    path = "/tmp/handpose-test-plate.stl"
    box.export(path)
    result = plan(Scene(object=path, hand="allegro_right", mass=0.3), top=3, candidates=200)
    assert result.grasps
    for sol in result.grasps:
        x = np.asarray(sol.contacts.positions)[:, 0]
        np.testing.assert_allclose(np.abs(x), 0.025, atol=1e-9)  # every contact on a +-X face
        assert x.min() < 0 < x.max()  # across the pair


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


def test_the_hand_reach_comes_from_its_model():
    """The Allegro's opposing aperture and spacing ranges are plausible and below its chain span."""
    reach = hand_reach("allegro_right")
    lo, hi = reach.aperture
    assert 0.02 < lo < hi < 0.25
    s_lo, s_hi = reach.spacing
    assert 2 * reach.tip_radius <= s_lo < s_hi < 0.2
    from handpose.hand import load_hand
    from handpose.ik import chain_span

    assert hi <= chain_span(load_hand("allegro_right"))


@pytest.mark.parametrize(
    "args, text",
    [
        (["--top", "0"], "top must be at least 1"),
        (["--candidates", "0"], "candidates must be at least 1"),
        (["--seed", "-1"], "seed must be at least 0"),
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
    from handpose.viewer import export_plan_html

    path = tmp_path / "plan.html"
    export_plan_html(egg_plan, str(path))
    page = path.read_text()
    assert page.count('<option value="') == len(egg_plan.grasps)
    assert "handposeShow" in page and 'id="legend-grasp2"' in page
    assert path.stat().st_size < 8_000_000


def test_plan_summary_is_a_ranked_table(egg_plan):
    """The summary lists each grasp with its cost, posture, fingers, friction use and hand verdict."""
    from handpose.report import plan_summary

    text = plan_summary(egg_plan)
    rows = [line for line in text.splitlines() if line.strip()[:1].isdigit()]
    assert len(rows) == len(egg_plan.grasps)
    assert "thumb" in rows[0] and "ok" in rows[0]
    assert math.isclose(float(rows[0].split()[1]), egg_plan.grasps[0].posture.cost, rel_tol=1e-3)
