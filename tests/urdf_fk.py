"""A small URDF forward kinematics, independent of Pinocchio, for checking hand results.

Reads joints (fixed and revolute), their origins, axes and limits, the links' masses and
centres of mass, and the visual meshes; computes every link's world placement from a root
placement and joint angles.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation about a unit axis."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def origin(el: ET.Element | None) -> np.ndarray:
    """4x4 transform of a URDF <origin> (identity when absent)."""
    T = np.eye(4)
    if el is not None:
        xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
        T[:3, :3] = rpy_matrix(*rpy)
        T[:3, 3] = xyz
    return T


@dataclass
class Joint:
    """One URDF joint."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float


class URDF:
    """Joints, limits, visual meshes and forward kinematics of a URDF file."""

    def __init__(self, path: Path, package_dir: Path):
        root = ET.parse(path).getroot()
        self.joints: dict[str, Joint] = {}
        for j in root.findall("joint"):
            limit = j.find("limit")
            axis = j.find("axis")
            self.joints[j.get("name")] = Joint(
                name=j.get("name"),
                kind=j.get("type"),
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                origin=origin(j.find("origin")),
                axis=np.array([float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]),
                lower=float(limit.get("lower", "nan")) if limit is not None else math.nan,
                upper=float(limit.get("upper", "nan")) if limit is not None else math.nan,
            )
        self.visuals: dict[str, list[tuple[Path, np.ndarray]]] = {}
        self.inertials: dict[str, tuple[float, np.ndarray]] = {}  # link: (mass, COM in its frame)
        for link in root.findall("link"):
            inertial = link.find("inertial")
            if inertial is not None and inertial.find("mass") is not None:
                mass = float(inertial.find("mass").get("value"))
                self.inertials[link.get("name")] = (mass, origin(inertial.find("origin"))[:3, 3])
            for v in link.findall("visual"):
                mesh = v.find("geometry/mesh")
                if mesh is None:
                    continue
                rel = mesh.get("filename").replace("package://", "")
                self.visuals.setdefault(link.get("name"), []).append(
                    (package_dir / rel, origin(v.find("origin")))
                )
        children = {j.child for j in self.joints.values()}
        self.root = next(j.parent for j in self.joints.values() if j.parent not in children)

    def placements(self, base: np.ndarray, angles: dict[str, float]) -> dict[str, np.ndarray]:
        """World placement (4x4) of every link for a root placement and joint angles."""
        out = {self.root: np.asarray(base, dtype=float)}
        pending = list(self.joints.values())
        while pending:
            rest = []
            for j in pending:
                if j.parent not in out:
                    rest.append(j)
                    continue
                T = out[j.parent] @ j.origin
                if j.kind == "revolute":
                    M = np.eye(4)
                    M[:3, :3] = axis_angle(j.axis, angles[j.name])
                    T = T @ M
                elif j.kind != "fixed":
                    raise ValueError(f"joint type {j.kind} not handled")
                out[j.child] = T
            if len(rest) == len(pending):
                raise ValueError("disconnected URDF")
            pending = rest
        return out
