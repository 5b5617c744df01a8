"""Joint torques tau = g(q) + sum J_i^T f_i, checked by virtual work on an independent URDF FK."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.exceptions import HandposeWarning
from handpose.hand.torques import torque_map
from handpose.io.scene import Scene
from handpose.pipeline import solve
from tests.urdf_fk import URDF

G = 9.81


@pytest.fixture(scope="module")
def held_box():
    """The box held by the Allegro hand with friction forces (min_norm: no stiffness posture holds)."""
    with pytest.warns(HandposeWarning, match="min_norm response is kept"):
        sol = solve(Scene(object="box", hand="allegro_right", mu=0.5))
    assert sol.hand.ok
    return sol


def virtual_work_torques(sol, forces_world, gravity_world, h=1e-6):
    """Torques from the derivative of the work of the contact forces and of gravity.

    Independent of Pinocchio: the URDF's own joints and inertials, central differences.
    tau_j = sum_i f_i . dp_i/dq_j + sum_l m_l (-gravity) . dc_l/dq_j, p_i the contact as a
    point of its fingertip link, c_l each link's centre of mass.
    """
    spec = sol.hand.model.spec
    urdf = URDF(spec.urdf, spec.package_dir)
    base = np.array(sol.hand.base_pose)
    joints = dict(sol.hand.joints)
    links = urdf.placements(base, joints)
    pose = np.array(sol.hand.object_pose)
    contacts = np.asarray(sol.contacts.positions) @ pose[:3, :3].T + pose[:3, 3]
    local = {}
    for tip in sol.hand.fingertips:
        T = links[tip.frame]
        local[tip.contact] = (tip.frame, np.linalg.solve(T, np.append(contacts[tip.contact], 1.0))[:3])

    def work(angles):
        L = urdf.placements(base, angles)
        w = 0.0
        for i, (frame, p) in local.items():
            w += forces_world[i] @ (L[frame][:3, :3] @ p + L[frame][:3, 3])
        for link, (m, c) in urdf.inertials.items():
            w += m * (-gravity_world) @ (L[link][:3, :3] @ c + L[link][:3, 3])
        return w

    out = {}
    for name in joints:
        plus, minus = dict(joints), dict(joints)
        plus[name] += h
        minus[name] -= h
        out[name] = (work(plus) - work(minus)) / (2 * h)
    return out


def test_torques_match_virtual_work(held_box):
    """The torque map's torques equal those from the virtual work of forces and gravity (1e-6 N m)."""
    sol = held_box
    tm = torque_map(sol.hand, sol.contacts)
    u = sol.posture.push_direction
    tau = tm.torques(u, G, sol.posture.forces)
    R = np.array(sol.posture.rotation)
    ref = virtual_work_torques(sol, np.asarray(sol.posture.forces) @ R.T, np.array([0.0, 0.0, -G]))
    for k, name in enumerate(tm.joints):
        assert tau[k] == pytest.approx(ref[name], abs=1e-6), name
    assert np.abs(tau).max() > 1e-3  # the forces load the joints


def test_torques_match_pinocchio_rnea_with_external_forces(held_box):
    """The same torques from Pinocchio's RNEA at rest with the fingertips pushed back by -f_i."""
    import pinocchio as pin

    sol = held_box
    hand = sol.hand.model
    model = hand.model
    data = model.createData()
    q = np.asarray(sol.hand.q)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pose = np.array(sol.hand.object_pose)
    R = pose[:3, :3]
    contacts = np.asarray(sol.contacts.positions) @ R.T + pose[:3, 3]
    forces = np.asarray(sol.posture.forces) @ R.T
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    for tip in sol.hand.fingertips:
        frame = model.frames[model.getFrameId(tip.frame)]
        oMi = data.oMi[frame.parentJoint]
        # -f_i at the contact point, as a spatial force in the joint's local frame
        world = pin.Force(-forces[tip.contact], np.cross(contacts[tip.contact], -forces[tip.contact]))
        fext[frame.parentJoint] += oMi.actInv(world)
    tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv), fext)
    tm = torque_map(sol.hand, sol.contacts)
    ours = tm.torques(sol.posture.push_direction, G, sol.posture.forces)
    for k, name in enumerate(tm.joints):
        assert ours[k] == pytest.approx(tau[hand.idx_v[name]], abs=1e-9), name


def _weak_hand(tmp_path, joint, limit):
    """The right Allegro hand with one joint's torque limit lowered."""
    from tests.conftest import ROOT

    text = (ROOT / "robots" / "allegro_right.toml").read_text()
    old = "torque = 0.7 "
    assert old in text
    names = [f"joint_{k}.0" for k in range(16)]
    table = ", ".join(f'"{n}" = {limit if n == joint else 0.7}' for n in names)
    path = tmp_path / "weak.toml"
    path.write_text(text.replace(old, "torque = { " + table + " } "))
    return path


def test_torque_limits_move_the_posture_when_they_bind(tmp_path, held_box):
    """A weak middle-finger joint: the torque-limited posture keeps it within its limit, at a higher cost.

    The hand is turned rigidly with the object: the torques recomputed at the new placement
    are the plan's, and the configuration checks still hold.
    """
    plain = {"mu": 0.5, "margin": 1.0, "min_normal": 0.0, "push": 0.0}  # the plain Coulomb model
    free_sol = solve(Scene(object="box", hand="allegro_right", **plain))
    free = free_sol.hand.torques["joint_5.0"]
    limit = round(0.7 * abs(free), 5)
    hand = _weak_hand(tmp_path, "joint_5.0", limit)
    limited = solve(Scene(object="box", hand=str(hand), **plain))
    assert limited.realized and limited.hand.torque_ok and limited.posture.friction.torque_limited
    assert abs(limited.hand.torques["joint_5.0"]) <= limit * (1 + 1e-6)
    assert limited.posture.cost >= free_sol.posture.cost * (1 - 1e-9)
    tm = torque_map(limited.hand, limited.contacts)
    tau = tm.torques(limited.posture.push_direction, G, limited.posture.forces)
    np.testing.assert_allclose(tau, list(limited.hand.torques.values()), atol=1e-12)
    unlimited = solve(Scene(object="box", hand=str(hand), torque_limits=False, **plain))
    assert not unlimited.realized and "joint_5.0" in unlimited.reason and "over its" in unlimited.reason


def test_a_grasp_over_the_limits_exits_3_with_the_reason(tmp_path):
    """A 1.5 kg box needs more thumb torque than 0.7 N m at every posture: exit 3, the joint named."""
    from tests.conftest import run_cli

    out = tmp_path / "r.json"
    r = run_cli(
        "solve",
        "--object",
        "box",
        "--mass",
        "1.5",
        "--mu",
        "0.5",
        "--hand",
        "allegro_right",
        "--json",
        str(out),
    )
    assert r.returncode == 3, r.stderr
    warning, error = r.stderr.splitlines()  # the stiffness response gave up first: one line says so
    assert warning.startswith("warning: the stiffness response") and "min_norm" in warning
    assert "over its 0.7 N m limit" in error
    import json

    hand = json.loads(out.read_text())["hand"]
    assert hand["torque_ok"] is False and hand["torque_limit"]["joint_14.0"] == 0.7
    assert abs(hand["torques"]["joint_14.0"]) > 0.7


def test_a_hand_description_without_torque_limits_is_refused(tmp_path):
    """A hand TOML that lacks [limits] torque: a one-line error naming the key, exit 2."""
    from tests.conftest import ROOT, run_cli

    text = (ROOT / "robots" / "allegro_right.toml").read_text()
    start = text.index("[limits]")
    end = text.index("\n", text.index("torque =", start))
    path = tmp_path / "no_limits.toml"
    path.write_text(text[:start] + text[end:])
    r = run_cli("solve", "--object", "box", "--hand", str(path))
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "'limits'" in r.stderr
