"""The situations a grasp is simulated in, and the schedule of one case's run."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from handpose.exceptions import InputError

MU_FACTOR = 0.8  # the "mu-20%" case
MASS_FACTOR = 1.2  # the "mass+20%" case
PUSH = 0.3  # [Mg] the push of the push cases, at the COM


@dataclass(frozen=True)
class Case:
    """One simulated situation: the nominal grasp or a perturbation of it.

    Attributes:
        name: e.g. ``nominal``, ``mu-20%``, ``push+x``.
        mu_factor: simulated over planned friction coefficients.
        mass_factor: simulated over planned mass (and inertia); the plan is not changed.
        push: (3,) force at the COM, world, in units of the planned weight Mg.
    """

    name: str
    mu_factor: float = 1.0
    mass_factor: float = 1.0
    push: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Schedule:
    """When the loads of a case come in and how it is stepped and read [s].

    The object's weight and the feed-forward ramp in over ``gravity_ramp`` (contacts at
    exactly zero distance are not all active at t = 0); a push, if any, ramps in from
    ``push_start`` over ``push_ramp`` and is then held; the run ends at ``duration``, when
    the object has fallen, or once it has settled (:mod:`handpose.sim.run`).

    Attributes:
        gravity_ramp: the weight and feed-forward ramp in over this time [s].
        push_start: a push starts ramping in at this time [s].
        push_ramp: and is fully on this long after [s].
        duration: the longest run [s].
        sample_period: contacts, forces and torques are read at this period [s].
        frame_period: the motion is kept at this period, for the page's animation [s].
        creep_window: creep is the COM's displacement over the last this long, per second [s].
        settle_window: a case whose loads are all on settles once it has stayed still, by
            the margins of ``tol.sim_settle``, for this long [s]; 0 runs every case to
            ``duration``.
    """

    gravity_ramp: float = 0.3
    push_start: float = 1.0
    push_ramp: float = 0.3
    duration: float = 2.5
    sample_period: float = 0.005
    frame_period: float = 0.02
    creep_window: float = 1.0
    settle_window: float = 0.1


def default_cases() -> tuple[Case, ...]:
    """Return the nominal case, mu -20 %, mass +20 % and a push of 0.3 Mg along each world axis."""
    cases = [Case("nominal"), Case("mu-20%", mu_factor=MU_FACTOR), Case("mass+20%", mass_factor=MASS_FACTOR)]
    for k, axis in enumerate("xyz"):
        for sign, text in ((1.0, "+"), (-1.0, "-")):
            push = [0.0, 0.0, 0.0]
            push[k] = sign * PUSH
            cases.append(Case(f"push{text}{axis}", push=(push[0], push[1], push[2])))
    return tuple(cases)


def resolve_cases(cases: Iterable[Case | str] | None) -> tuple[Case, ...]:
    """Return the cases to run: Case objects as given, names looked up among the default cases.

    Raises:
        InputError: a name is not a default case's, or no case is given.
    """
    known = {c.name: c for c in default_cases()}
    if cases is None:
        return tuple(known.values())
    out = []
    for c in cases:
        if isinstance(c, Case):
            out.append(c)
        elif c in known:
            out.append(known[c])
        else:
            raise InputError(f"unknown case '{c}'; known: {', '.join(known)}")
    if not out:
        raise InputError("no case to run: give at least one")
    return tuple(out)
