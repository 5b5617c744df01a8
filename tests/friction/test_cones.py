"""The friction cones as rows on the forces, and the fast single-point tests."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.friction import socp
from handpose.friction.cones import cone_block, cone_slices, inside, least_slack, normal_block
from tests.friction.references import shipped


def test_the_cone_rows_are_coulombs_law_scaled_to_the_normal_force():
    """A force on the edge of its cone (|f_t| = mu f_n) has cone slack 0; mu = 0 leaves f_n alone."""
    grasp = shipped("egg")
    frames = np.asarray(grasp.contacts.frames)
    inward, tangents = -np.asarray(grasp.contacts.normals), frames[:, :, :2]
    mus = np.array([0.3, 2.0, 0.0])
    C, dims = cone_block(inward, tangents, mus)
    assert dims == [3, 3, 1]
    f = np.zeros(9)
    for i, mu in enumerate(mus):  # f_n = 2, |f_t| = mu f_n along the first tangent
        f[3 * i : 3 * i + 3] = 2.0 * inward[i] + 2.0 * mu * tangents[i][:, 0]
    s = C @ f
    assert abs(least_slack(s[:6], np.array([3, 3]))) < 1e-12  # on the edges
    assert s[6] == pytest.approx(2.0, rel=1e-12)  # the frictionless contact: its normal force
    np.testing.assert_allclose(normal_block(inward) @ f, [2.0, 2.0, 2.0], atol=1e-12)
    assert s[0] == pytest.approx(2.0, rel=1e-12)  # mu f_n / min(mu, 1): the slack is relative to f_n
    assert s[3] == pytest.approx(2.0 * 2.0, rel=1e-12)  # mu > 1: mu f_n


def test_the_single_test_agrees_with_the_batched_one():
    """inside() of one row is socp.in_cones() of that row, on random rows around the boundaries."""
    rng = np.random.default_rng(3)
    dims = np.array([3, 1, 4, 3, 1])
    S = rng.normal(size=(2000, int(dims.sum())))
    S[:, 0] = np.abs(S[:, 0]) * 1.5
    expected = socp.in_cones(S, dims)
    slices = cone_slices(dims)
    assert slices[0] == (0, 3) and slices[-1] == (11, 12)
    assert [inside(s, slices) for s in S] == expected.tolist()
    assert 0 < expected.sum() < len(S)
    assert [least_slack(s, dims) >= 0 for s in S] == expected.tolist()
