"""Per-contact quantities of a force distribution: normal forces, usage, pushed states, violation."""

from __future__ import annotations

import numpy as np

from handpose.core.posture import rotation_to_world
from handpose.friction.model import FrictionModel
from tests.friction.references import G, P, shipped


def test_usage_is_one_on_the_cone_edge_and_zero_without_friction():
    """|f_t| = mu f_n gives usage 1 (of the real mu, whatever S); a frictionless contact, 0."""
    grasp = shipped("box")
    model = FrictionModel(grasp, [0.4, 0.8, 0.0], G, margin=2.0, push=0.0)
    frames = np.asarray(grasp.contacts.frames)
    inward = -np.asarray(grasp.contacts.normals)
    f = np.array([3.0 * inward[i] + 3.0 * mu * frames[i][:, 0] for i, mu in enumerate([0.4, 0.8, 0.0])])
    np.testing.assert_allclose(model.normal_forces(f), 3.0, atol=1e-12)
    np.testing.assert_allclose(model.friction_usage(f), [1.0, 1.0, 0.0], atol=1e-12)
    # the planned cones are mu / S: these forces are outside them by |f_t| - (mu / S) f_n
    assert model.violation(f) > 0.1


def test_the_pushed_states_are_the_response_to_each_world_axis():
    """State k is f - P M g Phi_d d_k, d_k = +-rows of rotation_to_world(u); the worst usage covers them."""
    grasp = shipped("egg")
    model = FrictionModel(grasp, 0.5, G, margin=1.5, push=P)
    u = np.array([0.0, 0.6, 0.8])
    sol = model.solve(u)
    states = model.disturbed_forces(u, sol.forces)
    R = rotation_to_world(u)
    for k, d in enumerate([*R, *-R]):
        expected = np.ravel(sol.forces) - P * model.Mg * model.program.Phi_d @ d
        np.testing.assert_allclose(states[k].ravel(), expected, atol=1e-12 * model.Mg)
    worst = model.worst_usage(u, sol.forces)
    usages = [model.friction_usage(f) for f in [sol.forces, *states]]
    np.testing.assert_array_equal(worst, np.max(usages, axis=0))
