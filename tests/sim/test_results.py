"""The check's results: a case is found by its name."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from handpose.sim import check as hsim  # noqa: E402
from tests.sim.grasps import paper  # noqa: E402


def test_case_by_name():
    """CheckResult.case returns the case of that name, and a KeyError for a name not run."""
    result = hsim.run_check(paper("box", "none"), cases=["nominal", "push+x"])
    assert result.case("push+x") is result.cases[1]
    with pytest.raises(KeyError):
        result.case("mu-20%")
