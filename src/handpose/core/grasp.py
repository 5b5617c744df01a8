"""The grasp: grasp matrix, gravity wrench, minimum-norm contact forces and their cost.

Forces are those the contacts apply to the object. The grasp matrix maps the stacked
contact forces to the wrench (force, torque) they exert about a reference point, built with
Pinocchio's spatial algebra: each contact is a placement ``oMc`` and its force acts through
``oMc.toDualActionMatrix()``. The paper puts the reference at the COM; any reference gives
the same forces (the tests check it).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from handpose._util import readonly
from handpose.core.contacts import ContactSet
from handpose.exceptions import InputError
from handpose.geometry.objects import RigidObject
from handpose.tolerances import tol


def skew(p: np.ndarray) -> np.ndarray:
    """Return the cross-product matrix R_i of eq. (6): ``skew(p) @ f == cross(p, f)``."""
    import pinocchio as pin

    return pin.skew(np.asarray(p, dtype=float))


def grasp_matrix_object(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Return the paper's L (eq. 5-6): object-frame forces -> wrench about ``reference``.

    Built with Pinocchio: column block i is the linear part of the dual action of the
    translation to p_i, i.e. ``[I3; skew(p_i - reference)]``.

    Args:
        points: (n, 3) contact positions [m].
        reference: (3,) point the torques are taken about [m]; default the frame origin.

    Returns:
        (6, 3n) matrix L.
    """
    import pinocchio as pin

    points = np.asarray(points, dtype=float)
    ref = np.zeros(3) if reference is None else np.asarray(reference, dtype=float)
    eye = np.eye(3)
    blocks = [pin.SE3(eye, p - ref).toDualActionMatrix()[:, :3] for p in points]
    return np.hstack(blocks)


def grasp_matrix(contacts: ContactSet, reference: np.ndarray | None = None) -> np.ndarray:
    """Return G = L T: contact-frame forces F_i -> wrench about ``reference`` (eq. 2, 4-5).

    Column block i is the linear part of ``oMc_i.toDualActionMatrix()`` for the contact
    placement ``oMc_i = SE3(T_i, p_i - reference)``.

    Args:
        contacts: the contacts.
        reference: (3,) point the torques are taken about [m]; default the frame origin.

    Returns:
        (6, 3n) matrix G.
    """
    import pinocchio as pin

    ref = np.zeros(3) if reference is None else np.asarray(reference, dtype=float)
    blocks = [
        pin.SE3(np.array(T), p - ref).toDualActionMatrix()[:, :3]
        for T, p in zip(contacts.frames, contacts.positions)
    ]
    return np.hstack(blocks)


def internal_forces_paper(points: np.ndarray) -> np.ndarray:
    """Return the paper's internal-force basis L_N for three contacts (eq. 12-13).

    ``L_N = [0 e13 e12; e23 0 e21; e32 e31 0]`` with ``e_ij = (p_i - p_j)/|p_i - p_j|``:
    column k squeezes (or pulls apart) the pair of contacts other than k.

    Args:
        points: (3, 3) contact positions.

    Returns:
        (9, 3) matrix whose columns span the null space of L.

    Raises:
        InputError: not exactly three points.
    """
    p = np.asarray(points, dtype=float)
    if p.shape != (3, 3):
        raise InputError(f"the paper's internal-force basis is for 3 contacts, got {len(p)}")

    def e(i: int, j: int) -> np.ndarray:
        d = p[i] - p[j]
        return d / np.linalg.norm(d)

    z = np.zeros(3)
    return np.block(
        [
            [z[:, None], e(0, 2)[:, None], e(0, 1)[:, None]],
            [e(1, 2)[:, None], z[:, None], e(1, 0)[:, None]],
            [e(2, 1)[:, None], e(2, 0)[:, None], z[:, None]],
        ]
    )


def internal_force_basis(L: np.ndarray) -> np.ndarray:
    """Return an orthonormal basis of the internal forces (null space of L or G), any n.

    Args:
        L: (6, 3n) grasp matrix of rank 6.

    Returns:
        (3n, 3n - 6) matrix with orthonormal columns and ``L @ N == 0``.
    """
    _, _, vt = np.linalg.svd(L)
    return vt[6:].T.copy()


def gravity_wrench(obj: RigidObject, gravity: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Return the wrench gravity exerts on the object about ``reference``.

    Computed from the object's ``pin.Inertia`` acting on the spatial acceleration of
    gravity (a body at rest): force ``m g``, torque ``(c - reference) x m g``.

    Args:
        obj: the object.
        gravity: (3,) gravity acceleration vector in the object frame [m/s^2].
        reference: (3,) point the torque is taken about [m]; default the frame origin.

    Returns:
        (6,) wrench (force, torque) [N, N m].
    """
    import pinocchio as pin

    ref = np.zeros(3) if reference is None else np.asarray(reference, dtype=float)
    inertia = pin.Inertia(obj.mass, np.array(obj.com) - ref, np.array(obj.inertia))
    return (inertia * pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))).vector


@dataclass(frozen=True)
class Grasp:
    """An object held at a set of contacts, with the paper's force model (eq. 4-17).

    Attributes:
        object: the object.
        contacts: the contacts.
        reference: (3,) point wrenches are taken about, mesh frame [m].
        L: (6, 3n) object-frame grasp matrix (eq. 5).
        G: (6, 3n) contact-frame grasp matrix, ``L @ blockdiag(T_i)``.
        support: (6, 3) wrench the contacts must supply per unit ``M g u`` (u the push
            direction): ``wrench(u) = M g * support @ u``.
    """

    object: RigidObject
    contacts: ContactSet
    reference: np.ndarray
    L: np.ndarray
    G: np.ndarray
    support: np.ndarray

    @property
    def n(self) -> int:
        """Number of contacts."""
        return len(self.contacts)

    def weight(self, g: float) -> float:
        """Return the object's weight M g [N]."""
        return self.object.mass * g

    def wrench(self, u: np.ndarray, g: float) -> np.ndarray:
        """Return the wrench the contacts must apply to hold the object (eq. 7-10).

        Args:
            u: (3,) unit push direction, opposite to gravity, object frame.
            g: gravity magnitude [m/s^2].
        """
        return -gravity_wrench(self.object, -g * np.asarray(u, dtype=float), self.reference)

    def min_norm_forces(self, wrench: np.ndarray) -> np.ndarray:
        """Return the minimum-norm object-frame forces ``L^+ wrench`` (eq. 11) as (n, 3)."""
        return (_pinv_apply(self.L, wrench)).reshape(-1, 3)

    @functools.cached_property
    def force_map(self) -> np.ndarray:
        """(3n, 3) Phi: the minimum-norm stacked forces per unit M g u, ``L^+ support``.

        The forces holding the object at push direction u are ``M g Phi u`` (eq. 11).
        """
        return readonly(_pinv_apply(self.L, self.support))

    def forces(self, u: np.ndarray, g: float) -> np.ndarray:
        """Return the minimum-norm forces (n, 3), object frame, holding the object at u."""
        return self.min_norm_forces(self.wrench(u, g))

    def contact_frame_forces(self, forces: np.ndarray) -> np.ndarray:
        """Return object-frame forces (n, 3) in the contact frames, F_i = T_i^T f_i (eq. 2)."""
        return np.einsum("nji,nj->ni", self.contacts.frames, np.asarray(forces, dtype=float))

    def cost(self, u: np.ndarray, g: float) -> float:
        """Return V = M^T (L L^T)^-1 M, the least ||F||^2 holding the object at u (eq. 17)."""
        y = _whiten(self.L, self.wrench(u, g))
        return float(y @ y)

    def cost_matrix(self, g: float) -> np.ndarray:
        """Return the (3, 3) matrix Q with ``V(u) = u^T Q u`` for every push direction u."""
        w = self.weight(g)
        y = _whiten(self.L, w * self.support)
        return y.T @ y

    def residual(self, forces: np.ndarray, u: np.ndarray, g: float) -> float:
        """Return ``|L f - wrench|``, how far object-frame forces are from balance [N, N m]."""
        return float(np.linalg.norm(self.L @ np.ravel(forces) - self.wrench(u, g)))


def rotational_stiffness_matrix(points: np.ndarray, com: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Return the (3, 3) stiffness of the object's rotation when the contact forces stay fixed.

    Derivation: forces f_i act at points r_i (from the COM) that turn with the object; the
    forces themselves keep their directions (applied by something that does not turn with
    the object), and gravity acts at the COM, so it adds no torque about it. Turning the
    object by a small rotation vector dtheta moves r_i to r_i + dtheta x r_i, so the torque
    about the COM changes by

        dtau = sum_i (dtheta x r_i) x f_i = sum_i [r_i (f_i . dtheta) - dtheta (r_i . f_i)]
             = -[(sum_i f_i . r_i) I - sum_i r_i f_i^T] dtheta.

    The restoring stiffness ``K = (sum_i f_i . r_i) I - sym(sum_i f_i r_i^T)`` (the
    antisymmetric part vanishes at equilibrium: it is the net torque). A positive
    eigenvalue is a stable direction of rotation, a negative one tips over. For the paper's
    optimum (every f_i = Mg u / n) it is ``Mg h (I - u u^T)`` with h the height of the
    contact centroid above the COM: stable about horizontal axes when the centroid is
    above, free about the vertical.

    Args:
        points: (n, 3) contact positions [m].
        com: (3,) centre of mass [m].
        forces: (n, 3) forces the contacts apply [N], same frame as the points.

    Returns:
        (3, 3) symmetric K [N m / rad], in the frame of the inputs.
    """
    r = np.asarray(points, dtype=float) - np.asarray(com, dtype=float)
    f = np.asarray(forces, dtype=float)
    M = f.T @ r  # sum_i f_i r_i^T
    return float(np.einsum("ij,ij->", f, r)) * np.eye(3) - 0.5 * (M + M.T)


def _whiten(L: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Return ``R^-T w`` for ``L^T = Q R``, so that ``|R^-T w|^2 = w^T (L L^T)^-1 w``."""
    _, r = np.linalg.qr(L.T)
    return np.linalg.solve(r.T, w)


def _pinv_apply(L: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Return ``L^T (L L^T)^-1 w`` through a QR factorization of L^T (no squared condition)."""
    q, r = np.linalg.qr(L.T)
    return q @ np.linalg.solve(r.T, w)


def build_grasp(obj: RigidObject, contacts: ContactSet, reference: str | np.ndarray = "origin") -> Grasp:
    """Build the grasp of an object at its contacts.

    Args:
        obj: the object.
        contacts: its contacts (from :func:`handpose.project_contacts`).
        reference: where torques are taken: ``"origin"`` (mesh origin), ``"com"``, or a
            (3,) point [m]. The forces and costs do not depend on it.

    Returns:
        The grasp.
    """
    if isinstance(reference, str):
        if reference == "origin":
            ref = np.zeros(3)
        elif reference == "com":
            ref = np.array(obj.com)
        else:
            raise InputError(f"unknown reference '{reference}'; use 'origin', 'com' or a point")
    else:
        ref = np.asarray(reference, dtype=float).reshape(3)
    L = grasp_matrix_object(contacts.positions, ref)
    G = grasp_matrix(contacts, ref)
    # wrench per unit M g u: minus gravity's wrench for gravity -u, column by column
    unit = obj.mass
    support = np.column_stack([-gravity_wrench(obj, -e, ref) / unit for e in np.eye(3)])
    return Grasp(
        object=obj,
        contacts=contacts,
        reference=readonly(ref),
        L=readonly(L),
        G=readonly(G),
        support=readonly(support),
    )


def cost_coefficients(points: np.ndarray) -> tuple[float, float, float, float, float]:
    """Return (E0, E1, E2, E3, E4) of eq. (44) for contacts in the centroid frame.

    In that frame the origin is the COM and the Z axis passes through the contact centroid
    (eq. 33-35), and ``V = (Mg)^2/E0 (E1 cos^2(theta) sin^2(phi) + E2 cos^2(phi)
    + E3 cos(theta) sin(theta) sin^2(phi) + E4)``. Written for three contacts in the paper;
    the same algebra holds for n contacts.

    Args:
        points: (n, 3) contact positions in the centroid frame.

    Returns:
        The coefficients, with E0 = det(L L^T) and ``E_k = (...) E0`` as in eq. (44).

    Raises:
        InputError: the centroid is not on the Z axis of this frame.
    """
    p = np.asarray(points, dtype=float)
    scale = np.abs(p).max()
    s = p.sum(axis=0)
    off_axis = tol.centroid_on_com * scale * len(p)
    if abs(s[0]) > off_axis or abs(s[1]) > off_axis:
        raise InputError("eq. (44) needs the contact centroid on the Z axis (eq. 33-34)")
    LLt = grasp_matrix_object(p) @ grasp_matrix_object(p).T  # eq. (36)
    E0 = float(np.linalg.det(LLt))
    Lam = np.linalg.inv(LLt)
    return (
        E0,
        float((Lam[0, 0] - Lam[1, 1]) * E0),
        float((Lam[2, 2] - Lam[1, 1]) * E0),
        float(2.0 * Lam[0, 1] * E0),
        float(Lam[1, 1] * E0),
    )


def centroid_frame(points: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Return the rotation R of the paper's centroid frame (Sec. 5, eq. 33-35).

    The frame has its origin at the COM and its Z axis through the contact centroid, so the
    contacts have coordinates ``(p - com) @ R`` with x and y summing to 0 and z summing
    to a positive number. The turn about Z is the smallest rotation from the object's own
    axes.

    Args:
        points: (n, 3) contact positions, object frame.
        com: (3,) centre of mass, object frame.

    Returns:
        (3, 3) rotation whose columns are the centroid frame's axes in the object frame.

    Raises:
        InputError: the centroid coincides with the COM (every posture is then optimal).
    """
    d = np.asarray(points, dtype=float).mean(axis=0) - np.asarray(com, dtype=float)
    nd = np.linalg.norm(d)
    if nd == 0.0:
        raise InputError("the contact centroid is at the COM: there is no centroid frame")
    return rotation_between(np.array([0.0, 0.0, 1.0]), d / nd)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the smallest rotation R with ``R @ a = b`` for unit vectors a, b.

    scipy's ``Rotation.align_vectors`` (accurate to rounding up to opposite vectors, where
    Pinocchio's ``Quaternion.FromTwoVectors`` loses half the digits: ``bench/bench_numerics.py``).
    For exactly opposite vectors the rotation is by pi about an axis orthogonal to a, chosen
    as the object's X axis when it is orthogonal to a, else the component of X (or Y) that is.
    """
    from scipy.spatial.transform import Rotation

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if np.any(np.cross(a, b)):
        return Rotation.align_vectors(b[None], a[None])[0].as_matrix()
    if float(a @ b) > 0:
        return np.eye(3)
    axis = np.array([1.0, 0.0, 0.0]) - a[0] * a
    if np.linalg.norm(axis) < 0.5:
        axis = np.array([0.0, 1.0, 0.0]) - a[1] * a
    axis /= np.linalg.norm(axis)
    return 2.0 * np.outer(axis, axis) - np.eye(3)
