"""Running the cases: forks are exact, a settled case stops early with the full run's verdict."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("mujoco")

from handpose.io.report import case_dict  # noqa: E402
from handpose.sim import check as hsim  # noqa: E402
from handpose.sim import run as hrun  # noqa: E402
from handpose.sim.cases import Schedule  # noqa: E402
from handpose.tolerances import tol  # noqa: E402
from tests.sim.grasps import paper, planned  # noqa: E402

FULL = Schedule(settle_window=0.0)  # every case to the end, as each case was run before


def test_result_arrays_read_only():
    """The measured and planned forces and the motion handed out cannot be written to."""
    c = hsim.run_check(planned("egg", "none"), cases=["nominal"]).cases[0]
    for a in (c.forces, c.planned_forces, c.trajectory.object_poses):
        with pytest.raises(ValueError):
            a.flat[0] = 1.0


@pytest.mark.parametrize("hand", ["allegro_right", "none"])
def test_forked_cases_are_the_cases_run_alone(hand):
    """The pushed cases forked from the unpushed run are, number for number, each case run on its own."""
    sim = planned("egg", hand)
    cases = [c for c in hsim.default_cases() if c.name in ("nominal", "mass+20%", "push+x", "push-z")]
    cases.append(hsim.Case("pushed-heavy", mass_factor=1.2, push=(0.0, 0.1, 0.0)))
    forked = hrun.run_cases(hsim.SimModel(sim), cases, FULL)
    model = hsim.SimModel(sim)
    alone = [hrun.run_case(model, c, FULL) for c in cases]
    assert [case_dict(c) for c in forked] == [case_dict(c) for c in alone]
    for a, b in zip(forked, alone):
        np.testing.assert_array_equal(a.trajectory.object_poses, b.trajectory.object_poses)
        assert a.sim_time == pytest.approx(2.5)


@pytest.mark.parametrize("hand", ["allegro_right", "none"])
def test_settled_cases_stop_early_with_the_full_runs_verdict(hand):
    """A held grasp's cases stop once settled, each with the verdict of the full run.

    The pushed ones stop half a second after their push starts, nearly at the full run's drift;
    a grasp that falls falls the same way.
    """
    for sim in (planned("egg", hand), paper("box", hand)):
        cases = hsim.default_cases()
        full = hrun.run_cases(hsim.SimModel(sim), cases, FULL)
        fast = hsim.run_check(sim).cases
        assert [c.held for c in fast] == [c.held for c in full]
        for a, b in zip(fast, full):
            if b.held:
                assert a.sim_time < (1.5 if a.name.startswith("push") else 0.5) < b.sim_time
                assert a.drift_mm == pytest.approx(b.drift_mm, abs=0.05)
                assert a.creep_mm_s < tol.sim_settle * tol.sim_creep * 1000
            else:
                assert a.reasons == b.reasons and a.sim_time == b.sim_time


def test_a_case_near_a_limit_runs_to_the_end(monkeypatch):
    """A case whose drift would use more than the settle share of the limit is not stopped early.

    With the drift limit just above the nominal drift it runs to the end and holds; just below, fails.
    """
    sim = planned("box", "none")
    drift = hsim.run_check(sim, ["nominal"]).case("nominal").drift_mm / 1000
    for factor, held in ((1.2, True), (0.8, False)):
        monkeypatch.setattr(hrun, "tol", dataclasses.replace(tol, sim_drift=factor * drift))
        c = hsim.run_check(sim, ["nominal"]).case("nominal")
        assert c.held is held and c.sim_time == pytest.approx(2.5), (factor, c.reasons)
