"""The grasp model against the paper's equations (5-6, 11-17, 21, 26, 36-44)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from handpose.core.contacts import project_contacts
from handpose.core.grasp import (
    build_grasp,
    centroid_frame,
    cost_coefficients,
    grasp_matrix,
    grasp_matrix_object,
    internal_force_basis,
    internal_forces_paper,
    rotation_between,
    skew,
)
from handpose.core.posture import direction_from_angles, optimal_posture
from handpose.geometry.objects import load_object
from tests.conftest import EQUILATERAL, ISOSCELES, contact_set, point_object

coord = st.floats(-0.1, 0.1, allow_nan=False)
point = st.tuples(coord, coord, coord)


def well_spread(points, min_off_line=0.005):
    """Whether points are far enough from collinear for a well-conditioned test."""
    p = np.asarray(points)
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[1] > min_off_line


def hand_built_L(points):
    """Eq. (5-6) typed in from the paper: L = [I I I; R1 R2 R3], R_i = [p_i]x."""
    blocks = []
    for x, y, z in points:
        R = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
        blocks.append(np.vstack([np.eye(3), R]))
    return np.hstack(blocks)


def paper_V(points, u, Mg=1.0):
    """V = M^T (L L^T)^-1 M with M = Mg (u, 0) (eq. 7-10, 17) for a COM at the origin."""
    L = hand_built_L(points)
    M = Mg * np.concatenate([u, np.zeros(3)])
    return float(M @ np.linalg.solve(L @ L.T, M))


@given(st.lists(point, min_size=3, max_size=6))
def test_pinocchio_L_equals_the_hand_built_L(points):
    """The Pinocchio-built L (dual action of each contact translation) is eq. (5-6)."""
    np.testing.assert_allclose(grasp_matrix_object(np.array(points)), hand_built_L(points), atol=1e-15)


@given(st.lists(point, min_size=3, max_size=6), st.integers(0, 2**31))
def test_G_equals_L_times_the_contact_frames(points, seed):
    """G = L blockdiag(T_i) (eq. 2 and 4): contact-frame forces act through T_i."""
    c = contact_set(points, seed=seed)
    T = np.zeros((3 * len(points), 3 * len(points)))
    for i, Ti in enumerate(c.frames):
        T[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Ti
    np.testing.assert_allclose(grasp_matrix(c), hand_built_L(points) @ T, atol=1e-15)


def test_skew_is_the_cross_product():
    """R_i f = p_i x f (eq. 6)."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        p, f = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(p) @ f, np.cross(p, f), atol=1e-15)


@given(st.lists(point, min_size=3, max_size=3))
def test_paper_internal_forces_span_the_null_space(points):
    """L L_N = 0, L_N has rank 3 = 9 - 6, and L_N^T L_N has 2 on its diagonal (eq. 12-17)."""
    assume(well_spread(points))
    p = np.array(points)
    LN = internal_forces_paper(p)
    L = hand_built_L(p)
    np.testing.assert_allclose(L @ LN, 0.0, atol=1e-15)
    assert np.linalg.matrix_rank(LN, tol=1e-9) == 3
    np.testing.assert_allclose(np.diag(LN.T @ LN), 2.0, atol=1e-14)


@given(st.lists(point, min_size=3, max_size=6))
def test_orthonormal_internal_basis_for_any_n(points):
    """For n contacts the internal forces form a (3n - 6)-dimensional orthonormal basis."""
    assume(well_spread(points))
    L = hand_built_L(points)
    N = internal_force_basis(L)
    n = len(points)
    assert N.shape == (3 * n, 3 * n - 6)
    np.testing.assert_allclose(L @ N, 0.0, atol=1e-14)
    np.testing.assert_allclose(N.T @ N, np.eye(3 * n - 6), atol=1e-12)


@given(
    st.lists(point, min_size=3, max_size=3),
    st.tuples(*[st.floats(-5, 5)] * 3),
    st.floats(0, math.pi),
    st.floats(-math.pi, math.pi),
)
def test_corrected_cost_with_internal_forces(points, a, phi, theta):
    """||L+ M + L_N a||^2 = M^T (L L^T)^-1 M + a^T (L_N^T L_N) a (eq. 17, corrected)."""
    assume(well_spread(points))
    p = np.array(points)
    L, LN = hand_built_L(p), internal_forces_paper(p)
    u = direction_from_angles(phi, theta)
    M = np.concatenate([u, np.zeros(3)])
    f = np.linalg.pinv(L) @ M + LN @ np.array(a)
    lhs = f @ f
    rhs = M @ np.linalg.solve(L @ L.T, M) + np.array(a) @ (LN.T @ LN) @ np.array(a)
    assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(L @ f, M, atol=1e-9)


@given(st.lists(point, min_size=3, max_size=6), st.floats(0, math.pi), st.floats(-math.pi, math.pi))
def test_grasp_cost_and_forces_match_the_direct_formulas(points, phi, theta):
    """Grasp.cost is M^T (L L^T)^-1 M and Grasp.forces is pinv(L) M, for a COM at the origin."""
    assume(well_spread(points))
    g = 9.81
    obj = point_object(mass=1.0 / g)  # Mg = 1, as in the paper's examples
    grasp = build_grasp(obj, contact_set(points))
    u = direction_from_angles(phi, theta)
    assert grasp.cost(u, g) == pytest.approx(paper_V(points, u), rel=1e-10)
    M = np.concatenate([u, np.zeros(3)])
    np.testing.assert_allclose(
        grasp.forces(u, g).ravel(), np.linalg.pinv(hand_built_L(points)) @ M, atol=1e-10
    )
    Q = grasp.cost_matrix(g)
    assert u @ Q @ u == pytest.approx(paper_V(points, u), rel=1e-10)


@settings(max_examples=50)
@given(
    st.lists(point, min_size=3, max_size=6),
    st.tuples(coord, coord, coord),
    st.tuples(coord, coord, coord),
    st.floats(0, math.pi),
    st.floats(-math.pi, math.pi),
)
def test_forces_do_not_depend_on_the_reference_point(points, com, ref, phi, theta):
    """Mesh origin, COM or any other reference point give the same forces and cost."""
    assume(well_spread(points))
    obj = point_object(mass=0.3, com=com)
    c = contact_set(points)
    u = direction_from_angles(phi, theta)
    grasps = [build_grasp(obj, c, "origin"), build_grasp(obj, c, "com"), build_grasp(obj, c, np.array(ref))]
    forces = [gr.forces(u, 9.81) for gr in grasps]
    costs = [gr.cost(u, 9.81) for gr in grasps]
    for f, v in zip(forces[1:], costs[1:]):
        np.testing.assert_allclose(f, forces[0], atol=1e-9)
        assert v == pytest.approx(costs[0], rel=1e-9)


def test_gravity_wrench_from_the_pinocchio_inertia():
    """Gravity's wrench about the origin is (m g, c x m g) for a COM at c."""
    from handpose.core.grasp import gravity_wrench

    obj = point_object(mass=2.0, com=(0.1, -0.2, 0.3))
    gvec = np.array([0.0, 0.0, -9.81])
    w = gravity_wrench(obj, gvec)
    np.testing.assert_allclose(w[:3], 2.0 * gvec, atol=1e-15)
    np.testing.assert_allclose(w[3:], np.cross(obj.com, 2.0 * gvec), atol=1e-15)


def eq21(phi):
    """Eq. (21): V = (Mg)^2/9 (5 - 2 cos^2 phi) for the equilateral triangle."""
    return (5.0 - 2.0 * math.cos(phi) ** 2) / 9.0


def eq26(theta, phi):
    """Eq. (26) for the isosceles right triangle."""
    s, c = math.sin, math.cos
    return (
        13 * c(theta) ** 2 * s(phi) ** 2
        + 20 * s(theta) ** 2 * s(phi) ** 2
        - 8 * math.sqrt(3) * s(theta) * s(phi) * c(phi)
        + 12 * c(phi) ** 2
    ) / 24.0


def test_equilateral_example_eq21_at_many_postures():
    """The cost of the equilateral triangle (18-20) is eq. (21) at every (theta, phi)."""
    g = 9.81
    grasp = build_grasp(point_object(mass=1 / g), contact_set(EQUILATERAL))
    rng = np.random.default_rng(21)
    for phi, theta in zip(rng.uniform(0, math.pi / 2, 200), rng.uniform(-math.pi, math.pi, 200)):
        u = direction_from_angles(phi, theta)
        assert grasp.cost(u, g) == pytest.approx(eq21(phi), rel=1e-12)


def test_isosceles_example_eq26_at_many_postures():
    """The cost of the isosceles right triangle (23-25) is eq. (26) at every (theta, phi)."""
    g = 9.81
    grasp = build_grasp(point_object(mass=1 / g), contact_set(ISOSCELES))
    rng = np.random.default_rng(26)
    for phi, theta in zip(rng.uniform(0, math.pi / 2, 200), rng.uniform(-math.pi, math.pi, 200)):
        u = direction_from_angles(phi, theta)
        assert grasp.cost(u, g) == pytest.approx(eq26(theta, phi), rel=1e-12)


def test_paper_printed_sign_of_eq29_is_the_wrong_one():
    """At theta = -pi/2, phi = pi/6, eq. (26) is 20/24, not the optimum 8/24 (PAPER_NOTES)."""
    assert eq26(-math.pi / 2, math.pi / 6) == pytest.approx(20 / 24)
    assert eq26(math.pi / 2, math.pi / 6) == pytest.approx(8 / 24)


def llt_paper(p):
    """Eq. (36)-(43): L L^T in the centroid frame, from the sums of the coordinates."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    n = len(p)
    Zs = z.sum()
    a, b, c = (y**2 + z**2).sum(), (z**2 + x**2).sum(), (x**2 + y**2).sum()
    lam, kap, nu = -(x * y).sum(), -(z * x).sum(), -(y * z).sum()
    return np.array(
        [
            [n, 0, 0, 0, Zs, 0],
            [0, n, 0, -Zs, 0, 0],
            [0, 0, n, 0, 0, 0],
            [0, -Zs, 0, a, lam, kap],
            [Zs, 0, 0, lam, b, nu],
            [0, 0, 0, kap, nu, c],
        ],
        dtype=float,
    )


@given(st.lists(point, min_size=3, max_size=3), st.tuples(coord, coord, coord))
def test_LLt_in_the_centroid_frame_is_eq36(points, com):
    """In the centroid frame L L^T is eq. (36) with the sums (37-43)."""
    assume(well_spread(points))
    p = np.array(points)
    d = p.mean(axis=0) - np.array(com)
    assume(np.linalg.norm(d) > 1e-3)
    R = centroid_frame(p, np.array(com))
    q = (p - np.array(com)) @ R
    np.testing.assert_allclose(q[:, :2].sum(axis=0), 0.0, atol=1e-14)  # (33-34)
    assert q[:, 2].sum() > 0  # (35), held from above
    L = hand_built_L(q)
    np.testing.assert_allclose(L @ L.T, llt_paper(q), atol=1e-14)
    Lam = np.linalg.inv(L @ L.T)
    assert abs(Lam[0, 2]) < 1e-8 * np.abs(Lam).max() and abs(Lam[1, 2]) < 1e-8 * np.abs(Lam).max()


@given(
    st.lists(point, min_size=3, max_size=5),
    st.tuples(coord, coord, coord),
    st.floats(0, math.pi),
    st.floats(-math.pi, math.pi),
)
def test_E_coefficient_form_eq44_equals_the_direct_cost(points, com, phi, theta):
    """V from (E0..E4) of eq. (44) / (A.1) equals M^T (L L^T)^-1 M, in the centroid frame."""
    assume(well_spread(points))
    p = np.array(points)
    assume(np.linalg.norm(p.mean(axis=0) - np.array(com)) > 1e-3)
    q = (p - np.array(com)) @ centroid_frame(p, np.array(com))
    E0, E1, E2, E3, E4 = cost_coefficients(q)
    s, c = math.sin, math.cos
    V44 = (
        E1 * c(theta) ** 2 * s(phi) ** 2 + E2 * c(phi) ** 2 + E3 * c(theta) * s(theta) * s(phi) ** 2 + E4
    ) / E0
    u = direction_from_angles(phi, theta)
    assert V44 == pytest.approx(paper_V(q, u), rel=1e-8)


def test_eq44_on_the_paper_examples():
    """On the paper's examples (already centroid-aligned) eq. (44) reproduces (21) and (26)."""
    # the equilateral triangle's centroid is on Z; the isosceles one's is not, so rotate it
    com = np.zeros(3)
    for pts, formula in ((EQUILATERAL, lambda t, f: eq21(f)), (ISOSCELES, eq26)):
        R = centroid_frame(pts, com)
        q = pts @ R
        E0, E1, E2, E3, E4 = cost_coefficients(q)
        for phi, theta in [(0.1, 0.2), (0.7, -1.0), (1.2, 2.5)]:
            u_centroid = direction_from_angles(phi, theta)
            t, f = _angles(R @ u_centroid)
            s, c = math.sin, math.cos
            V = (
                E1 * c(theta) ** 2 * s(phi) ** 2
                + E2 * c(phi) ** 2
                + E3 * c(theta) * s(theta) * s(phi) ** 2
                + E4
            ) / E0
            assert V == pytest.approx(formula(t, f), rel=1e-10)


def _angles(u):
    phi = math.atan2(math.hypot(u[0], u[1]), u[2])
    theta = math.atan2(u[1], u[0])
    return theta, phi


def test_grasp_arrays_are_read_only():
    """L, G and the reference point handed out by a Grasp cannot be modified."""
    grasp = build_grasp(point_object(), contact_set(EQUILATERAL))
    for a in (grasp.L, grasp.G, grasp.reference, grasp.support):
        with pytest.raises(ValueError):
            a[0] = 1.0


def _torque_about_com(points, com, forces, rotvec):
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(rotvec).as_matrix()
    r = (np.asarray(points) - com) @ R.T
    return np.cross(r, forces).sum(axis=0)


def test_rotational_stiffness_matches_a_finite_difference_rotation():
    """K = (sum f.r) I - sym(sum f r^T) equals -d(torque)/d(rotation) with the forces held fixed."""
    from handpose.core.grasp import rotational_stiffness_matrix
    from handpose.friction.result import friction_result

    for name, mu in (("box", None), ("box", 0.5), ("egg", 0.8), ("bottle", 0.5)):
        obj = load_object(name)
        grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
        res = friction_result(grasp, mu, margin=1.0, min_normal=0.0) if mu else optimal_posture(grasp)
        P, com, F = np.asarray(grasp.contacts.positions), np.asarray(obj.com), np.asarray(res.forces)
        K = rotational_stiffness_matrix(P, com, F)
        h = 1e-6
        numeric = np.column_stack(
            [
                -(_torque_about_com(P, com, F, h * e) - _torque_about_com(P, com, F, -h * e)) / (2 * h)
                for e in np.eye(3)
            ]
        )
        scale = np.abs(F).sum() * obj.size
        np.testing.assert_allclose(K, numeric, atol=1e-7 * scale)


def test_rotational_stiffness_of_the_papers_optimum():
    """For the paper's optimum K = Mg h (I - u u^T): stable about horizontal axes, free about the vertical."""
    from handpose.core.grasp import rotational_stiffness_matrix

    obj = load_object("box")
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    res = optimal_posture(grasp)
    u = res.push_direction
    h = float((grasp.contacts.centroid - obj.com) @ u)
    Mg = obj.mass * 9.81
    K = rotational_stiffness_matrix(grasp.contacts.positions, obj.com, res.forces)
    np.testing.assert_allclose(K, Mg * h * (np.eye(3) - np.outer(u, u)), atol=1e-12 * Mg * obj.size)
    assert res.rotational_stiffness == 0.0  # the free turn about the vertical


def _rodrigues(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The turn about a x b by the angle between a and b: I + [v]x + [v]x^2 / (1 + c)."""
    v, c = np.cross(a, b), float(a @ b)
    V = skew(v)
    return np.eye(3) + V + V @ V / (1.0 + c)


unit = st.tuples(coord, coord, coord).map(np.array).filter(lambda v: np.linalg.norm(v) > 1e-3)


@given(a=unit, b=unit)
def test_rotation_between_is_the_smallest_turn(a, b):
    """R is a rotation taking a to b about a x b, the Rodrigues turn by their angle."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    assume(float(a @ b) > -0.99)  # away from opposite, where 1 / (1 + c) loses digits
    R = rotation_between(a, b)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(R @ a, b, atol=1e-14)
    np.testing.assert_allclose(R, _rodrigues(a, b), atol=1e-12)


@pytest.mark.parametrize("off", [1e-4, 1e-8, 1e-12])
def test_rotation_between_nearly_opposite_vectors_is_exact(off):
    """Near-opposite vectors (a push near straight down) still map exactly (Pinocchio's loses ~1e-8)."""
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([off, 0.0, -1.0]) / math.hypot(off, 1.0)
    R = rotation_between(a, b)
    np.testing.assert_allclose(R @ a, b, atol=1e-15)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    # the smallest turn is about a x b = +Y: Y stays put
    np.testing.assert_allclose(R[:, 1], [0.0, 1.0, 0.0], atol=1e-15)


def test_rotation_between_equal_and_opposite_vectors():
    """Equal vectors give the identity; opposite ones a pi-turn about X, or about Y when a is along X."""
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(rotation_between(z, z), np.eye(3))
    np.testing.assert_array_equal(rotation_between(z, -z), np.diag([1.0, -1.0, -1.0]))
    x = np.array([1.0, 0.0, 0.0])
    np.testing.assert_array_equal(rotation_between(x, -x), np.diag([-1.0, 1.0, -1.0]))
