"""Joint torques tau = g(q) + sum J_i^T f_i, checked by virtual work on an independent URDF FK."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.pipeline import solve
from handpose.scene import Scene
from handpose.torques import torque_map

from .urdf_fk import URDF

G = 9.81


@pytest.fixture(scope="module")
def held_box():
    """The box held by the Allegro hand with friction forces."""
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
