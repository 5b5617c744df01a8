"""What a hand's thumb and two fingers can span when they oppose each other (its reach).

The planner draws contact sets the hand can make from it: the thumb-to-fingers aperture
and the index-to-middle spacing come from the hand's model, not from constants.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["REACH_PERCENTILES", "REACH_SAMPLES", "SPACING_SLACK", "Reach", "hand_reach"]

REACH_SAMPLES = 4000  # finger configurations sampled to find a hand's reach
REACH_PERCENTILES = (2.0, 98.0)  # of the opposing configurations' apertures and spacings
SPACING_SLACK = 0.002  # [m] index and middle tips stay this much farther apart than touching
OPPOSING = 0.5  # cosine: the pads face each other, and the gap between them, at least this much


@dataclass(frozen=True)
class Reach:
    """What a hand's thumb and two fingers can span when they oppose each other.

    Attributes:
        aperture: (lo, hi) distance from the thumb's tip centre to the midpoint of the
            index and middle tip centres [m].
        spacing: (lo, hi) distance between the index and middle tip centres [m].
        tip_radius: fingertip radius [m].
    """

    aperture: tuple[float, float]
    spacing: tuple[float, float]
    tip_radius: float

    @property
    def width(self) -> tuple[float, float]:
        """(lo, hi) object widths between the thumb's and the fingers' contacts [m]."""
        return self.aperture[0] - 2 * self.tip_radius, self.aperture[1] - 2 * self.tip_radius


def hand_reach(name: str | Path) -> Reach:
    """The reach of a hand (cached per hand file): sampled opposing configurations of its fingers.

    Finger joint angles are drawn uniformly within their limits (a fixed seed); a
    configuration opposes when the thumb's pad faces the index and middle pads across the
    gap between them. The 2nd and 98th percentiles of those configurations' apertures and
    spacings are the ranges.
    """
    from handpose.hand.model import hand_path

    return _reach(hand_path(name))


@functools.lru_cache(maxsize=8)
def _reach(path: Path) -> Reach:
    import pinocchio as pin

    from handpose.hand.model import load_hand

    hand = load_hand(path)
    model, data = hand.model, hand.model.createData()
    rng = np.random.default_rng(0)  # the hand's reach does not depend on the plan's seed
    joints = [j for f in ("thumb", "index", "middle") for j in hand.spec.fingers[f].joints]
    rows = [hand.idx_q[j] for j in joints]
    lo, hi = hand.lower[rows], hand.upper[rows]
    pad = hand.spec.pad_axis
    apertures, spacings = [], []
    q = hand.neutral()
    for _ in range(REACH_SAMPLES):
        q[rows] = rng.uniform(lo, hi)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        P, R = hand.grasp_tips(data)
        pads = R @ pad
        mid = 0.5 * (P[1] + P[2])
        v = mid - P[0]
        dist = float(np.linalg.norm(v))
        v /= dist
        # opposing: the thumb's pad faces the fingers' pads, and each faces the other side
        facing = (-pads[0] @ pads[1], -pads[0] @ pads[2], pads[0] @ v, -pads[1] @ v, -pads[2] @ v)
        if min(facing) > OPPOSING:
            apertures.append(dist)
            spacings.append(float(np.linalg.norm(P[1] - P[2])))
    r = hand.spec.tip_radius
    a = np.percentile(apertures, REACH_PERCENTILES)
    s = np.percentile(spacings, REACH_PERCENTILES)
    return Reach((float(a[0]), float(a[1])), (max(float(s[0]), 2 * r + SPACING_SLACK), float(s[1])), r)
