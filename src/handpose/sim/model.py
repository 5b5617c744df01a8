"""The MuJoCo model of a grasp: the object, and the hand or three point fingers, compiled.

Scene (world frame: gravity along -Z, the object's COM at the origin):

- the object: a free body, its convex hull as the collision geom, or the convex pieces of
  its decomposition (a non-convex object on its real surface, :mod:`handpose.geometry.decomposition`),
  one geom each, each fingertip's room cut out of them at its planned contact
  (:func:`tip_room`); explicit mass, COM and inertia (the object's own; the pieces weigh
  nothing, so their overlaps do not count twice);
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
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from handpose.exceptions import InputError
from handpose.sim.engine import mujoco_module as _mujoco
from handpose.sim.grasp import SimGrasp, SimHand, SimSettings, check_input
from handpose.tolerances import tol

OBJECT_BIT, HAND_BIT = 1, 2  # contype/conaffinity bits: the hand collides with the object only


def _quat(R: np.ndarray) -> list[float]:
    q = np.zeros(4)
    _mujoco().mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q.tolist()


def _contact_params(s: SimSettings) -> dict[str, Any]:
    """Geom attributes shared by the pads and the object (MuJoCo mixes the two geoms' values)."""
    return {
        "condim": 3,
        "gap": s.contact_gap,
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


def _clip(points: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Points whose hull is the hull of ``points`` cut to ``a . x <= b`` (empty if nothing is left)."""
    s = points @ a - b
    keep = s <= 0
    if keep.all() or not keep.any():
        return points if keep.all() else points[:0]
    inside, outside, si, so = points[keep], points[~keep], s[keep], s[~keep]
    t = si[:, None] / (si[:, None] - so[None, :])  # where each inside-outside segment crosses
    cross = inside[:, None, :] + t[..., None] * (outside[None, :, :] - inside[:, None, :])
    return np.vstack([inside, cross.reshape(-1, 3)])


def _convex(points: np.ndarray, min_volume: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, outward-wound faces) of the hull of points, or None when its volume is below min_volume."""
    from handpose.geometry.decomposition import convex_piece

    return convex_piece(points, min_volume)


def _meets(vertices: np.ndarray, A: np.ndarray, b: np.ndarray) -> bool:
    """Whether the hull of vertices meets the polytope ``A x <= b`` (a linear program)."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = ConvexHull(vertices).equations
    except (QhullError, ValueError):
        return False
    A_ub = np.vstack([eq[:, :3], A])
    b_ub = np.concatenate([-eq[:, 3], b])
    done = linprog(np.zeros(3), A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 3, method="highs")
    return bool(done.status == 0)


def tip_room(
    pieces: tuple[tuple[np.ndarray, np.ndarray], ...],
    points: np.ndarray,
    normals: np.ndarray,
    radius: float,
    min_volume: float,
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The convex pieces with each fingertip's room cut out of them, at its planned contact.

    A decomposition's pieces lie on the mesh where it is locally convex, but a piece spans
    any concavity shallower than CoACD's threshold, and remeshed pieces (an open mesh, or a
    closed one CoACD crashed on) stand ~1 % of the size proud of the surface: there a
    planned contact lies inside a piece, and the simulated fingertip would start pressed
    into it, touching elsewhere with another normal. For each contact p (outward normal n),
    every piece reaching more than ``tol.sim_tip_room`` into the box that bounds the
    fingertip sphere resting on p, ``|t . (x - p)| <= r`` along both tangents t and
    ``0 <= n . (x - p) <= 2 r``, is replaced by its parts outside that box (up to six
    convex pieces; they overlap, which is harmless: the body's mass properties are set
    explicitly). The pads then touch the shape at the planned points along the planned
    normals; elsewhere the pieces are unchanged (the planner's tip fit keeps the real
    surface out of the sphere, so what is cut is what stood above the surface).

    Args:
        pieces: convex pieces (vertices (v, 3), faces (f, 3)), the mesh's frame [m].
        points: (n, 3) contact points, the mesh's frame [m].
        normals: (n, 3) their outward unit normals, the mesh's frame.
        radius: the fingertip sphere's radius [m].
        min_volume: parts of smaller volume are dropped (slivers MuJoCo cannot weigh) [m^3].

    Returns:
        The pieces, the uncut ones as given.
    """
    out = [(np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64)) for v, f in pieces]
    eps, r = tol.sim_tip_room, float(radius)
    for p, n in zip(np.asarray(points, dtype=float), np.asarray(normals, dtype=float)):
        t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        A = np.array([t1, -t1, t2, -t2, n, -n])  # the box: A x <= b
        b = A @ p + np.array([r, r, r, r, 2.0 * r, 0.0])
        cut = []
        for vertices, faces in out:
            if not _meets(vertices, A, b - eps):  # reaches less than eps into the box
                cut.append((vertices, faces))
                continue
            for a, c in zip(A, b):  # the part beyond each of the box's faces
                part = _convex(_clip(vertices, -a, -c), min_volume)
                if part is not None:
                    cut.append(part)
        out = cut or out
    return tuple(out)


def _add_object(spec: Any, sim: SimGrasp, s: SimSettings) -> None:
    mujoco = _mujoco()
    T = np.asarray(sim.object_pose, dtype=float)
    if sim.pieces is None:
        shapes = [(sim.hull_vertices, sim.hull_faces)]
    else:  # the fingertips' room cut out of the pieces (contacts and normals in the mesh frame)
        R, t = T[:3, :3], T[:3, 3]
        hull = np.asarray(sim.hull_vertices, dtype=float)
        size = float(np.ptp(hull, axis=0).max())
        points = (np.asarray(sim.contacts, dtype=float) - t) @ R
        normals = np.asarray(sim.normals, dtype=float) @ R
        shapes = list(tip_room(sim.pieces, points, normals, sim.tip_radius, tol.piece_volume * size**3))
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
            geom.gap = s.contact_gap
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
        o.timestep = s.timestep
        o.gravity = [0.0, 0.0, -float(sim.gravity)]
        o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        o.noslip_iterations = s.noslip_iterations
        o.iterations = s.solver_iterations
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

    def reset(self, m: Any = None, d: Any = None) -> None:
        """Put the data (this model's, or the given copies) in the start state: as planned, at rest."""
        mujoco = _mujoco()
        m = self.model if m is None else m
        d = self.data if d is None else d
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.qpos0
        mujoco.mj_forward(m, d)

    def copy(self) -> tuple[Any, Any]:
        """Return a copy of the compiled model and fresh data for it (a run of its own)."""
        mujoco = _mujoco()
        m = copy.copy(self.model)
        return m, mujoco.MjData(m)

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


def contact_forces(sm: SimModel, m: Any, d: Any) -> tuple[np.ndarray, set[str]]:
    """Return the (n, 3) force of each pad on the object (world) and the other geoms pressing on it.

    Args:
        sm: the scene.
        m: its model (or a copy).
        d: the data to read.
    """
    mujoco = _mujoco()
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
