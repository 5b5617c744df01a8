"""Joint torques: what each finger joint must deliver to hold the planned contact forces.

At rest the hand's equation of motion ``M qdd + C + g(q) = tau + J^T F_ext`` leaves

    tau = g(q) + sum_i J_i(q)^T f_i

where g(q) is the generalized gravity of the fingers (Pinocchio's
``computeGeneralizedGravity``), f_i the force fingertip i applies to the object (the object
pushes back with -f_i) and J_i the linear Jacobian of the fingertip's material point at
contact i. Both terms are linear: g in the gravity vector, the second in the forces. So
once the hand is placed, the torques are a linear map of (push direction u, forces), which
is what the torque-limited posture search needs (:class:`TorqueMap`).

Frames: the hand result's world has gravity along -Z. A :class:`TorqueMap` is written in
the object's mesh frame, so it holds for every posture of the object with the hand rigidly
attached (the wrist is free: turning object and hand together changes only gravity's
direction relative to them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from handpose.core.contacts import ContactSet
    from handpose.hand.ik import HandResult


@dataclass(frozen=True)
class TorqueMap:
    """Joint torques of a placed hand as a linear map, in the object's mesh frame.

    ``tau = gravity @ (g_mag * u_down) + contact @ f`` with u_down = -u the gravity direction
    in the mesh frame and f the stacked forces (3n) each contact applies, mesh axes.

    Attributes:
        joints: the actuated joints' names (rows).
        gravity: (j, 3) torque per unit gravity vector (m/s^2) along the mesh axes [N m s^2/m].
        contact: (j, 3n) torque per unit contact force [m].
        limits: (j,) the joints' torque limits [N m].
    """

    joints: tuple[str, ...]
    gravity: np.ndarray
    contact: np.ndarray
    limits: np.ndarray

    def torques(self, u: np.ndarray, g: float, forces: np.ndarray) -> np.ndarray:
        """(j,) joint torques [N m] holding the object at push direction u with these forces."""
        return self.gravity @ (-g * np.asarray(u, dtype=float)) + self.contact @ np.ravel(forces)


def gravity_map(hand_result: HandResult) -> np.ndarray:
    """(nv, 3) generalized gravity of the hand per unit gravity vector along the world axes."""
    import pinocchio as pin

    model = hand_result.model.model
    data = model.createData()
    saved = pin.Motion(model.gravity)
    columns = []
    try:
        for axis in np.eye(3):
            model.gravity = pin.Motion(axis, np.zeros(3))
            columns.append(pin.computeGeneralizedGravity(model, data, np.asarray(hand_result.q)).copy())
    finally:
        model.gravity = saved
    return np.column_stack(columns)


def contact_jacobians(hand_result: HandResult, contacts_world: np.ndarray) -> np.ndarray:
    """(nv, 3n) transposed linear Jacobians of the fingertips' points at the contacts (world).

    A contact without a fingertip on it (an idle contact) has zero columns.
    """
    import pinocchio as pin

    hand = hand_result.model
    model = hand.model
    data = model.createData()
    q = np.asarray(hand_result.q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    n = len(contacts_world)
    JT = np.zeros((hand.nv, 3 * n))
    for tip in hand_result.fingertips:
        frame = model.getFrameId(tip.frame)
        J = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        arm = np.asarray(contacts_world[tip.contact]) - data.oMf[frame].translation
        Jp = J[:3] - pin.skew(arm) @ J[3:]  # the point p = o + arm: v_p = v + w x arm
        JT[:, 3 * tip.contact : 3 * tip.contact + 3] = Jp.T
    return JT


def torque_map(hand_result: HandResult, contacts: ContactSet) -> TorqueMap:
    """The torques of a placed hand as a linear map in the object's mesh frame.

    Args:
        hand_result: a solved hand (its ``object_pose`` places the object in the world).
        contacts: the contacts the fingertips touch.
    """
    hand = hand_result.model
    pose = np.asarray(hand_result.object_pose)
    R, t = pose[:3, :3], pose[:3, 3]
    p_world = np.asarray(contacts.positions) @ R.T + t
    rows = np.array([hand.idx_v[j] for j in hand.actuated])
    G = gravity_map(hand_result)[rows] @ R  # per unit gravity in mesh axes
    JT = contact_jacobians(hand_result, p_world)[rows]
    n = len(contacts)
    block = np.kron(np.eye(n), R)  # mesh-axes forces -> world forces, contact by contact
    limits = np.array([hand.spec.torque_limits[j] for j in hand.actuated])
    return TorqueMap(tuple(hand.actuated), G, JT @ block, limits)


def contact_stiffness(tm: TorqueMap, joint_stiffness: float, contact_stiffness: float) -> np.ndarray:
    """(3n, 3n) the stiffness of the contacts [N/m], mesh axes: each finger's joints in series with its pad.

    A force f at the contacts turns the joints by ``K_q^-1 J^T f`` (K_q = joint_stiffness I,
    J^T = ``tm.contact``) and moves the contact points by ``J K_q^-1 J^T f``; the pad adds
    ``f / contact_stiffness``. The stiffness is the inverse of the summed compliance (Cutkosky
    and Kao 1989, without the change of the Jacobian with the joint angles).

    Args:
        tm: the hand's torque map (its contact part is the fingertips' transposed Jacobian).
        joint_stiffness: each joint's stiffness [N m/rad] (the controller's kp).
        contact_stiffness: each pad contact's stiffness [N/m].
    """
    J = np.asarray(tm.contact)
    compliance = J.T @ J / joint_stiffness + np.eye(J.shape[1]) / contact_stiffness
    return np.linalg.inv(compliance)
