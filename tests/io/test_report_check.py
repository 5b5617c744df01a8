"""The physics check's JSON and summary lines (io.report.check_dict, check_summary_lines)."""

from __future__ import annotations

import json

import pytest

mujoco = pytest.importorskip("mujoco")

from handpose.io.report import check_dict, check_summary_lines  # noqa: E402
from handpose.sim import check as hsim  # noqa: E402
from tests.sim.grasps import paper  # noqa: E402


def test_json_plain_and_finite():
    """to_dict() is JSON without NaN: a case that fell reports its creep as null."""
    result = hsim.run_check(paper("box", "none"), cases=["nominal", "mass+20%"])
    doc = json.loads(json.dumps(check_dict(result), allow_nan=False))
    assert doc["engine"] == "mujoco" and doc["version"] == mujoco.__version__
    assert doc["ok"] is False
    assert doc["cases"][0]["creep_mm_s"] is None
    assert doc["planned_torque_ratio"] is None and doc["torques"] == {}
    assert len(doc["cases"][0]["forces"]) == 3


def test_check_summary_lines():
    """One verdict line, then one line per case naming why it failed."""
    result = hsim.run_check(paper("box", "none"), cases=["nominal"])
    lines = check_summary_lines(result)
    assert lines[0] == f"check     mujoco {mujoco.__version__}: FAILS"
    assert len(lines) == 2 and lines[1].startswith("  nominal") and "FAILED: fell" in lines[1]
