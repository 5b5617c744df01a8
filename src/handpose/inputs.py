"""What handpose accepts: the ranges of its inputs and the one function that checks each.

Every number a user gives passes through here, from the CLI, a scene or object TOML, or
the Python API, so a rule (mass or density, how mu is written, gravity's default) lives in
one place. Outside its range a value is refused with an :class:`InputError` that names the
range: handpose's solvers are exact inside these ranges, and a value outside them is
almost always a unit mistake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from handpose.exceptions import InputError
from handpose.tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

# numpy is imported inside the functions that need it: the CLI's help reads the defaults here

# ---- defaults: every entry point (CLI, solve, plan, batch, the model classes) reads these ----
DEFAULT_GRAVITY = 9.81  # [m/s^2]
DEFAULT_DENSITY = 1000.0  # [kg/m^3] water; used when neither mass nor density is known
DEFAULT_HAND = "none"  # point fingers
DEFAULT_METHOD = "closed_form"  # the frictionless optimum: the theorem
DEFAULT_TORQUE_LIMITS = True  # with a hand and friction, the posture search keeps the torques in
# the friction coefficient where one is needed and none is given: plan ranks grasps with it,
# and the physics check simulates a frictionless (paper's) solution with it
DEFAULT_MU = 0.5
# the margins friction grasps are planned with, by the pipeline and the model classes alike:
# forces that hold pushes of 0.3 M g along the six world axes (the check's pushes) within
# cones narrowed by a friction safety factor S, and no fixed squeeze. S is the smallest
# value of the grid in bench/bench_least_force.py with which every shipped grasp and every
# top-5 planned one held in all nine simulated cases and the 12 harder cases held at least
# as often as with the previous squeeze (FN = M g, S 2), in the hand and with point fingers
# (docs/friction.md, "Margins"; S 1.75 and 1.8 held fewer of them with point fingers).
DEFAULT_MARGIN = 1.85
DEFAULT_MIN_NORMAL_WEIGHTS = 0.0  # [Mg] per contact
DEFAULT_PUSH = 0.3  # [Mg] pushes along the six world axes the forces must hold (the check's)
# the least normal force of every contact under each push, as a share delta of its weight share:
# f_n >= delta M g / n in every pushed state (none at rest). The check's failures under a push
# are lost contacts, not slips (bench/capacity_egg_points.txt): a floor guards that failure
# directly where the margin S guards slipping. 0: no floor (bench/least_force_grid.txt)
DEFAULT_PUSH_FLOOR = 0.0
RESPONSES = ("min_norm", "stiffness")  # how the contact forces answer a push
# the response when none is given: the hand's own compliance where there is a hand (it
# matched MuJoCo's pad forces better; docs/friction.md, "Response models"), else the minimum-norm one
DEFAULT_RESPONSE_HAND = "stiffness"
DEFAULT_RESPONSE_POINTS = "min_norm"
DEFAULT_TOP = 5  # grasps a plan returns
DEFAULT_CANDIDATES = 400  # contact sets a plan samples without a hand ...
HAND_CANDIDATES = 1000  # ... and with one (its IK decides what is kept: more are needed)
DEFAULT_SEED = 0
DEFAULT_TIMEOUT = 600.0  # [s] per object of a batch: generous (a plan takes seconds)

# ---- accepted ranges, SI units (docs/cli.md, "Accepted values") ----
MASS = (1e-6, 1e6)  # [kg]: a milligram to a thousand tonnes
DENSITY = (0.1, 1e5)  # [kg/m^3]: aerogel to heavier than osmium
GRAVITY = (1e-3, 1e3)  # [m/s^2]
SIZE = (1e-4, 1e3)  # [m]: object size (largest extent) after scaling
MU = (0.0, 10.0)  # friction coefficient; below tol.mu_zero a contact is frictionless
CONTACTS = (3, 64)  # number of contacts
# the surface the fingers touch: the mesh's own ("mesh") or its convex hull ("hull", the
# paper's model of a convex object)
SURFACES = ("mesh", "hull")
DEFAULT_SURFACE = "mesh"
PUSH = (0.0, 10.0)  # [Mg] disturbance pushes of the friction model
PUSH_FLOOR = (0.0, 5.0)  # delta: the floor under a push in shares of M g / n (1: the whole share)
MARGIN = (1.0, 100.0)  # friction safety factor S
MIN_NORMAL_WEIGHTS = (0.0, 1000.0)  # [Mg] the squeeze FN, in object weights
# a plan's candidate contact sets: about 30 ms each, so 1e5 is about an hour. The screen runs in
# chunks of planner.SCREEN_CHUNK = 1024, so memory hardly grows with the count (peak RSS of a
# box's plan: 228 MB for 400 candidates, one chunk, and 255 MB for 1600, two; 78, 89, 92 MB
# for 400, 1600, 6400 were measured with chunks of 128; 10 million unchunked needed 7.4 GiB)
CANDIDATES = (1, 100_000)
TOP = (1, 1000)  # grasps a plan returns
SEED = (0, 2**63 - 1)


def _float(name: str, value: Any) -> float:
    if isinstance(value, bool) or isinstance(value, (list, tuple, dict)):
        raise InputError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a number, got {value!r}") from err


def number(name: str, value: Any, bounds: tuple[float, float], unit: str = "") -> float:
    """Return ``value`` as a float within ``bounds`` (both included).

    Raises:
        InputError: not a number (booleans are not numbers), not finite, or out of range;
            the message names the range and the unit.
    """
    v = _float(name, value)
    lo, hi = bounds
    unit_text = f" {unit}" if unit else ""
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {value!r}")
    if not lo <= v <= hi:
        raise InputError(f"{name} must be in [{lo:g}, {hi:g}]{unit_text}, got {value!r}")
    return v


def positive(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a positive finite float (a scale factor, say)."""
    v = _float(name, value)
    if not (math.isfinite(v) and v > 0.0):
        unit_text = f" [{unit}]" if unit else ""
        raise InputError(f"{name} must be positive and finite{unit_text}, got {value!r}")
    return v


def check_mass(value: Any) -> float:
    """Return a mass [kg] within :data:`MASS`."""
    return number("mass", value, MASS, "kg")


def check_density(value: Any) -> float:
    """Return a density [kg/m^3] within :data:`DENSITY`."""
    return number("density", value, DENSITY, "kg/m^3")


def check_gravity(value: Any) -> float:
    """Return a gravity magnitude [m/s^2] within :data:`GRAVITY`."""
    return number("gravity", value, GRAVITY, "m/s^2")


def check_scale(value: Any) -> float:
    """Return a mesh scale factor (mesh units -> metres): positive and finite."""
    return positive("scale", value)


def check_margin(value: Any) -> float:
    """Return a friction safety factor S within :data:`MARGIN`."""
    return number("margin", value, MARGIN)


def _min_normal_range(weight: float | None) -> str:
    lo, hi = MIN_NORMAL_WEIGHTS
    text = f"[{lo:g}, {hi:g} M g] N"
    if weight is not None:
        text += f" (M g = {weight:.6g} N here: [{lo * weight:.6g}, {hi * weight:.6g}] N)"
    return text


def check_min_normal(value: Any, weight: float | None = None) -> float:
    """Return a squeeze FN [N] within :data:`MIN_NORMAL_WEIGHTS` object weights.

    Args:
        value: the smallest normal force of every contact [N].
        weight: the object's weight M g [N], or None before the object is known (then only
            the lower bound can be checked; the message names the same range).

    Raises:
        InputError: not a finite number, or outside the range.
    """
    v = _float("min_normal", value)
    lo, hi = MIN_NORMAL_WEIGHTS
    top = math.inf if weight is None else hi * weight
    if not math.isfinite(v) or not lo * (weight or 0.0) <= v <= top:
        raise InputError(f"min_normal must be in {_min_normal_range(weight)}, got {value!r}")
    return v


def check_push(value: Any) -> float:
    """Return a push P [Mg] within :data:`PUSH`."""
    return number("push", value, PUSH, "Mg")


def check_push_floor(value: Any) -> float:
    """Return the push floor delta within :data:`PUSH_FLOOR` (None: :data:`DEFAULT_PUSH_FLOOR`).

    Under every push each of the n contacts keeps ``f_n >= delta M g / n``.
    """
    return number("push_floor", DEFAULT_PUSH_FLOOR if value is None else value, PUSH_FLOOR)


def default_response(hand: Any) -> str:
    """How the forces answer a push when none is said: see :data:`DEFAULT_RESPONSE_HAND`."""
    return DEFAULT_RESPONSE_POINTS if hand in (None, "none") else DEFAULT_RESPONSE_HAND


def check_response(value: Any, hand: Any = None) -> str:
    """Return a response model (one of :data:`RESPONSES`), or the default for ``hand`` if None.

    Raises:
        InputError: an unknown name, or ``stiffness`` without a hand (it is the hand's).
    """
    if value is None:
        return default_response(hand)
    if value not in RESPONSES:
        raise InputError(f"unknown response {value!r}; known: {', '.join(RESPONSES)}")
    if value == "stiffness" and hand in (None, "none"):
        raise InputError("the stiffness response needs a hand (--hand): without one the response is min_norm")
    return str(value)


def margins(margin: Any, min_normal: Any, weight: float, push: Any = None) -> tuple[float, float, float]:
    """(S, FN [N], P [Mg]) a friction grasp is planned with: the given ones, else the defaults, checked.

    The default squeeze is relative to the weight, ``DEFAULT_MIN_NORMAL_WEIGHTS * M g``, so
    that a heavy and a light object are held alike; so are the pushes, P M g.

    Args:
        margin: the friction safety factor S, or None for :data:`DEFAULT_MARGIN`.
        min_normal: the squeeze [N], or None for :data:`DEFAULT_MIN_NORMAL_WEIGHTS` x M g.
        weight: the object's weight M g [N].
        push: the pushes the forces must hold [Mg], or None for :data:`DEFAULT_PUSH`.
    """
    S = check_margin(DEFAULT_MARGIN if margin is None else margin)
    FN = check_min_normal(DEFAULT_MIN_NORMAL_WEIGHTS * weight if min_normal is None else min_normal, weight)
    P = check_push(DEFAULT_PUSH if push is None else push)
    return S, FN, P


def whole(name: str, value: Any, bounds: tuple[int, int]) -> int:
    """Return ``value`` as an int within ``bounds`` (both included); booleans are refused."""
    import numpy as np

    lo, hi = bounds
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise InputError(f"{name} must be a whole number in [{lo}, {hi}], got {value!r}")
    return int(value)


def default_candidates(hand: Any) -> int:
    """The candidate count a plan samples when none is given: more with a hand."""
    return DEFAULT_CANDIDATES if hand in (None, "none") else HAND_CANDIDATES


def check_plan_counts(top: Any, candidates: Any, seed: Any) -> tuple[int, int, int]:
    """(top, candidates, seed) of a plan, each within its range (:data:`TOP`, ...)."""
    return whole("top", top, TOP), whole("candidates", candidates, CANDIDATES), whole("seed", seed, SEED)


@dataclass(frozen=True)
class MassRule:
    """How an object's mass is decided: a mass, else a density, else the default density.

    Attributes:
        mass: [kg], or None when the mass follows from the density.
        density: [kg/m^3], or None when a mass is given.
        source: ``"mass"``, ``"density"`` or ``"default density"``.
    """

    mass: float | None
    density: float | None
    source: str


def check_surface(value: Any) -> str:
    """Return the surface model name (``"mesh"`` or ``"hull"``).

    Raises:
        InputError: anything else, naming the known ones.
    """
    if not isinstance(value, str) or value not in SURFACES:
        raise InputError(f"unknown surface {value!r}; known: {', '.join(SURFACES)}")
    return value


def mass_rule(mass: Any = None, density: Any = None, description: dict[str, Any] | None = None) -> MassRule:
    """Decide the mass: the given mass or density, else the description's, else 1000 kg/m^3.

    Raises:
        InputError: both a mass and a density given at one level, or a value out of range.
    """
    desc = description or {}
    for m, d, where in ((mass, density, ""), (desc.get("mass"), desc.get("density"), " in the description")):
        if m is not None and d is not None:
            raise InputError(f"give either mass or density{where}, not both")
        if m is not None:
            return MassRule(check_mass(m), None, "mass")
        if d is not None:
            return MassRule(None, check_density(d), "density")
    return MassRule(None, DEFAULT_DENSITY, "default density")


def parse_mu(value: Any) -> float | tuple[float, ...]:
    """Parse a friction coefficient, a list of them, or the text ``"0.5"`` / ``"0.5,0.8,0.5"``.

    Raises:
        InputError: not numbers, or outside :data:`MU`.
    """
    import numpy as np

    if isinstance(value, str):
        parts = [p for p in value.replace(" ", ",").split(",") if p]
        if not parts:
            raise InputError("mu: no value given")
        value = parts[0] if len(parts) == 1 else parts
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        if not value:
            raise InputError("mu: no value given")
        return tuple(number("mu", v, MU) for v in value)
    return number("mu", value, MU)


def check_mu(value: Any, n: int) -> np.ndarray:
    """Return per-contact friction coefficients (n,) from one value or one per contact.

    Coefficients below ``tol.mu_zero`` are set to 0 (frictionless).

    Raises:
        InputError: malformed, out of range, or a list of the wrong length.
    """
    import numpy as np

    parsed = parse_mu(value)
    arr = np.atleast_1d(np.asarray(parsed, dtype=float))
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise InputError(f"mu: give one value or one per contact ({n}), got {arr.size}")
    return np.where(arr < tol.mu_zero, 0.0, arr)


def parse_points(value: Any, what: str = "contacts") -> np.ndarray:
    """Parse points from a TOML list, an array, or the text ``"x,y,z;x,y,z;..."`` into (n, 3).

    Raises:
        InputError: malformed, boolean or non-finite values.
    """
    import numpy as np

    if isinstance(value, str):
        rows = [r for r in value.replace("\n", ";").split(";") if r.strip()]
        if not rows:
            raise InputError(f"{what}: no points given")
        parsed = []
        for k, row in enumerate(rows):
            parts = [p for p in row.replace(" ", ",").split(",") if p]
            if len(parts) != 3:
                raise InputError(f"{what}: point {k + 1} '{row.strip()}' must have 3 coordinates x,y,z")
            try:
                parsed.append([float(p) for p in parts])
            except ValueError as err:
                raise InputError(f"{what}: point {k + 1} '{row.strip()}' is not numeric") from err
        arr = np.array(parsed, dtype=float)
    else:
        if _holds_bool(value):
            raise InputError(f"{what}: coordinates must be numbers, got {value!r}")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise InputError(f"{what}: expected a list of [x, y, z] points, got {value!r}") from err
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise InputError(f"{what}: expected a list of [x, y, z] points, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{what}: coordinates must be finite")
    return arr


def _holds_bool(value: Any) -> bool:
    import numpy as np

    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == bool
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


def check_contact_count(n: int) -> None:
    """Refuse fewer than 3 or more than 64 contacts."""
    lo, hi = CONTACTS
    if n < lo:
        raise InputError(f"a grasp needs at least {lo} contacts, got {n}")
    if n > hi:
        raise InputError(f"at most {hi} contacts are supported, got {n}")


def parse_posture(value: Any) -> tuple[float, float]:
    """Parse the paper's angles ``"PHI,THETA"`` or a 2-list [deg] into two finite floats."""
    if isinstance(value, str):
        parts: list[Any] = [p for p in value.replace(" ", ",").split(",") if p]
    else:
        parts = list(value) if isinstance(value, (list, tuple)) else [value]
    if len(parts) != 2:
        raise InputError(f"posture must be PHI,THETA in degrees, got {value!r}")
    phi, theta = (_float("posture", p) for p in parts)
    if not (math.isfinite(phi) and math.isfinite(theta)):
        raise InputError(f"posture angles must be finite, got {value!r}")
    return phi, theta


def check_angles(phi: float, theta: float) -> tuple[float, float]:
    """Check the paper's angles [rad]: phi in [0, pi], theta in [-pi, pi].

    Raises:
        InputError: an angle is not finite or outside its range.
    """
    phi, theta = float(phi), float(theta)
    eps = tol.angle
    if not (math.isfinite(phi) and -eps <= phi <= math.pi + eps):
        raise InputError(f"posture phi must be in [0, 180] degrees, got {math.degrees(phi):.6g}")
    if not (math.isfinite(theta) and -math.pi - eps <= theta <= math.pi + eps):
        raise InputError(f"posture theta must be in [-180, 180] degrees, got {math.degrees(theta):.6g}")
    return min(max(phi, 0.0), math.pi), theta
