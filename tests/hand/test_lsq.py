"""The prioritized least-squares step, against numpy's and scipy's least squares and null spaces."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given
from hypothesis import strategies as st

from handpose.hand.lsq import Level, prioritized_step

NV = 7
FREE = (np.full(NV, -np.inf), np.full(NV, np.inf))  # no joint limits
# undamped levels carry the 1e-12 relative damping floor: its bias grows with the condition
# number squared, so the comparisons keep to well-conditioned rows (bias below ~1e-8)
CONDITION = 30.0


def _step(levels, qv=None, limits=FREE, frozen=None, max_step=1e9):
    """prioritized_step with defaults: no limits, nothing frozen, no step bound."""
    qv = np.zeros(NV) if qv is None else qv
    frozen = np.zeros(NV, dtype=bool) if frozen is None else frozen
    return prioritized_step(levels, qv, limits[0], limits[1], frozen, max_step)


def _rows(seed: int, r: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(r, NV)), rng.normal(size=r)


@given(seed=st.integers(0, 10_000), r=st.integers(1, NV - 1))
def test_one_undamped_level_is_the_minimum_norm_least_squares_solution(seed, r):
    """One undamped level gives numpy's lstsq: the minimum-norm solution of A dq = e."""
    A, e = _rows(seed, r)
    assume(np.linalg.cond(A) < CONDITION)
    dq = _step([Level(A, e, 0.0)])
    np.testing.assert_allclose(dq, np.linalg.lstsq(A, e, rcond=None)[0], rtol=1e-7, atol=1e-10)


@given(seed=st.integers(0, 10_000), damping=st.floats(1e-4, 10.0))
def test_a_damped_level_minimizes_the_tikhonov_objective(seed, damping):
    """With damping d the step minimizes |A dq - e|^2 + d |dq|^2 (lstsq on the stacked system)."""
    A, e = _rows(seed, 9)  # more rows than joints: damping keeps it well posed either way
    dq = _step([Level(A, e, damping)])
    stacked = np.vstack([A, np.sqrt(damping) * np.eye(NV)])
    expected = np.linalg.lstsq(stacked, np.concatenate([e, np.zeros(NV)]), rcond=None)[0]
    np.testing.assert_allclose(dq, expected, rtol=1e-8, atol=1e-10)


@given(seed=st.integers(0, 10_000))
def test_a_second_level_works_in_the_null_space_of_the_first(seed):
    """Two undamped levels: level 1 exactly, then level 2's least squares in scipy's null space of A1."""
    A1, e1 = _rows(seed, 3)
    # 3 rows in the 4-dimensional null space: solvable. (An undamped level with more rows than
    # the null space left is rank-deficient; the 1e-12 damping floor then amplifies rounding
    # to ~1e-5: the IK damps its lower levels.)
    A2, e2 = _rows(seed + 1, 3)
    dq = _step([Level(A1, e1, 0.0), Level(A2, e2, 0.0)])
    x1 = np.linalg.lstsq(A1, e1, rcond=None)[0]
    Z = scipy.linalg.null_space(A1)
    assume(np.linalg.cond(A1) < CONDITION and np.linalg.cond(A2 @ Z) < CONDITION)
    y = np.linalg.lstsq(A2 @ Z, e2 - A2 @ x1, rcond=None)[0]
    np.testing.assert_allclose(A1 @ dq, e1, atol=1e-9)
    np.testing.assert_allclose(dq, x1 + Z @ y, rtol=1e-7, atol=1e-9)


def test_the_gain_scales_a_level_and_empty_levels_are_skipped():
    """A gain of 0.5 halves a single level's step; a level with no rows changes nothing."""
    A, e = _rows(3, 4)
    full = _step([Level(A, e, 0.0)])
    half = _step([Level(A, e, 0.0, gain=0.5)])
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-14)
    empty = Level(np.zeros((0, NV)), np.zeros(0), 0.0)
    np.testing.assert_array_equal(_step([empty, Level(A, e, 0.0), empty]), full)


def test_the_first_level_is_shortened_to_the_step_bound_along_its_direction():
    """A step longer than max_step in one coordinate is scaled to it, keeping its direction."""
    A, e = _rows(4, 3)
    free = _step([Level(A, e, 0.0)])
    bound = 0.25 * np.abs(free).max()
    short = _step([Level(A, e, 0.0)], max_step=bound)
    assert np.abs(short).max() == pytest.approx(bound, rel=1e-14)
    np.testing.assert_allclose(short, free * bound / np.abs(free).max(), rtol=1e-12)


def test_a_joint_pushed_past_its_limit_is_frozen_and_the_rest_solve_without_it():
    """A joint at its upper limit that the step would raise stays still; the rest is lstsq without it."""
    A, e = _rows(5, 3)
    free = _step([Level(A, e, 0.0)])
    j = int(np.argmax(free))  # the joint the free step raises most
    assert free[j] > 0
    qv = np.zeros(NV)
    lower, upper = np.full(NV, -1.0), np.full(NV, 1.0)
    upper[j] = 0.0  # joint j sits at its upper limit
    frozen = np.zeros(NV, dtype=bool)
    dq = prioritized_step([Level(A, e, 0.0)], qv, lower, upper, frozen, 1e9)
    assert dq[j] == 0.0 and frozen[j]
    keep = np.arange(NV) != j
    np.testing.assert_allclose(dq[keep], np.linalg.lstsq(A[:, keep], e, rcond=None)[0], rtol=1e-8, atol=1e-10)
    # a joint at a limit whose step leads away from it stays free
    lower_j = np.full(NV, -1.0)
    lower_j[j] = 0.0  # at its lower limit, and the step raises it
    frozen = np.zeros(NV, dtype=bool)
    away = prioritized_step([Level(A, e, 0.0)], qv, lower_j, np.full(NV, 1.0), frozen, 1e9)
    assert not frozen.any()
    np.testing.assert_allclose(away, free, rtol=1e-14)
