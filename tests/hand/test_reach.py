"""A hand's reach: the spans of its opposing finger configurations, from its model, cached."""

from __future__ import annotations

import pytest

import handpose
from handpose.hand.ik import chain_span
from handpose.hand.model import load_hand
from handpose.hand.reach import Reach, hand_reach


def test_the_hand_reach_comes_from_its_model():
    """The Allegro's opposing aperture and spacing ranges are plausible and below its chain span."""
    reach = hand_reach("allegro_right")
    lo, hi = reach.aperture
    assert 0.02 < lo < hi < 0.25
    s_lo, s_hi = reach.spacing
    assert 2 * reach.tip_radius <= s_lo < s_hi < 0.2
    assert hi <= chain_span(load_hand("allegro_right"))


def test_the_reach_is_cached_and_exported():
    """One hand, one Reach object (sampled once per process); ``handpose.hand_reach`` is this function."""
    assert hand_reach("allegro_right") is hand_reach("allegro_right")
    assert handpose.hand_reach is hand_reach


def test_the_width_is_the_aperture_less_two_tip_radii():
    """The object width between the contacts is the tip-centre aperture minus a tip radius each side."""
    reach = Reach(aperture=(0.05, 0.12), spacing=(0.03, 0.05), tip_radius=0.01)
    assert reach.width == pytest.approx((0.03, 0.1), abs=1e-15)
