"""Physics check of a grasp: simulate it in MuJoCo and report whether it holds.

The input is one frozen dataclass of plain data (:class:`SimGrasp`), so this module does not
depend on the rest of the package; an adapter builds it from a solution. MuJoCo is an
optional extra (``pip install 'handpose[sim]'``), imported only inside the functions.

Scene (world frame: gravity along -Z, the object's COM at the origin):

- the object: a free body, its convex hull as the collision geom, or the convex pieces of
  its decomposition (a non-convex object on its real surface, :mod:`handpose.geometry.decomposition`),
  one geom each; explicit mass, COM and inertia (the object's own, not the pieces');
- with a hand: the URDF read by :class:`mujoco.MjSpec` with its visual meshes and tip links
  kept, the palm fixed at the base pose; the link meshes (MuJoCo collides their convex
  hulls) touch the object, the URDF's collision boxes are dropped (the last links' boxes are
  wider than the tips and reach their centres); a sphere of ``tip_radius`` at each tip link
  is its pad; the fingers do not collide with each other. The URDF's damping and friction
  losses (5-12 N m: they lock fingers that have 0.7 N m) are replaced. Each joint has one
  actuator ``kp (q_ik - q) - kv qdot + tau_ff - g(q_ik)``; MuJoCo's gravity compensation
  adds ``g(q)``, and the sum is clamped to the torque limit. The feed-forward is
  ``tau_ff = g(q_ik) + sum_i J_i^T f_i`` (f_i the planned force of contact i, J_i the
  translation Jacobian of the contact point on its tip link);
- without a hand: three point fingers (spheres of ``tip_radius``), each on a slide joint
  along its contact's inward normal, pushed with the planned normal force plus a spring
  about the start (``SimSettings.finger_stiffness``); the tangential forces come from
  MuJoCo's friction alone.

Contacts: elliptic friction cones, noslip iterations (without them MuJoCo's soft contacts
creep), stiff pad contacts (``solref`` 2 ms: the default 20 ms lets a 4 N pad sink 1.7 mm).

Schedule of a case: the object's weight and the feed-forward ramp in over ``GRAVITY_RAMP``
(contacts at exactly zero distance are not all active at t = 0); a push, if any, ramps in
from ``PUSH_START`` over ``PUSH_RAMP`` and is then held; the run ends at ``DURATION``, or
as soon as the object has clearly fallen (``FALLEN``).

A case holds when, at the end, the COM moved less than ``MAX_DRIFT`` and the object turned
less than ``MAX_TURN`` from its start; it crept less than ``MAX_CREEP`` over the last
``CREEP_WINDOW``; nothing but the pads touched the object; every pad pressed with at least
``LOST_FORCE`` after the gravity ramp; and the joint torques the controller asked for
stayed within the limit. A check is ``ok`` when every case it ran held.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handpose._util import readonly
from handpose.exceptions import InputError

ENGINE = "mujoco"
_TINY = float(np.finfo(float).tiny)

# ---- pass criterion ----
MAX_DRIFT = 0.002  # [m] COM displacement from the start, at the end
MAX_TURN = math.radians(2.0)  # [rad] rotation from the start, at the end
MAX_CREEP = 0.0005  # [m/s] COM displacement over the last CREEP_WINDOW, per second
CREEP_WINDOW = 1.0  # [s]
LOST_FORCE = 0.01  # [Mg] a pad pressing with less than this share of the weight lost its contact
FALLEN = 0.02  # [m] a case stops once the COM moved this far (it has failed)

# ---- perturbed cases ----
MU_FACTOR = 0.8  # the "mu-20%" case
MASS_FACTOR = 1.2  # the "mass+20%" case
PUSH = 0.3  # [Mg] the push of the push cases, at the COM

# ---- schedule [s] ----
TIMESTEP = 0.0005
GRAVITY_RAMP = 0.3
PUSH_START = 1.0
PUSH_RAMP = 0.3
DURATION = 2.5
SAMPLE_PERIOD = 0.005  # contacts, forces and torques are read at this period
FRAME_PERIOD = 0.02  # the motion is kept at this period, for the page's animation

# ---- solver ----
NOSLIP_ITERATIONS = 20
SOLVER_ITERATIONS = 100
CONTACT_GAP = 0.001  # [m] contacts are found this far out (inactive until they touch)
UNIT_TOL = 1e-6  # largest | |n| - 1 | of a normal given as a unit vector
OBJECT_BIT, HAND_BIT = 1, 2  # contype/conaffinity bits: the hand collides with the object only


@dataclass(frozen=True)
class SimSettings:
    """Model parameters of the simulated fingers and contacts (defaults: what holds the shipped grasps).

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
            [N m], or None to compute them (:func:`hand_torques`).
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
            place of the hull, or None to simulate the hull.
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


@dataclass(frozen=True)
class Case:
    """One simulated situation: the nominal grasp or a perturbation of it.

    Attributes:
        name: e.g. ``nominal``, ``mu-20%``, ``push+x``.
        mu_factor: simulated over planned friction coefficients.
        mass_factor: simulated over planned mass (and inertia); the plan is not changed.
        push: (3,) force at the COM, world, in units of the planned weight Mg.
    """

    name: str
    mu_factor: float = 1.0
    mass_factor: float = 1.0
    push: tuple[float, float, float] = (0.0, 0.0, 0.0)


def default_cases() -> tuple[Case, ...]:
    """Return the nominal case, mu -20 %, mass +20 % and a push of 0.3 Mg along each world axis."""
    cases = [Case("nominal"), Case("mu-20%", mu_factor=MU_FACTOR), Case("mass+20%", mass_factor=MASS_FACTOR)]
    for k, axis in enumerate("xyz"):
        for sign, text in ((1.0, "+"), (-1.0, "-")):
            push = [0.0, 0.0, 0.0]
            push[k] = sign * PUSH
            cases.append(Case(f"push{text}{axis}", push=(push[0], push[1], push[2])))
    return tuple(cases)


def _num(x: Any) -> float | None:
    """A float for JSON, None for None, NaN or inf."""
    if x is None or not math.isfinite(float(x)):
        return None
    return float(x)


def _rows(a: np.ndarray) -> list[list[float | None]]:
    return [[_num(x) for x in row] for row in np.asarray(a, dtype=float)]


@dataclass(frozen=True)
class Trajectory:
    """The simulated motion of one case, for an animation.

    Attributes:
        times: (T,) [s].
        object_poses: (T, 4, 4) world <- the object's mesh frame.
        joints: the hand's joint names (empty without a hand).
        angles: (T, j) their angles [rad].
    """

    times: np.ndarray
    object_poses: np.ndarray
    joints: tuple[str, ...]
    angles: np.ndarray


@dataclass(frozen=True)
class CaseResult:
    """What happened in one case.

    Attributes:
        name: the case's name.
        held: whether every criterion passed.
        reasons: the criteria that failed, in words.
        drift_mm: COM displacement from the start at the end [mm].
        drift_deg: rotation from the start at the end [deg].
        creep_mm_s: COM displacement over the last CREEP_WINDOW, per second [mm/s] (NaN
            when the case stopped early).
        max_torque_ratio: largest |joint torque asked for| / limit over the run (None: no hand).
        lost_contacts: contacts whose pad pressed with less than LOST_FORCE after the ramp.
        other_contacts: names of the geoms other than the pads that touched the object.
        forces: (n, 3) measured force of each pad on the object at the end, world [N].
        planned_forces: (n, 3) the planned forces, world [N].
        force_error: |measured - planned| / |planned| over all contacts, at the end.
        min_normal_force: smallest normal force of a pad after the ramp [N].
        sim_time: simulated time [s] (less than DURATION when the object fell).
        warnings: MuJoCo's warnings during the run (instability, too many contacts, ...).
        trajectory: the motion, every FRAME_PERIOD (not in the JSON).
    """

    name: str
    held: bool
    reasons: tuple[str, ...]
    drift_mm: float
    drift_deg: float
    creep_mm_s: float
    max_torque_ratio: float | None
    lost_contacts: tuple[int, ...]
    other_contacts: tuple[str, ...]
    forces: np.ndarray = field(repr=False)
    planned_forces: np.ndarray = field(repr=False)
    force_error: float
    min_normal_force: float
    sim_time: float
    warnings: tuple[str, ...] = ()
    trajectory: Trajectory | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """Return the result as JSON-able plain types (None for non-finite numbers)."""
        return {
            "name": self.name,
            "held": bool(self.held),
            "reasons": list(self.reasons),
            "drift_mm": _num(self.drift_mm),
            "drift_deg": _num(self.drift_deg),
            "creep_mm_s": _num(self.creep_mm_s),
            "max_torque_ratio": _num(self.max_torque_ratio),
            "lost_contacts": [int(i) for i in self.lost_contacts],
            "other_contacts": list(self.other_contacts),
            "forces": _rows(self.forces),
            "planned_forces": _rows(self.planned_forces),
            "force_error": _num(self.force_error),
            "min_normal_force": _num(self.min_normal_force),
            "sim_time": _num(self.sim_time),
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True)
class CheckResult:
    """The verdict of a physics check.

    Attributes:
        engine: ``"mujoco"``.
        version: the engine's version.
        ok: whether every case run held (by default the nominal case and all perturbations).
        cases: one result per case, in the order run.
        seconds: wall time of the whole check, model building included [s].
        build_seconds: wall time of building the model [s].
        torques: the feed-forward joint torques used, by joint name [N m] (empty: no hand).
        planned_torque_ratio: largest |feed-forward torque| / limit (None: no hand).
    """

    engine: str
    version: str
    ok: bool
    cases: tuple[CaseResult, ...]
    seconds: float
    build_seconds: float
    torques: dict[str, float]
    planned_torque_ratio: float | None

    def case(self, name: str) -> CaseResult:
        """Return the result of the case with that name.

        Raises:
            KeyError: no case of that name was run.
        """
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """Return the result as JSON-able plain types (None for non-finite numbers)."""
        return {
            "engine": self.engine,
            "version": self.version,
            "ok": bool(self.ok),
            "seconds": _num(self.seconds),
            "build_seconds": _num(self.build_seconds),
            "planned_torque_ratio": _num(self.planned_torque_ratio),
            "torques": {k: _num(v) for k, v in self.torques.items()},
            "cases": [c.to_dict() for c in self.cases],
        }

    def summary_lines(self) -> list[str]:
        """Return one line per case and a verdict, for people."""
        lines = [f"check     {self.engine} {self.version}: {'holds' if self.ok else 'FAILS'}"]
        for c in self.cases:
            torque = "" if c.max_torque_ratio is None else f", torque {c.max_torque_ratio:.2f} x limit"
            head = "held" if c.held else "FAILED: " + "; ".join(c.reasons)
            lines.append(f"  {c.name:<9} {c.drift_mm:7.3f} mm {c.drift_deg:6.2f} deg{torque}: {head}")
        return lines


def _mujoco() -> Any:
    """The mujoco module, or an InputError saying how to install it."""
    try:
        import mujoco
    except ImportError as err:
        raise InputError(
            "the physics check needs MuJoCo, which is not installed: pip install 'handpose[sim]'"
        ) from err
    return mujoco


# ---------------------------------------------------------------- input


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
    if not np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=UNIT_TOL):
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


# ---------------------------------------------------------------- scene


def _quat(R: np.ndarray) -> list[float]:
    q = np.zeros(4)
    _mujoco().mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q.tolist()


def _contact_params(s: SimSettings) -> dict[str, Any]:
    """Geom attributes shared by the pads and the object (MuJoCo mixes the two geoms' values)."""
    return {
        "condim": 3,
        "gap": CONTACT_GAP,
        "solref": [s.contact_timeconst, 1.0],
        # impedance from min(0.9, dmax) to dmax over the first millimetre of depth
        "solimp": [min(0.9, s.contact_dmax), s.contact_dmax, 0.001, 0.5, 2.0],
        "density": 0.0,
    }


def _hand_spec(hand: SimHand) -> Any:
    """Return the hand's MjSpec: the URDF with its visual meshes and tip links kept."""
    mujoco = _mujoco()
    try:
        root = ET.parse(str(hand.urdf)).getroot()
    except ET.ParseError as err:
        raise InputError(f"SimHand.urdf: '{hand.urdf}' is not valid XML: {err}") from err
    for old in root.findall("mujoco"):
        root.remove(old)
    # options the URDF parser needs to know (visual meshes are dropped while parsing)
    block = ET.Element("mujoco")
    ET.SubElement(block, "compiler", discardvisual="false", fusestatic="false", balanceinertia="true")
    root.insert(0, block)
    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as err:
        raise InputError(f"MuJoCo cannot read the URDF '{hand.urdf}': {err}") from err
    spec.meshdir = str(hand.package_dir)
    for mesh in spec.meshes:
        if mesh.file.startswith("package://"):  # MuJoCo does not resolve package URIs
            mesh.file = mesh.file[len("package://") :]
    return spec


def _add_object(spec: Any, sim: SimGrasp, s: SimSettings) -> None:
    mujoco = _mujoco()
    T = np.asarray(sim.object_pose, dtype=float)
    shapes = [(sim.hull_vertices, sim.hull_faces)] if sim.pieces is None else list(sim.pieces)
    for k, (vertices, faces) in enumerate(shapes):
        spec.add_mesh(
            name="object_hull" if k == 0 else f"object_piece{k}",
            uservert=np.asarray(vertices, dtype=float).reshape(-1).tolist(),
            userface=np.asarray(faces, dtype=np.int64).reshape(-1).tolist(),
        )
    body = spec.worldbody.add_body(name="object", pos=T[:3, 3].tolist(), quat=_quat(T[:3, :3]))
    body.add_freejoint(name="object")
    J = np.asarray(sim.inertia, dtype=float)
    body.explicitinertial = True
    body.mass = float(sim.mass)
    body.ipos = np.asarray(sim.com, dtype=float).tolist()
    body.fullinertia = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
    for k in range(len(shapes)):
        body.add_geom(
            name="object" if k == 0 else f"object_piece{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="object_hull" if k == 0 else f"object_piece{k}",
            contype=OBJECT_BIT,
            conaffinity=HAND_BIT,
            friction=[0.0, 0.0, 0.0],  # MuJoCo takes the larger of two geoms' values: the pad's
            rgba=[0.9, 0.6, 0.2, 0.6],
            **_contact_params(s),
        )


def _pad(body: Any, i: int, sim: SimGrasp, s: SimSettings) -> None:
    body.add_geom(
        name=f"pad{i}",
        type=_mujoco().mjtGeom.mjGEOM_SPHERE,
        size=[sim.tip_radius, 0.0, 0.0],
        contype=HAND_BIT,
        conaffinity=OBJECT_BIT,
        friction=[float(sim.mu[i]), 0.0, 0.0],  # condim 3: sliding friction only
        rgba=[0.2, 0.8, 0.2, 1.0],
        **_contact_params(s),
    )


def _add_hand(spec: Any, sim: SimGrasp, s: SimSettings) -> None:
    mujoco = _mujoco()
    hand = sim.hand
    if hand is None:
        raise InputError("no hand to build: SimGrasp.hand is None")
    bodies = {b.name: b for b in spec.bodies}
    for name in hand.tip_links:
        if name not in bodies:
            raise InputError(f"SimHand.tip_links: no link '{name}' in '{hand.urdf}'")
    tips = set(hand.tip_links)
    for geom in list(spec.geoms):
        link = geom.parent.name
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)  # the URDF's collision primitives
            continue
        geom.name = f"{link}_mesh"
        geom.density = 0.0
        if link in tips:
            geom.contype = geom.conaffinity = 0  # the pad sphere is the tip's contact
        else:
            geom.contype, geom.conaffinity = HAND_BIT, OBJECT_BIT
            geom.gap = CONTACT_GAP
    for i, name in enumerate(hand.tip_links):
        _pad(bodies[name], i, sim, s)
    T = np.asarray(hand.base_pose, dtype=float)
    palm = spec.worldbody.first_body()
    palm.pos = T[:3, 3].tolist()
    palm.quat = _quat(T[:3, :3])
    for b in spec.bodies:
        if b.name != "world":
            b.gravcomp = 1.0
    joints = [j.name for j in spec.joints]
    missing = sorted(set(joints) - set(hand.joints))
    if missing:
        raise InputError(f"SimHand.joints lacks {missing}")
    if hand.torques is not None and set(joints) - set(hand.torques):
        raise InputError(f"SimHand.torques lacks {sorted(set(joints) - set(hand.torques))}")
    for j in spec.joints:
        j.damping = [0.0, 0.0, 0.0]
        j.frictionloss = 0.0
        j.armature = s.armature
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-hand.limit(j.name), hand.limit(j.name)]  # the URDF says 15 N m
        j.actgravcomp = True  # gravity compensation counts against the torque limit
        act = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=s.joint_stiffness, kv=s.joint_damping)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE


def _add_fingers(spec: Any, sim: SimGrasp, s: SimSettings) -> None:
    mujoco = _mujoco()
    points, normals = np.asarray(sim.contacts, dtype=float), np.asarray(sim.normals, dtype=float)
    for i, (p, n) in enumerate(zip(points, normals)):
        body = spec.worldbody.add_body(name=f"finger{i}", pos=(p + sim.tip_radius * n).tolist())
        body.gravcomp = 1.0
        body.explicitinertial = True
        body.mass = s.finger_mass
        body.inertia = [s.finger_inertia] * 3  # never used (slide joint), must be positive
        body.add_joint(
            name=f"finger{i}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=(-n).tolist(),
            stiffness=[s.finger_stiffness, 0.0, 0.0],
            damping=[s.finger_damping, 0.0, 0.0],
            armature=0.0,
            range=[-s.finger_travel, s.finger_travel],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        _pad(body, i, sim, s)
        act = spec.add_actuator(name=f"finger{i}", target=f"finger{i}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()


class SimModel:
    """A compiled scene of one grasp, ready to run cases.

    Args:
        sim: the grasp.
        settings: model parameters (default: :class:`SimSettings`).

    Raises:
        InputError: MuJoCo is missing, the input is malformed, or MuJoCo cannot build it.
    """

    def __init__(self, sim: SimGrasp, settings: SimSettings | None = None):
        mujoco = _mujoco()
        check_input(sim)
        self.sim = sim
        self.settings = s = settings or SimSettings()
        spec = _hand_spec(sim.hand) if sim.hand is not None else mujoco.MjSpec()
        spec.modelname = "handpose_check"
        o = spec.option
        o.timestep = TIMESTEP
        o.gravity = [0.0, 0.0, -float(sim.gravity)]
        o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        o.noslip_iterations = NOSLIP_ITERATIONS
        o.iterations = SOLVER_ITERATIONS
        o.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        if sim.hand is not None:
            _add_hand(spec, sim, s)
        else:
            _add_fingers(spec, sim, s)
        _add_object(spec, sim, s)
        try:
            self.model = m = spec.compile()
        except ValueError as err:
            raise InputError(f"MuJoCo cannot build the scene: {err}") from err
        self.data = mujoco.MjData(m)
        ids = mujoco.mj_name2id
        self.object_body = ids(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self.object_geom = ids(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
        self.object_geoms = frozenset(int(g) for g in np.flatnonzero(m.geom_bodyid == self.object_body))
        self.pad_geoms = [ids(m, mujoco.mjtObj.mjOBJ_GEOM, f"pad{i}") for i in range(len(sim.mu))]
        self.normals = np.asarray(sim.normals, dtype=float)
        self.base = (
            float(m.body_mass[self.object_body]),
            m.body_inertia[self.object_body].copy(),
            m.geom_friction[self.pad_geoms, 0].copy(),
        )
        self.qpos0 = m.qpos0.copy()
        if sim.hand is None:
            self.joints: list[str] = []
            self.torques: dict[str, float] = {}
            # the motors push with the planned normal force
            self.ctrl_ff = np.einsum("ij,ij->i", np.asarray(sim.forces, dtype=float), -self.normals)
            return
        self.joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
        self.joints = [j for j in self.joints if j != "object"]
        jid = [ids(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joints]
        self.joint_qpos = m.jnt_qposadr[jid]
        self.joint_dof = m.jnt_dofadr[jid]
        self.limits = np.array([sim.hand.limit(j) for j in self.joints])
        self.q_ik = np.array([sim.hand.joints[j] for j in self.joints], dtype=float)
        self.qpos0[self.joint_qpos] = self.q_ik
        planned = self.hand_torques() if sim.hand.torques is None else dict(sim.hand.torques)
        self.torques = {j: float(planned[j]) for j in self.joints}
        tau = np.array([self.torques[j] for j in self.joints])
        # the actuator adds tau - g(q_ik) to MuJoCo's gravity compensation g(q); ctrl is
        # its position target, shifted so that kp (target - q_ik) is that feed-forward
        self.ctrl_ff = (tau - self.gravity_torques()) / s.joint_stiffness

    def reset(self) -> None:
        """Put the scene in its start state: object and hand as planned, at rest, no load."""
        mujoco = _mujoco()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.qpos0
        mujoco.mj_forward(m, d)

    def gravity_torques(self) -> np.ndarray:
        """Return g(q_ik), the joint torques holding the fingers against gravity [N m]."""
        mujoco = _mujoco()
        self.reset()
        d = self.data
        out = np.zeros(self.model.nv)
        mujoco.mj_rne(self.model, d, 0, out)  # bias forces at qvel = 0: gravity alone
        return out[self.joint_dof]

    def hand_torques(self, gravity: bool = True) -> dict[str, float]:
        """Return ``g(q) + sum_i J_i^T f_i`` at the IK angles, by joint name [N m].

        J_i is the translation Jacobian of contact point i on its tip link, f_i the planned
        force its finger applies to the object; ``gravity=False`` leaves out g(q).
        """
        mujoco = _mujoco()
        sim = self.sim
        if sim.hand is None:
            raise InputError("joint torques need a hand: SimGrasp.hand is None")
        m, d = self.model, self.data
        tau = self.gravity_torques() if gravity else np.zeros(len(self.joints))
        self.reset()
        jacp = np.zeros((3, m.nv))
        points, forces = np.asarray(sim.contacts, dtype=float), np.asarray(sim.forces, dtype=float)
        for p, f, link in zip(points, forces, sim.hand.tip_links):
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
            mujoco.mj_jac(m, d, jacp, None, p, body)
            tau = tau + jacp[:, self.joint_dof].T @ f
        return {j: float(t) for j, t in zip(self.joints, tau)}

    def run(self, case: Case) -> CaseResult:
        """Simulate one case from the start state (at most DURATION / TIMESTEP steps)."""
        return _Run(self, case).result()


class _Run:
    """One case's simulation and its measurements."""

    def __init__(self, sm: SimModel, case: Case):
        mujoco = _mujoco()
        self.sm, self.case = sm, case
        m, d, sim = sm.model, sm.data, sm.sim
        mass, inertia, friction = sm.base
        m.geom_friction[sm.pad_geoms, 0] = friction * case.mu_factor
        m.body_mass[sm.object_body] = mass * case.mass_factor
        m.body_inertia[sm.object_body] = inertia * case.mass_factor
        sm.reset()
        self.Mg = sim.mass * sim.gravity
        self.x0 = d.xipos[sm.object_body].copy()
        self.R0 = d.xmat[sm.object_body].reshape(3, 3).copy()
        self.max_ratio = 0.0
        self.lost: set[int] = set()
        self.others: set[str] = set()
        self.min_fn = math.inf
        push = np.asarray(case.push, dtype=float) * self.Mg
        n_steps = round(DURATION / TIMESTEP)
        ramp = round(GRAVITY_RAMP / TIMESTEP)
        push_from, push_steps = round(PUSH_START / TIMESTEP), round(PUSH_RAMP / TIMESTEP)
        every = max(1, round(SAMPLE_PERIOD / TIMESTEP))
        creep_from = n_steps - round(CREEP_WINDOW / TIMESTEP)
        hand = sim.hand is not None
        q_ik = sm.q_ik if hand else 0.0
        self.x_creep = None
        self.fell = False
        self.frames: list[tuple[float, np.ndarray, np.ndarray]] = []
        frame_every = max(1, round(FRAME_PERIOD / TIMESTEP))
        step = 0
        self._frame()
        while step < n_steps:
            ramping = step < ramp or push_from <= step < push_from + push_steps
            s = _smooth(step / ramp)
            m.body_gravcomp[sm.object_body] = 1.0 - s  # the object's weight ramps in
            d.ctrl[:] = q_ik + s * sm.ctrl_ff
            d.xfrc_applied[sm.object_body, :3] = _smooth((step - push_from) / push_steps) * push
            k = 1 if ramping else min(every - step % every, n_steps - step)
            mujoco.mj_step(m, d, k)
            step += k
            if self.x_creep is None and step >= creep_from:
                self.x_creep = d.xipos[sm.object_body].copy()
            if step % frame_every == 0:
                self._frame()
            if step % every == 0:
                self._sample(after_ramp=step >= ramp)
                if np.linalg.norm(d.xipos[sm.object_body] - self.x0) > FALLEN:
                    self.fell = True
                    break
        self._sample(after_ramp=True)  # also when the object fell during the ramp
        self.steps = step
        self.warnings = tuple(
            f"{mujoco.mjtWarning(w).name} x{int(d.warning[w].number)}"
            for w in range(len(d.warning))
            if d.warning[w].number > 0
        )

    def _frame(self) -> None:
        sm, d = self.sm, self.sm.data
        T = np.eye(4)
        T[:3, :3] = d.xmat[sm.object_body].reshape(3, 3)
        T[:3, 3] = d.xpos[sm.object_body]
        angles = d.qpos[sm.joint_qpos].copy() if sm.sim.hand is not None else np.zeros(0)
        self.frames.append((float(d.time), T, angles))

    def trajectory(self) -> Trajectory:
        times, poses, angles = zip(*self.frames)
        return Trajectory(
            times=readonly(times),
            object_poses=readonly(poses),
            joints=tuple(self.sm.joints),
            angles=readonly(np.array(angles).reshape(len(times), -1)),
        )

    def _sample(self, after_ramp: bool) -> None:
        sm, d = self.sm, self.sm.data
        if sm.sim.hand is not None:
            asked = d.actuator_force + d.qfrc_gravcomp[sm.joint_dof]
            self.max_ratio = max(self.max_ratio, float((np.abs(asked) / sm.limits).max()))
        forces, others = _contact_forces(sm)
        self.others |= others
        if after_ramp:
            fn = np.einsum("ij,ij->i", forces, -sm.normals)
            self.min_fn = min(self.min_fn, float(fn.min()))
            self.lost.update(int(i) for i in np.flatnonzero(fn < LOST_FORCE * self.Mg))

    def result(self) -> CaseResult:
        sm, d, sim = self.sm, self.sm.data, self.sm.sim
        x1 = d.xipos[sm.object_body]
        drift = float(np.linalg.norm(x1 - self.x0))
        turn = _angle(d.xmat[sm.object_body].reshape(3, 3) @ self.R0.T)
        creep = math.nan if self.x_creep is None else float(np.linalg.norm(x1 - self.x_creep)) / CREEP_WINDOW
        forces, _ = _contact_forces(sm)
        planned = np.asarray(sim.forces, dtype=float)
        ferr = float(np.linalg.norm(forces - planned) / max(float(np.linalg.norm(planned)), _TINY))
        reasons = []
        if self.fell:
            reasons.append(f"fell: the COM moved {FALLEN * 1000:g} mm by t = {d.time:.2f} s")
        elif not drift < MAX_DRIFT:
            reasons.append(f"the COM moved {drift * 1000:.2f} mm (limit {MAX_DRIFT * 1000:g})")
        if not self.fell and not turn < MAX_TURN:
            reasons.append(f"turned {math.degrees(turn):.2f} deg (limit {math.degrees(MAX_TURN):g})")
        if not self.fell and not creep < MAX_CREEP:
            reasons.append(f"creeps {creep * 1000:.3f} mm/s (limit {MAX_CREEP * 1000:g})")
        if self.lost:
            reasons.append(f"lost contacts {sorted(self.lost)}")
        if self.others:
            reasons.append(f"touched by {', '.join(sorted(self.others))}")
        hand = sim.hand is not None
        if hand and not self.max_ratio <= 1.0:
            reasons.append(f"joint torque {self.max_ratio:.2f} x the limit")
        if self.warnings:
            reasons.append(f"MuJoCo warned: {', '.join(self.warnings)}")
        return CaseResult(
            name=self.case.name,
            held=not reasons,
            reasons=tuple(reasons),
            drift_mm=drift * 1000,
            drift_deg=math.degrees(turn),
            creep_mm_s=creep * 1000,
            max_torque_ratio=self.max_ratio if hand else None,
            lost_contacts=tuple(sorted(self.lost)),
            other_contacts=tuple(sorted(self.others)),
            forces=readonly(forces),
            planned_forces=readonly(planned),
            force_error=ferr,
            min_normal_force=self.min_fn,
            sim_time=float(d.time),
            warnings=self.warnings,
            trajectory=self.trajectory(),
        )


def _contact_forces(sm: SimModel) -> tuple[np.ndarray, set[str]]:
    """Return the (n, 3) force of each pad on the object (world) and the other geoms pressing on it."""
    mujoco = _mujoco()
    m, d = sm.model, sm.data
    forces = np.zeros((len(sm.pad_geoms), 3))
    others: set[str] = set()
    pad = {g: i for i, g in enumerate(sm.pad_geoms)}
    f6 = np.zeros(6)
    for k in range(d.ncon):
        c = d.contact[k]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        on_object = g2 in sm.object_geoms
        if not (on_object or g1 in sm.object_geoms) or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(m, d, k, f6)
        # f6: in the contact frame (rows of c.frame), the force geom[0] exerts on geom[1]
        f = c.frame.reshape(3, 3).T @ f6[:3]
        other = g1 if on_object else g2
        if other in pad:
            forces[pad[other]] += f if on_object else -f
        elif f6[0] > 0:
            others.add(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other) or f"geom {other}")
    return forces, others


def _smooth(x: float) -> float:
    """Smoothstep from 0 to 1 on [0, 1], clamped outside."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _angle(R: np.ndarray) -> float:
    """Rotation angle of a rotation matrix [rad]."""
    return math.acos(min(1.0, max(-1.0, (float(np.trace(R)) - 1.0) / 2.0)))


def hand_torques(
    sim: SimGrasp, gravity: bool = True, settings: SimSettings | None = None
) -> dict[str, float]:
    """Return the feed-forward joint torques ``g(q) + sum_i J_i^T f_i`` of a grasp, by joint [N m].

    Computed in MuJoCo at the IK angles (g: bias force at rest; J_i: ``mj_jac`` at contact i
    on its tip link; f_i: the planned force of contact i on the object).

    Raises:
        InputError: the grasp has no hand, MuJoCo is missing, or the input is malformed.
    """
    if sim.hand is None:
        raise InputError("joint torques need a hand: SimGrasp.hand is None")
    return SimModel(sim, settings).hand_torques(gravity)


def run_check(
    sim: SimGrasp, cases: Iterable[Case | str] | None = None, settings: SimSettings | None = None
) -> CheckResult:
    """Simulate a grasp in MuJoCo and report whether it holds.

    Args:
        sim: the grasp.
        cases: Case objects or names of default cases; None runs every default case
            (:func:`default_cases`).
        settings: model parameters (default: :class:`SimSettings`).

    Returns:
        The verdict; ``ok`` when every case run held.

    Raises:
        InputError: MuJoCo is missing (``pip install 'handpose[sim]'``), the input is
            malformed, or a case name is unknown.
    """
    mujoco = _mujoco()
    t0 = time.perf_counter()
    todo = _cases(cases)
    model = SimModel(sim, settings)
    built = time.perf_counter() - t0
    results = tuple(model.run(c) for c in todo)
    ratio = None
    if sim.hand is not None:
        ratio = max(abs(v) / sim.hand.limit(j) for j, v in model.torques.items())
    return CheckResult(
        engine=ENGINE,
        version=mujoco.__version__,
        ok=all(r.held for r in results),
        cases=results,
        seconds=time.perf_counter() - t0,
        build_seconds=built,
        torques=dict(model.torques),
        planned_torque_ratio=ratio,
    )


def _cases(cases: Iterable[Case | str] | None) -> tuple[Case, ...]:
    known = {c.name: c for c in default_cases()}
    if cases is None:
        return tuple(known.values())
    out = []
    for c in cases:
        if isinstance(c, Case):
            out.append(c)
        elif c in known:
            out.append(known[c])
        else:
            raise InputError(f"unknown case '{c}'; known: {', '.join(known)}")
    if not out:
        raise InputError("no case to run: give at least one")
    return tuple(out)
