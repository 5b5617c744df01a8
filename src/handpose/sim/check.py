"""Physics check of a grasp: simulate it in MuJoCo and report whether it holds.

The pieces, by job: :mod:`handpose.sim.grasp` (the input and the model's settings),
:mod:`handpose.sim.model` (the MuJoCo scene), :mod:`handpose.sim.cases` (the cases and
their schedule), :mod:`handpose.sim.run` (running the cases and the verdict) and
:mod:`handpose.sim.results` (what was found; its JSON and text: :mod:`handpose.io.report`).
MuJoCo is an optional extra (``pip install 'handpose[sim]'``), imported only when used.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

from handpose.exceptions import InputError
from handpose.sim.cases import Case, Schedule, default_cases, resolve_cases
from handpose.sim.engine import ENGINE
from handpose.sim.engine import mujoco_module as _mujoco
from handpose.sim.grasp import SimGrasp, SimHand, SimSettings, check_input
from handpose.sim.model import SimModel
from handpose.sim.results import CaseResult, CheckResult, Trajectory
from handpose.sim.run import run_case, run_cases

__all__ = [
    "ENGINE",
    "Case",
    "CaseResult",
    "CheckResult",
    "Schedule",
    "SimGrasp",
    "SimHand",
    "SimModel",
    "SimSettings",
    "Trajectory",
    "check_input",
    "default_cases",
    "hand_torques",
    "run_case",
    "run_check",
]


def hand_torques(
    sim: SimGrasp, gravity: bool = True, settings: SimSettings | None = None
) -> dict[str, float]:
    """Return the feed-forward joint torques ``g(q) + sum_i J_i^T f_i`` of a grasp, by joint [N m].

    Computed in MuJoCo at the IK angles (g: bias force at rest; J_i: ``mj_jac`` at contact i
    on its tip link; f_i: the planned force of contact i on the object).

    Raises:
        InputError: the grasp has no hand, MuJoCo is missing, or the input is malformed.
    """
    if sim.hand is None:
        raise InputError("joint torques need a hand: SimGrasp.hand is None")
    return SimModel(sim, settings).hand_torques(gravity)


def run_check(
    sim: SimGrasp,
    cases: Iterable[Case | str] | None = None,
    settings: SimSettings | None = None,
    schedule: Schedule | None = None,
) -> CheckResult:
    """Simulate a grasp in MuJoCo and report whether it holds.

    Args:
        sim: the grasp.
        cases: Case objects or names of default cases; None runs every default case
            (:func:`default_cases`).
        settings: model parameters (default: :class:`SimSettings`).
        schedule: the loads' timing and the stop (default: :class:`Schedule`).

    Returns:
        The verdict; ``ok`` when every case run held.

    Raises:
        InputError: MuJoCo is missing (``pip install 'handpose[sim]'``), the input is
            malformed, or a case name is unknown.
    """
    mujoco = _mujoco()
    t0 = time.perf_counter()
    todo = resolve_cases(cases)
    model = SimModel(sim, settings)
    built = time.perf_counter() - t0
    results = run_cases(model, todo, schedule)
    ratio = None
    if sim.hand is not None:
        ratio = max(abs(v) / sim.hand.limit(j) for j, v in model.torques.items())
    return CheckResult(
        engine=ENGINE,
        version=mujoco.__version__,
        ok=all(r.held for r in results),
        cases=results,
        seconds=time.perf_counter() - t0,
        build_seconds=built,
        torques=dict(model.torques),
        planned_torque_ratio=ratio,
    )
