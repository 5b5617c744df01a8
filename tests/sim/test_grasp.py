"""The check's input: wrong shapes and values are InputErrors naming the field."""

from __future__ import annotations

import dataclasses

import pytest

from handpose.exceptions import InputError

pytest.importorskip("mujoco")

from handpose.sim import check as hsim  # noqa: E402
from handpose.sim.grasp import check_input  # noqa: E402
from tests.sim.grasps import planned  # noqa: E402


def test_bad_input():
    """Wrong shapes and values are InputErrors that say which field, from check_input and run_check."""
    sim = planned("box", "none")
    check_input(sim)
    with pytest.raises(InputError, match="forces"):
        hsim.run_check(dataclasses.replace(sim, forces=sim.forces[:2]))
    with pytest.raises(InputError, match="mass"):
        hsim.run_check(dataclasses.replace(sim, mass=-1.0))
    with pytest.raises(InputError, match="normals"):
        hsim.run_check(dataclasses.replace(sim, normals=2 * sim.normals))
