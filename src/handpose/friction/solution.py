"""What the friction model answers: the forces at one posture, the costs at many."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForceSolution:
    """The optimal contact forces at one posture.

    Attributes:
        feasible: whether any force distribution within the constraints holds the object.
        u: (3,) push direction (opposite to gravity), mesh frame.
        cost: V = sum |f_i|^2 [N^2], or None when infeasible.
        forces: (n, 3) force each contact applies to the object, mesh axes [N], or None.
        internal: the internal-force coordinates a (units of Mg), or None.
    """

    feasible: bool
    u: np.ndarray
    cost: float | None
    forces: np.ndarray | None
    internal: np.ndarray | None


@dataclass(frozen=True)
class ForceBatch:
    """Optimal costs at many postures.

    Attributes:
        feasible: (B,) whether each posture can hold.
        cost: (B,) V [N^2] as a masked array, masked where the posture cannot hold (so
            ``cost.min()`` is the best feasible one).
    """

    feasible: np.ndarray
    cost: np.ma.MaskedArray
