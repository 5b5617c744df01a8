"""The whole pipeline: scene -> object -> contacts -> grasp -> posture -> hand.

This is the one module that knows every stage; the CLI and the Python API's
:func:`solve` both go through it.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handpose.core.contacts import ContactSet, project_contacts
from handpose.core.grasp import Grasp, build_grasp
from handpose.core.posture import FrictionDetails, PostureResult, evaluate_posture, optimal_posture
from handpose.exceptions import ContactError, HandposeWarning, InputError, NumericalError
from handpose.geometry.objects import RigidObject, load_object
from handpose.inputs import (
    DEFAULT_MU,
    check_gravity,
    check_margin,
    check_min_normal,
    check_push,
    check_push_floor,
    check_response,
    check_surface,
    margins,
)
from handpose.io.scene import Scene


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
        check: the physics check (:func:`check`), or None when it was not run.
        timings: seconds spent in each stage (``load``, ``contacts``, ``grasp``,
            ``posture``, ``hand``, ``torques``, ``check``).
    """

    scene: Scene
    object: RigidObject
    contacts: ContactSet
    grasp: Grasp
    posture: PostureResult
    hand: Any = None
    check: Any = field(default=None, kw_only=True)
    timings: dict[str, float] = field(default_factory=dict, compare=False, kw_only=True)

    @property
    def realized(self) -> bool:
        """Whether the request was realized: a feasible posture, a hand that holds it, a check that holds.

        The hand only when one was asked for; the check's nominal case only when it was run.
        """
        held = self.check is None or self.check.case("nominal").held
        return self.posture.feasible and (self.hand is None or self.hand.holds) and held

    @property
    def reason(self) -> str | None:
        """Why the request was not realized, or None."""
        if not self.posture.feasible:
            f = self.posture.friction
            return f.reason if f is not None and f.reason else "no feasible posture"
        if self.hand is not None and not self.hand.holds:
            return str(self.hand.reason)
        if self.check is not None and not self.check.case("nominal").held:
            return "the simulated grasp does not hold: " + "; ".join(self.check.case("nominal").reasons)
        return None

    def to_dict(self) -> dict[str, Any]:
        """Return the result as the JSON document of schema 3 (docs/json.md)."""
        from handpose.io.report import to_dict

        return to_dict(self)

    def _repr_html_(self) -> str:
        """The 3-D page inline, for Jupyter: the self-contained page in an iframe."""
        import html

        from handpose.io.viewer import scene_html

        page, _ = scene_html(self)
        return f'<iframe srcdoc="{html.escape(page)}" style="width:100%;height:560px;border:0"></iframe>'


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
    if scene.object is None:
        raise InputError("no object given: pass --object NAME|PATH or set 'object' in the scene")
    check_scene(scene)
    t = time.perf_counter()
    obj = load_object(
        scene.object, scale=scene.scale, mass=scene.mass, density=scene.density, surface=scene.surface
    )
    return solve_object(obj, scene, {"load": time.perf_counter() - t})


def check_scene(scene: Scene) -> None:
    """Refuse a scene's bad values before anything is loaded.

    Raises:
        InputError, UnknownName: bad gravity, method, hand or margins.
    """
    check_gravity(scene.gravity)
    check_surface(scene.surface)
    if scene.method not in ("closed_form", "numeric"):
        raise InputError(f"unknown posture method '{scene.method}'; known: closed_form, numeric")
    check_hand(scene.hand)
    _check_margins(scene)


def solve_object(obj: RigidObject, scene: Scene, timings: dict[str, float] | None = None) -> Solution:
    """Run the pipeline from a loaded object (the scene's object fields are not read again).

    :func:`solve_contacts` (contacts, grasp, posture), then :func:`add_hand` (hand, torques).
    A HandposeWarning says when the stiffness response found no posture with the hand and
    the min_norm one was kept (``posture.friction.response`` names it).

    Args:
        obj: the object.
        scene: the rest of the request (contacts, posture, gravity, hand, friction).
        timings: seconds already spent (e.g. ``load``), extended here.
    """
    sol, fallback = _add_hand(solve_contacts(obj, scene, timings))
    if fallback is not None:
        warnings.warn(fallback, HandposeWarning, stacklevel=3)
    return sol


def solve_contacts(obj: RigidObject, scene: Scene, timings: dict[str, float] | None = None) -> Solution:
    """The pipeline up to the posture: contacts projected, grasp, posture and forces; no hand yet.

    The posture does not depend on the hand (its stiffness and torque limits enter in
    :func:`add_hand`), so a planner can rank postures first and put the hand on the best.

    Args:
        obj: the object.
        scene: the rest of the request (contacts, posture, gravity, friction).
        timings: seconds already spent (e.g. ``load``), extended here.

    Raises:
        ContactError: no contacts given and the object has none, or unusable contacts.
    """
    timings = dict(timings or {})
    g = check_gravity(scene.gravity)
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
    return Solution(scene, obj, contacts, grasp, posture, None, timings=timings)


def add_hand(sol: Solution) -> Solution:
    """The solution with the scene's hand on it: IK, joint torques, the torque-limited posture.

    Without a hand (or a feasible posture) the solution is returned as it is.
    :func:`solve_object` is ``add_hand(solve_contacts(...))`` (and warns of a fallback to
    the min_norm response, see :func:`_hold`).
    """
    return _add_hand(sol)[0]


def _add_hand(sol: Solution) -> tuple[Solution, str | None]:
    """:func:`add_hand`, and why the stiffness response was given up for min_norm (or None)."""
    hand_spec = check_hand(sol.scene.hand)
    if hand_spec is None or not sol.posture.feasible or sol.hand is not None:
        return sol, None
    from handpose.hand.ik import solve_hand
    from handpose.hand.model import load_hand

    timings = dict(sol.timings)
    posture = sol.posture
    t = time.perf_counter()
    hand = solve_hand(load_hand(hand_spec), sol.object, sol.contacts, _array(posture.object_pose))
    timings["hand"] = time.perf_counter() - t
    fallback = None
    if hand.ok:
        t = time.perf_counter()
        posture, hand, fallback = _hold(posture, hand, sol.scene, check_gravity(sol.scene.gravity))
        timings["torques"] = time.perf_counter() - t
    return dataclasses.replace(sol, posture=posture, hand=hand, timings=timings), fallback


_BUG = "this is a bug in handpose, please report it with the input"


def _array(value: np.ndarray | None) -> np.ndarray:
    """A feasible posture's array (present by construction)."""
    if value is None:
        raise NumericalError(
            "numerical failure: a feasible posture without its values; this is a bug in handpose"
        )
    return np.asarray(value)


def _friction(posture: PostureResult) -> FrictionDetails:
    """A friction posture's details (present by construction)."""
    if posture.friction is None:
        raise NumericalError(
            "numerical failure: a friction posture without its details; this is a bug in handpose"
        )
    return posture.friction


def _hold(posture: PostureResult, hand: Any, scene: Scene, g: float) -> tuple[PostureResult, Any, str | None]:
    """The joint torques holding the planned forces; the posture again with the hand's torques and stiffness.

    Stages: the friction optimum (no torque limits, the minimum-norm response to pushes)
    places the object; the IK puts the hand on it; the torques follow. With pushes (and the
    ``stiffness`` response, the default with a hand) or when a joint is over its limit at
    rest or under a push, the posture search runs again with the hand's stiffness weighting
    the response to the pushes and the torque limits as constraints in every state, the
    hand kept rigid with the object (its configuration relative to the object does not
    depend on the posture: the wrist is free), and the hand is turned with the object to
    the new posture. When that search finds nothing, the first posture (its response
    ``min_norm``) is kept and judged; the third value then says why, when the stiffness
    response was asked for (None otherwise).
    """
    from handpose.friction.result import friction_result
    from handpose.hand.torques import torque_map
    from handpose.tolerances import tol

    grasp = _grasp_of(posture)
    tm = torque_map(hand, grasp.contacts)
    tau = tm.torques(_array(posture.push_direction), g, _array(posture.forces))
    fr = posture.friction
    fallback = None
    over = _over_limits(posture, tm, g) if posture.feasible else False
    if fr is not None and posture.mode == "optimal" and posture.feasible:
        stiff = fr.push > 0 and planning_response(scene) == "stiffness"
        if stiff or (over and scene.torque_limits):
            better = friction_result(
                grasp,
                fr.mu,
                g,
                margin=fr.margin,
                min_normal=fr.min_normal,
                torques=tm if scene.torque_limits else None,
                starts=_array(posture.push_direction)[None],
                push=fr.push,
                stiffness=_hand_stiffness(grasp, tm) if stiff else None,
                push_floor=fr.push_floor,
            )
            if better.feasible:
                posture, hand = better, hand.moved(better.object_pose)
                tm = torque_map(hand, _grasp_of(posture).contacts)
                tau = tm.torques(_array(posture.push_direction), g, _array(posture.forces))
            elif stiff:
                why = better.friction.reason if better.friction is not None else None
                fallback = (
                    f"the stiffness response to the pushes found no posture ({why or 'none holds'}); "
                    "the posture planned with the min_norm response is kept and judged"
                )
    if posture.friction is not None and posture.feasible:
        posture = _with_hand_capacity(posture, tm, g)
    hand = hand.with_torques(dict(zip(tm.joints, tau.tolist())), tol.torque_slack)
    pushed = _pushed_torques(posture, tm, g)
    if hand.holds and pushed is not None:
        j, value, limit = pushed
        hand = dataclasses.replace(
            hand,
            torque_ok=False,
            reason=f"joint {j} would have to apply {value:.3g} N m under a push of "
            f"{_friction(posture).push:g} M g, "
            f"over its {limit:.3g} N m limit: the grasp needs more force than "
            "the hand can deliver",
        )
    return posture, hand, fallback


def _grasp_of(posture: PostureResult) -> Grasp:
    """A posture's grasp (present on every posture the pipeline builds)."""
    if posture.grasp is None:
        raise NumericalError(f"numerical failure: a posture without its grasp; {_BUG}")
    return posture.grasp


def _pushed_torques(posture: PostureResult, tm: Any, g: float) -> tuple[str, float, float] | None:
    """(joint, |torque| [N m], limit) of the joint furthest over its limit under a push, or None."""
    from handpose.tolerances import tol

    fr = posture.friction
    if fr is None or fr.push == 0 or not posture.feasible:
        return None
    u = _array(posture.push_direction)
    states = _disturbed_model(posture, tm, g).disturbed_forces(u, _array(posture.forces))
    tau = np.array([tm.torques(u, g, f) for f in states])
    ratio = np.abs(tau).max(axis=0) / tm.limits
    k = int(np.argmax(ratio))
    if ratio[k] <= 1 + tol.torque_slack:
        return None
    return tm.joints[k], float(np.abs(tau[:, k]).max()), float(tm.limits[k])


def _disturbed_model(posture: PostureResult, tm: Any, g: float) -> Any:
    """The posture's friction model with the hand's torque limits (and its response to pushes)."""
    from handpose.friction.model import FrictionModel

    fr = _friction(posture)
    grasp = _grasp_of(posture)
    stiffness = _hand_stiffness(grasp, tm) if fr.response == "stiffness" else None
    return FrictionModel(
        grasp,
        fr.mu,
        g,
        margin=fr.margin,
        min_normal=fr.min_normal,
        torques=tm,
        push=fr.push,
        stiffness=stiffness,
        push_floor=fr.push_floor,
    )


def _hand_stiffness(grasp: Grasp, tm: Any) -> np.ndarray:
    """(3n, 3n) the contacts' stiffness in the hand the check simulates [N/m], mesh axes.

    The joints' stiffness is the check's controller gain; a pad contact's is MuJoCo's for
    its ``solref`` time constant with the object's mass, ``M / (d_max t_c)^2``.
    """
    from handpose.hand.torques import contact_stiffness
    from handpose.sim.check import SimSettings

    s = SimSettings()
    pad = grasp.object.mass / (s.contact_dmax * s.contact_timeconst) ** 2
    return contact_stiffness(tm, s.joint_stiffness, pad)


def _over_limits(posture: PostureResult, tm: Any, g: float) -> bool:
    """Whether a joint is over its limit at rest or, with pushes, under any of them."""
    from handpose.tolerances import tol

    u = _array(posture.push_direction)
    states = [_array(posture.forces)]
    if posture.friction is not None and posture.friction.push > 0:
        states += list(_disturbed_model(posture, tm, g).disturbed_forces(u, states[0]))
    return any(bool((np.abs(tm.torques(u, g, f)) > tm.limits * (1 + tol.torque_slack)).any()) for f in states)


def _with_hand_capacity(posture: PostureResult, tm: Any, g: float) -> PostureResult:
    """The posture with its push capacity counting the hand's torque limits too."""
    model = _disturbed_model(posture, tm, g)
    capacity = model.push_capacity(_array(posture.push_direction), _array(posture.forces))
    friction = dataclasses.replace(_friction(posture), push_capacity=capacity)
    return dataclasses.replace(posture, friction=friction)


def _posture(grasp: Grasp, scene: Scene, g: float) -> PostureResult:
    given = (
        None if scene.posture is None else (math.radians(scene.posture[0]), math.radians(scene.posture[1]))
    )
    if scene.mu is not None:
        from handpose.friction.result import friction_result

        margin, min_normal, push = planning_margins(scene, grasp.weight(g))
        return friction_result(
            grasp,
            scene.mu,
            g,
            given,
            margin=margin,
            min_normal=min_normal,
            push=push,
            push_floor=planning_floor(scene),
        )
    if given is not None:
        return evaluate_posture(grasp, given[0], given[1], g)
    return optimal_posture(grasp, g, method=scene.method)


def _check_margins(scene: Scene) -> None:
    """Refuse bad margins early; warn when they cannot apply (no friction model)."""
    if scene.margin is not None:
        check_margin(scene.margin)
    if scene.min_normal is not None:
        check_min_normal(scene.min_normal)  # the upper bound, M g times a factor, once loaded
    if scene.push is not None:
        check_push(scene.push)
    check_push_floor(scene.push_floor)
    check_response(scene.response, scene.hand)
    planned = (scene.margin, scene.min_normal, scene.push, scene.push_floor)
    if scene.mu is None and any(v is not None for v in planned):
        warnings.warn(
            "margin, min_normal, push and push_floor plan friction grasps (--mu); the paper's push-or-pull "
            "model has no friction, so they are not used",
            HandposeWarning,
            stacklevel=3,
        )


def planning_margins(scene: Scene, weight: float) -> tuple[float, float, float]:
    """(S, FN [N], P [Mg]) a friction grasp is planned with: the scene's, else the defaults.

    The rule is :func:`handpose.inputs.margins`, which the model classes apply too.
    """
    return margins(scene.margin, scene.min_normal, weight, scene.push)


def planning_floor(scene: Scene) -> float:
    """The push floor delta a friction grasp is planned with: the scene's, else the default.

    The rule is :func:`handpose.inputs.check_push_floor`.
    """
    return check_push_floor(scene.push_floor)


def planning_response(scene: Scene) -> str:
    """How the forces answer a push: the scene's, else ``stiffness`` with a hand, ``min_norm`` without.

    The rule is :func:`handpose.inputs.check_response`.
    """
    return check_response(scene.response, scene.hand)


def check_hand(name: str | None) -> str | None:
    """Return the hand's name (checked to exist) or None for 'none'."""
    if name is None or name == "none":
        return None
    from handpose.hand.model import load_hand_spec

    load_hand_spec(name)  # raises UnknownName, naming the known hands
    return name


POINT_FINGER_RADIUS = 0.012  # [m] point fingers without a hand: the Allegro's tip size


def simulation_input(sol: Solution) -> Any:
    """The physics check's input (:class:`handpose.sim.grasp.SimGrasp`) for a solution.

    The object is simulated as the surface its contacts were planned on: its convex hull,
    or, for a non-convex object on its real surface, the convex pieces of its decomposition
    (:func:`handpose.geometry.decomposition.decompose`, cached per mesh), with the object's own mass
    properties either way.

    Raises:
        InputError: the solution holds nothing to check (no feasible posture, or a hand
            that cannot hold it).
    """
    from handpose.sim.grasp import SimGrasp, SimHand

    post, hand = sol.posture, sol.hand
    if not post.feasible or post.forces is None:
        raise InputError(f"nothing to check: {sol.reason}")
    if hand is not None and not hand.ok:
        raise InputError(f"nothing to check: the hand cannot hold it ({hand.reason})")
    pose = np.asarray(hand.object_pose if hand is not None else post.object_pose)
    R, t = pose[:3, :3], pose[:3, 3]
    n = len(sol.contacts)
    sim_hand = None
    if hand is not None:
        spec = hand.model.spec
        tips = {f.contact: f.frame for f in hand.fingertips}
        sim_hand = SimHand(
            urdf=spec.urdf,
            package_dir=spec.package_dir,
            base_pose=np.asarray(hand.base_pose),
            joints=dict(hand.joints),
            tip_links=tuple(tips[i] for i in range(n)),
            torque_limit=dict(spec.torque_limits),
            torques=None if hand.torques is None else dict(hand.torques),
        )
    # a frictionless (paper's) solution has no mu: it is simulated with the default one
    mu = np.asarray(post.friction.mu) if post.friction is not None else np.full(n, DEFAULT_MU)
    pieces = None
    if not sol.object.on_hull:
        from handpose.geometry.decomposition import decompose

        pieces = decompose(sol.object.mesh.vertices, sol.object.mesh.faces).pieces
    return SimGrasp(
        hull_vertices=np.asarray(sol.object.hull.vertices),
        hull_faces=np.asarray(sol.object.hull.faces),
        object_pose=pose,
        mass=float(sol.object.mass),
        com=np.asarray(sol.object.com),
        inertia=np.asarray(sol.object.inertia),
        gravity=float(post.gravity),
        contacts=np.asarray(sol.contacts.positions) @ R.T + t,
        normals=np.asarray(sol.contacts.normals) @ R.T,
        forces=np.asarray(post.forces) @ R.T,
        mu=mu,
        tip_radius=float(hand.tip_radius) if hand is not None else POINT_FINGER_RADIUS,
        hand=sim_hand,
        pieces=pieces,
    )


def check(sol: Solution, cases: Any = None) -> Solution:
    """Simulate a solved grasp in MuJoCo (the ``sim`` extra); return the solution with its check.

    The hand (or three point fingers pushing along the normals) holds the object with the
    planned forces: joint stiffness around the IK angles plus the feed-forward torques;
    the nominal case and perturbations (mu -20 %, mass +20 %, a 0.3 Mg push along each
    world axis) are run (:mod:`handpose.sim.check`).

    Args:
        sol: a solution with a feasible posture.
        cases: names of the cases to run (default all).

    Raises:
        InputError: MuJoCo is not installed, or the solution holds nothing to check.
    """
    from handpose.sim.check import run_check

    t = time.perf_counter()
    result = run_check(simulation_input(sol), cases)
    timings = {**sol.timings, "check": time.perf_counter() - t}
    return dataclasses.replace(sol, check=result, timings=timings)
