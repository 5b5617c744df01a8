"""Choose the grasp: contact sets sampled on the surface, ranked by their friction optimum.

``plan`` answers "how should this object be held" from a mesh alone. A :class:`Planner`
runs the stages on one table of candidates (:class:`Candidates`):

1. **Sample** contact sets the hand could make, on the surface the object's ``surface``
   model touches (the real mesh, or the hull; :class:`handpose.geometry.surface.Surface`).
   With a hand: the thumb on a point drawn uniformly over that surface's area, the two
   fingers opposite it (antipodal style: the exit point of a ray from the thumb along its
   inward normal, tilted within the friction cone; on the real mesh, where the ray leaves
   the object, across a gap when the near exit is closer than the hand closes), on the
   real mesh only where a fingertip fits and rests, side by side along a random tangent,
   at a spacing the index and middle fingers can take; the thumb-to-fingers aperture and
   the spacing ranges come from the hand model (:func:`handpose.hand.reach.hand_reach`),
   not from constants. Without a hand: the same opposition with a spacing relative to the
   object's size, and a share of fully random triples (point fingers need no opposition).
   Both: a share of *balanced* sets (:func:`_balanced`), in equilibrium against gravity at
   a drawn posture without any squeeze (two contacts and their forces drawn, the third put
   where its force balances them): the grasps that rest on the fingers (two on one face of
   a box and one on a neighbouring face), the cheapest where they hold the pushes, and too
   rare among random triples to be found by them (the balance is two equations on the
   contacts); most of them are cradles (:func:`_cradles`). Each is screened at its own
   posture too. On a real mesh every point is drawn from facets where a fingertip fits
   (:meth:`handpose.geometry.surface.Surface.sample`), offset fingers are moved onto such
   facets (:func:`_onto`), and without a hand the mix is ``MESH_SHARES``.
2. **Screen** every candidate at once: the contacts projected in one batched query
   (:meth:`handpose.geometry.surface.Surface.project`), then the least cost over a coarse
   set of postures, one batched cone program for all
   (:func:`handpose.friction.search.least_costs`); candidates that hold at no coarse
   posture are dropped. The pushed screen is paid only where it can change the answer:
   first every candidate's push-free cost at the same postures
   (:func:`handpose.friction.search.push_free_costs`, the program without its six pushed
   states, a few times cheaper), a lower bound of its pushed screened cost; then the
   pushed screen, least bound first, in waves, until the bound of every candidate left
   exceeds the K-th least pushed cost found in the round, K the exact optimizations the
   round can still receive (see :meth:`Planner.screen_costs`: those candidates can never
   be optimized exactly, so the plan is the same as with every candidate screened).
3. **Exact** global posture optimization (the pipeline up to the posture,
   :func:`handpose.pipeline.solve_contacts`), best screened first, for the candidates
   whose screened cost is within ``EXACT_WITHIN`` of the best exact cost so far (the screen
   is an upper bound of each candidate's optimum, a few per cent above it), at most a
   budget of them.
4. **Refine around the best**: in rounds of ever smaller moves, the best exact candidates
   are perturbed locally, half of the moves keeping the seed's balance (two contacts, their
   forces and the posture moved, the third put where it balances them: :func:`_rebalanced`),
   the rest Gaussian; only the new candidates are screened and optimized exactly.
5. **Realize**: the hand is put on the exactly ranked candidates (IK, joint torques,
   torque-limited posture: :func:`handpose.pipeline.add_hand`, so each grasp is what
   ``handpose solve`` of its contacts gives), best first, until ``top`` of them hold with
   the planning margins (links, fingers, fingertip errors and pads kept a stated distance
   from each limit, see :meth:`handpose.hand.ik.HandResult.margin_reason`) and no further
   candidate can enter the top (a candidate's cost with the hand is at least its cost
   without: the hand adds constraints); with ``check``, each is simulated and those that
   do not hold are dropped.

Deterministic: the same input and seed give the same plan, byte for byte.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handpose._util import FRICTIONLESS_NOTE, frictionless, mu_text
from handpose.core.contacts import ContactSet, check_contact_geometry, contact_frame
from handpose.core.grasp import Grasp, build_grasp
from handpose.exceptions import HandposeError, InputError
from handpose.geometry.objects import RigidObject
from handpose.geometry.surface import Surface, TipFit
from handpose.hand.reach import Reach, hand_reach
from handpose.inputs import (
    DEFAULT_CANDIDATES,
    DEFAULT_MU,
    DEFAULT_SEED,
    DEFAULT_TOP,
    check_plan_counts,
    default_candidates,
)
from handpose.io.scene import Scene
from handpose.pipeline import (
    POINT_FINGER_RADIUS,
    Solution,
    add_hand,
    check_scene,
    planning_margins,
    planning_response,
    solve_contacts,
)
from handpose.tolerances import tol

# its API, and names re-exported from inputs.py and hand.reach
__all__ = [
    "DEFAULT_CANDIDATES",
    "DEFAULT_TOP",
    "Candidates",
    "Plan",
    "Planner",
    "Reach",
    "candidate_grasp",
    "cap_directions",
    "default_candidates",
    "hand_reach",
    "plan",
    "rank",
]
COARSE_DIRECTIONS = 64  # postures of the screen
RANDOM_SHARE = 0.3  # fully random triples among the first samples ...
CLUSTER_SHARE = 0.2  # ... three fingers on one side (resting on them) ...
BALANCED_SHARE = 0.2  # ... sets in equilibrium without a squeeze (see _balanced) ...; the rest oppose
BALANCE_SHARE = (0.2, 0.7)  # [Mg] the first force of a balanced sample, uniform within
CRADLE_SHARE = 0.5  # ... half of them, without a hand, with the second contact on the first's face ...
HAND_CRADLE_SHARE = 0.75  # ... with a hand, this share of them, the second contact beside the first
CRADLE_POOL = 8  # ... the farthest of this many points on it (see _cradles)
BALANCED_TRIES = 8  # rounds of balanced tries at most (each tries 10x the sets still missing)
# on a real mesh without a hand (the fingertip fit applies): shares (random, clustered, balanced; the
# rest opposed) and the refinement's share. A tangent offset or a ray's exit there mostly lands where
# no tip fits or rests; random triples and balanced sets hold the cheapest grasps (measured over five
# seeds on seven pybullet meshes and checked on six more: docs/performance.md, "Plan quality")
MESH_SHARES = (0.4, 0.0, 0.4)
MESH_LOCAL_SHARE = 0.15
LOCAL_SEEDS = 6  # best exact candidates refined locally ...
LOCAL_SHARE = 0.3  # ... with this share of the candidate budget ...
LOCAL_STEPS = (0.1, 0.04, 0.015)  # [object sizes] ... in rounds moving the contacts this far ...
REBALANCED_SHARE = 0.5  # ... half of them keeping the seed's balance (see _rebalanced) ...
REBALANCED_TRIES = 4  # ... from this many tries each ...
LOCAL_DIRECTIONS = 16  # ... each move screened at this many postures ...
LOCAL_CAP = 0.35  # [rad] ... within this angle of its seed's optimal posture (a move shifts it little)
BOUND_SCREEN = True  # the push-free bound before the pushed screen (False: every candidate pushed)
SCREEN_WAVE = 16  # candidates per wave of the pushed screen at least (and twice the exact budget)
EXACT_WITHIN = 1.1  # exact optimization for screened costs up to this x the best exact one
MAX_EXACT = 1 / 64  # exact optimizations of the first screen at most, a share of the candidates ...
MIN_EXACT = 8  # ... and at least this many
LOCAL_EXACT = 1 / 200  # exact optimizations per refinement round at most, a share of the candidates ...
MIN_LOCAL_EXACT = 2  # ... and at least this many
MAX_REALIZE = 4  # with a hand: realizations at most this many times top, + LOCAL_SEEDS
POINT_SPACING = (0.15, 0.6)  # [object sizes] finger spacing without a hand
PROGRESS_EVERY = 0.25  # [s] between progress reports
COST_TIE = 1e-3  # grasps whose costs are within this share of each other: the larger push capacity first
# candidates per batched screen: memory is bounded by it, not by the candidate count (the
# default counts fit in one chunk, as one batch)
SCREEN_CHUNK = 1024
STAGES = ("sampled", "feasible", "exact", "reachable", "torque_ok", "checked", "held")


@dataclass(frozen=True)
class Plan:
    """The best grasps of an object, ranked, and what each stage kept.

    Attributes:
        scene: the request (its contacts are not used).
        object: the object.
        settings: hand, mu, margin, min_normal, top, candidates (asked for), seed (as used).
        stages: how many candidates each stage kept: ``sampled``, ``feasible`` (hold at
            some screened posture; with the pushes, or, for those the push-free bound ruled
            out of the exact stage, without them), ``exact`` (optimized exactly), ``reachable`` (a valid
            hand configuration), ``torque_ok`` (within the torque limits), ``checked`` and
            ``held`` (the physics check). ``reachable`` and ``torque_ok`` are None without a
            hand: nothing was evaluated.
        grasps: the kept grasps, best (least cost) first, each a complete solution.
        reason: why no grasp survived, or None.
        timings: seconds per stage.
        screened: every screened contact set (n, 3, 3) (on the touched surface) with its screened
            cost (n,) [N^2] (inf: holds at no screened posture; NaN: not screened with the
            pushes, its push-free bound already above the costs it had to beat), for
            benchmarks and tools.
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


@dataclass
class Candidates:
    """The planner's table: one row per screened contact set, in the order they were screened.

    Attributes:
        points: (n, 3, 3) the contact points as sampled [m].
        positions: (n, 3, 3) the same on the touched surface (the screen's projection) [m].
        screened: (n,) least cost over the screen's postures [N^2]; inf: none holds; NaN:
            not screened with the pushes, its ``bound`` proves it cannot be optimized exactly.
        bound: (n,) least push-free cost over the same postures [N^2], at most ``screened``
            (inf: none holds even without the pushes).
        exact: (n,) the exact optimum's cost [N^2]; NaN: not optimized, inf: no posture holds.
        round: (n,) 0 for the first samples, r for the r-th refinement round.
        holds: (n,) with a hand, 1 where it holds the exact posture (with the planning
            margins), 0 where it does not, NaN: not tried (without a hand: NaN throughout).
    """

    points: np.ndarray = field(default_factory=lambda: np.empty((0, 3, 3)))
    positions: np.ndarray = field(default_factory=lambda: np.empty((0, 3, 3)))
    screened: np.ndarray = field(default_factory=lambda: np.empty(0))
    bound: np.ndarray = field(default_factory=lambda: np.empty(0))
    exact: np.ndarray = field(default_factory=lambda: np.empty(0))
    round: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    holds: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __len__(self) -> int:
        return len(self.screened)

    def extend(
        self,
        points: np.ndarray,
        positions: np.ndarray,
        screened: np.ndarray,
        round_: int,
        bound: np.ndarray | None = None,
    ) -> range:
        """Append screened rows (``bound`` None: the screened costs); return their indices."""
        first = len(self)
        self.bound = np.concatenate(
            [self.bound, np.asarray(screened if bound is None else bound, dtype=float)]
        )
        self.points = np.concatenate([self.points, np.reshape(points, (-1, 3, 3))])
        self.positions = np.concatenate([self.positions, np.reshape(positions, (-1, 3, 3))])
        self.screened = np.concatenate([self.screened, np.asarray(screened, dtype=float)])
        self.exact = np.concatenate([self.exact, np.full(len(screened), math.nan)])
        self.round = np.concatenate([self.round, np.full(len(screened), round_, dtype=np.int64)])
        self.holds = np.concatenate([self.holds, np.full(len(screened), math.nan)])
        return range(first, len(self))

    def by_screened(self, rows: range | None = None) -> list[int]:
        """Rows not optimized yet that hold at some screened posture, least screened cost first.

        Of ``rows`` (None: all); ties keep the row order.
        """
        idx = np.arange(len(self)) if rows is None else np.array(rows, dtype=np.int64)
        idx = idx[np.isfinite(self.screened[idx]) & np.isnan(self.exact[idx])]
        return idx[np.argsort(self.screened[idx], kind="stable")].tolist()

    def by_exact(self) -> list[int]:
        """The rows with a finite exact cost the hand is not known to fail, least first (ties: row order)."""
        idx = np.flatnonzero(np.isfinite(self.exact) & (self.holds != 0))
        return idx[np.argsort(self.exact[idx], kind="stable")].tolist()

    @property
    def best_exact(self) -> float:
        """The least exact cost so far, of the rows the hand is not known to fail [N^2] (inf: none)."""
        finite = self.exact[np.isfinite(self.exact) & (self.holds != 0)]
        return float(finite.min()) if len(finite) else math.inf


@dataclass
class _Sampled:
    points: list[np.ndarray] = field(default_factory=list)
    too_small: int = 0
    too_large: int = 0
    widths: list[np.ndarray] = field(default_factory=list)  # of every opposed sample [m]
    postures: list[np.ndarray] = field(default_factory=list)  # the balanced samples' postures u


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
    return Planner(scene, top, candidates, seed, check=check, progress=progress).run()


class Planner:
    """One plan's stages (sample, screen, exact, refine, realize, check) on one candidate table.

    Built from the request (checked, the object loaded); :meth:`run` runs the stages once.
    """

    def __init__(
        self,
        scene: Scene,
        top: int | None = None,
        candidates: int | None = None,
        seed: int | None = None,
        *,
        check: bool = False,
        progress: Callable[[str, int, int], None] | None = None,
    ):
        from handpose.geometry.objects import load_object

        self.top, self.candidates, self.seed = check_plan_counts(
            DEFAULT_TOP if top is None else top,
            default_candidates(scene.hand) if candidates is None else candidates,
            DEFAULT_SEED if seed is None else seed,
        )
        if scene.object is None:
            raise InputError("no object given: pass --object NAME|PATH or set 'object' in the scene")
        self.scene = dataclasses.replace(
            scene, mu=DEFAULT_MU if scene.mu is None else scene.mu, contacts=None, posture=None
        )
        check_scene(self.scene)
        self.check = check
        self.timings: dict[str, float] = {}
        t = time.perf_counter()
        self.obj = load_object(
            scene.object, scale=scene.scale, mass=scene.mass, density=scene.density, surface=scene.surface
        )
        self.timings["load"] = time.perf_counter() - t
        self.g = float(self.scene.gravity)
        self.margin, self.min_normal, self.push = planning_margins(self.scene, self.obj.mass * self.g)
        self.hand = None if scene.hand in (None, "none") else str(scene.hand)
        self.settings: dict[str, Any] = {
            "hand": "none" if self.hand is None else self.hand,
            "mu": self.scene.mu,
            "margin": self.margin,
            "min_normal": self.min_normal,
            "push": self.push,
            "response": planning_response(self.scene),
            "top": self.top,
            "candidates": self.candidates,
            "seed": self.seed,
            "surface": self.obj.surface,
        }
        self.mu = float(np.min(np.atleast_1d(np.asarray(self.scene.mu, dtype=float))))
        self.reach = hand_reach(self.hand) if self.hand is not None else None
        tip = self.reach.tip_radius if self.reach is not None else POINT_FINGER_RADIUS
        self.fits = None if self.obj.on_hull else TipFit(self.obj, tip)
        self.surface = Surface(self.obj, self.fits)  # on a real mesh, samples only where a tip fits
        self.mesh_mix = self.fits is not None and self.hand is None  # the sample's mix: MESH_SHARES
        self.rng = np.random.default_rng(self.seed)
        self.table = Candidates()
        self.sampled = _Sampled()
        self.balanced = range(0)  # the balanced samples among the first (see sample)
        self.solutions: dict[int, Solution] = {}  # row -> the pipeline's solution (the hand's once realized)
        self.counts = dict.fromkeys(("sampled", "exact", "checked", "held"), 0)
        self.notes: list[str] = []
        self.shortfall: list[str] = []  # why fewer candidates than asked for were sampled
        self.report = _Progress(progress)
        self.pulls = max(MIN_EXACT, int(MAX_EXACT * self.candidates))  # exact optimizations left for pull()
        self.realized = 0  # candidates the hand was put on

    # ---- the stages ----
    def run(self) -> Plan:
        """Sample, screen, optimize, refine, realize (and check): the plan."""
        first = self.first_count()
        t = time.perf_counter()
        points = self.sample(first)
        self.timings["sample"] = time.perf_counter() - t
        if not len(points):
            return self.unsampled()
        t = time.perf_counter()
        self.timings["exact"] = 0.0
        rows = self.screen_first(points)
        self.optimize(rows, self.exact_budget(0))
        self.refine(first)
        self.timings["screen"] = time.perf_counter() - t - self.timings["exact"]
        t = time.perf_counter()
        grasps = rank(self.realize())[: self.top]
        self.timings["realize"] = time.perf_counter() - t
        if self.check and grasps:
            t = time.perf_counter()
            grasps = self.simulate(grasps)
            self.timings["check"] = time.perf_counter() - t
        return self.result(rank(grasps))

    def first_count(self) -> int:
        """Candidates of the first sample (the rest refine around the best)."""
        n = self.candidates
        share = MESH_LOCAL_SHARE if self.mesh_mix else LOCAL_SHARE
        return n - int(share * n) if n > 2 * LOCAL_SEEDS else n

    def sample(self, first: int) -> np.ndarray:
        """(k, 3, 3) the first contact sets: random, clustered, then opposed (k <= first)."""
        reach, size = self.reach, self.obj.size
        if reach is not None:
            spread = (reach.spacing[0], reach.aperture[1])
        else:
            spread = (POINT_SPACING[0] * size, POINT_SPACING[1] * size)
        cone = math.atan(self.mu / self.margin)
        shares = MESH_SHARES if self.mesh_mix else (RANDOM_SHARE, CLUSTER_SHARE, BALANCED_SHARE)
        _random(self.surface, int(shares[0] * first), self.rng, self.sampled)
        _clustered(self.surface, int(shares[1] * first), self.rng, spread, self.sampled)
        start = len(self.sampled.points)
        wanted = start + int(shares[2] * first)
        for _ in range(BALANCED_TRIES):  # most tries have no balance: about one in ten is kept
            missing = wanted - len(self.sampled.points)
            if missing <= 0:
                break
            _balanced(self.surface, self.obj.com, 10 * missing, self.rng, cone, reach, self.sampled)
        del self.sampled.points[wanted:]
        del self.sampled.postures[wanted - start :]
        self.balanced = range(start, len(self.sampled.points))
        attempts = 0
        while len(self.sampled.points) < first and attempts < 20:  # the aperture rejects some
            k = 2 * (first - len(self.sampled.points))
            _opposed(self.surface, k, self.rng, reach, size, cone, self.sampled)
            attempts += 1
        points = self.sampled.points[:first]
        if len(points) < first and reach is not None:
            self.shortfall.append(
                f"the fingers' span ({reach.width[0] * 1000:.3g} to {reach.width[1] * 1000:.3g} mm) fits "
                f"too few of the thumb positions tried ({self.sampled.too_small} too narrow, "
                f"{self.sampled.too_large} too wide), so {first - len(points)} of the first {first} were not "
                "drawn"
            )
        return np.array(points).reshape(-1, 3, 3)

    def screen(self, points: np.ndarray, round_: int, U: np.ndarray | None = None) -> range:
        """Screen contact sets in chunks of ``SCREEN_CHUNK``; append those with a grasp to the table.

        At the postures U: (D, 3) for every set, (n, D, 3) one set of postures per contact
        set, None: ``COARSE_DIRECTIONS`` over the sphere. A chunk's grasps and models are
        dropped once its costs are known (memory is bounded by the chunk).
        """
        from handpose.friction.directions import fibonacci_sphere

        if U is None:
            U = fibonacci_sphere(COARSE_DIRECTIONS)
        first = len(self.table)
        for start in range(0, len(points), SCREEN_CHUNK):
            chunk = points[start : start + SCREEN_CHUNK]
            self.counts["sampled"] += len(chunk)
            kept, positions, models = self.models(chunk)
            if models:
                at = U if U.ndim == 2 else U[start : start + SCREEN_CHUNK][kept]
                costs, bound = self.screen_costs(models, at, round_)
                self.table.extend(chunk[kept], positions, costs, round_, bound)
        return range(first, len(self.table))

    def screen_first(self, points: np.ndarray) -> range:
        """Screen the first samples: at the coarse postures, the balanced ones also around their own."""
        from handpose.friction.directions import fibonacci_sphere

        lo, hi = self.balanced.start, min(self.balanced.stop, len(points))
        plain = self.screen(np.concatenate([points[:lo], points[hi:]]), 0)
        if hi <= lo:
            return plain
        coarse = fibonacci_sphere(COARSE_DIRECTIONS)
        own = np.array(
            [
                np.concatenate([coarse, cap_directions(u, LOCAL_DIRECTIONS, LOCAL_CAP)])
                for u in self.sampled.postures[: hi - lo]
            ]
        )
        balanced = self.screen(points[lo:hi], 0, own)
        return range(plain.start, balanced.stop)

    def exact_budget(self, round_: int) -> int:
        """Exact optimizations of a round's own candidates at most (round 0: the first screen)."""
        if round_ == 0:
            return max(MIN_EXACT, int(MAX_EXACT * self.candidates))
        return max(MIN_LOCAL_EXACT, int(LOCAL_EXACT * self.candidates))

    def screen_costs(self, models: list[Any], U: np.ndarray, round_: int) -> tuple[np.ndarray, np.ndarray]:
        """(screened (n,), bound (n,)) of a round's models: the pushed screen only where it can matter.

        The bound B(i, u) is the push-free cost (:func:`handpose.friction.search.push_free_costs`),
        at most the pushed cost C(i, u) at every posture u. Why a candidate left unscreened
        (NaN) is never optimized exactly, so that the plan is the one of every candidate
        screened: a round's exactly optimized rows are always the least screened of its
        rows not optimized yet (:meth:`optimize` takes them in that order, :meth:`pull`
        takes the least over all rounds, so the least of its own round), at most K = the
        round's :meth:`exact_budget` plus the pulls left (the pull budget only shrinks): a
        prefix of length <= K of the round's screened order. Let c be a cost that K rows of
        the round are known not to exceed (the K-th least of their pushed costs, or of
        upper bounds of them: a pushed cost at one posture). A posture u with B(i, u) > c
        has C(i, u) > c: it cannot give a screened cost <= c, so it is not solved; if the
        least pushed cost over the postures solved is <= c it is the screened cost exactly,
        else every posture of i costs more than c, K rows precede i, and it is never
        reached (NaN, left out of the exact order). The slack ``tol.screen_bound`` keeps the
        solvers' rounding from deciding. An upper bound of c first, from the least-bound
        candidates' pushed costs at their least-bound posture; then the candidates in waves
        of ``max(SCREEN_WAVE, 2 K)``, least bound first, c falling as they go.
        """
        import handpose.friction.search as friction_search

        if not BOUND_SCREEN:
            costs, _ = friction_search.least_costs(models, U)
            return costs, costs.copy()
        B = friction_search.push_free_costs(models, U)
        bound = B.min(axis=1)
        screened = np.where(np.isfinite(bound), math.nan, math.inf)  # infeasible without pushes: with them
        K = self.exact_budget(round_) + self.pulls
        t = self.table
        known = t.screened[(t.round == round_) & np.isfinite(t.screened)]
        order = np.flatnonzero(np.isfinite(bound))
        order = order[np.argsort(bound[order], kind="stable")]
        wave = max(SCREEN_WAVE, 2 * K)

        def kth(values: np.ndarray) -> float:
            return float(np.partition(values, K - 1)[K - 1]) if len(values) >= K else math.inf

        c = kth(known)
        if not math.isfinite(c) and len(order):  # an upper bound of c: pushed costs at one posture each
            first = order[:wave]
            mask = np.zeros(B.shape, dtype=bool)
            mask[first, np.argmin(B[first], axis=1)] = True
            upper = friction_search.cost_matrix([models[i] for i in first], _rows(U, first), mask[first]).min(
                axis=1
            )
            c = kth(np.concatenate([known, upper[np.isfinite(upper)]]))
        for start in range(0, len(order), wave):
            take = order[start : start + wave]
            take = take[bound[take] <= c * (1 + tol.screen_bound)]
            if not len(take):
                break  # least bound first: the rest are above c too
            mask = B[take] <= c * (1 + tol.screen_bound)
            costs = friction_search.cost_matrix([models[i] for i in take], _rows(U, take), mask).min(axis=1)
            screened[take] = np.where(costs <= c, costs, math.nan)  # above c: never optimized
            known = np.concatenate([known, costs[costs <= c]])
            c = min(c, kth(known))
        return screened, bound

    def models(self, chunk: np.ndarray) -> tuple[list[int], np.ndarray, list[Any]]:
        """(rows of the chunk with a usable grasp, their projected contacts, their friction models)."""
        from handpose.friction.model import FrictionModel

        projection = self.surface.project(chunk.reshape(-1, 3))
        shape = (len(chunk), 3, 3)
        positions, normals = projection.positions.reshape(shape), projection.normals.reshape(shape)
        facets, distances = (
            projection.facets.reshape(len(chunk), 3),
            projection.distances.reshape(len(chunk), 3),
        )
        near = (distances <= tol.contact_distance * self.obj.size).all(axis=1)
        kept, models = [], []
        for i in np.flatnonzero(near):
            contacts = _contact_set(self.obj, chunk[i], positions[i], normals[i], facets[i], distances[i])
            grasp = None if contacts is None else _usable_grasp(self.obj, contacts, self.fits)
            if grasp is None:
                continue
            kept.append(int(i))
            models.append(
                FrictionModel(
                    grasp,
                    self.scene.mu,
                    self.g,
                    margin=self.margin,
                    min_normal=self.min_normal,
                    push=self.push,
                    push_floor=self.scene.push_floor,
                )
            )
            self.report("screen", len(self.table) + len(models), self.candidates)
        return kept, positions[kept], models

    def optimize(self, rows: range | None, budget: int) -> int:
        """Exact optimization of rows not optimized yet, best screened first, while they may beat the best.

        A row is optimized while its screened cost (an upper bound of its optimum, a few
        per cent above it) is within ``EXACT_WITHIN`` of the best exact cost so far (of the
        rows the hand is not known to fail), at most ``budget`` rows of ``rows`` (None:
        all). Returns how many were optimized.
        """
        t = time.perf_counter()
        done = 0
        for k in self.table.by_screened(rows):
            if done >= budget or self.table.screened[k] > EXACT_WITHIN * self.table.best_exact:
                break
            done += 1
            self.counts["exact"] += 1
            self.report("exact", self.counts["exact"], max(MIN_EXACT, int(MAX_EXACT * self.candidates)))
            sol = self.exact_solution(k)
            if sol is not None and sol.posture.feasible and sol.posture.cost is not None:
                self.table.exact[k] = float(sol.posture.cost)
                self.solutions[k] = sol
            else:
                self.table.exact[k] = math.inf
        self.timings["exact"] += time.perf_counter() - t
        return done

    def pull(self) -> bool:
        """One more exact optimization, over every screened row, when the hand failed the best ones.

        Within the pull budget (``MIN_EXACT`` plus ``MAX_EXACT`` of the candidates); False
        when nothing more may beat the best.
        """
        if self.pulls <= 0:
            return False
        self.pulls -= 1
        return self.optimize(None, 1) > 0

    def exact_solution(self, k: int) -> Solution | None:
        """The pipeline up to the posture at row k's contacts (None: its contacts are unusable)."""
        scene = dataclasses.replace(self.scene, contacts=np.array(self.table.positions[k]))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # 'touches air' on a concave mesh: judged by the ranking
                sol = solve_contacts(self.obj, scene)
        except HandposeError:  # coincident or collinear once projected exactly
            return None
        if self.fits is not None and not self.fits(sol.contacts.positions, sol.contacts.normals):
            return None
        return sol

    def refine(self, first: int) -> None:
        """Rounds of ever smaller moves around the best exact candidates (only the new ones screened)."""
        rest = self.candidates - first
        if rest <= 0:
            return
        if not self.seeds():  # nothing to refine around: half the refinement's budget samples afresh
            fresh = self.fresh_sample(rest // 2)
            rest -= len(fresh)
            self.optimize(self.screen(fresh, 0), self.exact_budget(0))
        for r, step in enumerate(LOCAL_STEPS):
            per_round = rest // len(LOCAL_STEPS) + (r == 0) * (rest % len(LOCAL_STEPS))
            best = self.seeds()
            if not best:
                self.shortfall.append(f"the rest refine around the best grasps, and {self.why_no_seed()}")
                return
            if per_round <= 0:
                return
            first_row = len(self.table)
            for j, k in enumerate(best):  # each seed's moves screened around its optimal posture
                quota = per_round // len(best) + (j < per_round % len(best))
                moved = self.moves(k, quota, step * self.obj.size)
                u = np.asarray(self.solutions[k].posture.push_direction, dtype=float)
                self.screen(moved, r + 1, cap_directions(u, LOCAL_DIRECTIONS, LOCAL_CAP))
            rows = range(first_row, len(self.table))
            self.optimize(rows, self.exact_budget(r + 1))

    def fresh_sample(self, count: int) -> np.ndarray:
        """(k, 3, 3) more first samples (k <= count): random, then opposed, as :meth:`sample` draws them.

        When the first sample holds no grasp to refine around (a real mesh where few
        contacts fit a fingertip: pybullet's random object 028 at one seed in two).
        """
        fresh = _Sampled()
        _random(self.surface, int(RANDOM_SHARE * count), self.rng, fresh)
        cone = math.atan(self.mu / self.margin)
        for _ in range(20):  # the aperture rejects some
            if len(fresh.points) >= count:
                break
            k = 2 * (count - len(fresh.points))
            _opposed(self.surface, k, self.rng, self.reach, self.obj.size, cone, fresh)
        return np.array(fresh.points[:count]).reshape(-1, 3, 3)

    def moves(self, k: int, count: int, step: float) -> np.ndarray:
        """(count, 3, 3) local moves of row k's grasp by ~step [m]: balanced ones first, then Gaussian.

        ``REBALANCED_SHARE`` of them keep the seed's balance (:func:`_rebalanced`, from
        ``REBALANCED_TRIES`` tries each), the rest move every contact at random
        (:func:`_local`).
        """
        sol = self.solutions[k]
        want = int(round(REBALANCED_SHARE * count))
        moved = np.empty((0, 3, 3))
        if want and sol.posture.forces is not None:
            seed = (
                np.asarray(sol.contacts.positions, dtype=float),
                np.asarray(sol.posture.forces, dtype=float) / (self.obj.mass * self.g),
                np.asarray(sol.posture.push_direction, dtype=float),
            )
            cone = math.atan(self.mu / self.margin)
            moved = _rebalanced(
                self.surface, self.obj.com, seed, REBALANCED_TRIES * want, self.rng, step, cone
            )[:want]
        rest = _local([np.asarray(sol.contacts.positions)], count - len(moved), self.rng, step)
        return np.concatenate([moved, rest])

    def seeds(self) -> list[int]:
        """The rows of the best exact candidates, none the hand is known not to hold.

        With a hand, the best of them is realized until one holds (pulling more exact
        optimizations while the hand fails them): the refinement starts from a grasp the
        hand holds; the others are realized later, if they rank.
        """
        if self.hand is not None:
            while not (self.table.holds == 1).any():
                order = self.table.by_exact()
                if order:
                    self.realize_row(order[0])
                elif not self.pull():
                    return []
        return self.table.by_exact()[:LOCAL_SEEDS]

    def why_no_seed(self) -> str:
        """Why no candidate seeds the refinement."""
        if not np.isfinite(self.table.screened).any():
            return "no candidate holds the object at any screened posture"
        if self.hand is not None:
            return f"the hand '{self.hand}' holds none of the {self.counts['exact']} optimized exactly"
        return f"none of the {self.counts['exact']} optimized exactly holds"

    def realize_row(self, k: int) -> Solution:
        """Row k's solution with the hand on it (cached); its ``holds`` entry set."""
        sol = self.solutions[k]
        if self.hand is not None and np.isnan(self.table.holds[k]):
            sol = self.solutions[k] = add_hand(sol)
            self.table.holds[k] = float(_kept(sol))
            self.realized += 1
        return sol

    def realize(self) -> list[Solution]:
        """The kept grasps: exact candidates, best first, with the hand on, until no other can rank.

        Without a hand each exact solution is already the pipeline's: the ``top`` best. With
        one, a candidate whose cost without the hand is above the ``top``-th kept cost with
        it cannot enter the top (the hand's torque limits and stiffness only constrain the
        posture more); while fewer than ``top`` hold, more are optimized exactly
        (:meth:`pull`); at most ``MAX_REALIZE * top + LOCAL_SEEDS`` are realized.
        """
        if self.hand is None:
            while len(self.table.by_exact()) < self.top and self.pull():
                pass
            return [self.solutions[k] for k in self.table.by_exact()[: self.top]]
        limit = MAX_REALIZE * self.top + LOCAL_SEEDS
        while self.realized < limit:
            kept = sorted(_cost(self.solutions[int(k)]) for k in np.flatnonzero(self.table.holds == 1))
            waiting = [k for k in self.table.by_exact() if np.isnan(self.table.holds[k])]
            if len(kept) >= self.top and (not waiting or self.table.exact[waiting[0]] > kept[self.top - 1]):
                break
            if not waiting:
                if self.pull():
                    continue
                break
            self.realize_row(waiting[0])
            self.report("hand", self.realized, limit)
        return [self.solutions[int(k)] for k in np.flatnonzero(self.table.holds == 1)]

    def simulate(self, grasps: list[Solution]) -> list[Solution]:
        """The grasps that hold in the physics check (each simulated)."""
        from handpose.pipeline import check as run_check

        if not self.obj.on_hull:  # the real shape's convex pieces: computed once (cached), shown as a stage
            from handpose.geometry.decomposition import decompose

            self.report("shape", 0, 1)
            decompose(self.obj.mesh.vertices, self.obj.mesh.faces)
            self.report("shape", 1, 1)
        checked = []
        for i, sol in enumerate(grasps):
            done = run_check(sol)
            self.report("check", i + 1, len(grasps))
            self.counts["checked"] += 1
            if done.realized:
                self.counts["held"] += 1
                checked.append(done)
        return checked

    # ---- the result ----
    def stages(self) -> dict[str, int | None]:
        """How many candidates each stage kept."""
        stages: dict[str, int | None] = dict.fromkeys(STAGES, 0)
        stages["sampled"], stages["exact"] = self.counts["sampled"], self.counts["exact"]
        t = self.table  # skipped by the bound (NaN): they hold without the pushes at least
        stages["feasible"] = int(
            (np.isfinite(t.screened) | (np.isnan(t.screened) & np.isfinite(t.bound))).sum()
        )
        if self.hand is None:  # nothing reaches or has torques: not evaluated
            stages["reachable"] = stages["torque_ok"] = None
        else:  # every candidate the hand was put on (valid with the planning margins)
            hands = [sol.hand for sol in self.solutions.values() if sol.hand is not None]
            stages["reachable"] = sum(h.margin_reason() is None for h in hands)
            stages["torque_ok"] = sum(h.holds and h.margin_reason() is None for h in hands)
        if self.check and self.counts["checked"]:
            stages["checked"], stages["held"] = self.counts["checked"], self.counts["held"]
        return stages

    def result(self, grasps: list[Solution]) -> Plan:
        """The plan of the ranked grasps, with the stages, the reason and the notes."""
        stages = self.stages()
        if self.counts["sampled"] < self.candidates:
            self.notes.append(
                f"{self.candidates - self.counts['sampled']} of the {self.candidates} candidates were not "
                "sampled: " + "; ".join(self.shortfall or ["the sampler found no more"])
            )
        reason = None
        if not grasps:
            misfits = self.sampled.too_small + self.sampled.too_large
            if self.reach is not None and misfits > len(
                self.sampled.points
            ):  # most opposed samples did not fit
                reason = _size_reason(self.obj, self.reach, self.sampled, self.settings["hand"])
            else:
                reason = _no_grasp_reason(stages, self.settings, self.hand, self.check)
        self.report.close()
        screened = (self.table.positions.copy(), self.table.screened.copy())
        return Plan(
            self.scene,
            self.obj,
            self.settings,
            stages,
            tuple(grasps),
            reason,
            self.timings,
            screened,
            tuple(self.notes),
        )

    def unsampled(self) -> Plan:
        """The plan when not one candidate could be sampled."""
        if self.reach is not None:
            reason = _size_reason(self.obj, self.reach, self.sampled, self.settings["hand"])
        else:
            reason = "no candidate"
        stages: dict[str, int | None] = dict.fromkeys(STAGES, 0)
        if self.hand is None:
            stages["reachable"] = stages["torque_ok"] = None
        self.notes.append(
            f"none of the {self.candidates} candidates was sampled: " + "; ".join(self.shortfall or [reason])
        )
        return Plan(
            self.scene, self.obj, self.settings, stages, (), reason, self.timings, notes=tuple(self.notes)
        )


# ---- the screen's contacts ----
def _rows(U: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The postures of some candidates: U itself when shared (D, 3), else their rows of (n, D, 3)."""
    return U if U.ndim == 2 else U[rows]


def _contact_set(
    obj: RigidObject,
    requested: np.ndarray,
    positions: np.ndarray,
    normals: np.ndarray,
    facets: np.ndarray,
    distances: np.ndarray,
) -> ContactSet | None:
    """The contacts of one candidate from the batched projection, or None when they coincide or align."""
    try:
        check_contact_geometry(positions, obj.size)
    except HandposeError:
        return None
    return ContactSet(
        requested=requested,
        positions=positions,
        normals=normals,
        distances=distances,
        frames=np.array([contact_frame(n) for n in normals]),
        facets=facets,
        surface="hull" if obj.surface == "hull" else "mesh",
    )


def _usable_grasp(obj: RigidObject, contacts: ContactSet, fits: TipFit | None) -> Grasp | None:
    """The grasp at the contacts, or None where a fingertip does not fit (real surface) or it fails."""
    if fits is not None and not fits(contacts.positions, contacts.normals):
        return None
    try:
        return build_grasp(obj, contacts)
    except HandposeError:
        return None


def candidate_grasp(obj: RigidObject, points: np.ndarray, fits: TipFit | None = None) -> Grasp | None:
    """The grasp of a contact set projected exactly, or None when its contacts are unusable.

    On the real surface (``fits`` given) a contact counts only where the fingertip fits.
    """
    from handpose.core.contacts import project_contacts

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # 'touches air' on a concave mesh: judged by the ranking
            contacts = project_contacts(obj, points)
    except HandposeError:  # coincident, collinear or too far after a perturbation
        return None
    return _usable_grasp(obj, contacts, fits)


# ---- sampling ----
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


def _opposed(
    surface: Surface,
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
    q, nq = surface.exit(surface.inward(p, n), d, lo)
    width = np.linalg.norm(q - p, axis=1)
    if reach is not None:
        spacing = rng.uniform(*reach.spacing, size=k)
    else:
        spacing = rng.uniform(*POINT_SPACING, size=k) * size
    t = _tangent(np.where(np.isfinite(nq), nq, n), rng)
    out.widths.append(width[np.isfinite(width)])
    kept = []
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
        kept.append(np.array([p[i], q[i] + half, q[i] - half]))
    if kept:
        out.points.extend(_onto(surface, np.array(kept)))


def _onto(surface: Surface, sets: np.ndarray) -> np.ndarray:
    """Contact sets (k, 3, 3) or points (k, 3) moved onto a real surface (unchanged on the hull).

    On the real mesh (``surface.fits`` given) a finger offset along a tangent leaves a
    curved or folded surface; its projection off an edge would carry the direction to the
    point as its normal, where no fingertip rests. Here it is projected and moved off the
    edge onto a facet where a tip fits (:meth:`handpose.geometry.surface.Surface.onto_fitting`).
    """
    if surface.fits is None or not len(sets):
        return sets
    return surface.onto_fitting(sets.reshape(-1, 3)).reshape(sets.shape)  # (k, 3, 3) or (k, 3)


def _balanced(
    surface: Surface,
    com: np.ndarray,
    k: int,
    rng: np.random.Generator,
    cone: float,
    reach: Reach | None,
    out: _Sampled,
) -> None:
    """Contact sets that hold the object against gravity at some posture, without squeezing (tries k).

    Two contacts p1, p2 on the surface (uniform over the area; with a hand, p2 beside p1
    at a spacing the fingers take) push along directions d1, d2 within their friction
    cones, with forces a d1 and b d2 (a uniform in (0, 1) Mg), at a posture u drawn in
    the hemisphere p1 can push towards; the third contact balances them
    (:func:`_third_contact`). Such a set is in equilibrium without the pushes: it rests on
    the fingers (two on one face and one on a neighbouring face of a box, a corner, a
    cradle), a kind of grasp rare among uniform-random triples (the balance is two
    equations on the contacts) and cheap when it exists (no squeeze). With a hand, kept
    only where the thumb-to-fingers width fits.
    """
    p1, n1 = surface.sample(rng, k)
    if reach is not None:
        spacing = rng.uniform(*reach.spacing, size=k)
        beside = surface.project(_onto(surface, p1 + spacing[:, None] * _tangent(n1, rng)))
        p2, n2 = beside.positions, beside.normals
    else:
        p2, n2 = surface.sample(rng, k)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u = np.where((np.einsum("ij,ij->i", u, n1) > 0)[:, None], -u, u)  # towards where p1 pushes
    d1 = _tilt(-n1, cone * rng.random(k) ** 2, rng)
    d2 = _tilt(-n2, cone * rng.random(k) ** 2, rng)
    a = rng.uniform(*BALANCE_SHARE, size=k)
    _cradles(surface, com, p1, n1, p2, n2, d1, d2, u, a, rng, cone, far=reach is None)
    p3, ok = _third_contact(surface, com, p1, d1, p2, d2, u, a, cone)
    if reach is not None:
        with np.errstate(invalid="ignore"):
            width = np.linalg.norm(p3 - 0.5 * (p1 + p2), axis=1)
            ok &= (width >= reach.width[0]) & (width <= reach.width[1])
    out.points.extend(np.stack([p3, p1, p2], axis=1)[ok])
    out.postures.extend(u[ok])


def _cradles(
    surface: Surface,
    com: np.ndarray,
    p1: np.ndarray,
    n1: np.ndarray,
    p2: np.ndarray,
    n2: np.ndarray,
    d1: np.ndarray,
    d2: np.ndarray,
    u: np.ndarray,
    a: np.ndarray,
    rng: np.random.Generator,
    cone: float,
    far: bool = True,
) -> None:
    """Make ``CRADLE_SHARE`` (with a hand ``HAND_CRADLE_SHARE``) of the balanced tries cradles (in place).

    ``far`` False (with a hand): p2 stays beside p1 where the fingers reach, and only the
    tries whose p2 lies on p1's face become cradles.

    A cradle: p2 on p1's face away from it (the farthest of ``CRADLE_POOL`` points uniform
    over the area whose normal is within ``cone`` of n1; rows without one are left), both
    pushing it nearly straight in, and the third force f3 = c e3 along e3, a direction
    across that face (a random tangent of n1 tilted by up to ``cone``): the third
    contact sits on a neighbouring face and the object rests on the three. The moment
    balance (:func:`_third_contact`) gives b = -a (c1 . e3) / (c2 . e3); c makes the
    posture ``u = a d1 + b d2 + c e3`` a unit vector. Two equations on the contacts: rare
    among uniform pairs, and the cheapest grasps of a box without a squeeze.
    """
    m = int((CRADLE_SHARE if far else HAND_CRADLE_SHARE) * len(p1))
    if m <= 0:
        return
    if far:
        q, nq = surface.sample(rng, m * CRADLE_POOL)
        q, nq = q.reshape(m, CRADLE_POOL, 3), nq.reshape(m, CRADLE_POOL, 3)
        rows = rng.choice(len(p1), size=m, replace=False)
        parallel = np.einsum("ijk,ik->ij", nq, n1[rows]) >= math.cos(cone)
        distance = np.where(parallel, np.linalg.norm(q - p1[rows][:, None], axis=2), -1.0)
        picked = np.flatnonzero(parallel.any(axis=1))
        j = np.argmax(distance[picked], axis=1)
        rows = rows[picked]
        p2[rows], n2[rows] = q[picked, j], nq[picked, j]
    else:
        rows = rng.choice(len(p1), size=m, replace=False)
        rows = rows[np.einsum("ij,ij->i", n2[rows], n1[rows]) >= math.cos(cone)]
    d2[rows] = _tilt(-n2[rows], cone * rng.random(len(rows)) ** 2, rng)
    _, n3 = surface.sample(rng, len(rows) * CRADLE_POOL)
    n3 = n3.reshape(len(rows), CRADLE_POOL, 3)
    across = np.abs(np.einsum("ijk,ik->ij", n3, n1[rows])) <= math.sin(cone)
    e3 = -n3[np.arange(len(rows)), np.argmax(across, axis=1)]  # the first across (none: any)
    e3 = _tilt(e3, cone * rng.random(len(rows)) ** 2, rng)
    c1 = np.cross(p1[rows] - com, d1[rows])
    c2 = np.cross(p2[rows] - com, d2[rows])
    with np.errstate(divide="ignore", invalid="ignore"):
        b = -a[rows] * np.einsum("ij,ij->i", c1, e3) / np.einsum("ij,ij->i", c2, e3)
        w = a[rows, None] * d1[rows] + b[:, None] * d2[rows]
        we = np.einsum("ij,ij->i", w, e3)
        c = -we + np.sqrt(we**2 - np.einsum("ij,ij->i", w, w) + 1.0)
        v = w + c[:, None] * e3
    good = np.isfinite(v).all(axis=1) & (b > 0) & (c > 0)
    u[rows[good]] = v[good] / np.linalg.norm(v[good], axis=1, keepdims=True)


def _third_contact(
    surface: Surface,
    com: np.ndarray,
    p1: np.ndarray,
    d1: np.ndarray,
    p2: np.ndarray,
    d2: np.ndarray,
    u: np.ndarray,
    a: np.ndarray,
    cone: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(p3 (k, 3), ok (k,)): the contact whose force balances gravity with the forces a d1, b d2.

    In units of Mg, at the posture u (the contacts push the object along u in all): the
    third force is ``f3 = u - a d1 - b d2`` and its moment about the COM
    ``m3 = -(a c1 + b c2)``, ``c = (p - com) x d``. A line of action with that moment
    exists when ``m3 . f3 = 0``; since ``c1 . d1 = c2 . d2 = 0`` this is linear in b given
    a. The third contact is where that line enters the hull (:meth:`Surface.enter`); ok
    where b > 0 and f3 lies within the friction cone (half-angle ``cone``) there.
    """
    c1, c2 = np.cross(p1 - com, d1), np.cross(p2 - com, d2)
    mixed = np.einsum("ij,ij->i", c1, d2) + np.einsum("ij,ij->i", c2, d1)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = -a * np.einsum("ij,ij->i", c1, u) / (np.einsum("ij,ij->i", c2, u) - a * mixed)
        f3 = u - a[:, None] * d1 - b[:, None] * d2
        m3 = -(a[:, None] * c1 + b[:, None] * c2)
        size = np.linalg.norm(f3, axis=1, keepdims=True)
        e = f3 / size
        line = com + np.cross(e, m3) / size  # the line's point nearest the COM
    ok = np.isfinite(b) & (b > 0) & np.isfinite(line).all(axis=1)
    p3, n3 = np.full_like(p1, np.nan), np.full_like(p1, np.nan)
    p3[ok], n3[ok] = surface.enter(line[ok], e[ok])
    with np.errstate(invalid="ignore"):
        ok &= np.einsum("ij,ij->i", e, -n3) >= math.cos(cone)  # NaN (a miss) compares False
    return p3, ok


def _rebalanced(
    surface: Surface,
    com: np.ndarray,
    seed: tuple[np.ndarray, np.ndarray, np.ndarray],
    k: int,
    rng: np.random.Generator,
    step: float,
    cone: float,
) -> np.ndarray:
    """(m, 3, 3), m <= k: moves of one seed that keep its balance (tries k).

    The seed is (positions (3, 3) [m], forces (3, 3) [Mg], posture u (3,)). Two of its
    contacts (the third drawn at random) move by ~step [m] along the surface, their force
    directions, the first's magnitude and the posture turn by ~step / size; the third
    contact is put where it balances them (:func:`_third_contact`). A Gaussian move of all
    three breaks the balance of a grasp that rests on the fingers (two equations on the
    contacts) and rarely holds; these moves stay on it.
    """
    P, F, u0 = seed
    j = rng.integers(0, 3, size=k)
    i1, i2 = (j + 1) % 3, (j + 2) % 3
    moved = surface.project(
        (np.stack([P[i1], P[i2]], axis=1) + rng.normal(scale=step / math.sqrt(3), size=(k, 2, 3))).reshape(
            -1, 3
        )
    )
    q = moved.positions.reshape(k, 2, 3)
    size = np.linalg.norm(F, axis=1)
    fallback = surface.project(P).normals  # a contact without force: along its normal
    D = np.where(size[:, None] > tol.idle_force, F / np.maximum(size, tol.idle_force)[:, None], -fallback)
    angle = step / surface.size
    d1 = _tilt(D[i1], np.abs(rng.normal(scale=angle, size=k)), rng)
    d2 = _tilt(D[i2], np.abs(rng.normal(scale=angle, size=k)), rng)
    u = _tilt(np.repeat(u0[None], k, axis=0), np.abs(rng.normal(scale=angle, size=k)), rng)
    a = size[i1] * np.exp(rng.normal(scale=angle, size=k))
    p3, ok = _third_contact(surface, com, q[:, 0], d1, q[:, 1], d2, u, a, cone)
    out = np.empty((k, 3, 3))
    rows = np.arange(k)
    out[rows, j], out[rows, i1], out[rows, i2] = p3, q[:, 0], q[:, 1]
    return out[ok]


def _random(surface: Surface, k: int, rng: np.random.Generator, out: _Sampled) -> None:
    """Three points uniform over the area (no structure: what a plain random search tries)."""
    p, _ = surface.sample(rng, 3 * k)
    out.points.extend(p.reshape(k, 3, 3))


def _clustered(
    surface: Surface, k: int, rng: np.random.Generator, spread: tuple[float, float], out: _Sampled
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
    sets = np.stack([p, p + d1[:, None] * t1, p + d2[:, None] * t3], axis=1)
    out.points.extend(_onto(surface, sets))


def cap_directions(u: np.ndarray, n: int, angle: float) -> np.ndarray:
    """(n, 3) unit directions spread evenly over the cap of half-angle ``angle`` [rad] around u, u first.

    A Fibonacci spiral on the cap: the i-th at polar angle ``angle * sqrt(i / (n - 1))``
    from u, at golden-angle steps of azimuth.
    """
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    a = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(u, a)
    i = np.arange(n)
    polar = angle * np.sqrt(i / max(n - 1, 1))
    azimuth = i * math.pi * (3.0 - math.sqrt(5.0))
    ring = np.cos(azimuth)[:, None] * a + np.sin(azimuth)[:, None] * b
    return np.cos(polar)[:, None] * u + np.sin(polar)[:, None] * ring


def _local(best: list[np.ndarray], k: int, rng: np.random.Generator, step: float) -> np.ndarray:
    """(k, 3, 3) perturbations of the best contact sets: each contact moved by ~step [m]."""
    base = np.array([best[i % len(best)] for i in range(k)]).reshape(k, 3, 3)
    return base + rng.normal(scale=step / math.sqrt(3), size=base.shape)


# ---- ranking and reasons ----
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


def _cost(sol: Solution) -> float:
    """A kept (feasible) solution's cost [N^2]."""
    return math.inf if sol.posture.cost is None else float(sol.posture.cost)


def _capacity(sol: Any) -> float:
    fr = sol.posture.friction
    if fr is None:
        return 0.0
    return math.inf if fr.push_capacity is None else float(fr.push_capacity)  # None: no push slips it


def _key(sol: Any) -> tuple[float, ...]:
    """A tie-breaker that does not depend on the order of evaluation."""
    return tuple(np.asarray(sol.contacts.positions).ravel().tolist())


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
