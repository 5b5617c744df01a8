"""The physics check: planned margins hold, the paper's forces fall, torques agree, bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.io.scene import Scene
from handpose.pipeline import check, simulation_input, solve
from tests.conftest import SHIPPED, run_cli

mujoco = pytest.importorskip("mujoco")

from handpose.io.report import case_dict, check_dict, check_summary_lines  # noqa: E402
from handpose.sim import check as hsim  # noqa: E402
from handpose.sim.run import run_case  # noqa: E402
from tests.sim.grasps import MU, paper, planned, solved  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("obj", SHIPPED)
@pytest.mark.parametrize("hand", ["allegro_right", "none"])
def test_planned_grasps_hold_in_every_case(obj, hand):
    """With the default margins every shipped grasp holds all nine cases, in the hand and on point fingers."""
    result = check(solved(obj, hand, mu=MU)).check
    assert result.ok, check_summary_lines(result)
    assert [c.name for c in result.cases] == [c.name for c in hsim.default_cases()]
    nominal = result.case("nominal")
    assert nominal.drift_mm < 0.5 and nominal.drift_deg < 0.5
    if hand != "none":
        assert 0 < nominal.max_torque_ratio < 1


def test_nominal_case_reproduces_the_plan():
    """Nominal: the pads press with the planned forces (within 5 %) and together carry the weight."""
    sim = planned("sphere")
    c = hsim.run_check(sim, cases=["nominal"]).case("nominal")
    assert c.held, c.reasons
    assert c.force_error < 0.05
    np.testing.assert_allclose(c.forces.sum(axis=0), [0.0, 0.0, sim.mass * sim.gravity], atol=0.02)
    assert c.lost_contacts == () and c.other_contacts == ()


@pytest.mark.parametrize("hand", ["allegro_right", "none"])
def test_the_papers_forces_fall(hand):
    """The paper's frictionless forces (index and middle would pull) drop the box, hand or not."""
    sim = paper("box", hand)
    normal = np.einsum("ij,ij->i", sim.forces, -sim.normals)
    assert (normal < 0).sum() == 2  # they pull: pads cannot
    c = hsim.run_check(sim, cases=["nominal"]).case("nominal")
    assert not c.held
    assert c.reasons[0].startswith("fell")
    assert set(c.lost_contacts) >= {1, 2}


def test_the_friction_optimum_without_margins_fails():
    """The plain optimum (forces on the cone edges, a finger at ~0 N) does not hold."""
    sol = solved("sphere", "allegro_right", mu=MU, margin=1.0, min_normal=0.0, push=0.0)
    c = hsim.run_check(simulation_input(sol), cases=["nominal"]).case("nominal")
    assert not c.held
    assert c.lost_contacts


def test_solve_check_exit_codes(tmp_path):
    """`handpose check` exits 0 when the grasp holds; `solve --check` of the paper's forces exits 3."""
    out = tmp_path / "r.json"
    r = run_cli("check", "--object", "egg", "--mu", "0.5", "--hand", "allegro_right", "--json", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["check"]["engine"] == "mujoco" and doc["check"]["ok"] is True
    assert len(doc["check"]["cases"]) == 9 and "check     mujoco" in r.stdout
    r = run_cli("solve", "--object", "egg", "--hand", "allegro_right", "--check", "--json", str(out))
    assert r.returncode == 3 and "does not hold" in r.stderr and r.stderr.count("\n") == 1
    case = json.loads(out.read_text())["check"]["cases"][0]
    assert case["name"] == "nominal" and case["held"] is False


def test_deterministic():
    """The same input gives the same result, also after running other cases in between."""
    sim = planned("egg")
    cases = ["nominal", "push-x"]
    a = check_dict(hsim.run_check(sim, cases=cases))
    model = hsim.SimModel(sim)
    run_case(model, hsim.Case("other", mu_factor=0.5, mass_factor=2.0, push=(0.0, 0.2, 0.0)))
    b = [case_dict(run_case(model, c)) for c in hsim.default_cases() if c.name in cases]
    assert a["cases"] == b
    c = check_dict(hsim.run_check(sim, cases=cases))
    assert c["cases"] == a["cases"]


@pytest.mark.parametrize("obj", SHIPPED)
def test_torques_mujoco_equal_handposes(obj):
    """Torques g(q) + sum J_i^T f_i: MuJoCo's (mj_rne, mj_jac) and the plan's (Pinocchio) agree (1e-9)."""
    sol = solved(obj, "allegro_right", mu=MU)
    sim = dataclasses.replace(planned(obj), hand=dataclasses.replace(planned(obj).hand, torques=None))
    mj = hsim.hand_torques(sim)
    assert mj.keys() == sol.hand.torques.keys() and len(mj) == 16
    for name in mj:
        assert mj[name] == pytest.approx(sol.hand.torques[name], abs=1e-9), name
    # gravity alone: the finger links' weight, a few hundredths of N m
    g_only = hsim.hand_torques(dataclasses.replace(sim, forces=np.zeros_like(sim.forces)))
    assert 0.005 < max(abs(v) for v in g_only.values()) < 0.1


def test_given_torques_are_used():
    """Torques given in SimHand are the ones applied and reported."""
    sim = planned("sphere")
    tau = dict(sim.hand.torques)
    scaled = {k: 0.5 * v for k, v in tau.items()}
    given = dataclasses.replace(sim, hand=dataclasses.replace(sim.hand, torques=scaled))
    assert hsim.run_check(given, cases=["nominal"]).torques == scaled


def test_bad_input():
    """Unknown case names, a grasp without a hand asked for torques, nothing to check: InputErrors."""
    sim = planned("box", "none")
    with pytest.raises(InputError, match="unknown case 'wobble'; known: nominal"):
        hsim.run_check(sim, cases=["wobble"])
    with pytest.raises(InputError, match="need a hand"):
        hsim.hand_torques(sim)
    infeasible = solve(
        Scene(
            object="box", mu=0.0, contacts=np.array([[-0.03, 0, 0.02], [0.03, 0.01, 0.035], [0, 0.04, -0.01]])
        )
    )
    with pytest.raises(InputError, match="nothing to check"):
        check(infeasible)


def test_the_page_plays_the_simulated_motion(tmp_path):
    """A checked solution's page carries one animation per case and a control to pick one."""
    from handpose.io.viewer import export_html

    sol = check(solved("egg", "allegro_right", mu=MU), cases=["nominal", "push+x"])
    path = tmp_path / "p.html"
    info = export_html(sol, str(path))
    assert info.animations == ("nominal", "push+x")
    page = path.read_text()
    assert 'id="handpose-case"' in page and "handposeAnimate" in page


def test_plan_check_drops_what_falls_and_counts_it():
    """`plan --check` simulates the kept grasps: checked and held are counted, each kept grasp holds."""
    from handpose.planning.planner import plan

    result = plan(Scene(object="egg"), top=2, candidates=80, check=True)
    assert result.stages["checked"] == 2 and result.stages["held"] == len(result.grasps)
    for sol in result.grasps:
        assert sol.check is not None and sol.check.case("nominal").held
