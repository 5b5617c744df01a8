"""Choose the grasp: contact sets sampled on the surface, ranked by their friction optimum.

``plan`` answers "how should this object be held" from a mesh alone. Stages:

1. **Sample** contact sets the hand could make, on the surface the object's ``surface``
   model touches (the real mesh, or the hull). With a hand: the thumb on a point drawn
   uniformly over that surface's area, the two fingers opposite it (antipodal style: the exit
   point of a ray from the thumb along its inward normal, tilted within the friction cone;
   on the real mesh, where the ray leaves the object, across a gap when the near exit is
   closer than the hand closes), on the real mesh only where a fingertip fits and rests,
   side by side along a random tangent, at a spacing the index and middle fingers can
   take; the thumb-to-fingers aperture and the spacing ranges come from the hand model
   (:func:`hand_reach`: its fingers' reachable opposing configurations), not from
   constants. Without a hand: the same opposition with a spacing relative to the object's
   size, and a share of fully random triples (point fingers need no opposition).
2. **Screen** every candidate at once: the least cost over a coarse set of postures, one
   batched cone program for all (:func:`handpose.friction.search.least_costs`); candidates that
   hold at no coarse posture are dropped.
3. **Exact** global posture optimization, best screened first, for every candidate whose
   screened cost is within ``EXACT_WITHIN`` of the best exact cost so far (the screen is
   an upper bound of each candidate's optimum, a few per cent above it).
4. **Refine around the best**: in rounds of ever smaller moves, the best exact candidates
   are perturbed locally, screened and optimized exactly too (candidates are spent where
   they pay).
5. **Realize**: each exactly ranked candidate is solved by the same pipeline as
   ``handpose solve`` of its contacts (posture, hand IK, joint torques, torque-limited
   posture), best first, until ``top`` of them hold with the planning margins (links,
   fingers, fingertip errors and pads kept a stated distance from each limit, see
   :meth:`handpose.hand.ik.HandResult.margin_reason`); with ``check``, each is simulated and
   those that do not hold are dropped.

Deterministic: the same input and seed give the same plan, byte for byte.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handpose._util import FRICTIONLESS_NOTE, frictionless, mu_text
from handpose.exceptions import InputError
from handpose.geometry.objects import RigidObject
from handpose.inputs import (
    DEFAULT_CANDIDATES,
    DEFAULT_MU,
    DEFAULT_SEED,
    DEFAULT_TOP,
    check_plan_counts,
    default_candidates,
)
from handpose.io.scene import Scene
from handpose.tolerances import tol

# its API, and three names re-exported from inputs.py
__all__ = [
    "DEFAULT_CANDIDATES",
    "DEFAULT_TOP",
    "Plan",
    "Reach",
    "default_candidates",
    "hand_reach",
    "plan",
    "rank",
]
COARSE_DIRECTIONS = 64  # postures of the screen
RANDOM_SHARE = 0.3  # fully random triples among the first samples ...
CLUSTER_SHARE = 0.2  # ... three fingers on one side (resting on them) ...; the rest oppose
LOCAL_SEEDS = 6  # best exact candidates refined locally ...
LOCAL_SHARE = 0.3  # ... with this share of the candidate budget ...
LOCAL_STEPS = (0.1, 0.04, 0.015)  # [object sizes] ... in rounds moving the contacts this far
LOCAL_EXACT = 1 / 64  # exact optimizations per round at most, a share of the candidates
EXACT_WITHIN = 1.2  # exact optimization for screened costs up to this x the best exact one
MAX_EXACT = 1 / 16  # exact optimizations of the first screen at most, a share of the candidates
MIN_EXACT = 24  # ... and at least this many
POINT_SPACING = (0.15, 0.6)  # [object sizes] finger spacing without a hand
REACH_SAMPLES = 4000  # finger configurations sampled to find a hand's reach
REACH_PERCENTILES = (2.0, 98.0)  # of the opposing configurations' apertures and spacings
SPACING_SLACK = 0.002  # [m] index and middle tips stay this much farther apart than touching
PROGRESS_EVERY = 0.25  # [s] between progress reports
EXIT_TIE = 1e-6  # [object sizes] ray crossings this close count as one (touching pieces)
PATCH = 0.25  # [tip radii] on the real surface, a pad rests on the surface this far around its contact ...
PATCH_ANGLE = math.radians(35.0)  # ... whose normals are within this of the contact's (not a rim or an edge)
COST_TIE = 1e-3  # grasps whose costs are within this share of each other: the larger push capacity first
# candidates per batched screen: memory is bounded by it, not by the candidate count (the
# default counts fit in one chunk, as one batch)
SCREEN_CHUNK = 1024
EXIT_BLOCK = 1 << 21  # ray-facet pairs per block of the sampler's ray casting (16 MB per array)


@dataclass(frozen=True)
class Reach:
    """What a hand's thumb and two fingers can span when they oppose each other.

    Attributes:
        aperture: (lo, hi) distance from the thumb's tip centre to the midpoint of the
            index and middle tip centres [m].
        spacing: (lo, hi) distance between the index and middle tip centres [m].
        tip_radius: fingertip radius [m].
    """

    aperture: tuple[float, float]
    spacing: tuple[float, float]
    tip_radius: float

    @property
    def width(self) -> tuple[float, float]:
        """(lo, hi) object widths between the thumb's and the fingers' contacts [m]."""
        return self.aperture[0] - 2 * self.tip_radius, self.aperture[1] - 2 * self.tip_radius


@functools.lru_cache(maxsize=8)
def _reach(path: Path) -> Reach:
    import pinocchio as pin

    from handpose.hand.model import load_hand

    hand = load_hand(path)
    model, data = hand.model, hand.model.createData()
    rng = np.random.default_rng(0)  # the hand's reach does not depend on the plan's seed
    joints = [j for f in ("thumb", "index", "middle") for j in hand.spec.fingers[f].joints]
    rows = [hand.idx_q[j] for j in joints]
    lo, hi = hand.lower[rows], hand.upper[rows]
    pad = hand.spec.pad_axis
    apertures, spacings = [], []
    q = hand.neutral()
    for _ in range(REACH_SAMPLES):
        q[rows] = rng.uniform(lo, hi)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        P, R = hand.grasp_tips(data)
        pads = R @ pad
        mid = 0.5 * (P[1] + P[2])
        v = mid - P[0]
        dist = float(np.linalg.norm(v))
        v /= dist
        # opposing: the thumb's pad faces the fingers' pads, and each faces the other side
        if min(-pads[0] @ pads[1], -pads[0] @ pads[2], pads[0] @ v, -pads[1] @ v, -pads[2] @ v) > 0.5:
            apertures.append(dist)
            spacings.append(float(np.linalg.norm(P[1] - P[2])))
    r = hand.spec.tip_radius
    a = np.percentile(apertures, REACH_PERCENTILES)
    s = np.percentile(spacings, REACH_PERCENTILES)
    return Reach((float(a[0]), float(a[1])), (max(float(s[0]), 2 * r + SPACING_SLACK), float(s[1])), r)


def hand_reach(name: str | Path) -> Reach:
    """The reach of a hand (cached): sampled opposing configurations of its fingers.

    Finger joint angles are drawn uniformly within their limits (a fixed seed); a
    configuration opposes when the thumb's pad faces the index and middle pads across the
    gap between them. The 2nd and 98th percentiles of those configurations' apertures and
    spacings are the ranges.
    """
    from handpose.hand.model import hand_path

    return _reach(hand_path(name))


@dataclass(frozen=True)
class Plan:
    """The best grasps of an object, ranked, and what each stage kept.

    Attributes:
        scene: the request (its contacts are not used).
        object: the object.
        settings: hand, mu, margin, min_normal, top, candidates (asked for), seed (as used).
        stages: how many candidates each stage kept: ``sampled``, ``feasible`` (hold at
            some screened posture), ``exact`` (optimized exactly), ``reachable`` (a valid
            hand configuration), ``torque_ok`` (within the torque limits), ``checked`` and
            ``held`` (the physics check). ``reachable`` and ``torque_ok`` are None without a
            hand: nothing was evaluated.
        grasps: the kept grasps, best (least cost) first, each a complete solution.
        reason: why no grasp survived, or None.
        timings: seconds per stage.
        screened: every screened contact set (n, 3, 3) (on the touched surface) with its screened
            cost (n,) [N^2] (inf: holds at no screened posture), for benchmarks and tools.
        notes: what the plan did otherwise than asked, in words (fewer candidates sampled
            than asked for, and why).
    """

    scene: Scene
    object: RigidObject
    settings: dict[str, Any]
    stages: dict[str, int | None]
    grasps: tuple[Any, ...]
    reason: str | None = None
    timings: dict[str, float] = field(default_factory=dict, compare=False)
    screened: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)
    notes: tuple[str, ...] = ()

    @property
    def realized(self) -> bool:
        """Whether at least one grasp survived."""
        return bool(self.grasps)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (schema 3, ``kind: "plan"``; see the README)."""
        from handpose.io.report import plan_dict

        return plan_dict(self)


class _Surface:
    """Area-uniform points on the touched surface (hull or real mesh) and ray exits through it."""

    def __init__(self, obj: RigidObject):
        self.on_hull = obj.on_hull
        self.size = obj.size
        if self.on_hull:
            hull = obj.hull
            self.vertices = np.asarray(hull.vertices)
            self.faces = np.asarray(hull.faces)
            self.normals = np.asarray(hull.face_normals)
            self.offsets = np.einsum("ij,ij->i", self.normals, self.vertices[self.faces[:, 0]])
            area = np.asarray(hull.area_faces)
        else:  # the real surface: its faces with an area, their outward normals
            import trimesh

            geometry = obj.mesh_geometry
            self.vertices, self.faces = geometry.vertices, geometry.faces
            self.normals = np.asarray(obj.touched_normals)
            tri = geometry.triangles
            area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
            self.mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        self.cdf = np.cumsum(area) / area.sum()

    def sample(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(points (k, 3), their facets' normals (k, 3)), uniform over the area."""
        f = np.minimum(np.searchsorted(self.cdf, rng.random(k)), len(self.faces) - 1)
        a, b = rng.random(k), rng.random(k)
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        tri = self.vertices[self.faces[f]]
        p = tri[:, 0] + a[:, None] * (tri[:, 1] - tri[:, 0]) + b[:, None] * (tri[:, 2] - tri[:, 0])
        return p, self.normals[f]

    def exit(self, p: np.ndarray, d: np.ndarray, least: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(exit points, their facets' normals) of rays p + t d (d unit) leaving the surface.

        On the real mesh the ray leaves the object where it leaves the material it started
        in (not the hull); of the places it leaves the object (across a hole or a gap it
        enters and leaves again) the first at least ``least`` [m] away, else the farthest.
        A ray that never leaves (an open mesh) gives NaN. On the hull, rays go in blocks of
        at most ``EXIT_BLOCK`` ray-facet pairs: memory is bounded by it, not by the number
        of rays (each ray's answer does not depend on the block).
        """
        if not self.on_hull:
            return self._exit_mesh(p, d, least)
        rows = max(1, EXIT_BLOCK // len(self.normals))
        j = np.empty(len(p), dtype=np.int64)
        tj = np.empty(len(p))
        for start in range(0, len(p), rows):
            block = slice(start, start + rows)
            rate = d[block] @ self.normals.T  # (rows, F)
            room = self.offsets[None] - p[block] @ self.normals.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(rate > tol.ray_exit, room / rate, np.inf)
            j[block] = np.argmin(t, axis=1)
            tj[block] = t[np.arange(len(t)), j[block]]
        return p + tj[:, None] * d, self.normals[j]

    def _exit_mesh(self, p: np.ndarray, d: np.ndarray, least: float) -> tuple[np.ndarray, np.ndarray]:
        """Ray exits through the real mesh, counting the closed pieces the ray is inside.

        The ray starts inside one piece (depth 1); each surface it crosses leaves a piece
        (its outward normal along the ray) or enters one; crossings within
        ``EXIT_TIE * size`` of each other count together (two pieces that touch), and the
        ray leaves the object where the depth reaches 0.
        """
        from trimesh.ray.ray_triangle import ray_triangle_id

        points, normals = np.full_like(p, np.nan), np.full_like(p, np.nan)
        tri, ray, where = ray_triangle_id(  # every hit (trimesh's intersectors merge coincident ones)
            self.mesh.triangles, p, d, triangles_normal=self.mesh.face_normals, tree=self.mesh.triangles_tree
        )
        if not len(ray):
            return points, normals
        step = np.where(np.einsum("ij,ij->i", self.normals[tri], d[ray]) > 0, -1, 1)
        # a ray through an edge or a vertex hits each face there: one crossing per direction
        key = np.column_stack([ray, step, np.round(where / (EXIT_TIE * self.size))])
        _, once = np.unique(key, axis=0, return_index=True)
        tri, ray, where, step = tri[once], ray[once], where[once], step[once]
        t = np.einsum("ij,ij->i", where - p[ray], d[ray])
        order = np.lexsort((t, ray))
        tie = EXIT_TIE * self.size
        for r in np.unique(ray):
            hits = order[ray[order] == r]
            hits = hits[t[hits] > 0]
            depth, k = 1, 0
            while k < len(hits):
                group = hits[(t[hits] >= t[hits[k]]) & (t[hits] <= t[hits[k]] + tie)]
                depth = depth + int(step[group].sum())
                if depth <= 0:  # out: an exit (the ray may enter again across a gap)
                    last = group[np.argmax(t[group])]
                    points[r], normals[r] = where[last], self.normals[tri[last]]
                    if t[last] >= least:
                        break
                    depth = 0
                k += len(group)
        return points, normals


def _tangent(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random unit vectors orthogonal to each row of n."""
    r = rng.normal(size=n.shape)
    r -= np.einsum("ij,ij->i", r, n)[:, None] * n
    return r / np.linalg.norm(r, axis=1, keepdims=True)


def _tilt(d: np.ndarray, angle: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Directions d tilted by the given angles towards random perpendicular directions."""
    t = _tangent(d, rng)
    out = d * np.cos(angle)[:, None] + t * np.sin(angle)[:, None]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass
class _Sampled:
    points: list[np.ndarray] = field(default_factory=list)
    too_small: int = 0
    too_large: int = 0
    widths: list[np.ndarray] = field(default_factory=list)  # of every opposed sample [m]


def _opposed(
    surface: _Surface,
    k: int,
    rng: np.random.Generator,
    reach: Reach | None,
    size: float,
    cone: float,
    out: _Sampled,
) -> None:
    """Thumb on the surface, two fingers side by side opposite it (see the module docstring)."""
    p, n = surface.sample(rng, k)
    d = _tilt(-n, cone * np.sqrt(rng.random(k)), rng)  # within the (planned) friction cone
    lo, hi = reach.width if reach is not None else (0.0, math.inf)
    q, nq = surface.exit(p - (1e-9 if surface.on_hull else 1e-6) * size * n, d, lo)
    width = np.linalg.norm(q - p, axis=1)
    if reach is not None:
        spacing = rng.uniform(*reach.spacing, size=k)
    else:
        spacing = rng.uniform(*POINT_SPACING, size=k) * size
    t = _tangent(np.where(np.isfinite(nq), nq, n), rng)
    out.widths.append(width[np.isfinite(width)])
    for i in range(k):
        if not math.isfinite(width[i]):  # the ray left through a hole of an open mesh
            continue
        if width[i] < lo:
            out.too_small += 1
            continue
        if width[i] > hi:
            out.too_large += 1
            continue
        half = 0.5 * spacing[i] * t[i]
        out.points.append(np.array([p[i], q[i] + half, q[i] - half]))


def _random(surface: _Surface, k: int, rng: np.random.Generator, out: _Sampled) -> None:
    """Three points uniform over the area (no structure: what a plain random search tries)."""
    p, _ = surface.sample(rng, 3 * k)
    out.points.extend(p.reshape(k, 3, 3))


def _clustered(
    surface: _Surface, k: int, rng: np.random.Generator, spread: tuple[float, float], out: _Sampled
) -> None:
    """Three fingers on one side, spread around a point (the object resting on them, a tray).

    The second and third contacts are moved from the first along tangents at least 60 deg
    apart, by distances within ``spread`` [m], then projected onto the hull.
    """
    p, n = surface.sample(rng, k)
    t1 = _tangent(n, rng)
    t2 = np.cross(n, t1)
    a = rng.uniform(math.pi / 3, math.pi, k)
    t3 = t1 * np.cos(a)[:, None] + t2 * np.sin(a)[:, None]
    d1, d2 = rng.uniform(*spread, size=k), rng.uniform(*spread, size=k)
    out.points.extend(np.stack([p, p + d1[:, None] * t1, p + d2[:, None] * t3], axis=1))


def _local(best: list[np.ndarray], k: int, rng: np.random.Generator, step: float) -> list[np.ndarray]:
    """The k perturbations of the best contact sets: each contact moved by ~step [m], then projected."""
    out = []
    for i in range(k):
        base = best[i % len(best)]
        out.append(base + rng.normal(scale=step / math.sqrt(3), size=base.shape))
    return out


def _size_reason(obj: RigidObject, reach: Reach, sampled: _Sampled, hand: str) -> str:
    """Why no sampled contact set fits the hand, naming the sizes measured."""
    lo, hi = reach.width
    widths = np.concatenate(sampled.widths) if sampled.widths else np.array([obj.size])
    fit = int(np.count_nonzero((widths >= lo) & (widths <= hi)))
    measured = (
        f"where the thumb would oppose the fingers it is {np.median(widths) * 1000:.3g} mm across "
        f"(the median of {len(widths)} sampled thumb positions; {fit} of them fit)"
    )
    if sampled.too_small >= sampled.too_large:
        return (
            f"the object is too small for hand '{hand}': {measured}, and the fingers close to no less than "
            f"{lo * 1000:.3g} mm between the pads (object {obj.size * 1000:.3g} mm in size)"
        )
    return (
        f"the object is too large for hand '{hand}': {measured}, and the fingers open to no more than "
        f"{hi * 1000:.3g} mm between the pads (object {obj.size * 1000:.3g} mm in size)"
    )


def plan(
    scene: Scene,
    top: int | None = None,
    candidates: int | None = None,
    seed: int | None = None,
    *,
    check: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
) -> Plan:
    """Find the best grasps of the scene's object: contacts, posture and hand configuration.

    Args:
        scene: the object, hand, friction (mu, default ``inputs.DEFAULT_MU``), margins and
            gravity; its contacts and posture are not used.
        top: how many grasps to return at most (None: ``inputs.DEFAULT_TOP``).
        candidates: contact sets to sample (the local refinement's included); None:
            ``inputs.default_candidates(hand)``.
        seed: the sampler's seed (same seed, same plan); None: ``inputs.DEFAULT_SEED``.
        check: simulate each returned grasp in MuJoCo and drop those that do not hold.
        progress: called as ``progress(stage, done, total)`` while it runs.

    Returns:
        The plan; ``grasps`` is empty (with a ``reason``) when no candidate survives.

    Raises:
        HandposeError: bad input (mesh, values, unknown hand); InputError for a bad top,
            candidates or seed.
    """
    from handpose.core.grasp import build_grasp
    from handpose.friction.directions import fibonacci_sphere
    from handpose.friction.model import FrictionModel
    from handpose.friction.search import least_costs, optimize_posture
    from handpose.geometry.objects import load_object
    from handpose.pipeline import (
        POINT_FINGER_RADIUS,
        check_scene,
        planning_margins,
        planning_response,
        solve_object,
    )
    from handpose.pipeline import check as run_check

    top, candidates, seed = check_plan_counts(
        DEFAULT_TOP if top is None else top,
        default_candidates(scene.hand) if candidates is None else candidates,
        DEFAULT_SEED if seed is None else seed,
    )
    if scene.object is None:
        raise InputError("no object given: pass --object NAME|PATH or set 'object' in the scene")
    scene = dataclasses.replace(
        scene, mu=DEFAULT_MU if scene.mu is None else scene.mu, contacts=None, posture=None
    )
    check_scene(scene)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    obj = load_object(
        scene.object, scale=scene.scale, mass=scene.mass, density=scene.density, surface=scene.surface
    )
    timings["load"] = time.perf_counter() - t0
    g = float(scene.gravity)
    margin, min_normal, push = planning_margins(scene, obj.mass * g)
    hand = None if scene.hand in (None, "none") else scene.hand
    settings = {
        "hand": "none" if hand is None else str(scene.hand),
        "mu": scene.mu,
        "margin": margin,
        "min_normal": min_normal,
        "push": push,
        "response": planning_response(scene),
        "top": top,
        "candidates": candidates,
        "seed": seed,
        "surface": obj.surface,
    }
    stages: dict[str, int | None] = dict.fromkeys(
        ("sampled", "feasible", "exact", "reachable", "torque_ok", "checked", "held"), 0
    )
    counts: dict[str, int] = dict.fromkeys(("sampled", "exact", "checked", "held"), 0)
    notes: list[str] = []
    shortfall: list[str] = []  # why fewer candidates than asked for were sampled
    reporter = _Progress(progress)
    rng = np.random.default_rng(seed)
    surface = _Surface(obj)
    reach = hand_reach(hand) if hand is not None else None
    tip = reach.tip_radius if reach is not None else POINT_FINGER_RADIUS
    fits = None if obj.on_hull else _TipFit(obj, tip)
    cone = math.atan(float(np.min(np.atleast_1d(scene.mu))) / margin)

    # 1. sample
    t = time.perf_counter()
    first = candidates - int(LOCAL_SHARE * candidates) if candidates > 2 * LOCAL_SEEDS else candidates
    sampled = _Sampled()
    spread = (
        (reach.spacing[0], reach.aperture[1]) if reach is not None else (np.array(POINT_SPACING) * obj.size)
    )
    _random(surface, int(RANDOM_SHARE * first), rng, sampled)
    _clustered(surface, int(CLUSTER_SHARE * first), rng, tuple(spread), sampled)
    attempts = 0
    while len(sampled.points) < first and attempts < 20:  # the aperture rejects some
        _opposed(surface, 2 * (first - len(sampled.points)), rng, reach, obj.size, cone, sampled)
        attempts += 1
    points = sampled.points[:first]
    timings["sample"] = time.perf_counter() - t
    if len(points) < first and reach is not None:
        shortfall.append(
            f"the fingers' span ({reach.width[0] * 1000:.3g} to {reach.width[1] * 1000:.3g} mm) fits too few "
            f"of the thumb positions tried ({sampled.too_small} too narrow, {sampled.too_large} too wide), so "
            f"{first - len(points)} of the first {first} were not drawn"
        )
    if not points:
        reason = _size_reason(obj, reach, sampled, settings["hand"]) if reach is not None else "no candidate"
        if hand is None:
            stages["reachable"] = stages["torque_ok"] = None
        notes.append(f"none of the {candidates} candidates was sampled: " + "; ".join(shortfall or [reason]))
        return Plan(scene, obj, settings, stages, (), reason, timings, notes=tuple(notes))

    # 2. screen (and 3. refine around the best)
    t = time.perf_counter()
    U = fibonacci_sphere(COARSE_DIRECTIONS)
    pool: list[Any] = []  # (screened cost, order, sampled points (3, 3), contacts on the hull (3, 3))

    def screen(batch: list[np.ndarray]) -> None:
        """Screen in chunks: a chunk's grasps and models are dropped once its costs are known."""
        for start in range(0, len(batch), SCREEN_CHUNK):
            chunk = batch[start : start + SCREEN_CHUNK]
            models, kept = [], []
            for p in chunk:
                grasp = _grasp(obj, p, build_grasp, fits)
                if grasp is None:
                    continue
                kept.append((p, np.asarray(grasp.contacts.positions)))
                models.append(
                    FrictionModel(grasp, scene.mu, g, margin=margin, min_normal=min_normal, push=push)
                )
                reporter("screen", len(pool) + len(models), candidates)
            counts["sampled"] += len(chunk)
            if not models:
                continue
            costs, _ = least_costs(models, U)
            for cost, (p, positions) in zip(costs, kept):
                pool.append((float(cost), len(pool), p, positions))

    def model_of(k: int) -> Any:
        """The friction model of pool entry k, built again (the same input gives the same model)."""
        grasp = _grasp(obj, pool[k][2], build_grasp, fits)
        return FrictionModel(grasp, scene.mu, g, margin=margin, min_normal=min_normal, push=push)

    exact: list[tuple[float, int]] = []  # (exact cost, index into pool)
    state = {"best": math.inf, "t_exact": 0.0}

    solved: dict[int, Any] = {}  # pool index -> its pipeline solution (hand, torques included)

    def realize(k: int) -> Any:
        if k not in solved:
            positions = np.array(pool[k][3])
            solved[k] = solve_object(obj, dataclasses.replace(scene, contacts=positions))
        return solved[k]

    def optimize(first_new: int, budget: int) -> None:
        """Exact optimization of the new pool entries, best screened first, near the best."""
        t_start = time.perf_counter()
        for cost, k in sorted((c, k) for c, k, _, _ in pool[first_new:] if math.isfinite(c)):
            if cost > EXACT_WITHIN * state["best"] or budget <= 0:
                break
            budget -= 1
            counts["exact"] += 1
            reporter("exact", counts["exact"], first_budget)
            if hand is None:
                found = optimize_posture(model_of(k))
                value = float(found.cost) if found.feasible else math.inf
            else:  # with a hand what counts is what it holds: the whole pipeline, IK included
                sol = realize(k)
                value = float(sol.posture.cost) if _kept(sol) else math.inf
            if math.isfinite(value):
                exact.append((value, k))
                state["best"] = min(state["best"], value)
        state["t_exact"] += time.perf_counter() - t_start

    def seeds() -> list[np.ndarray]:
        """The best exact candidates the hand can hold (all of them without a hand)."""
        out = []
        for _, k in sorted(exact)[: 2 * LOCAL_SEEDS]:
            if hand is None or _kept(realize(k)):
                out.append(np.asarray(pool[k][3]))
            if len(out) == LOCAL_SEEDS:
                break
        return out

    first_budget = max(MIN_EXACT, int(MAX_EXACT * candidates))
    screen(points)
    optimize(0, first_budget)
    # 3. refine around the best: rounds of ever smaller moves around the best exact ones
    rounds = LOCAL_STEPS if candidates > len(points) else ()
    for r, step in enumerate(rounds):
        per_round = (candidates - len(points)) // len(rounds) + (r == 0) * (
            (candidates - len(points)) % len(rounds)
        )
        best = seeds()
        if not best and per_round > 0:
            why = (
                "no candidate holds the object at any screened posture"
                if not any(math.isfinite(c[0]) for c in pool)
                else f"the hand '{hand}' holds none of the {counts['exact']} optimized exactly"
                if hand is not None
                else f"none of the {counts['exact']} optimized exactly holds"
            )
            shortfall.append(f"the rest refine around the best grasps, and {why}")
        if not best or per_round <= 0:
            break
        first_new = len(pool)
        screen(_local(best, per_round, rng, step * obj.size))
        optimize(first_new, max(MIN_EXACT // 4, int(LOCAL_EXACT * candidates)))
    stages["feasible"] = sum(1 for c, _, _, _ in pool if math.isfinite(c))
    stages["sampled"], stages["exact"] = counts["sampled"], counts["exact"]
    if counts["sampled"] < candidates:
        notes.append(
            f"{candidates - counts['sampled']} of the {candidates} candidates were not sampled: "
            + "; ".join(shortfall or ["the sampler found no more"])
        )
    exact.sort()
    timings["exact"] = state["t_exact"]
    timings["screen"] = time.perf_counter() - t - state["t_exact"]

    # 5. realize (hand, torques) and check
    t = time.perf_counter()
    grasps = []
    for n_done, (_, k) in enumerate(exact):
        if len(grasps) >= top:
            break
        sol = realize(k)
        reporter("hand" if hand is not None else "solve", n_done + 1, len(exact))
        if _kept(sol):
            grasps.append(sol)
    timings["realize"] = time.perf_counter() - t
    if hand is None:  # nothing reaches or has torques: not evaluated
        stages["reachable"] = stages["torque_ok"] = None
    else:  # every candidate the pipeline solved with the hand (valid with the planning margins)
        hands = [sol.hand for sol in solved.values() if sol.hand is not None]
        stages["reachable"] = sum(h.margin_reason() is None for h in hands)
        stages["torque_ok"] = sum(h.holds and h.margin_reason() is None for h in hands)
    if check and grasps:
        t = time.perf_counter()
        if not obj.on_hull:  # the real shape's convex pieces: computed once (cached), shown as a stage
            from handpose.geometry.decomposition import decompose

            reporter("shape", 0, 1)
            decompose(obj.mesh.vertices, obj.mesh.faces)
            reporter("shape", 1, 1)
        checked = []
        for i, sol in enumerate(grasps):
            done = run_check(sol)
            reporter("check", i + 1, len(grasps))
            counts["checked"] += 1
            if done.realized:
                counts["held"] += 1
                checked.append(done)
        grasps = checked
        stages["checked"], stages["held"] = counts["checked"], counts["held"]
        timings["check"] = time.perf_counter() - t
    grasps = rank(grasps)
    reason = None
    if not grasps:
        misfits = sampled.too_small + sampled.too_large
        if reach is not None and misfits > len(sampled.points):  # most opposed samples did not fit
            reason = _size_reason(obj, reach, sampled, settings["hand"])
        else:
            reason = _no_grasp_reason(stages, settings, hand, check)
    reporter.close()
    screened = (
        np.array([c[3] for c in pool]).reshape(-1, 3, 3),
        np.array([c[0] for c in pool]),
    )
    return Plan(scene, obj, settings, stages, tuple(grasps), reason, timings, screened, tuple(notes))


def _kept(sol: Any) -> bool:
    """Whether a plan keeps a solution: realized, its hand valid with the planning margins.

    ``handpose solve`` of the same contacts accepts the configuration without the margins
    (:meth:`handpose.hand.ik.HandResult.margin_reason`), so a planned grasp re-solved from its
    JSON, even from contacts rounded to 9 digits, gets the same verdict.
    """
    return bool(sol.realized) and (sol.hand is None or sol.hand.margin_reason() is None)


def rank(grasps: list[Any]) -> list[Any]:
    """The grasps by cost; runs of costs within ``COST_TIE`` of the run's cheapest by push capacity.

    A larger capacity (the push the planned forces still hold in the real friction cones,
    :attr:`FrictionDetails.push_capacity`) first; equal capacities keep the cost order.
    """
    ordered = sorted(grasps, key=lambda s: (s.posture.cost, _key(s)))
    out: list[Any] = []
    while ordered:
        head = ordered[0].posture.cost
        run = [s for s in ordered if s.posture.cost <= head * (1 + COST_TIE)]
        ordered = ordered[len(run) :]
        out.extend(sorted(run, key=lambda s: -_capacity(s)))  # stable: ties keep the cost order
    return out


def _capacity(sol: Any) -> float:
    fr = sol.posture.friction
    if fr is None:
        return 0.0
    return math.inf if fr.push_capacity is None else float(fr.push_capacity)  # None: no push slips it


def _key(sol: Any) -> tuple[float, ...]:
    """A tie-breaker that does not depend on the order of evaluation."""
    return tuple(np.asarray(sol.contacts.positions).ravel().tolist())


def _grasp(obj: RigidObject, points: np.ndarray, build_grasp: Any, fits: _TipFit | None = None) -> Any:
    """The grasp of a candidate contact set, or None when its contacts are unusable.

    On the real surface (``fits`` given) a contact counts only where the fingertip fits.
    """
    import warnings

    from handpose.core.contacts import project_contacts
    from handpose.exceptions import HandposeError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # 'touches air' on a concave mesh: judged by the ranking
            contacts = project_contacts(obj, points)
    except HandposeError:  # coincident, collinear or too far after a perturbation
        return None
    if fits is not None and not fits(contacts.positions, contacts.normals):
        return None
    try:
        return build_grasp(obj, contacts)
    except HandposeError:
        return None


class _TipFit:
    """Whether a fingertip sphere touching the real surface at a contact fits and rests there.

    Fits: a sphere of radius r touching at p with outward normal n is centred at
    c = p + r n; it penetrates no other part of the surface (a concavity's walls, a
    neighbouring piece) when the distance from c to the mesh is at least r, within
    ``tol.tip_fit * r`` (scan noise, the facets of a curved surface).

    Rests: the surface around p is a patch the pad can press on, not a thin rim or a sharp
    edge that the pad slides off: the points ``PATCH * r`` away from p in four tangent
    directions project onto faces whose normals are within ``PATCH_ANGLE`` of n.
    """

    def __init__(self, obj: RigidObject, radius: float):
        self.radius = radius
        self.mesh = obj.mesh_geometry.placed()
        self.normals = np.asarray(obj.touched_normals)

    def __call__(self, positions: np.ndarray, normals: np.ndarray) -> bool:
        from handpose.geometry.collision import point_distance
        from handpose.tolerances import tol

        r = self.radius
        cos_limit = math.cos(PATCH_ANGLE)
        for p, n in zip(np.asarray(positions), np.asarray(normals)):
            if point_distance(self.mesh, p + r * n)[0] < (1.0 - tol.tip_fit) * r:
                return False
            t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            for t in (t1, -t1, t2, -t2):
                _, face = point_distance(self.mesh, p + PATCH * r * t)
                if 0 <= face < len(self.normals) and self.normals[face] @ n < cos_limit:
                    return False
        return True


def _no_grasp_reason(stages: dict[str, Any], settings: dict[str, Any], hand: str | None, check: bool) -> str:
    if stages["feasible"] == 0:
        mu = np.atleast_1d(np.asarray(settings["mu"], dtype=float))
        none = frictionless(mu)  # then a margin changes nothing, and is not named
        margin = "" if none else f", margin {settings['margin']:g}"
        asked = f"mu {mu_text(mu)}{margin} and squeeze {settings['min_normal']:.4g} N"
        text = (
            f"none of the {stages['sampled']} candidate contact sets holds the object at any of the "
            f"{COARSE_DIRECTIONS} screened postures with {asked}"
        )
        if none:  # a frictionless question is a fair one: say what it means
            return f"{text}: {FRICTIONLESS_NOTE}"
        return text + ": a larger mu or a smaller margin would widen the friction cones"
    if hand is not None and stages["reachable"] == 0:
        return f"the hand '{hand}' reaches none of the {stages['exact']} best contact sets"
    if hand is not None and stages["torque_ok"] == 0:
        return f"every grasp the hand '{hand}' reaches needs more joint torque than its limits"
    if check:
        return f"none of the {stages['checked']} grasps holds in the physics check"
    return "no candidate survived"


class _Progress:
    """Reports progress to a callback, at most every PROGRESS_EVERY seconds."""

    def __init__(self, callback: Callable[[str, int, int], None] | None):
        self.callback = callback
        self.last = -math.inf

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.perf_counter()
        if self.callback is not None and (now - self.last >= PROGRESS_EVERY or done == total):
            self.last = now
            self.callback(stage, done, total)

    def close(self) -> None:
        if self.callback is not None:
            self.callback("done", 1, 1)
