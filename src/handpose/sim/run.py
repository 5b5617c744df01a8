"""Running the cases of a check: the loads over time, the readings, the stop, the verdict.

A case runs from the start state (:meth:`SimModel.reset`) under the loads of its
:class:`Schedule`: the object's weight and the feed-forward ramp in, then a push, if any.
Its state is read every ``sample_period`` (pad forces, other contacts, asked-for torques)
and the motion kept every ``frame_period``.

A run stops

- at ``duration``;
- as fallen, once the COM has moved ``tol.sim_fallen`` (it has failed);
- as settled, once every load is on and the object has stayed still for ``settle_window``:
  its largest displacement and turn rates over that window, extrapolated to ``duration``,
  use at most ``tol.sim_settle`` of the drift, turn and creep limits, every pad presses
  with at least ``lost force / tol.sim_settle``, the torques stayed ``tol.sim_settle_torque``
  below their limits, and nothing failed so far. Its inputs no longer change, so its
  verdict is the one the full run gives (measured on the bench grid: ``bench/bench_check.py``).

The cases of one model (the same mu and mass factors) are the same run until a push
starts; the pushed ones are forked from one run at ``push_start`` (an exact copy of its
state), so that their common prefix is simulated once.

A case holds when, at the end, the COM moved less than ``tol.sim_drift`` and the object
turned less than ``tol.sim_turn`` from its start; it crept less than ``tol.sim_creep`` over
the last ``creep_window`` (of a settled case: its rate over the settle window); nothing but
the pads touched the object; every pad pressed with at least ``tol.sim_lost_force`` Mg after
the gravity ramp; and the joint torques the controller asked for stayed within the limit.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from handpose._util import readonly
from handpose.sim.cases import Case, Schedule
from handpose.sim.engine import mujoco_module as _mujoco
from handpose.sim.model import SimModel, contact_forces
from handpose.sim.results import CaseResult, Trajectory
from handpose.tolerances import tol

_TINY = float(np.finfo(float).tiny)


def _smooth(x: float) -> float:
    """Smoothstep from 0 to 1 on [0, 1], clamped outside."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _angle(R: np.ndarray) -> float:
    """Rotation angle of a rotation matrix [rad]."""
    return math.acos(min(1.0, max(-1.0, (float(np.trace(R)) - 1.0) / 2.0)))


class Steps:
    """A schedule in steps of the model's timestep."""

    def __init__(self, schedule: Schedule, timestep: float):
        self.schedule = schedule
        self.total = round(schedule.duration / timestep)
        self.ramp = round(schedule.gravity_ramp / timestep)
        self.push_from = round(schedule.push_start / timestep)
        self.push_steps = round(schedule.push_ramp / timestep)
        self.every = max(1, round(schedule.sample_period / timestep))
        self.frame_every = max(1, round(schedule.frame_period / timestep))
        self.creep_from = self.total - round(schedule.creep_window / timestep)
        self.settle = round(schedule.settle_window / timestep)
        self.timestep = timestep

    def ramping(self, step: int) -> bool:
        """Whether a load changes during this step (the steps are then taken one at a time)."""
        return step < self.ramp or self.push_from <= step < self.push_from + self.push_steps

    def loading(self, step: int) -> bool:
        """Whether the loads are set at this step: while ramping, and once when each ramp is done."""
        return step <= self.ramp or self.push_from <= step <= self.push_from + self.push_steps

    def loaded(self, case: Case) -> int:
        """The first step at which every load of the case is on."""
        return self.push_from + self.push_steps if any(case.push) else self.ramp


class Loads:
    """The inputs of one case over time: the weight ramp, the feed-forward, the push."""

    def __init__(self, sm: SimModel, case: Case, steps: Steps):
        sim = sm.sim
        self.sm, self.steps = sm, steps
        self.push = np.asarray(case.push, dtype=float) * (sim.mass * sim.gravity)
        self.q_ik = sm.q_ik if sim.hand is not None else 0.0

    def apply(self, m: Any, d: Any, step: int) -> None:
        """Set the loads of a step at which they are set (:meth:`Steps.loading`; else they stay)."""
        sm, st = self.sm, self.steps
        if step <= st.ramp:
            s = _smooth(step / st.ramp)
            m.body_gravcomp[sm.object_body] = 1.0 - s  # the object's weight ramps in
            d.ctrl[:] = self.q_ik + s * sm.ctrl_ff
        d.xfrc_applied[sm.object_body, :3] = _smooth((step - st.push_from) / st.push_steps) * self.push


class Readings:
    """What a run measured along the way: torques, lost and other contacts, the motion."""

    def __init__(self, sm: SimModel, d: Any):
        self.sm = sm
        self.Mg = sm.sim.mass * sm.sim.gravity
        self.x0 = d.xipos[sm.object_body].copy()
        self.R0 = d.xmat[sm.object_body].reshape(3, 3).copy()
        self.max_ratio = 0.0
        self.lost: set[int] = set()
        self.others: set[str] = set()
        self.min_fn = math.inf
        self.x_creep: np.ndarray | None = None
        self.frames: list[tuple[float, np.ndarray, np.ndarray]] = []
        # (step, COM, rotation, smallest pad normal force) of the last settle window's samples
        # since the loads are all on
        self.still: deque[tuple[int, np.ndarray, np.ndarray, float]] = deque()

    def copy(self) -> Readings:
        """An independent copy (for a forked run)."""
        out = copy.copy(self)
        out.lost, out.others = set(self.lost), set(self.others)
        out.frames, out.still = list(self.frames), deque(self.still)
        return out

    def frame(self, d: Any) -> None:
        """Keep the object's placement and the joint angles at this time."""
        sm = self.sm
        T = np.eye(4)
        T[:3, :3] = d.xmat[sm.object_body].reshape(3, 3)
        T[:3, 3] = d.xpos[sm.object_body]
        angles = d.qpos[sm.joint_qpos].copy() if sm.sim.hand is not None else np.zeros(0)
        self.frames.append((float(d.time), T, angles))

    def sample(self, m: Any, d: Any, step: int, after_ramp: bool, loaded: bool) -> None:
        """Read the torques asked for and the contacts; after the ramp, the pads' normal forces."""
        sm = self.sm
        if sm.sim.hand is not None:
            asked = d.actuator_force + d.qfrc_gravcomp[sm.joint_dof]
            self.max_ratio = max(self.max_ratio, float((np.abs(asked) / sm.limits).max()))
        forces, others = contact_forces(sm, m, d)
        self.others |= others
        fn_min = math.inf
        if after_ramp:
            fn = np.einsum("ij,ij->i", forces, -sm.normals)
            fn_min = float(fn.min())
            self.min_fn = min(self.min_fn, fn_min)
            self.lost.update(int(i) for i in np.flatnonzero(fn < tol.sim_lost_force * self.Mg))
        if loaded:
            x = d.xipos[sm.object_body].copy()
            self.still.append((step, x, d.xmat[sm.object_body].reshape(3, 3).copy(), fn_min))

    def drift(self, d: Any) -> tuple[float, float]:
        """The COM's displacement [m] and the rotation [rad] from the start."""
        sm = self.sm
        x1 = d.xipos[sm.object_body]
        turn = _angle(d.xmat[sm.object_body].reshape(3, 3) @ self.R0.T)
        return float(np.linalg.norm(x1 - self.x0)), turn

    def settled(self, d: Any, steps: Steps, step: int) -> float | None:
        """The creep rate [m/s] if the case has settled at this step (module docstring), else None."""
        still = self.still
        while still and still[0][0] < step - steps.settle:
            still.popleft()
        if not still or still[0][0] > step - steps.settle or still[-1][0] != step:
            return None  # not still for a whole window yet
        if self.lost or self.others or self.max_ratio > 1.0 - tol.sim_settle_torque:
            return None
        _, x0, R0, _ = still[0]
        window = steps.settle * steps.timestep
        rate = max(float(np.linalg.norm(x - x0)) for _, x, _, _ in still) / window
        spin = max(_angle(R @ R0.T) for _, _, R, _ in still) / window
        fn = min(f for _, _, _, f in still)
        drift, turn = self.drift(d)
        remaining = (steps.total - step) * steps.timestep
        share = tol.sim_settle
        ok = (
            drift + rate * remaining <= share * tol.sim_drift
            and turn + spin * remaining <= share * tol.sim_turn
            and rate <= share * tol.sim_creep
            and fn * share >= tol.sim_lost_force * self.Mg
        )
        return rate if ok else None

    def trajectory(self, joints: Sequence[str]) -> Trajectory:
        """The kept motion."""
        times, poses, angles = zip(*self.frames)
        return Trajectory(
            times=readonly(times),
            object_poses=readonly(poses),
            joints=tuple(joints),
            angles=readonly(np.array(angles).reshape(len(times), -1)),
        )


class CaseRun:
    """One case simulated: stepped under its loads, read, stopped when the verdict is known.

    Args:
        sm: the scene.
        case: the case.
        steps: the schedule in steps.
        m, d: the model (set to the case's mu and mass) and the data this run steps.
    """

    def __init__(self, sm: SimModel, case: Case, steps: Steps, m: Any, d: Any):
        self.sm, self.case, self.steps, self.m, self.d = sm, case, steps, m, d
        mass, inertia, friction = sm.base
        m.geom_friction[sm.pad_geoms, 0] = friction * case.mu_factor
        m.body_mass[sm.object_body] = mass * case.mass_factor
        m.body_inertia[sm.object_body] = inertia * case.mass_factor
        sm.reset(m, d)
        self.loads = Loads(sm, case, steps)
        self.readings = Readings(sm, d)
        self.readings.frame(d)
        self.step = 0
        self.fell = False
        self.creep: float | None = None  # the rate when it settled
        self.result: CaseResult | None = None

    def fork(self, case: Case) -> CaseRun:
        """A run of another case with the same mu and mass, continuing from this run's state.

        Exact while both cases' loads are equal so far (a push that has not started).
        """
        out = copy.copy(self)
        out.case = case
        out.d = copy.copy(self.d)  # mj_copyData: the whole state, warnings included
        out.loads = Loads(self.sm, case, self.steps)
        out.readings = self.readings.copy()
        out.readings.still = deque(s for s in out.readings.still if s[0] >= self.steps.loaded(case))
        out.creep, out.result = None, None
        return out

    def advance(self, until: int, stop_settled: bool = True) -> None:
        """Step to ``until`` (at most to the end) or until the object fell, or settled.

        Args:
            until: the step to stop at.
            stop_settled: stop once settled; else keep stepping (a run forks later) with
                the verdict fixed when it settled.
        """
        if self.result is not None and stop_settled:
            return
        mujoco = _mujoco()
        m, d, st, r = self.m, self.d, self.steps, self.readings
        until = min(until, st.total)
        loaded = st.loaded(self.case)
        settle = st.schedule.settle_window > 0
        while self.step < until and not self.fell:
            step = self.step
            if st.loading(step):
                self.loads.apply(m, d, step)
            k = 1 if st.ramping(step) else min(st.every - step % st.every, until - step)
            mujoco.mj_step(m, d, k)
            self.step = step = step + k
            if r.x_creep is None and step >= st.creep_from:
                r.x_creep = d.xipos[self.sm.object_body].copy()
            if step % st.frame_every == 0:
                r.frame(d)
            if step % st.every == 0:
                r.sample(m, d, step, after_ramp=step >= st.ramp, loaded=step >= loaded)
                if np.linalg.norm(d.xipos[self.sm.object_body] - r.x0) > tol.sim_fallen:
                    self.fell = True
                elif settle and self.result is None and step < st.total:
                    self.creep = r.settled(d, st, step)
                    if self.creep is not None:
                        self.result = verdict(self)
                        if stop_settled:
                            return
                        self.creep = None  # keep stepping, for the forks
        if self.result is None and (self.fell or self.step >= st.total):
            # a last reading, also when the object fell during the ramp
            r.sample(m, d, self.step, after_ramp=True, loaded=False)
            self.result = verdict(self)


def verdict(run: CaseRun) -> CaseResult:
    """Decide whether the case held, from its run's state and readings now."""
    sm, d, r = run.sm, run.d, run.readings
    mujoco = _mujoco()
    warnings = tuple(
        f"{mujoco.mjtWarning(w).name} x{int(d.warning[w].number)}"
        for w in range(len(d.warning))
        if d.warning[w].number > 0
    )
    drift, turn = r.drift(d)
    x1 = d.xipos[sm.object_body]
    window = run.steps.schedule.creep_window
    if run.creep is not None:
        creep = run.creep
    else:
        creep = math.nan if r.x_creep is None else float(np.linalg.norm(x1 - r.x_creep)) / window
    forces, _ = contact_forces(sm, run.m, d)
    planned = np.asarray(sm.sim.forces, dtype=float)
    ferr = float(np.linalg.norm(forces - planned) / max(float(np.linalg.norm(planned)), _TINY))
    reasons = []
    if run.fell:
        reasons.append(f"fell: the COM moved {tol.sim_fallen * 1000:g} mm by t = {d.time:.2f} s")
    elif not drift < tol.sim_drift:
        reasons.append(f"the COM moved {drift * 1000:.2f} mm (limit {tol.sim_drift * 1000:g})")
    if not run.fell and not turn < tol.sim_turn:
        reasons.append(f"turned {math.degrees(turn):.2f} deg (limit {math.degrees(tol.sim_turn):g})")
    if not run.fell and not creep < tol.sim_creep:
        reasons.append(f"creeps {creep * 1000:.3f} mm/s (limit {tol.sim_creep * 1000:g})")
    if r.lost:
        reasons.append(f"lost contacts {sorted(r.lost)}")
    if r.others:
        reasons.append(f"touched by {', '.join(sorted(r.others))}")
    hand = sm.sim.hand is not None
    if hand and not r.max_ratio <= 1.0:
        reasons.append(f"joint torque {r.max_ratio:.2f} x the limit")
    if warnings:
        reasons.append(f"MuJoCo warned: {', '.join(warnings)}")
    return CaseResult(
        name=run.case.name,
        held=not reasons,
        reasons=tuple(reasons),
        drift_mm=drift * 1000,
        drift_deg=math.degrees(turn),
        creep_mm_s=creep * 1000,
        max_torque_ratio=r.max_ratio if hand else None,
        lost_contacts=tuple(sorted(r.lost)),
        other_contacts=tuple(sorted(r.others)),
        forces=readonly(forces),
        planned_forces=readonly(planned),
        force_error=ferr,
        min_normal_force=r.min_fn,
        sim_time=float(d.time),
        warnings=warnings,
        trajectory=r.trajectory(sm.joints),
    )


def run_case(sm: SimModel, case: Case, schedule: Schedule | None = None) -> CaseResult:
    """Simulate one case from the start state, on the scene's own model and data."""
    steps = Steps(schedule or Schedule(), float(sm.model.opt.timestep))
    run = CaseRun(sm, case, steps, sm.model, sm.data)
    run.advance(steps.total)
    if run.result is None:
        raise AssertionError("a finished run has a verdict")  # pragma: no cover
    return run.result


def run_cases(
    sm: SimModel, cases: Sequence[Case], schedule: Schedule | None = None
) -> tuple[CaseResult, ...]:
    """Simulate cases, each as :func:`run_case` would, sharing the runs' common prefixes.

    The cases with the same mu and mass factors are one run until ``push_start``: the
    unpushed ones are that run, the pushed ones forks of it.
    """
    steps = Steps(schedule or Schedule(), float(sm.model.opt.timestep))
    groups: dict[tuple[float, float], list[int]] = {}
    for i, c in enumerate(cases):
        groups.setdefault((c.mu_factor, c.mass_factor), []).append(i)
    out: dict[int, CaseResult] = {}
    for (mu, mass), members in groups.items():
        still = [i for i in members if not any(cases[i].push)]
        pushed = [i for i in members if any(cases[i].push)]
        base_case = cases[still[0]] if still else Case("prefix", mu_factor=mu, mass_factor=mass)
        base = CaseRun(sm, base_case, steps, sm.model, sm.data)
        runs = []
        if pushed:
            base.advance(steps.push_from, stop_settled=False)
            runs = [(i, base.fork(cases[i])) for i in pushed]
        if still:
            base.advance(steps.total)
            first = _finished(base)
            for i in still:
                out[i] = dataclasses.replace(first, name=cases[i].name)
        for i, run in runs:
            run.advance(steps.total)
            out[i] = _finished(run)
    return tuple(out[i] for i in range(len(cases)))


def _finished(run: CaseRun) -> CaseResult:
    if run.result is None:
        raise AssertionError("a finished run has a verdict")  # pragma: no cover
    return run.result
