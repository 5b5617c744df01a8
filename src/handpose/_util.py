"""Small helpers shared by the modules: read-only arrays, finiteness, mu as text, optional imports."""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np

from handpose.exceptions import InputError, NumericalError
from handpose.tolerances import tol

# what a grasp without friction cannot do, in the words of every "no grasp" message
FRICTIONLESS_NOTE = "frictionless contacts push only along their normals"


def readonly(a: Any) -> np.ndarray:
    """Return a float copy of ``a`` that cannot be written to."""
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def require_finite(where: str, **values: Any) -> None:
    """Refuse to hand out a non-finite number: it is a bug, never an answer.

    Args:
        where: the result being built (for the message).
        values: named numbers or arrays; None (an absent value) is allowed.

    Raises:
        NumericalError: some value holds NaN or infinity.
    """
    for name, value in values.items():
        if value is None:
            continue
        arr = np.asarray(value, dtype=float)
        if not np.isfinite(arr).all():
            raise NumericalError(
                f"numerical failure: {where}.{name} is not finite; this is a bug in handpose, "
                "please report it with the input that caused it"
            )


def mu_text(mu: Any) -> str:
    """Friction coefficients as text: ``0.5`` when all equal, else ``[0.5, 0.8, 0.5]``."""
    values = np.atleast_1d(np.asarray(mu, dtype=float))
    if np.all(values == values[0]):
        return f"{values[0]:g}"
    return "[" + ", ".join(f"{m:g}" for m in values) + "]"


def frictionless(mu: Any) -> bool:
    """Whether every friction coefficient is below ``tol.mu_zero`` (no friction cone at all)."""
    return not np.any(np.atleast_1d(np.asarray(mu, dtype=float)) >= tol.mu_zero)


def distinct(value: float, limit: float, digits: int = 3) -> tuple[str, str]:
    """``value`` and ``limit`` as text, with as many significant digits as tell them apart.

    "error 0.1 mm, limit 0.1 mm" says nothing; "error 0.10004 mm, limit 0.1 mm" does.
    At least ``digits``; equal numbers print alike.
    """
    a, b = f"{value:.{digits}g}", f"{limit:.{digits}g}"
    for d in range(digits + 1, 18):
        if a != b:
            break
        a, b = f"{value:.{d}g}", f"{limit:.{d}g}"
    return a, b


def require_module(name: str, what: str, extra: str | None) -> ModuleType:
    """Import an optional module, or say in one line how to install it.

    Args:
        name: the module (``"dask.distributed"``).
        what: what needs it, for the message (``"handpose batch"``).
        extra: handpose's extra that installs it, or None for a plain dependency.

    Raises:
        InputError: the module cannot be imported; the message names
            ``pip install 'handpose[extra]'`` (or the package itself).
    """
    try:
        return importlib.import_module(name)
    except ImportError as err:
        top = name.split(".")[0]
        hint = f"pip install 'handpose[{extra}]'" if extra else f"pip install {top}"
        raise InputError(f"{what} needs {top}, which is not installed: {hint}") from err
