"""MuJoCo physics check: planned margins hold, the paper's forces fall, torques agree, bad input."""

from __future__ import annotations

import dataclasses
import functools
import json
import sys

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.io.scene import Scene
from handpose.pipeline import check, simulation_input, solve
from tests.conftest import SHIPPED, run_cli

mujoco = pytest.importorskip("mujoco")

from handpose.sim import check as hsim  # noqa: E402

MU = 0.5


@functools.lru_cache(maxsize=32)
def solved(obj: str, hand: str = "allegro_right", **scene) -> object:
    """A solution of a shipped object, planned with the default margins when mu is given."""
    return solve(Scene(object=obj, hand=hand, **scene))


def planned(obj: str = "box", hand: str = "allegro_right") -> hsim.SimGrasp:
    """The friction posture with the default margins (what `handpose solve --mu` plans)."""
    return simulation_input(solved(obj, hand, mu=MU))


def paper(obj: str = "box", hand: str = "allegro_right") -> hsim.SimGrasp:
    """The paper's frictionless posture and forces (some pull), simulated at mu 0.5."""
    return simulation_input(solved(obj, hand))


@pytest.mark.slow
@pytest.mark.parametrize("obj", SHIPPED)
@pytest.mark.parametrize("hand", ["allegro_right", "none"])
def test_planned_grasps_hold_in_every_case(obj, hand):
    """With the default margins every shipped grasp holds all nine cases, in the hand and on point fingers."""
    result = check(solved(obj, hand, mu=MU)).check
    assert result.ok, result.summary_lines()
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
    a = hsim.run_check(sim, cases=cases).to_dict()
    model = hsim.SimModel(sim)
    model.run(hsim.Case("other", mu_factor=0.5, mass_factor=2.0, push=(0.0, 0.2, 0.0)))
    b = [model.run(c).to_dict() for c in hsim.default_cases() if c.name in cases]
    assert a["cases"] == b
    c = hsim.run_check(sim, cases=cases).to_dict()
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


def test_json_plain_and_finite():
    """to_dict() is JSON without NaN: a case that fell reports its creep as null."""
    result = hsim.run_check(paper("box", "none"), cases=["nominal", "mass+20%"])
    doc = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert doc["engine"] == "mujoco" and doc["version"] == mujoco.__version__
    assert doc["ok"] is False
    assert doc["cases"][0]["creep_mm_s"] is None
    assert doc["planned_torque_ratio"] is None and doc["torques"] == {}
    assert len(doc["cases"][0]["forces"]) == 3


def test_missing_mujoco_says_how_to_install(monkeypatch, tmp_path):
    """Without MuJoCo: an InputError naming the extra; the CLI: one line, exit 2, nothing written."""
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(InputError, match=r"pip install 'handpose\[sim\]'"):
        hsim.run_check(planned("box", "none"))
    from handpose import cli

    out = tmp_path / "r.json"
    code = cli.main(["check", "--object", "box", "--mu", "0.5", "--json", str(out)])
    assert code == 2 and not out.exists()


def test_bad_input():
    """Wrong shapes, values and names are InputErrors that say which field."""
    sim = planned("box", "none")
    with pytest.raises(InputError, match="forces"):
        hsim.run_check(dataclasses.replace(sim, forces=sim.forces[:2]))
    with pytest.raises(InputError, match="mass"):
        hsim.run_check(dataclasses.replace(sim, mass=-1.0))
    with pytest.raises(InputError, match="normals"):
        hsim.run_check(dataclasses.replace(sim, normals=2 * sim.normals))
    with pytest.raises(InputError, match="unknown case 'wobble'; known: nominal"):
        hsim.run_check(sim, cases=["wobble"])
    with pytest.raises(InputError, match="need a hand"):
        hsim.hand_torques(sim)
    hand_sim = planned("box")
    bad_tip = dataclasses.replace(hand_sim.hand, tip_links=("link_15.0_tip", "link_3.0_tip", "nope"))
    with pytest.raises(InputError, match="no link 'nope'"):
        hsim.run_check(dataclasses.replace(hand_sim, hand=bad_tip), cases=["nominal"])
    few = dataclasses.replace(hand_sim.hand, joints=dict(list(hand_sim.hand.joints.items())[:10]))
    with pytest.raises(InputError, match="lacks"):
        hsim.run_check(dataclasses.replace(hand_sim, hand=few))
    infeasible = solve(
        Scene(
            object="box", mu=0.0, contacts=np.array([[-0.03, 0, 0.02], [0.03, 0.01, 0.035], [0, 0.04, -0.01]])
        )
    )
    with pytest.raises(InputError, match="nothing to check"):
        check(infeasible)


def test_result_arrays_read_only():
    """The measured and planned forces and the motion handed out cannot be written to."""
    c = hsim.run_check(planned("egg", "none"), cases=["nominal"]).cases[0]
    for a in (c.forces, c.planned_forces, c.trajectory.object_poses):
        with pytest.raises(ValueError):
            a.flat[0] = 1.0


def test_default_cases():
    """Nine cases: nominal, mu -20 %, mass +20 % and a 0.3 Mg push along each world axis."""
    cases = hsim.default_cases()
    names = "nominal mu-20% mass+20% push+x push-x push+y push-y push+z push-z"
    assert [c.name for c in cases] == names.split()
    pushes = np.array([c.push for c in cases[3:]])
    np.testing.assert_array_equal(np.abs(pushes).sum(axis=1), hsim.PUSH)
    np.testing.assert_array_equal(pushes.sum(axis=0), 0.0)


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


def test_a_non_convex_object_is_simulated_as_its_convex_pieces(tmp_path):
    """A ring on its real surface is simulated as its decomposition (its hole open), and holds.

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
