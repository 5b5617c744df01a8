"""Results as the JSON document (schema 3) and as a short readable summary."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from handpose._util import mu_text
from handpose.core.posture import PostureResult
from handpose.exceptions import NumericalError
from handpose.hand.ik import HandResult
from handpose.io.types import PlanLike, SolutionLike
from handpose.sim.results import CaseResult, CheckResult

SCHEMA_VERSION = 3  # 3: friction grasps hold pushes (posture.push, response, push_capacity; worst_usage)
UNITS = {"length": "m", "mass": "kg", "force": "N", "angle": "rad"}


def _list(a: Any) -> Any:
    return (np.asarray(a, dtype=float) + 0.0).tolist()  # + 0.0 turns -0.0 into 0.0


def _opt(x: float | None) -> float | None:
    return None if x is None else float(x)


def _capacity(p: float | None) -> str:
    return "any push" if p is None else f"{p:.3g} M g"


def _opt_list(a: Any) -> Any:
    return None if a is None else _list(a)


def to_dict(sol: SolutionLike) -> dict[str, Any]:
    """Return the solution as the schema-3 JSON document (plain Python types)."""
    from handpose._version import __version__

    obj, contacts, post = sol.object, sol.contacts, sol.posture
    gaps = contacts.surface_distances
    posture: dict[str, Any] = {
        "mode": post.mode,
        "model": post.model,
        "method": post.method,
        "feasible": bool(post.feasible),
        "gravity_direction": _opt_list(post.gravity_direction),
        "phi": _opt(post.phi),
        "theta": _opt(post.theta),
        "rotation": _opt_list(post.rotation),
        "cost": _opt(post.cost),
        "cost_as_loaded": _opt(post.cost_as_loaded),
        "contact_centroid": _list(contacts.centroid),
        "rotational_stiffness": _opt(post.rotational_stiffness),
        "note": post.note,
    }
    if post.friction is not None:
        fr = post.friction
        posture.update(
            {
                "mu": _list(fr.mu),
                "margin": float(fr.margin),
                "min_normal": float(fr.min_normal),
                "push": float(fr.push),
                "push_floor": float(fr.push_floor),
                "response": fr.response,
                "push_capacity": _opt(fr.push_capacity),
                "torque_limited": bool(fr.torque_limited),
                "frictionless_cost": float(fr.frictionless_cost),
                "frictionless_gravity_direction": _list(-np.asarray(fr.frictionless_direction)),
                "angle_to_frictionless": _opt(fr.angle_to_frictionless),
                "feasible_fraction": float(fr.feasible_fraction),
                "reason": fr.reason,
            }
        )
    return {
        "schema_version": SCHEMA_VERSION,
        "handpose_version": __version__,
        "title": sol.scene.title or obj.name,
        "units": dict(UNITS),
        "gravity": float(post.gravity),
        "object": object_dict(obj),
        "contacts": [
            {
                "requested": _list(contacts.requested[k]),
                "position": _list(contacts.positions[k]),
                "normal": _list(contacts.normals[k]),
                "projection_distance": float(contacts.distances[k]),
                "surface": contacts.surface,
                "surface_distance": 0.0 if gaps is None else float(gaps[k]),  # None: on the mesh
                "frame": _list(contacts.frames[k]),
            }
            for k in range(len(contacts))
        ],
        "posture": posture,
        "forces": _force_entries(post, len(contacts)),
        "hand": None if sol.hand is None else hand_dict(sol.hand),
        "check": None if sol.check is None else check_dict(sol.check),
        "realized": sol.realized,
        "reason": sol.reason,
    }


def _force_entries(post: PostureResult, n: int) -> list[dict[str, Any]]:
    """The JSON ``forces``: each contact's force in the three frames (none if infeasible)."""
    in_contact, in_object, rotation = post.contact_forces, post.forces, post.rotation
    if not post.feasible or in_contact is None or in_object is None or rotation is None:
        return []
    world = np.asarray(in_object) @ np.asarray(rotation).T
    entries = []
    for k in range(n):
        entry: dict[str, Any] = {
            "contact_frame": _list(in_contact[k]),
            "object_frame": _list(in_object[k]),
            "world_frame": _list(world[k]),
            "magnitude": float(np.linalg.norm(in_object[k])),
        }
        fr = post.friction
        if fr is not None:
            normal, usage, worst = fr.normal_forces, fr.friction_usage, fr.worst_usage
            if normal is None or usage is None or worst is None:
                raise NumericalError("a feasible friction posture came without its normal forces")
            entry["normal_force"] = float(normal[k])
            entry["friction_usage"] = float(usage[k])
            entry["worst_usage"] = float(worst[k])
        entries.append(entry)
    return entries


def hand_dict(hand: HandResult) -> dict[str, Any]:
    """The JSON ``hand``: the configuration, its fingertips, clearances and joint torques."""
    return {
        "name": hand.name,
        "ok": hand.ok,
        "reason": hand.reason,
        "tip_radius": hand.tip_radius,
        "base_pose": np.asarray(hand.base_pose).tolist(),
        "object_pose": np.asarray(hand.object_pose).tolist(),
        "joints": dict(hand.joints),
        "fingertips": [
            {
                "finger": f.finger,
                "frame": f.frame,
                "contact": f.contact,
                "error": f.error,
                "pad_angle": f.pad_angle,
            }
            for f in hand.fingertips
        ],
        "min_clearance": hand.min_clearance,
        "finger_clearance": hand.finger_clearance,
        "pregrasp": hand.pregrasp,
        "iterations": hand.iterations,
        "torques": None if hand.torques is None else dict(hand.torques),
        "torque_limit": hand.torque_limits,
        "torque_ok": hand.torque_ok,
    }


def object_dict(obj: Any) -> dict[str, Any]:
    """The JSON ``object``: its source, mass properties and hull (arrays: it rebuilds the object)."""
    return {
        "name": obj.name,
        "source": obj.source,
        "scale": obj.scale,
        "mass": obj.mass,
        "density": obj.density,
        "mass_source": obj.mass_source,
        "mass_from": obj.mass_from,
        "volume": obj.volume,
        "size": obj.size,
        "com": _list(obj.com),
        "inertia": _list(obj.inertia),
        "convex": obj.convex,
        "watertight": obj.watertight,
        "surface": obj.surface,
        "hull": {
            "vertices": _list(obj.hull.vertices),
            "faces": np.asarray(obj.hull.faces, dtype=int).tolist(),
        },
    }


GRASP_KEYS = ("contacts", "posture", "forces", "hand", "check")  # a plan's grasp: as a solve's


def plan_dict(plan: PlanLike) -> dict[str, Any]:
    """The plan as the schema-3 JSON document of kind ``plan`` (plain Python types)."""
    from handpose._version import __version__

    grasps = []
    for rank, sol in enumerate(plan.grasps, 1):
        doc = to_dict(sol)
        grasps.append({"rank": rank, **{k: doc[k] for k in GRASP_KEYS}, "realized": doc["realized"]})
    return {
        "schema_version": SCHEMA_VERSION,
        "handpose_version": __version__,
        "kind": "plan",
        "title": plan.scene.title or plan.object.name,
        "units": dict(UNITS),
        "gravity": float(plan.scene.gravity),
        "object": object_dict(plan.object),
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in plan.settings.items()},
        "stages": dict(plan.stages),
        "notes": list(plan.notes),
        "grasps": grasps,
        "realized": plan.realized,
        "reason": plan.reason,
    }


def plan_json(plan: PlanLike) -> str:
    """The plan's JSON text (no NaN or infinity)."""
    try:
        return dumps(plan_dict(plan)) + "\n"
    except ValueError as err:
        raise NumericalError(f"numerical failure: the JSON would hold a non-finite value ({err})") from err


def plan_summary(plan: PlanLike) -> str:
    """A ranked table of the plan's grasps, for people."""
    obj = plan.object
    st = plan.settings
    lines = [f"handpose plan - {plan.scene.title or obj.name}"]
    lines.append(
        f"object    {obj.name}: {obj.mass:.4g} kg, {obj.size * 100:.3g} cm across; hand {st['hand']}, "
        f"mu {mu_text(st['mu'])}, margin {st['margin']:g}, squeeze {st['min_normal']:.3g} N, "
        f"pushes {st['push']:g} M g"
    )
    s = plan.stages
    asked = "" if s["sampled"] == st["candidates"] else f" of {st['candidates']} asked for"
    lines.append(
        f"stages    sampled {s['sampled']}{asked}, feasible {s['feasible']}, exact {s['exact']}"
        + (f", reachable {s['reachable']}, torque ok {s['torque_ok']}" if s["reachable"] is not None else "")
        + (f", checked {s['checked']}, held {s['held']}" if s["checked"] else "")
    )
    lines.extend(f"note      {note}" for note in plan.notes)
    if plan.grasps:
        lines.append(
            "rank   V [N^2]   phi [deg] theta [deg]  fingers on contacts 1-3         usage  hand   check"
        )
    for rank, sol in enumerate(plan.grasps, 1):
        post, hand = sol.posture, sol.hand
        if hand is not None:
            by_contact = {f.contact: f.finger for f in hand.fingertips}
            fingers = ", ".join(by_contact.get(i, "-") for i in range(len(sol.contacts)))
            hand_text = "ok" if hand.holds else "FAIL"
        else:
            fingers, hand_text = "point fingers", "-"
        fr = post.friction
        usage = (
            float(np.max(fr.friction_usage)) if fr is not None and fr.friction_usage is not None else math.nan
        )
        phi = math.degrees(post.phi) if post.phi is not None else math.nan
        theta = math.degrees(post.theta) if post.theta is not None else math.nan
        check = "-" if sol.check is None else f"{sum(c.held for c in sol.check.cases)}/{len(sol.check.cases)}"
        lines.append(
            f"{rank:>4} {post.cost:9.4g}  {phi:9.2f} {theta:11.2f}  "
            f"{fingers:<30} {usage:5.2f}  {hand_text:<5}  {check}"
        )
    if not plan.realized:
        lines.append(f"NOT REALIZED: {plan.reason}")
    return "\n".join(lines) + "\n"


def to_json(sol: SolutionLike) -> str:
    """Return the schema-3 JSON text (no NaN or infinity: absent values are null).

    Raises:
        NumericalError: a value is not finite (a bug; the results refuse them already).
    """
    try:
        return dumps(to_dict(sol)) + "\n"
    except ValueError as err:  # json refuses NaN and infinity (allow_nan=False)
        raise NumericalError(f"numerical failure: the JSON would hold a non-finite value ({err})") from err


def dumps(value: Any, indent: int = 2, _level: int = 0) -> str:
    """Return JSON text with objects indented and numeric arrays kept on one line."""
    pad = " " * (indent * (_level + 1))
    end = " " * (indent * _level)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{pad}{json.dumps(str(k))}: {dumps(v, indent, _level + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + end + "}"
    if isinstance(value, list) and not _numeric(value):
        if not value:
            return "[]"
        items = [f"{pad}{dumps(v, indent, _level + 1)}" for v in value]
        return "[\n" + ",\n".join(items) + "\n" + end + "]"
    return json.dumps(value, allow_nan=False, separators=(", ", ": "))


def _numeric(value: list[Any]) -> bool:
    return all(
        isinstance(v, (int, float)) and not isinstance(v, bool) or isinstance(v, list) and _numeric(v)
        for v in value
    )


def _vec(v: Any, fmt: str = "{:+.4f}") -> str:
    return "(" + ", ".join(fmt.format(x) for x in np.asarray(v, dtype=float)) + ")"


def summary(sol: SolutionLike) -> str:
    """Return a short readable summary of a solution."""
    obj, contacts, post = sol.object, sol.contacts, sol.posture
    lines = []
    lines.append(f"handpose - {sol.scene.title or obj.name}")
    lines.append(
        f"object    {obj.name}: {obj.mass:.4g} kg ({obj.mass_source}"
        + (f" {obj.density:.4g} kg/m^3" if obj.mass_source != "mass" else "")
        + f"), {obj.size * 100:.3g} cm across, COM {_vec(obj.com * 1000, '{:+.2f}')} mm"
    )
    lines.append(
        f"contacts  {len(contacts)}, moved onto the surface by at most "
        f"{contacts.distances.max() * 1000:.3f} mm; centroid {_vec(contacts.centroid * 1000, '{:+.2f}')} mm"
    )
    how = "optimal" if post.mode == "optimal" else "given"
    method = post.method.replace("_", " ")
    if post.gravity_direction is None or post.phi is None or post.theta is None:
        lines.append(f"posture   none ({post.model}, {method}): no posture can hold the object")
    else:
        lines.append(
            f"posture   {how} ({post.model}, {method}): phi {math.degrees(post.phi):.3f} deg, "
            f"theta {math.degrees(post.theta):.3f} deg; gravity in the mesh frame "
            f"{_vec(post.gravity_direction)}"
        )
    if post.feasible and post.cost is not None:
        rel = (post.cost / post.cost_as_loaded - 1) * 100 if post.cost_as_loaded else float("nan")
        loaded = (
            f"{post.cost_as_loaded:.6g} N^2"
            if post.cost_as_loaded is not None and math.isfinite(post.cost_as_loaded)
            else "infeasible"
        )
        extra = f", {rel:+.1f} %" if math.isfinite(rel) else ""
        lines.append(f"cost      V = {post.cost:.6g} N^2 (as loaded {loaded}{extra})")
    if post.friction is not None:
        fr = post.friction
        if post.feasible:
            angle = (
                math.degrees(fr.angle_to_frictionless) if fr.angle_to_frictionless is not None else math.nan
            )
            ratio = post.cost / fr.frictionless_cost if post.cost is not None else math.nan
            lines.append(
                f"friction  mu {mu_text(fr.mu)}, margin {fr.margin:g}, squeeze {fr.min_normal:g} N, "
                f"pushes {fr.push:g} M g, {fr.response} response (holds up to {_capacity(fr.push_capacity)})"
                + (", within the joint torque limits" if fr.torque_limited else "")
                + ": V / paper's (Mg)^2/n = "
                f"{ratio:.4f}; {angle:.2f} deg from the paper's posture; "
                f"feasible on {fr.feasible_fraction * 100:.3g} % of directions"
            )
        else:
            lines.append(f"friction  mu {mu_text(fr.mu)}: no feasible posture")
    stiffness = post.rotational_stiffness
    if stiffness is not None:
        if stiffness < 0:
            verdict = "the planned forces alone would tip it; the fingers' stiffness must hold it"
        elif stiffness == 0:
            verdict = "stable but for a free turn about the vertical"
        else:
            verdict = "stable under the planned forces"
        lines.append(f"stability smallest rotational stiffness {stiffness:+.4g} N m/rad: {verdict}")
    if post.note:
        lines.append(f"note      {post.note}")
    if post.feasible and post.forces is not None and post.contact_forces is not None:
        friction = post.friction
        head = "forces [N] on the object   contact frame (X, Y, Z=normal)    mesh axes                    |f|"
        lines.append(head + ("       f_n  usage" if friction is not None else ""))
        for k in range(len(contacts)):
            extra = ""
            if (
                friction is not None
                and friction.normal_forces is not None
                and friction.friction_usage is not None
            ):
                extra = f"  {friction.normal_forces[k]:8.4f}  {friction.friction_usage[k]:5.3f}"
            lines.append(
                f"  {k + 1:<24} {_vec(post.contact_forces[k])}  {_vec(post.forces[k])}  "
                f"{np.linalg.norm(post.forces[k]):.4f}{extra}"
            )
    if sol.hand is not None:
        lines.extend(sol.hand.summary_lines())
    if sol.check is not None:
        lines.extend(check_summary_lines(sol.check))
    if not sol.realized:
        lines.append(f"NOT REALIZED: {sol.reason}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- physics check


def _num(x: Any) -> float | None:
    """A float for JSON, None for None, NaN or inf."""
    if x is None or not math.isfinite(float(x)):
        return None
    return float(x)


def _rows(a: Any) -> list[list[float | None]]:
    return [[_num(x) for x in row] for row in np.asarray(a, dtype=float)]


def case_dict(c: CaseResult) -> dict[str, Any]:
    """One simulated case as JSON-able plain types (None for non-finite numbers; no trajectory)."""
    return {
        "name": c.name,
        "held": bool(c.held),
        "reasons": list(c.reasons),
        "drift_mm": _num(c.drift_mm),
        "drift_deg": _num(c.drift_deg),
        "creep_mm_s": _num(c.creep_mm_s),
        "max_torque_ratio": _num(c.max_torque_ratio),
        "lost_contacts": [int(i) for i in c.lost_contacts],
        "other_contacts": list(c.other_contacts),
        "forces": _rows(c.forces),
        "planned_forces": _rows(c.planned_forces),
        "force_error": _num(c.force_error),
        "min_normal_force": _num(c.min_normal_force),
        "sim_time": _num(c.sim_time),
        "warnings": list(c.warnings),
    }


def check_dict(result: CheckResult) -> dict[str, Any]:
    """The JSON ``check``: a physics check as plain types (None for non-finite numbers)."""
    return {
        "engine": result.engine,
        "version": result.version,
        "ok": bool(result.ok),
        "seconds": _num(result.seconds),
        "build_seconds": _num(result.build_seconds),
        "planned_torque_ratio": _num(result.planned_torque_ratio),
        "torques": {k: _num(v) for k, v in result.torques.items()},
        "cases": [case_dict(c) for c in result.cases],
    }


def check_summary_lines(result: CheckResult) -> list[str]:
    """A physics check for people: the verdict, then one line per case."""
    lines = [f"check     {result.engine} {result.version}: {'holds' if result.ok else 'FAILS'}"]
    for c in result.cases:
        torque = "" if c.max_torque_ratio is None else f", torque {c.max_torque_ratio:.2f} x limit"
        head = "held" if c.held else "FAILED: " + "; ".join(c.reasons)
        lines.append(f"  {c.name:<9} {c.drift_mm:7.3f} mm {c.drift_deg:6.2f} deg{torque}: {head}")
    return lines
