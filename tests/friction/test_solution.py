"""The answers of the friction model: exported from handpose, frozen, and what the model returns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import handpose
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.solution import ForceBatch, ForceSolution
from tests.friction.references import PLAIN, G, shipped


def test_the_answers_are_the_exported_frozen_types():
    """handpose.ForceSolution / ForceBatch are these classes; a solution cannot be changed."""
    assert handpose.ForceSolution is ForceSolution and handpose.ForceBatch is ForceBatch
    model = FrictionModel(shipped("egg"), 0.5, G, **PLAIN)
    sol = model.solve(np.array([0.0, 0.0, 1.0]))
    batch = model.solve_many(fibonacci_sphere(30))
    assert isinstance(sol, ForceSolution) and isinstance(batch, ForceBatch)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.cost = 0.0  # type: ignore[misc]
    assert not sol.forces.flags.writeable
    np.testing.assert_array_equal(np.ma.getmaskarray(batch.cost), ~batch.feasible)
