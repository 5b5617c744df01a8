"""Shipped grasps for the physics check's tests, solved once per process."""

from __future__ import annotations

import functools

from handpose.io.scene import Scene
from handpose.pipeline import simulation_input, solve
from handpose.sim.grasp import SimGrasp

MU = 0.5


@functools.lru_cache(maxsize=32)
def solved(obj: str, hand: str = "allegro_right", **scene) -> object:
    """A solution of a shipped object, planned with the default margins when mu is given."""
    return solve(Scene(object=obj, hand=hand, **scene))


def planned(obj: str = "box", hand: str = "allegro_right") -> SimGrasp:
    """The friction posture with the default margins (what `handpose solve --mu` plans)."""
    return simulation_input(solved(obj, hand, mu=MU))


def paper(obj: str = "box", hand: str = "allegro_right") -> SimGrasp:
    """The paper's frictionless posture and forces (some pull), simulated at mu 0.5."""
    return simulation_input(solved(obj, hand))
