"""Small helpers shared by the modules: read-only arrays and number checks."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .exceptions import InputError


def readonly(a: Any) -> np.ndarray:
    """Return a float copy of ``a`` that cannot be written to."""
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def positive_number(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a float, refusing non-numbers, non-finite values and values <= 0.

    Raises:
        InputError: naming ``name`` (and its unit) and the value given.
    """
    if isinstance(value, bool):
        raise InputError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a number, got {value!r}") from err
    if not math.isfinite(v) or v <= 0.0:
        unit_text = f" [{unit}]" if unit else ""
        raise InputError(f"{name} must be positive and finite{unit_text}, got {value!r}")
    return v


def mu_text(mu: Any) -> str:
    """Friction coefficients as text: ``0.5`` when all equal, else ``[0.5, 0.8, 0.5]``."""
    values = np.atleast_1d(np.asarray(mu, dtype=float))
    if np.all(values == values[0]):
        return f"{values[0]:g}"
    return "[" + ", ".join(f"{m:g}" for m in values) + "]"
