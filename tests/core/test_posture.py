"""The optimal posture: the theorem, its numeric cross-check and the paper's optima."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from handpose.core.grasp import build_grasp
from handpose.core.posture import (
    angles_of,
    direction_from_angles,
    evaluate_posture,
    optimal_posture,
    rotation_to_world,
)
from handpose.exceptions import InputError
from tests.conftest import EQUILATERAL, ISOSCELES, contact_set, point_object

from .test_grasp import point, well_spread

G = 9.81
coord = st.floats(-0.05, 0.05)
com_strategy = st.tuples(coord, coord, coord)
grasps = st.tuples(
    st.lists(point, min_size=3, max_size=6),
    com_strategy,
    st.floats(0.05, 3.0),
    st.integers(0, 2**31),
)


def make(points, com, mass, seed):
    return build_grasp(point_object(mass=mass, com=com), contact_set(points, seed=seed))


def far_from_com(points, com, d=0.005):
    return np.linalg.norm(np.mean(points, axis=0) - np.array(com)) > d


@given(grasps)
def test_optimum_is_mg_squared_over_n_with_equal_forces(args):
    """At u along centroid - COM, V = (Mg)^2/n and every contact carries Mg u / n."""
    points, com, mass, seed = args
    assume(well_spread(points) and far_from_com(points, com))
    grasp = make(points, com, mass, seed)
    res = optimal_posture(grasp, G)
    n = len(points)
    Mg = mass * G
    assert res.cost == pytest.approx(Mg**2 / n, rel=1e-9)
    u = res.push_direction
    d = np.mean(points, axis=0) - np.array(com)
    np.testing.assert_allclose(u, d / np.linalg.norm(d), atol=1e-15)
    np.testing.assert_allclose(res.forces, np.tile(Mg * u / n, (n, 1)), atol=1e-9 * Mg)
    assert res.residual() < 1e-9 * Mg


@given(grasps, st.floats(0, math.pi), st.floats(-math.pi, math.pi))
def test_no_posture_beats_the_optimum_and_cost_is_even(args, phi, theta):
    """V(u) >= (Mg)^2/n for every u, and V(u) = V(-u)."""
    points, com, mass, seed = args
    assume(well_spread(points))
    grasp = make(points, com, mass, seed)
    u = direction_from_angles(phi, theta)
    Vstar = (mass * G) ** 2 / len(points)
    assert grasp.cost(u, G) >= Vstar * (1 - 1e-12)
    assert grasp.cost(u, G) == pytest.approx(grasp.cost(-u, G), rel=1e-10)


@settings(max_examples=40, deadline=None)
@given(grasps)
def test_numeric_minimizer_agrees_with_the_closed_form(args):
    """A search over (phi, theta) finds the theorem's direction and cost."""
    points, com, mass, seed = args
    assume(well_spread(points, 0.01) and far_from_com(points, com, 0.01))
    grasp = make(points, com, mass, seed)
    closed = optimal_posture(grasp, G, "closed_form")
    numeric = optimal_posture(grasp, G, "numeric")
    assert numeric.cost == pytest.approx(closed.cost, rel=1e-10)
    angle = math.acos(min(1.0, float(closed.push_direction @ numeric.push_direction)))
    assert angle < 1e-5


@given(grasps)
def test_smallest_eigenvector_of_the_cost_matrix_is_the_centroid_direction(args):
    """V(u) = u^T Q u: Q's smallest eigenvalue is (Mg)^2/n with eigenvector centroid - COM."""
    points, com, mass, seed = args
    assume(well_spread(points) and far_from_com(points, com))
    grasp = make(points, com, mass, seed)
    w, v = np.linalg.eigh(grasp.cost_matrix(G))
    n = len(points)
    assert w[0] == pytest.approx((mass * G) ** 2 / n, rel=1e-9)
    d = np.mean(points, axis=0) - np.array(com)
    assert abs(v[:, 0] @ d / np.linalg.norm(d)) == pytest.approx(1.0, abs=1e-9)


def test_equilateral_optimum_eq22():
    """Equilateral triangle: phi = 0 and V = (Mg)^2 / 3 (eq. 22)."""
    grasp = build_grasp(point_object(mass=1 / G), contact_set(EQUILATERAL))
    for method in ("closed_form", "numeric"):
        res = optimal_posture(grasp, G, method)
        assert res.phi == pytest.approx(0.0, abs=1e-7)
        assert res.cost == pytest.approx(1 / 3, rel=1e-12)


def test_isosceles_optimum_eq29():
    """Isosceles right triangle: (theta, phi) = (pi/2, pi/6) and V = (Mg)^2 / 3 (eq. 29)."""
    grasp = build_grasp(point_object(mass=1 / G), contact_set(ISOSCELES))
    for method in ("closed_form", "numeric"):
        res = optimal_posture(grasp, G, method)
        assert res.theta == pytest.approx(math.pi / 2, abs=1e-7)
        assert res.phi == pytest.approx(math.pi / 6, abs=1e-7)
        assert res.cost == pytest.approx(1 / 3, rel=1e-12)


def test_evaluate_at_a_given_posture_matches_eq21():
    """Evaluating the equilateral triangle at phi = 60 deg gives eq. (21)'s (5 - 2/4)/9."""
    grasp = build_grasp(point_object(mass=1 / G), contact_set(EQUILATERAL))
    res = evaluate_posture(grasp, math.radians(60), 0.3, G)
    assert res.mode == "given" and res.method == "given"
    assert res.cost == pytest.approx((5 - 2 * 0.25) / 9, rel=1e-12)
    assert res.cost_as_loaded == pytest.approx(1 / 3, rel=1e-12)


@given(st.floats(0, math.pi), st.floats(-math.pi, math.pi))
def test_rotation_takes_gravity_to_world_minus_z(phi, theta):
    """Rotation @ gravity_direction = (0, 0, -1) and the rotation is proper."""
    u = direction_from_angles(phi, theta)
    R = rotation_to_world(u)
    np.testing.assert_allclose(R @ -u, [0, 0, -1], atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_rotation_rule_for_the_free_turn_about_the_vertical():
    """The mesh as loaded is not turned; u = -Z is a half turn about the mesh X axis."""
    np.testing.assert_allclose(rotation_to_world([0, 0, 1]), np.eye(3), atol=1e-15)
    np.testing.assert_allclose(rotation_to_world([0, 0, -1]), np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    # smallest rotation: the axis is horizontal, orthogonal to u and Z
    u = direction_from_angles(0.4, 1.0)
    R = rotation_to_world(u)
    w, v = np.linalg.eig(R)
    axis = np.real(v[:, np.argmin(np.abs(w - 1))])
    assert abs(axis[2]) < 1e-12 and abs(axis @ u) < 1e-12


@given(st.floats(0, math.pi), st.floats(-math.pi, math.pi))
def test_angles_round_trip(phi, theta):
    """angles_of inverts direction_from_angles, however near the poles (theta 0 only on them)."""
    u = direction_from_angles(phi, theta)
    p2, t2 = angles_of(u)
    np.testing.assert_allclose(direction_from_angles(p2, t2), u, atol=1e-15)
    assert 0 <= p2 <= math.pi and -math.pi < t2 <= math.pi


@pytest.mark.parametrize("phi", [1e-300, 1e-15, 1e-12, 1e-9, math.pi - 1e-12])
def test_angles_near_the_poles_keep_their_azimuth(phi):
    """Just off a pole the azimuth is still defined and kept (it was once snapped to 0)."""
    for theta in (-3.0, -1.0, 0.5, 2.5):
        p2, t2 = angles_of(direction_from_angles(phi, theta))
        assert p2 == pytest.approx(phi, rel=1e-12, abs=1e-15)
        assert t2 == pytest.approx(theta, abs=1e-9)


def test_centroid_at_com_keeps_the_object_as_loaded():
    """When the centroid is at the COM every posture is optimal: kept as loaded, with a note."""
    pts = EQUILATERAL - EQUILATERAL.mean(axis=0)
    grasp = build_grasp(point_object(mass=1 / G), contact_set(pts))
    res = optimal_posture(grasp, G)
    np.testing.assert_allclose(res.gravity_direction, [0, 0, -1])
    assert "every posture" in res.note
    for phi, theta in [(0.3, 1.0), (2.0, -2.0)]:
        assert grasp.cost(direction_from_angles(phi, theta), G) == pytest.approx(res.cost, rel=1e-12)


def test_bad_posture_angles_and_gravity_are_refused():
    """Phi outside [0, pi], theta outside [-pi, pi], non-finite angles or g <= 0 raise InputError."""
    grasp = build_grasp(point_object(), contact_set(EQUILATERAL))
    for phi, theta in [(-0.1, 0), (3.2, 0), (0.5, 3.2), (math.nan, 0), (0.5, math.inf)]:
        with pytest.raises(InputError):
            evaluate_posture(grasp, phi, theta)
    for g in (0.0, -9.81, math.nan):
        with pytest.raises(InputError):
            optimal_posture(grasp, g)
    with pytest.raises(InputError, match="known: closed_form, numeric"):
        optimal_posture(grasp, 9.81, "newton")


def test_result_arrays_are_read_only():
    """Arrays of a PostureResult cannot be modified."""
    res = optimal_posture(build_grasp(point_object(), contact_set(EQUILATERAL)))
    for a in (res.gravity_direction, res.rotation, res.forces, res.contact_forces):
        with pytest.raises(ValueError):
            a[0] = 1.0
