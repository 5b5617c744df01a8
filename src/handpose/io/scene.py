"""Scene files: what to solve, as a TOML file the CLI flags can override.

A scene holds the same keys as ``handpose solve``'s flags::

    object = "box"                 # shipped name, object TOML or mesh path (relative to the scene)
    scale = 1.0                    # mesh units -> m
    mass = 0.3                     # [kg]   (or density = 1000.0 [kg/m^3])
    contacts = [[-0.03, 0, 0.02], [0.03, 0.02, 0.035], [0.03, -0.02, 0.03]]  # mesh frame [m]
    posture = [20.0, 45.0]         # paper's (phi, theta) [deg]: evaluate there, don't optimize
    gravity = 9.81                 # [m/s^2]
    hand = "allegro_right"         # or "none"
    surface = "mesh"               # fingers on the real surface, or "hull" (the paper's convex model)
    mu = 0.5                       # friction coefficient, or one per contact: [0.5, 0.5, 0.8]
    push = 0.3                     # [Mg] pushes along the world axes to hold (friction model)
    push_floor = 0.0               # under a push every f_n >= push_floor M g / n (friction model)
    response = "stiffness"         # or "min_norm": how the forces answer a push
    method = "closed_form"         # or "numeric" (frictionless model only)
    title = "Box in an Allegro hand"
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from handpose._io import read_toml
from handpose.exceptions import InputError
from handpose.geometry.objects import MESH_SUFFIXES
from handpose.inputs import (
    DEFAULT_GRAVITY,
    DEFAULT_HAND,
    DEFAULT_METHOD,
    DEFAULT_SURFACE,
    DEFAULT_TORQUE_LIMITS,
    check_surface,
    parse_mu,
    parse_points,
    parse_posture,
)


@dataclass(frozen=True)
class Scene:
    """A solve request.

    Attributes:
        object: shipped object name, object TOML or mesh path.
        scale: mesh units -> m, or None for the object's own (default 1).
        mass: [kg] or None.
        density: [kg/m^3] or None.
        contacts: (n, 3) contacts in the mesh frame after scaling [m], or None for the
            object's default contacts.
        posture: the paper's (phi, theta) in degrees to evaluate at, or None to optimize.
        gravity: [m/s^2].
        hand: hand name, or ``"none"``.
        mu: friction coefficient (a float or one per contact), or None for the paper's
            frictionless model.
        margin: friction safety factor S >= 1 of the friction model (``|f_t| <= mu f_n / S``),
            or None for the default (``inputs.DEFAULT_MARGIN``).
        min_normal: smallest normal force of every contact in the friction model [N], or
            None for the default (``inputs.DEFAULT_MIN_NORMAL_WEIGHTS`` object weights).
        push: P [Mg]: friction grasps also hold pushes of P M g at the COM along the six
            world axes, or None for the default (``inputs.DEFAULT_PUSH``); 0 turns them off.
        push_floor: delta: under each push every contact keeps ``f_n >= delta M g / n``,
            or None for the default (``inputs.DEFAULT_PUSH_FLOOR``).
        response: how the forces answer a push: ``"stiffness"`` (weighted by the hand's
            stiffness) or ``"min_norm"``, or None for the default
            (:func:`handpose.inputs.default_response`: stiffness with a hand).
        torque_limits: with a hand and friction, keep the joint torques within the hand's
            limits in the posture search (on by default).
        method: ``"closed_form"`` or ``"numeric"`` (frictionless model).
        title: a name for the scene, for summaries and pages.
        surface: what the fingers touch: ``"mesh"`` (the object's real surface, default)
            or ``"hull"`` (its convex hull, the paper's model).
    """

    object: str | None = None
    scale: float | None = None
    mass: float | None = None
    density: float | None = None
    contacts: np.ndarray | None = None
    posture: tuple[float, float] | None = None
    gravity: float = DEFAULT_GRAVITY
    hand: str = DEFAULT_HAND
    mu: float | tuple[float, ...] | None = None
    margin: float | None = None
    min_normal: float | None = None
    push: float | None = None
    push_floor: float | None = None
    response: str | None = None
    torque_limits: bool = DEFAULT_TORQUE_LIMITS
    method: str = DEFAULT_METHOD
    title: str | None = None
    surface: str = DEFAULT_SURFACE

    def override(self, **changes: Any) -> Scene:
        """Return a copy with the given fields replaced; ``None`` values are ignored.

        ``mass`` and ``density`` exclude each other: setting one clears the other.
        """
        changes = {k: v for k, v in changes.items() if v is not None}
        if "mass" in changes and "density" in changes:
            raise InputError("give either mass or density, not both")
        if "mass" in changes:
            changes["density"] = None
        elif "density" in changes:
            changes["mass"] = None
        return replace(self, **changes)


KEYS = tuple(f.name for f in fields(Scene))


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"scene key '{key}' must be a number, got {value!r}")
    return float(value)


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene TOML. Relative object paths are taken from the scene's folder.

    Raises:
        InputError: unreadable file, invalid TOML, an unknown key or a malformed value.
    """
    p = Path(path)
    if p.suffix.lower() in MESH_SUFFIXES:
        raise InputError(f"'{p}' is a mesh, not a scene file: pass it as --object {p}")
    data = read_toml(p)
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise InputError(f"unknown key '{unknown[0]}' in scene '{p}'; known: {', '.join(KEYS)}")
    values: dict[str, Any] = {}
    if "object" in data:
        obj = data["object"]
        if not isinstance(obj, str) or not obj:
            raise InputError(f"scene key 'object' must be a name or a path, got {obj!r}")
        candidate = p.parent / obj
        looks_like_path = "/" in obj or os.sep in obj or Path(obj).suffix != ""
        values["object"] = str(candidate) if looks_like_path else obj
    for key in ("scale", "mass", "density", "gravity", "margin", "min_normal", "push", "push_floor"):
        if key in data:
            values[key] = _number(key, data[key])
    if "contacts" in data:
        values["contacts"] = parse_points(data["contacts"], f"contacts in '{p.name}'")
    if "posture" in data:
        values["posture"] = parse_posture(data["posture"])
    if "mu" in data:
        values["mu"] = parse_mu(data["mu"])
    if "torque_limits" in data:
        if not isinstance(data["torque_limits"], bool):
            raise InputError(
                f"scene key 'torque_limits' must be true or false, got {data['torque_limits']!r}"
            )
        values["torque_limits"] = data["torque_limits"]
    if "surface" in data:
        try:
            values["surface"] = check_surface(data["surface"])
        except InputError as err:
            raise InputError(f"scene key 'surface': {err}") from err
    for key in ("hand", "method", "title", "response"):
        if key in data:
            if not isinstance(data[key], str):
                raise InputError(f"scene key '{key}' must be a string, got {data[key]!r}")
            values[key] = data[key]
    if values.get("mass") is not None and values.get("density") is not None:
        raise InputError(f"scene '{p}' gives both mass and density: keep one")
    if "title" not in values:
        values["title"] = p.stem
    return Scene(**values)
