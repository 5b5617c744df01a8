"""Robot hands: descriptions in ``robots/*.toml`` and their Pinocchio models.

A hand description names its URDF (located at run time inside an installed distribution,
e.g. example-robot-data), the fingertip frames of the thumb, index and middle fingers, the
fingertip radius and pad, the idle fingers and the pre-grasp postures the wrist is fitted
from. Adding a hand needs a new file, not new code.

The model has a free-flyer root (the wrist is free); its geometry for clearance checks is
the URDF's *visual* meshes (the collision boxes of the Allegro's last links are wider than
the fingertips and report millimetres of penetration for a perfect fingertip contact).
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handpose._io import read_toml
from handpose._resources import data_dir, shipped_names
from handpose.exceptions import InputError, UnknownName

if TYPE_CHECKING:  # pragma: no cover
    from handpose.geometry.collision import MeshGeometry

GRASP_FINGERS = ("thumb", "index", "middle")


@dataclass(frozen=True)
class Finger:
    """One finger: its tip frame and its joints (by URDF name)."""

    name: str
    frame: str
    joints: tuple[str, ...]
    posture: tuple[float, ...] | None = None  # idle fingers: where they rest


@dataclass(frozen=True)
class HandSpec:
    """A hand description read from ``robots/<name>.toml``.

    Attributes:
        name: the hand's name.
        description: free text.
        urdf: path of the URDF file.
        package_dir: folder Pinocchio resolves ``package://`` mesh paths against.
        root_link: the URDF's root link (the free-flyer's body).
        tip_radius: fingertip dome radius [m]; the tip frame is the dome's centre.
        pad_axis: (3,) unit pad direction in the tip frame.
        pad_cone: largest angle between a contact's direction and the pad axis [rad].
        dome_axis: (3,) unit axis in the tip frame; contacts must have a direction with a
            non-negative component along it (on the dome, not behind it).
        fingers: the thumb, index and middle fingers.
        idle: the other fingers, with their rest postures.
        torque_limits: {joint: largest torque it can hold [N m]} for every finger joint.
        pregrasps: (name, {joint: angle}) pairs to fit the wrist from.
        source: the description file.
    """

    name: str
    description: str
    urdf: Path
    package_dir: Path
    root_link: str
    tip_radius: float
    pad_axis: np.ndarray
    pad_cone: float
    dome_axis: np.ndarray
    fingers: dict[str, Finger]
    idle: dict[str, Finger]
    torque_limits: dict[str, float]
    pregrasps: tuple[tuple[str, dict[str, float]], ...] = field(default=())
    source: Path | None = None


def shipped_hands() -> list[str]:
    """Return the names of the hand descriptions shipped in ``robots/``."""
    return shipped_names("robots")


def _unit(v: Any, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n == 0:
        raise InputError(f"{what} must be a non-zero 3-vector")
    return a / n


def load_hand_spec(name_or_path: str | Path) -> HandSpec:
    """Read a hand description by shipped name or TOML path.

    Raises:
        UnknownName: no shipped hand has that name.
        InputError: the description is incomplete, or its URDF cannot be found.
    """
    path = hand_path(name_or_path)
    d = read_toml(path)
    try:
        urdf_d, tip_d = d["urdf"], d["tip"]
        try:
            dist = importlib.metadata.distribution(urdf_d["distribution"])
        except importlib.metadata.PackageNotFoundError as err:
            raise InputError(
                f"hand '{d['name']}' needs the Python distribution '{urdf_d['distribution']}': "
                f"pip install {urdf_d['distribution']}"
            ) from err
        share = Path(str(dist.locate_file(urdf_d["share"])))
        urdf = share / urdf_d["path"]
        if not urdf.is_file():
            raise InputError(f"hand '{d['name']}': URDF not found at '{urdf}'")
        fingers = {k: Finger(k, v["frame"], tuple(v["joints"])) for k, v in d["fingers"].items()}
        missing = [f for f in GRASP_FINGERS if f not in fingers]
        if missing:
            raise InputError(f"hand '{d['name']}' lacks fingers {missing} in its description")
        idle = {
            k: Finger(k, v["frame"], tuple(v["joints"]), tuple(float(x) for x in v["posture"]))
            for k, v in d.get("idle", {}).items()
        }
        pregrasps = tuple(
            (p["name"], {j: float(a) for j, a in p["joints"].items()}) for p in d.get("pregrasp", [])
        )
        if not pregrasps:
            raise InputError(f"hand '{d['name']}' needs at least one [[pregrasp]]")
        joints = [j for f in (*fingers.values(), *idle.values()) for j in f.joints]
        torque_limits = _torque_limits(d["limits"]["torque"], joints, d["name"])
        return HandSpec(
            name=d["name"],
            description=d.get("description", ""),
            urdf=urdf,
            package_dir=share,
            root_link=urdf_d["root_link"],
            tip_radius=float(tip_d["radius"]),
            pad_axis=_unit(tip_d["pad_axis"], "tip.pad_axis"),
            pad_cone=math.radians(float(tip_d["pad_cone_deg"])),
            dome_axis=_unit(tip_d["dome_axis"], "tip.dome_axis"),
            fingers=fingers,
            idle=idle,
            torque_limits=torque_limits,
            pregrasps=pregrasps,
            source=path.resolve(),
        )
    except KeyError as err:
        raise InputError(f"hand description '{path}' lacks the key {err}") from err


def _torque_limits(value: Any, joints: list[str], hand: str) -> dict[str, float]:
    """{joint: limit [N m]} from one limit for all joints or a table with one per joint."""
    from handpose.inputs import positive

    if isinstance(value, dict):
        missing = [j for j in joints if j not in value]
        if missing:
            raise InputError(f"hand '{hand}': [limits] torque has no value for {', '.join(missing)}")
        return {j: positive(f"torque limit of {j}", value[j], "N m") for j in joints}
    limit = positive("[limits] torque", value, "N m")
    return {j: limit for j in joints}


@dataclass(frozen=True)
class LinkGeometry:
    """One visual mesh of the hand, attached to a joint frame.

    Attributes:
        name: the geometry's name (link name with a suffix).
        link: the link it belongs to.
        joint: index of the Pinocchio joint it moves with.
        placement: (4, 4) mesh frame in that joint's frame.
        mesh: the mesh [m] as collision geometry (exact checks).
        hull: its convex hull as collision geometry (fast signed distances, lower bounds).
        probes: (p, 3) its vertices and face centres in the mesh frame, for penetration depth.
        centre: (3,) centre of its bounding box, mesh frame [m].
        radius: radius of the sphere around ``centre`` holding it [m].
        reach: largest distance of its hull from its joint's origin [m].
        fingertip: whether it is a fingertip (allowed to touch the object).
        finger: the finger it belongs to ('palm' for the palm).
    """

    name: str
    link: str
    joint: int
    placement: np.ndarray
    mesh: MeshGeometry = field(repr=False)
    hull: MeshGeometry = field(repr=False)
    probes: np.ndarray = field(repr=False)
    centre: np.ndarray
    radius: float
    reach: float
    fingertip: bool
    finger: str

    def pose(self, data: Any) -> np.ndarray:
        """(4, 4) world placement of the mesh after forward kinematics into ``data``."""
        return data.oMi[self.joint].homogeneous @ self.placement


class HandModel:
    """A hand's Pinocchio model with a free-flyer root, its frames, limits and geometry.

    Attributes:
        spec: the description.
        model: the Pinocchio model (free-flyer root: nq = 7 + joints, nv = 6 + joints).
        tip_frames: {finger: frame id} for the grasping and idle fingers.
        grasp_frames: frame ids of the thumb, index and middle tips, in that order.
        actuated: the finger joints' names, in Pinocchio's order.
        idx_q: {joint: index in q}; idx_v: {joint: index in v}.
        lower_v: (nv,) joint lower limits laid out like v (-inf for the free-flyer).
        upper_v: (nv,) upper limits.
        torque_limit_v: (nv,) torque limits laid out like v (inf for the free-flyer).
        rest_v: (nv,) the idle fingers' rest posture; rest_mask_v: which entries hold one.
        geometry: the visual meshes.
    """

    def __init__(self, spec: HandSpec):
        import pinocchio as pin

        self.spec = spec
        self.model = pin.buildModelFromUrdf(str(spec.urdf), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        m = self.model
        self.nq, self.nv = m.nq, m.nv
        self.tip_frames = {}
        for f in (*spec.fingers.values(), *spec.idle.values()):
            if not m.existFrame(f.frame):
                raise InputError(f"hand '{spec.name}': frame '{f.frame}' not in the URDF")
            self.tip_frames[f.name] = m.getFrameId(f.frame)
        self.grasp_frames = [self.tip_frames[f] for f in GRASP_FINGERS]
        self.actuated = [m.names[j] for j in range(2, m.njoints)]  # after universe, root
        self.idx_q = {name: m.idx_qs[m.getJointId(name)] for name in self.actuated}
        self.idx_v = {name: m.idx_vs[m.getJointId(name)] for name in self.actuated}
        for f in (*spec.fingers.values(), *spec.idle.values()):
            for j in f.joints:
                if j not in self.idx_q:
                    raise InputError(f"hand '{spec.name}': joint '{j}' not in the URDF")
        missing = [j for j in self.actuated if j not in spec.torque_limits]
        if missing:
            raise InputError(f"hand '{spec.name}': no torque limit for {', '.join(missing)}")
        self.lower = m.lowerPositionLimit.copy()
        self.upper = m.upperPositionLimit.copy()
        v_idx = np.array([self.idx_v[j] for j in self.actuated])
        q_idx = np.array([self.idx_q[j] for j in self.actuated])
        self._v_idx, self._q_idx = v_idx, q_idx
        self.lower_v = np.full(self.nv, -np.inf)
        self.upper_v = np.full(self.nv, np.inf)
        self.lower_v[v_idx] = self.lower[q_idx]
        self.upper_v[v_idx] = self.upper[q_idx]
        self.torque_limit_v = np.full(self.nv, np.inf)
        self.torque_limit_v[v_idx] = [spec.torque_limits[j] for j in self.actuated]
        self.rest_v = np.zeros(self.nv)
        self.rest_mask_v = np.zeros(self.nv, dtype=bool)
        for f in spec.idle.values():
            for j, a in zip(f.joints, f.posture or ()):
                self.rest_v[self.idx_v[j]] = a
                self.rest_mask_v[self.idx_v[j]] = True
        self.finger_of_joint = {
            j: f.name for f in (*spec.fingers.values(), *spec.idle.values()) for j in f.joints
        }
        self.geometry = self._load_geometry()

    def _load_geometry(self) -> list[LinkGeometry]:
        """The URDF's visual meshes, each with its hull and bounds, attached to joints."""
        import pinocchio as pin
        import trimesh

        from handpose.geometry.collision import MeshGeometry

        m, spec = self.model, self.spec
        visual = pin.buildGeomFromUrdf(
            m, str(spec.urdf), pin.GeometryType.VISUAL, package_dirs=[str(spec.package_dir)]
        )
        tip_links = {m.frames[self.tip_frames[f]].name for f in self.tip_frames}
        joint_finger = {m.getJointId(j): finger for j, finger in self.finger_of_joint.items()}
        cache: dict[tuple[str, tuple[float, ...]], Any] = {}
        out = []
        for g in visual.geometryObjects:
            scale = np.asarray(g.meshScale, dtype=float)
            key = (g.meshPath, tuple(scale))
            if key not in cache:
                mesh = trimesh.load_mesh(g.meshPath)
                vertices = np.asarray(mesh.vertices) * scale
                hull = trimesh.convex.convex_hull(vertices)
                faces = np.asarray(mesh.faces)
                cache[key] = (
                    MeshGeometry(vertices, faces),
                    MeshGeometry(hull.vertices, hull.faces),
                    np.vstack([vertices, vertices[faces].mean(axis=1)]),
                )
            mesh_g, hull_g, probes = cache[key]
            placement = g.placement.homogeneous
            centre = 0.5 * (mesh_g.vertices.min(axis=0) + mesh_g.vertices.max(axis=0))
            local = hull_g.vertices @ placement[:3, :3].T + placement[:3, 3]
            link = m.frames[g.parentFrame].name
            out.append(
                LinkGeometry(
                    name=g.name,
                    link=link,
                    joint=int(g.parentJoint),
                    placement=placement,
                    mesh=mesh_g,
                    hull=hull_g,
                    probes=probes,
                    centre=centre,
                    radius=float(np.linalg.norm(mesh_g.vertices - centre, axis=1).max()),
                    reach=float(np.linalg.norm(local, axis=1).max()),
                    fingertip=link in tip_links,
                    finger=joint_finger.get(int(g.parentJoint), "palm"),
                )
            )
        return out

    def neutral(self) -> np.ndarray:
        """Return a configuration within the limits: identity wrist, joints mid-range or 0."""
        import pinocchio as pin

        q = pin.neutral(self.model)
        return self.clip(q)

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip the finger joints to their limits (the free-flyer is unbounded)."""
        q = q.copy()
        q[7:] = np.clip(q[7:], self.lower[7:], self.upper[7:])
        return q

    def set_joints(self, q: np.ndarray, joints: dict[str, float]) -> np.ndarray:
        """Return q with the given joints (by URDF name) set."""
        q = q.copy()
        for name, value in joints.items():
            if name not in self.idx_q:
                raise InputError(f"hand '{self.spec.name}': no joint '{name}'")
            q[self.idx_q[name]] = value
        return q

    def joints_of(self, q: np.ndarray) -> dict[str, float]:
        """Return {joint name: angle} for every actuated joint."""
        return {name: float(q[self.idx_q[name]]) for name in self.actuated}

    def joint_values(self, q: np.ndarray) -> np.ndarray:
        """Joint angles laid out like a velocity vector (zeros for the free-flyer)."""
        qv = np.zeros(self.nv)
        qv[self._v_idx] = q[self._q_idx]
        return qv

    def of_v(self, v: np.ndarray) -> dict[str, float]:
        """{joint name: value} from a velocity-shaped vector (torques, say)."""
        return {name: float(v[self.idx_v[name]]) for name in self.actuated}

    def idle_joints(self) -> dict[str, float]:
        """The idle fingers' rest posture by joint name."""
        out: dict[str, float] = {}
        for f in self.spec.idle.values():
            out.update(dict(zip(f.joints, f.posture or ())))
        return out

    def pregrasp_configurations(self) -> list[tuple[str, np.ndarray]]:
        """(name, q) of each pre-grasp posture, idle fingers at rest, within the limits."""
        return [
            (name, self.clip(self.set_joints(self.neutral(), {**self.idle_joints(), **joints})))
            for name, joints in self.spec.pregrasps
        ]

    def forward(self, data: Any, q: np.ndarray) -> None:
        """Forward kinematics, joint Jacobians and frame placements of q into ``data``."""
        import pinocchio as pin

        pin.computeJointJacobians(self.model, data, q)
        pin.updateFramePlacements(self.model, data)

    def grasp_tips(self, data: Any) -> tuple[np.ndarray, np.ndarray]:
        """Tip positions (3, 3) and rotations (3, 3, 3) of thumb, index, middle after forward."""
        P = np.array([data.oMf[f].translation for f in self.grasp_frames])
        R = np.array([data.oMf[f].rotation for f in self.grasp_frames])
        return P, R


@functools.lru_cache(maxsize=8)
def _load_hand(path: Path) -> HandModel:
    return HandModel(load_hand_spec(path))


def load_hand(name: str | Path) -> HandModel:
    """Return the (cached) model of a shipped hand or a hand TOML path."""
    return _load_hand(hand_path(name))


def hand_path(name_or_path: str | Path) -> Path:
    """The description file of a shipped hand name or a TOML path (resolved).

    Raises:
        UnknownName: no shipped hand has that name.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = data_dir("robots") / f"{name_or_path}.toml"
        if not path.is_file():
            raise UnknownName("hand", str(name_or_path), [*shipped_hands(), "none"])
    return path.resolve()
