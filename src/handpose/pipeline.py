"""The whole pipeline: scene -> object -> contacts -> grasp -> posture -> hand.

This is the one module that knows every stage; the CLI and the Python API's
:func:`solve` both go through it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from .contacts import ContactSet, project_contacts
from .exceptions import ContactError, InputError
from .grasp import Grasp, build_grasp
from .objects import RigidObject, load_object
from .inputs import check_gravity
from .posture import PostureResult, evaluate_posture, optimal_posture
from .scene import Scene


@dataclass(frozen=True)
class Solution:
    """Everything a solve produced.

    Attributes:
        scene: the request.
        object: the object.
        contacts: the projected contacts.
        grasp: the grasp model.
        posture: the posture and its forces.
        hand: the hand configuration, or None when no hand was asked for.
        timings: seconds spent in each stage (``load``, ``contacts``, ``grasp``,
            ``posture``, ``hand``).
    """

    scene: Scene
    object: RigidObject
    contacts: ContactSet
    grasp: Grasp
    posture: PostureResult
    hand: Any = None
    timings: dict[str, float] = field(default_factory=dict, compare=False)

    @property
    def realized(self) -> bool:
        """Whether the request was realized (a feasible posture and, if asked, a hand)."""
        return self.posture.feasible and (self.hand is None or bool(self.hand.ok))

    @property
    def reason(self) -> str | None:
        """Why the request was not realized, or None."""
        if not self.posture.feasible:
            f = self.posture.friction
            return f.reason if f is not None and f.reason else "no feasible posture"
        if self.hand is not None and not self.hand.ok:
            return str(self.hand.reason)
        return None

    def to_dict(self) -> dict[str, Any]:
        """Return the result as the JSON document of schema 2 (see the README)."""
        from .report import to_dict

        return to_dict(self)


def solve(scene: Scene) -> Solution:
    """Run the pipeline on a scene.

    Args:
        scene: the request (object, contacts, posture, gravity, hand, friction).

    Returns:
        The solution. A valid request that cannot be realized (no feasible friction
        posture, hand cannot reach) is returned with ``realized == False`` and a reason.

    Raises:
        HandposeError: bad input (mesh, contacts, values, unknown names).
    """
    timings: dict[str, float] = {}
    if scene.object is None:
        raise InputError("no object given: pass --object NAME|PATH or set 'object' in the scene")
    g = check_gravity(scene.gravity)
    if scene.method not in ("closed_form", "numeric"):
        raise InputError(f"unknown posture method '{scene.method}'; known: closed_form, numeric")
    hand_spec = _hand_spec(scene.hand)

    t = time.perf_counter()
    obj = load_object(scene.object, scale=scene.scale, mass=scene.mass, density=scene.density)
    timings["load"] = time.perf_counter() - t

    points = scene.contacts if scene.contacts is not None else obj.default_contacts
    if points is None:
        raise ContactError(
            f"no contacts given and object '{obj.name}' has no default contacts: "
            "pass --contacts 'x,y,z;x,y,z;x,y,z'"
        )
    t = time.perf_counter()
    contacts = project_contacts(obj, points)
    timings["contacts"] = time.perf_counter() - t

    t = time.perf_counter()
    grasp = build_grasp(obj, contacts)
    timings["grasp"] = time.perf_counter() - t

    t = time.perf_counter()
    posture = _posture(grasp, scene, g)
    timings["posture"] = time.perf_counter() - t

    hand = None
    if hand_spec is not None and posture.feasible:
        from .hand import load_hand
        from .ik import solve_hand

        t = time.perf_counter()
        hand = solve_hand(load_hand(hand_spec), obj, contacts, posture.object_pose)
        timings["hand"] = time.perf_counter() - t
    return Solution(scene, obj, contacts, grasp, posture, hand, timings)


def _posture(grasp: Grasp, scene: Scene, g: float) -> PostureResult:
    given = None if scene.posture is None else tuple(math.radians(a) for a in scene.posture)
    if scene.mu is not None:
        from .friction import friction_result

        return friction_result(grasp, scene.mu, g, given, margin=scene.margin, min_normal=scene.min_normal)
    if given is not None:
        return evaluate_posture(grasp, given[0], given[1], g)
    return optimal_posture(grasp, g, method=scene.method)


def _hand_spec(name: str | None) -> str | None:
    """Return the hand's name (checked to exist) or None for 'none'."""
    if name is None or name == "none":
        return None
    from .hand import load_hand_spec

    load_hand_spec(name)  # raises UnknownName, naming the known hands
    return name
