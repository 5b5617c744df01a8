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
from typing import Any

import numpy as np

from ._io import read_toml
from ._resources import data_dir, shipped_names
from .exceptions import InputError, UnknownName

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
        pregrasps: (name, {joint: angle}) pairs to fit the wrist from.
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
    pregrasps: tuple[tuple[str, dict[str, float]], ...] = field(default=())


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
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = data_dir("robots") / f"{name_or_path}.toml"
        if not path.is_file():
            raise UnknownName("hand", str(name_or_path), [*shipped_hands(), "none"])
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
            pregrasps=pregrasps,
        )
    except KeyError as err:
        raise InputError(f"hand description '{path}' lacks the key {err}") from err


@dataclass
class LinkGeometry:
    """One visual mesh of the hand, attached to a joint frame.

    Attributes:
        name: the geometry's name (link name with a suffix).
        link: the link it belongs to.
        joint: index of the Pinocchio joint it moves with.
        placement: (4, 4) mesh frame in that joint's frame.
        vertices: (m, 3) mesh vertices in the mesh frame [m].
        faces: (k, 3) triangles.
        hull_vertices: (h, 3) vertices of the mesh's convex hull, mesh frame [m].
        hull_faces: (f, 3) triangles of that hull (outward).
        probes: (p, 3) its vertices and face centres in the mesh frame, for penetration depth.
        fingertip: whether it is a fingertip (allowed to touch the object).
        finger: the finger it belongs to ('palm' for the palm).
    """

    name: str
    link: str
    joint: int
    placement: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    hull_vertices: np.ndarray
    hull_faces: np.ndarray
    probes: np.ndarray
    fingertip: bool
    finger: str


class HandModel:
    """A hand's Pinocchio model with a free-flyer root, its frames, limits and geometry."""

    def __init__(self, spec: HandSpec):
        import pinocchio as pin
        import trimesh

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
        self.actuated = [m.names[j] for j in range(2, m.njoints)]  # after universe, root
        self.idx_q = {name: m.idx_qs[m.getJointId(name)] for name in self.actuated}
        self.idx_v = {name: m.idx_vs[m.getJointId(name)] for name in self.actuated}
        for f in (*spec.fingers.values(), *spec.idle.values()):
            for j in f.joints:
                if j not in self.idx_q:
                    raise InputError(f"hand '{spec.name}': joint '{j}' not in the URDF")
        self.lower = m.lowerPositionLimit.copy()
        self.upper = m.upperPositionLimit.copy()
        self.finger_of_joint = {
            j: f.name for f in (*spec.fingers.values(), *spec.idle.values()) for j in f.joints
        }

        visual = pin.buildGeomFromUrdf(
            m, str(spec.urdf), pin.GeometryType.VISUAL, package_dirs=[str(spec.package_dir)]
        )
        tip_links = {m.frames[self.tip_frames[f]].name for f in self.tip_frames}
        joint_finger = {}
        for jname, finger in self.finger_of_joint.items():
            joint_finger[m.getJointId(jname)] = finger
        self.geometry: list[LinkGeometry] = []
        cache: dict[str, Any] = {}
        for g in visual.geometryObjects:
            path = g.meshPath
            if path not in cache:
                mesh = trimesh.load(path, force="mesh")
                cache[path] = mesh
            mesh = cache[path]
            scale = np.asarray(g.meshScale, dtype=float)
            vertices = np.asarray(mesh.vertices) * scale
            link = m.frames[g.parentFrame].name
            placement = g.placement.homogeneous
            hull = trimesh.convex.convex_hull(vertices)
            self.geometry.append(
                LinkGeometry(
                    name=g.name,
                    link=link,
                    joint=int(g.parentJoint),
                    placement=placement,
                    vertices=vertices,
                    faces=np.asarray(mesh.faces),
                    hull_vertices=np.asarray(hull.vertices),
                    hull_faces=np.asarray(hull.faces),
                    probes=np.vstack([vertices, vertices[np.asarray(mesh.faces)].mean(axis=1)]),
                    fingertip=link in tip_links,
                    finger=joint_finger.get(int(g.parentJoint), "palm"),
                )
            )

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


@functools.lru_cache(maxsize=8)
def load_hand(name: str) -> HandModel:
    """Return the (cached) model of a shipped hand or a hand TOML path."""
    return HandModel(load_hand_spec(name))
