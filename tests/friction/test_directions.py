"""The directions a posture search tries: the sphere, subspaces, caps and the sweep's minima."""

from __future__ import annotations

import numpy as np

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.friction.directions import (
    cap_directions,
    fibonacci_sphere,
    frictionless_limit_directions,
    local_minima,
    subspace_directions,
)
from handpose.friction.model import FrictionModel
from handpose.geometry.objects import load_object
from tests.friction.references import PLAIN, G, shipped


def test_the_fibonacci_sphere_covers_the_sphere_evenly():
    """Unit vectors, every cap of 1/20 of the sphere holds about 1/20 of them."""
    U = fibonacci_sphere(4000)
    np.testing.assert_allclose(np.linalg.norm(U, axis=1), 1.0, atol=1e-12)
    for axis in fibonacci_sphere(12):
        share = float((U @ axis > 0.9).mean())  # cap area (1 - 0.9) / 2 = 0.05
        assert abs(share - 0.05) < 0.005


def test_subspace_and_cap_directions_stay_where_they_must():
    """Directions of a plane lie in it; a cap's lie within ~29 deg of its centre, unit."""
    Q = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 2)))[0]
    U = subspace_directions(Q, 36)
    np.testing.assert_allclose(U - (U @ Q) @ Q.T, 0.0, atol=1e-12)
    assert len(subspace_directions(Q[:, :1], 36)) == 2 and len(subspace_directions(Q[:, :0], 36)) == 0
    center = np.array([0.0, 0.6, 0.8])
    C = cap_directions(center, 200)
    np.testing.assert_allclose(np.linalg.norm(C, axis=1), 1.0, atol=1e-12)
    assert (C @ center >= np.cos(0.5) - 1e-12).all()


def test_little_friction_adds_the_frictionless_limit_and_minima_are_local():
    """Contacts with mu < 0.1 add the mu = 0 plane of directions; a minimum beats its 8 neighbours."""
    assert len(frictionless_limit_directions(FrictionModel(shipped("box"), 0.5, G, **PLAIN).program)) == 0
    obj = load_object("box")  # three contacts under the bottom face: without friction, upright only
    bottom = [[-0.02, -0.02, -0.05], [0.02, -0.015, -0.05], [0.0, 0.025, -0.05]]
    grasp = build_grasp(obj, project_contacts(obj, bottom))
    small = FrictionModel(grasp, [0.05, 0.01, 0.5], G, **PLAIN).program
    zero = FrictionModel(grasp, [0.0, 0.0, 0.5], G, **PLAIN).program
    U = frictionless_limit_directions(small)
    assert len(U) > 0 and zero.allowed(U).all() and zero.Qu.shape[1] < 3
    S = fibonacci_sphere(500)
    cost = (S @ np.array([0.0, 0.0, 1.0]) - 0.3) ** 2  # minima on the circle z = 0.3
    picked = local_minima(S, cost, 4)
    assert len(picked) == 4 and all(abs(S[i, 2] - 0.3) < 0.1 for i in picked)
