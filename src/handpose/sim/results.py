"""What a physics check found: per case, and the verdict (JSON and text: :mod:`handpose.io.report`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """The simulated motion of one case, for an animation.

    Attributes:
        times: (T,) [s].
        object_poses: (T, 4, 4) world <- the object's mesh frame.
        joints: the hand's joint names (empty without a hand).
        angles: (T, j) their angles [rad].
    """

    times: np.ndarray
    object_poses: np.ndarray
    joints: tuple[str, ...]
    angles: np.ndarray


@dataclass(frozen=True)
class CaseResult:
    """What happened in one case.

    Attributes:
        name: the case's name.
        held: whether every criterion passed.
        reasons: the criteria that failed, in words.
        drift_mm: COM displacement from the start at the end [mm].
        drift_deg: rotation from the start at the end [deg].
        creep_mm_s: COM displacement over the last creep window, per second [mm/s]; of a
            case that settled early, the largest rate over its settle window (NaN when the
            object fell).
        max_torque_ratio: largest |joint torque asked for| / limit over the run (None: no hand).
        lost_contacts: contacts whose pad pressed with less than ``tol.sim_lost_force``
            after the ramp.
        other_contacts: names of the geoms other than the pads that touched the object.
        forces: (n, 3) measured force of each pad on the object at the end, world [N].
        planned_forces: (n, 3) the planned forces, world [N].
        force_error: |measured - planned| / |planned| over all contacts, at the end.
        min_normal_force: smallest normal force of a pad after the ramp [N].
        sim_time: simulated time [s] (less than the schedule's duration when the object
            fell or settled early).
        warnings: MuJoCo's warnings during the run (instability, too many contacts, ...).
        trajectory: the motion, every frame period (not in the JSON).
    """

    name: str
    held: bool
    reasons: tuple[str, ...]
    drift_mm: float
    drift_deg: float
    creep_mm_s: float
    max_torque_ratio: float | None
    lost_contacts: tuple[int, ...]
    other_contacts: tuple[str, ...]
    forces: np.ndarray = field(repr=False)
    planned_forces: np.ndarray = field(repr=False)
    force_error: float
    min_normal_force: float
    sim_time: float
    warnings: tuple[str, ...] = ()
    trajectory: Trajectory | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class CheckResult:
    """The verdict of a physics check.

    Attributes:
        engine: ``"mujoco"``.
        version: the engine's version.
        ok: whether every case run held (by default the nominal case and all perturbations).
        cases: one result per case, in the order asked for.
        seconds: wall time of the whole check, model building included [s].
        build_seconds: wall time of building the model [s].
        torques: the feed-forward joint torques used, by joint name [N m] (empty: no hand).
        planned_torque_ratio: largest |feed-forward torque| / limit (None: no hand).
    """

    engine: str
    version: str
    ok: bool
    cases: tuple[CaseResult, ...]
    seconds: float
    build_seconds: float
    torques: dict[str, float]
    planned_torque_ratio: float | None

    def case(self, name: str) -> CaseResult:
        """Return the result of the case with that name.

        Raises:
            KeyError: no case of that name was run.
        """
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)
