"""The forces' response to a push: the world axes, the minimum-norm and stiffness responses."""

from __future__ import annotations

import numpy as np

from handpose.core.posture import rotation_to_world
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.response import push_vectors
from handpose.friction.result import friction_result
from handpose.hand.torques import TorqueMap
from tests.friction.references import (
    G,
    P,
    shipped,
    spd,
)


def test_push_axes_are_the_reported_rotations():
    """The pushes are +-P times the rows of rotation_to_world(u), also near u = -Z."""
    U = np.vstack([fibonacci_sphere(60), [[0, 0, -1.0]], [[1e-7, 0, -1.0]], [[0, 0, 1.0]]])
    D = push_vectors(U, 0.7)
    for u, d in zip(U, D):
        R = rotation_to_world(u)
        np.testing.assert_allclose(d[:3], 0.7 * R, atol=1e-12)
        np.testing.assert_allclose(d[3:], -0.7 * R, atol=1e-12)


def test_stiffness_response_balances_and_is_min_norm_for_equal_springs():
    """L R = support for any stiffness; R = Phi (the minimum-norm map) when K is a multiple of I."""
    from handpose.friction.response import stiffness_response

    grasp = shipped("bottle")
    rng = np.random.default_rng(1)
    R = stiffness_response(grasp, spd(rng, grasp.n))
    np.testing.assert_allclose(np.asarray(grasp.L) @ R, np.asarray(grasp.support), atol=1e-12)
    np.testing.assert_allclose(stiffness_response(grasp, 7.0 * np.eye(9)), grasp.force_map, atol=1e-12)


def test_contact_stiffness_is_joints_in_series_with_pads():
    """A force at the contacts moves them by the joints' and the pads' compliance together."""
    from handpose.hand.torques import contact_stiffness

    rng = np.random.default_rng(4)
    J = rng.normal(size=(12, 9)) * 0.05  # (joints, 3n): the transposed Jacobian
    tm = TorqueMap(tuple("abcdefghijkl"), np.zeros((12, 3)), J, np.ones(12))
    K = contact_stiffness(tm, 10.0, 5e4)
    f = rng.normal(size=9)
    dq = J.T.T @ f / 10.0  # each joint turns by its torque J^T f over kp
    moved = J.T @ dq + f / 5e4  # the contact points: through the joints, plus the pads
    np.testing.assert_allclose(np.linalg.solve(K, f), moved, rtol=1e-10)


def test_a_frictionless_contact_answers_a_push_along_its_normal_only():
    """With one frictionless contact the response gives it no tangential force and still balances."""
    grasp = shipped("box")
    model = FrictionModel(grasp, [0.5, 0.0, 0.5], G, push=P)
    assert model.program.push_balanced
    R = model.program.Phi_d
    np.testing.assert_allclose(np.asarray(grasp.L) @ R, np.asarray(grasp.support), atol=1e-12)
    frame = np.asarray(grasp.contacts.frames)[1]
    assert np.abs(frame[:, :2].T @ R[3:6]).max() < 1e-12  # contact 2: normal changes only
    res = friction_result(grasp, [0.5, 0.0, 0.5], G, push=P)
    assert res.feasible
    for f in model.disturbed_forces(-np.asarray(res.gravity_direction), res.forces):
        tangential = frame[:, :2].T @ np.reshape(f, (-1, 3))[1]
        assert np.abs(tangential).max() < 1e-9 * grasp.weight(G)
