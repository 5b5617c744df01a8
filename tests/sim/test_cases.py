"""The cases: nine by default, names resolved, unknown ones refused."""

from __future__ import annotations

import numpy as np
import pytest

from handpose.exceptions import InputError
from handpose.sim import cases as hsim
from handpose.sim.cases import Case, resolve_cases


def test_default_cases():
    """Nine cases: nominal, mu -20 %, mass +20 % and a 0.3 Mg push along each world axis."""
    cases = hsim.default_cases()
    names = "nominal mu-20% mass+20% push+x push-x push+y push-y push+z push-z"
    assert [c.name for c in cases] == names.split()
    pushes = np.array([c.push for c in cases[3:]])
    np.testing.assert_array_equal(np.abs(pushes).sum(axis=1), hsim.PUSH)
    np.testing.assert_array_equal(pushes.sum(axis=0), 0.0)


def test_resolve_cases():
    """Names are looked up among the default cases, Case objects pass; none or unknown: InputError."""
    mine = Case("mine", push=(0.0, 0.1, 0.0))
    assert [c.name for c in resolve_cases(["push-z", mine])] == ["push-z", "mine"]
    assert resolve_cases(None) == hsim.default_cases()
    with pytest.raises(InputError, match="unknown case 'wobble'; known: nominal"):
        resolve_cases(["wobble"])
    with pytest.raises(InputError, match="no case to run"):
        resolve_cases([])
