"""The friction posture result: its fields, the CLI and JSON; the pipeline, planner and batch using them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.core.posture import direction_from_angles
from handpose.exceptions import HandposeWarning, InputError
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from handpose.geometry.objects import load_object
from tests.conftest import SHIPPED, run_cli
from tests.friction.references import (
    PLAIN,
    G,
    P,
    Reference,
    shipped,
)


@pytest.mark.parametrize("name", SHIPPED)
def test_forces_balance_gravity_and_respect_the_cones(name):
    """At the optimum: balance to 1e-9 relative, f_n >= 0 and |f_t| <= mu f_n."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, **PLAIN)
    assert res.feasible and res.model == "friction"
    Mg = obj.mass * G
    assert res.residual() < 1e-9 * Mg
    fr = res.friction
    assert (fr.normal_forces >= -1e-9 * Mg).all()
    assert (fr.friction_usage <= 1 + 1e-7).all()
    model = FrictionModel(grasp, 0.5, G, **PLAIN)
    # Clarabel's own accuracy (RETRY_TOL, relative to the weight): 1e-9 is below what the
    # solver promises and failed on some BLAS kernels (4e-9 on the box)
    assert model.violation(res.forces) < 1e-8
    assert res.cost == pytest.approx(float((np.asarray(res.forces) ** 2).sum()), rel=1e-12)
    assert res.cost >= fr.frictionless_cost * (1 - 1e-12)


def test_resting_on_the_fingers_gives_the_papers_optimum():
    """Three contacts under a ball: the paper's equal shares Mg u/n fit the cones; V = (Mg)^2/3."""
    obj = load_object("sphere")
    r = 0.035
    pts = [
        [r * math.sin(0.5) * math.cos(a), r * math.sin(0.5) * math.sin(a), -r * math.cos(0.5)]
        for a in (0, 2.1, 4.2)
    ]
    grasp = build_grasp(obj, project_contacts(obj, pts))
    res = friction_result(grasp, 0.6, G, **PLAIN)
    Mg = obj.mass * G
    assert res.cost == pytest.approx(Mg**2 / 3, rel=1e-6)
    # the object rests on the fingers (pushed up, the centroid below the COM) with the
    # paper's equal shares, which fit in the cones there
    u = res.push_direction
    assert u[2] > 0.999
    np.testing.assert_allclose(res.forces, np.tile(Mg * u / 3, (3, 1)), atol=1e-5 * Mg)
    assert res.friction.angle_to_frictionless < 1e-3


def normal_force_balance_matrix(grasp):
    """(6, 6) matrix of [forces; torques] for normal-only forces lambda_i and the weight u.

    Balance with frictionless contacts reads M (lambda, u) = 0 with lambda_i the normal
    force magnitudes; if M is nonsingular only lambda = 0, u = 0 solves it: no posture.
    """
    inward = -np.asarray(grasp.contacts.normals)
    com = np.asarray(grasp.object.com)
    P = np.asarray(grasp.contacts.positions) - com
    Mg = grasp.weight(G)
    M = np.zeros((6, 6))
    M[:3, :3] = inward.T
    M[3:, :3] = np.cross(P, inward).T
    M[:3, 3:] = -Mg * np.eye(3)
    return M


def test_frictionless_side_contacts_cannot_hold_at_any_posture(tmp_path):
    """Mu = 0, contacts on three side faces of a box at generic heights: no posture holds.

    Why: normal-only forces and the weight must satisfy six balance equations in six
    unknowns (three normal forces, the weight's direction), and that matrix is nonsingular.
    """
    obj = load_object("box")
    pts = [[-0.03, 0.0, 0.02], [0.03, 0.01, 0.035], [0.0, 0.04, -0.01]]
    grasp = build_grasp(obj, project_contacts(obj, pts))
    sv = np.linalg.svd(normal_force_balance_matrix(grasp), compute_uv=False)
    assert sv.min() > 1e-3 * sv.max()
    res = friction_result(grasp, 0.0, G, **PLAIN)
    assert not res.feasible and "mu = 0" in res.friction.reason
    out = tmp_path / "r.json"
    r = run_cli(
        "solve",
        "--object",
        "box",
        "--mu",
        "0",
        "--contacts=" + ";".join(",".join(map(str, p)) for p in pts),
        "--json",
        str(out),
    )
    assert r.returncode == 3 and r.stderr.count("\n") == 1
    doc = json.loads(out.read_text())
    assert doc["posture"]["feasible"] is False and doc["posture"]["reason"]
    assert doc["posture"]["cost"] is None and doc["forces"] == []


def test_given_posture_is_evaluated():
    """--posture with --mu evaluates the friction optimum there."""
    obj = load_object("box")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, posture=(math.radians(100), math.radians(10)), **PLAIN)
    u = direction_from_angles(math.radians(100), math.radians(10))
    ok, value = Reference(grasp, np.full(3, 0.5)).solve(u)
    assert res.mode == "given" and res.feasible == ok
    assert res.cost == pytest.approx(value, rel=1e-6)


def test_cli_friction_json_fields():
    """The JSON of a friction solve: model, frictionless cost, angle, fraction, per-contact data."""
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    p = doc["posture"]
    assert p["model"] == "friction" and p["feasible"] is True
    assert p["frictionless_cost"] == pytest.approx((doc["object"]["mass"] * G) ** 2 / 3)
    assert 0 <= p["angle_to_frictionless"] <= math.pi and 0 < p["feasible_fraction"] <= 1
    assert p["cost"] >= p["frictionless_cost"]
    for f in doc["forces"]:
        assert f["normal_force"] >= 0 and 0 <= f["friction_usage"] <= 1 + 1e-7
    s = run_cli("solve", "--object", "egg", "--mu", "0.5")
    assert "friction  mu 0.5" in s.stdout and "deg from the paper's posture" in s.stdout


@pytest.mark.parametrize("mu", ["-1", "abc", "0.5,0.5", "inf"])
def test_cli_bad_mu_exit_2(mu):
    """Malformed --mu values are bad input: exit 2, one error line."""
    r = run_cli("solve", "--object", "box", f"--mu={mu}")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and r.stderr.count("\n") == 1


@pytest.mark.parametrize("name", SHIPPED)
def test_the_global_optimum_with_margins_keeps_them(name):
    """The optimum with S = 1.5, FN = 0.3 N: every contact keeps both; a sweep does not beat it."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = friction_result(grasp, 0.5, G, margin=1.5, min_normal=0.3, push=0.0)
    assert res.feasible and res.friction.margin == 1.5 and res.friction.min_normal == 0.3
    assert (res.friction.normal_forces >= 0.3 - 1e-9).all()
    assert (res.friction.friction_usage <= 1 / 1.5 + 1e-7).all()
    model = FrictionModel(grasp, 0.5, G, margin=1.5, min_normal=0.3, push=0.0)
    assert res.cost <= model.solve_many(fibonacci_sphere(5000)).cost.min() * (1 + 1e-3)


def test_cli_json_reports_pushes(tmp_path):
    """Schema 3: posture.push, response, push_capacity; worst_usage per force."""
    out = tmp_path / "egg.json"
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--json", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    post = doc["posture"]
    assert doc["schema_version"] == 3
    assert post["push"] == 0.3 and post["response"] == "min_norm" and post["min_normal"] == 0.0
    assert post["push_capacity"] > 0.3 * (1 + 1e-3)  # the real cones hold more than the planned mu / S
    usage = [f["worst_usage"] for f in doc["forces"]]
    assert len(usage) == 3 and max(usage) == pytest.approx(1 / post["margin"], rel=1e-5)
    assert all(f["worst_usage"] >= f["friction_usage"] for f in doc["forces"])
    off = tmp_path / "off.json"
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--push", "0", "--margin", "1", "--json", str(off))
    assert r.returncode == 0, r.stderr
    plain = json.loads(off.read_text())["posture"]
    grasp = shipped("egg")
    assert plain["push"] == 0.0
    assert plain["cost"] == pytest.approx(
        friction_result(grasp, 0.5, G, margin=1.0, min_normal=0.0, push=0.0).cost, rel=1e-12
    )


@pytest.mark.parametrize("bad", ["-0.1", "11", "nan", "x"])
def test_cli_bad_push_exit_2(bad):
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--push", bad)
    assert r.returncode == 2
    assert r.stderr.startswith("error:") or "error:" in r.stderr
    assert "Traceback" not in r.stderr


# through the pipeline, the planner and the batch: the friction result's fields where they are used


def test_scene_push_key(tmp_path):
    """A scene's push is read as a number (not a boolean) and planned with; without mu it warns."""
    from handpose.io.scene import Scene, load_scene
    from handpose.pipeline import solve

    path = tmp_path / "s.toml"
    path.write_text('object = "egg"\nmu = 0.5\npush = 0.2\n')
    scene = load_scene(path)
    assert scene.push == 0.2
    assert solve(scene).posture.friction.push == 0.2
    path.write_text('object = "egg"\npush = true\n')
    with pytest.raises(InputError):
        load_scene(path)
    with pytest.warns(HandposeWarning, match="push"):
        solve(Scene(object="egg", push=0.2))


def test_cli_stiffness_needs_a_hand():
    r = run_cli("solve", "--object", "egg", "--mu", "0.5", "--response", "stiffness")
    assert r.returncode == 2 and "needs a hand" in r.stderr and "Traceback" not in r.stderr


def test_batch_rows_carry_the_pushes(tmp_path):
    """The batch table has push, response, push_capacity and worst_usage per grasp."""
    import pyarrow.parquet as pq
    import trimesh

    from handpose.planning.batch import Settings, read_input, run_batch

    folder = tmp_path / "in"
    folder.mkdir()
    trimesh.creation.icosphere(subdivisions=2, radius=0.035).export(folder / "ball.stl")
    out = tmp_path / "t.parquet"
    run_batch(read_input(folder, mass=0.2), Settings(candidates=60, top=1), out, workers=0)
    rows = [r for r in pq.read_table(out).to_pylist() if r["status"] == "ok"]
    assert rows
    for r in rows:
        assert r["push"] == 0.3 and r["response"] == "min_norm" and r["min_normal"] == 0.0
        assert r["push_capacity"] > 0.3 * (1 + 1e-3)  # measured in the real cones: the margin's reserve
        assert len(r["worst_usage"]) == 3
        assert all(w >= u - 1e-12 for w, u in zip(r["worst_usage"], r["friction_usage"]))


def test_planner_prefers_capacity_within_a_cost_tie():
    """Costs within COST_TIE: the larger capacity first; beyond it, the cheaper first."""
    from types import SimpleNamespace

    from handpose.planning.planner import COST_TIE, rank

    def sol(cost, capacity, x):
        fr = SimpleNamespace(push_capacity=capacity)
        return SimpleNamespace(
            posture=SimpleNamespace(cost=cost, friction=fr), contacts=SimpleNamespace(positions=[[x, 0, 0]])
        )

    a, b = sol(10.0, 0.3, 0), sol(10.0 * (1 + COST_TIE / 2), 0.5, 1)
    c = sol(10.0 * (1 + 3 * COST_TIE), 0.9, 2)
    assert [s.contacts.positions[0][0] for s in rank([c, a, b])] == [1, 0, 2]
    assert math.isfinite(COST_TIE)


def test_a_grasp_over_a_torque_limit_under_a_push_is_not_planned():
    """The box in the Allegro hand at S = 2: within the limits at rest, over them under a push."""
    from handpose.hand.torques import torque_map
    from handpose.io.scene import Scene
    from handpose.pipeline import _disturbed_model, solve

    with pytest.warns(HandposeWarning, match="min_norm response is kept"):  # no stiffness posture either
        over = solve(Scene(object="box", mu=0.5, hand="allegro_right", margin=2.0, push=P))
    assert over.posture.friction.response == "min_norm"
    assert not over.realized and not over.hand.torque_ok
    assert "under a push of 0.3 M g" in over.reason
    fine = solve(Scene(object="box", mu=0.5, hand="allegro_right", margin=1.5, push=P))
    assert fine.realized
    tm = torque_map(fine.hand, fine.contacts)
    post = fine.posture
    model = _disturbed_model(post, tm, G)
    for f in model.disturbed_forces(post.push_direction, post.forces):
        assert (np.abs(tm.torques(post.push_direction, G, f)) <= tm.limits * (1 + 1e-9)).all()
    assert post.friction.push_capacity >= P * (1 - 1e-6)


def test_the_hand_plans_with_its_stiffness():
    """With a hand the response is the stiffness-weighted one by default, min_norm on request."""
    from handpose.hand.torques import torque_map
    from handpose.io.scene import Scene
    from handpose.pipeline import _disturbed_model, solve

    sol = solve(Scene(object="egg", mu=0.5, hand="allegro_right"))
    fr = sol.posture.friction
    assert sol.realized and fr.response == "stiffness" and fr.push_capacity >= P * (1 - 1e-6)
    tm = torque_map(sol.hand, sol.contacts)
    model = _disturbed_model(sol.posture, tm, G)
    assert model.response == "stiffness"
    u = sol.posture.push_direction
    for f in model.disturbed_forces(u, sol.posture.forces):
        assert (model.friction_usage(f) <= 1 / fr.margin + 1e-6).all()
        assert (np.abs(tm.torques(u, G, f)) <= tm.limits * (1 + 1e-9)).all()
    plain = solve(Scene(object="egg", mu=0.5, hand="allegro_right", response="min_norm"))
    assert plain.posture.friction.response == "min_norm"
    assert plain.posture.cost != sol.posture.cost  # another response, another optimum
