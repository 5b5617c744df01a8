"""What the physics check simulates: the grasp as plain data, the hand, the model's settings.

The input is one frozen dataclass of plain data (:class:`SimGrasp`), so the simulation does
not depend on the rest of the package; an adapter (:func:`handpose.pipeline.simulation_input`)
builds it from a solution. World frame: gravity along -Z, the object's COM at the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handpose.exceptions import InputError
from handpose.tolerances import tol


@dataclass(frozen=True)
class SimSettings:
    """Parameters of the simulated fingers, contacts and solver (defaults: what holds the shipped grasps).

    Attributes:
        joint_stiffness: kp of each finger joint [N m/rad].
        joint_damping: kv of each finger joint [N m s/rad].
        armature: reflected rotor inertia of each finger joint [kg m^2].
        finger_stiffness: point fingers: spring along the normal about the start [N/m]
            (0: pure force control, which cannot take any load change along parallel normals).
        finger_damping: point fingers: damping along the normal [N s/m].
        finger_mass: point fingers: mass of each [kg].
        finger_travel: point fingers: slide range each way [m].
        finger_inertia: point fingers: rotational inertia [kg m^2] (they do not turn).
        contact_timeconst: solref time constant of the pad and object contacts [s].
        contact_dmax: solimp impedance at depth of those contacts.
        timestep: MuJoCo's integration step [s].
        contact_gap: contacts are found this far out, inactive until they touch [m].
        noslip_iterations: MuJoCo's noslip solver iterations (without them soft contacts creep).
        solver_iterations: MuJoCo's main solver iterations.
    """

    joint_stiffness: float = 10.0
    joint_damping: float = 0.1
    armature: float = 1e-4
    finger_stiffness: float = 1000.0
    finger_damping: float = 2.0
    finger_mass: float = 0.02
    finger_travel: float = 0.02
    finger_inertia: float = 1e-6
    contact_timeconst: float = 0.002
    contact_dmax: float = 0.95
    timestep: float = 0.0005
    contact_gap: float = 0.001
    noslip_iterations: int = 20
    solver_iterations: int = 100


@dataclass(frozen=True)
class SimHand:
    """The hand holding the object.

    Attributes:
        urdf: the hand's URDF file.
        package_dir: the folder ``package://`` mesh URIs are relative to.
        base_pose: (4, 4) world <- the URDF root link; the palm is fixed there.
        joints: IK joint angles by URDF joint name, every actuated joint [rad].
        tip_links: the fingertip link of each contact, in contact order; a link's origin is
            the centre of its tip sphere.
        torque_limit: largest torque of a joint [N m]: one value for all, or one per joint.
        torques: planned feed-forward joint torques ``g(q) + sum J_i^T f_i`` by joint name
            [N m], or None to compute them (:func:`handpose.sim.check.hand_torques`).
    """

    urdf: Path
    package_dir: Path
    base_pose: np.ndarray
    joints: dict[str, float]
    tip_links: tuple[str, ...]
    torque_limit: float | dict[str, float] = 0.7
    torques: dict[str, float] | None = None

    def limit(self, joint: str) -> float:
        """The torque limit of one joint [N m]."""
        if isinstance(self.torque_limit, dict):
            return float(self.torque_limit[joint])
        return float(self.torque_limit)


@dataclass(frozen=True)
class SimGrasp:
    """Everything the simulation needs. World frame: gravity along -Z, the object's COM at the origin.

    Attributes:
        hull_vertices: (v, 3) the object's convex hull, mesh frame [m].
        hull_faces: (f, 3) its triangles.
        object_pose: (4, 4) world <- mesh frame.
        mass: [kg].
        com: (3,) mesh frame [m].
        inertia: (3, 3) about the COM, mesh axes [kg m^2].
        gravity: [m/s^2].
        contacts: (n, 3) contact points, world [m].
        normals: (n, 3) outward unit normals, world.
        forces: (n, 3) planned force each finger applies to the object, world [N].
        mu: (n,) friction coefficients.
        tip_radius: fingertip sphere radius [m].
        hand: the hand, or None for point fingers.
        pieces: convex pieces (vertices (v, 3) [m, mesh frame], faces (f, 3)) simulated in
            place of the hull (each fingertip's room cut out of them at its contact:
            :func:`handpose.sim.model.tip_room`), or None to simulate the hull.
    """

    hull_vertices: np.ndarray
    hull_faces: np.ndarray
    object_pose: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    gravity: float
    contacts: np.ndarray
    normals: np.ndarray
    forces: np.ndarray
    mu: np.ndarray
    tip_radius: float
    hand: SimHand | None = None
    pieces: tuple[tuple[np.ndarray, np.ndarray], ...] | None = None


def _array(sim: SimGrasp, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    a = np.asarray(getattr(sim, name), dtype=float)
    if a.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"SimGrasp.{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"SimGrasp.{name} must be finite")
    return a


def check_input(sim: SimGrasp) -> None:
    """Check the shapes and values of a grasp.

    Raises:
        InputError: naming the field that is wrong.
    """
    _array(sim, "hull_vertices", (None, 3))
    _array(sim, "hull_faces", (None, 3))
    for k, (vertices, faces) in enumerate(sim.pieces or ()):
        for name, value in (("vertices", vertices), ("faces", faces)):
            a = np.asarray(value, dtype=float)
            if a.ndim != 2 or a.shape[1] != 3 or len(a) < 4 or not np.isfinite(a).all():
                raise InputError(f"SimGrasp.pieces[{k}] {name} must be a finite (n, 3) array with n >= 4")
    _array(sim, "object_pose", (4, 4))
    _array(sim, "com", (3,))
    _array(sim, "inertia", (3, 3))
    n = len(_array(sim, "contacts", (None, 3)))
    for name in ("normals", "forces"):
        if len(_array(sim, name, (None, 3))) != n:
            raise InputError(f"SimGrasp.{name} must have one row per contact ({n})")
    normals = np.asarray(sim.normals, dtype=float)
    if not np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=tol.sim_unit_normal):
        raise InputError("SimGrasp.normals must be unit vectors")
    mu = _array(sim, "mu", (None,))
    if len(mu) != n or (mu < 0).any():
        raise InputError(f"SimGrasp.mu must hold {n} values >= 0, got {mu.tolist()}")
    for name in ("mass", "gravity", "tip_radius"):
        v = getattr(sim, name)
        number = isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)
        if not (number and math.isfinite(v) and v > 0):
            raise InputError(f"SimGrasp.{name} must be positive and finite, got {v!r}")
    h = sim.hand
    if h is None:
        return
    if len(h.tip_links) != n or len(set(h.tip_links)) != n:
        raise InputError(f"SimHand.tip_links must name a different link per contact ({n}), got {h.tip_links}")
    if not Path(h.urdf).is_file():
        raise InputError(f"SimHand.urdf: no file '{h.urdf}'")
    limits = list(h.torque_limit.values()) if isinstance(h.torque_limit, dict) else [h.torque_limit]
    if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in limits):
        raise InputError(f"SimHand.torque_limit must be positive, got {h.torque_limit!r}")
    if isinstance(h.torque_limit, dict) and set(h.joints) - set(h.torque_limit):
        raise InputError(f"SimHand.torque_limit lacks {sorted(set(h.joints) - set(h.torque_limit))}")
    T = np.asarray(h.base_pose, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError("SimHand.base_pose must be a finite (4, 4) matrix")
