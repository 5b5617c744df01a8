"""The push capacity: the exact ray exit in the real cones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from tests.conftest import SHIPPED
from tests.friction.references import (
    G,
    P,
    shipped,
)


def _bisect_capacity(model, u, forces):
    """The largest P whose pushed states keep the real cones (mu, not mu / S), by bisection."""

    def holds(p):  # every contact pushes and stays within mu (the squeeze is a rest constraint)
        return all(
            (model.normal_forces(f) >= 0).all() and (model.friction_usage(f) <= 1 + 1e-12).all()
            for f in model.disturbed_forces(u, forces, p)
        )

    lo, hi = 0.0, 1.0
    while holds(hi):
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo


@pytest.mark.parametrize("name", SHIPPED)
def test_push_capacity_matches_bisection(name):
    """The exact ray exit equals bisection on the real cones, for squeezed and plain forces."""
    grasp = shipped(name)
    squeezed = {"min_normal": grasp.weight(G), "push": 0.0}
    compared = 0
    optimum = friction_result(grasp, 0.5, G, margin=2.0, push=P).push_direction  # the least force that holds
    for kwargs in (squeezed, {"min_normal": 0.5 * grasp.weight(G), "push": 0.2}, {"push": P}):
        model = FrictionModel(grasp, 0.5, G, margin=2.0, **kwargs)
        for u in [*fibonacci_sphere(6), optimum]:
            sol = model.solve(u)
            if not sol.feasible:
                continue
            compared += 1
            cap = model.push_capacity(u, sol.forces)
            assert cap == pytest.approx(_bisect_capacity(model, u, sol.forces), abs=1e-6)
    assert compared >= 3


@pytest.mark.parametrize("name", SHIPPED)
def test_push_capacity_is_the_reserve_of_the_margin(name):
    """At a least-force optimum: capacity >= P, strictly with S > 1 when a friction cone binds.

    With S = 1 the planned cones are the real ones and the capacity is the planned push P.
    """
    grasp = shipped(name)
    greater = 0
    for margin in (1.0, 1.5, 2.0):
        model = FrictionModel(grasp, 0.5, G, margin=margin, push=P)
        for u in fibonacci_sphere(8):
            sol = model.solve(u)
            if not sol.feasible:
                continue
            cap = model.push_capacity(u, sol.forces)
            # the planned cones (the old meaning): the planned mu / S, tight at P
            planned = FrictionModel(grasp, model.program.mu_plan, G, margin=1.0, push=P).push_capacity(
                u, sol.forces
            )
            assert planned == pytest.approx(P, rel=1e-5)
            if margin == 1.0:
                assert cap == pytest.approx(planned, rel=1e-12)
            else:  # no torque limits here: a friction cone binds, and the real cone holds more
                assert cap > P * (1 + 1e-3)
                greater += 1
    assert greater >= 2


def test_a_row_already_outside_at_rest_gives_no_capacity():
    """A linear row (a torque limit) violated at P = 0 ends the ray at 0, even if a push would ease it."""
    from handpose.friction.capacity import ray_exit

    assert ray_exit(np.array([-0.1]), np.array([1.0]), [1]) == 0.0
    assert ray_exit(np.array([0.1]), np.array([-1.0]), [1]) == pytest.approx(0.1)
    assert math.isinf(ray_exit(np.array([0.1]), np.array([1.0]), [1]))


def test_push_capacity_ends_where_a_normal_force_reaches_the_floor():
    """With a push floor the capacity ends where a contact slips or its f_n falls to delta M g / n.

    Bisection on both conditions agrees; the floor lowers the capacity where it is what fails first.
    """
    grasp = shipped("egg")
    Mg, delta = grasp.weight(G), 1.2
    lowered = 0
    floored = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=delta)
    free = FrictionModel(grasp, 0.5, G, margin=1.5, push=P, push_floor=0.0)
    for u in fibonacci_sphere(8):
        sol = floored.solve(u)
        if not sol.feasible:
            continue

        def holds(p, sol=sol, u=u):
            states = floored.disturbed_forces(u, sol.forces, p)
            return all(
                (floored.normal_forces(f) >= delta * Mg / grasp.n).all()
                and (floored.friction_usage(f) <= 1 + 1e-12).all()
                for f in states
            )

        lo, hi = 0.0, 4.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if holds(mid) else (lo, mid)
        cap = floored.push_capacity(u, sol.forces)
        assert cap == pytest.approx(lo, abs=1e-6)
        assert cap >= P - 1e-9  # the plan holds its own pushes above the floor
        lowered += cap < free.push_capacity(u, sol.forces) - 1e-6
    assert lowered >= 1
