"""The posture map: a valid PNG whose data has its minimum where the solver's optimum is."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from handpose.core.grasp import build_grasp
from handpose.core.posture import direction_from_angles, optimal_posture
from handpose.io.plot import plot_posture_map, posture_map
from handpose.io.scene import Scene
from handpose.pipeline import Solution, solve
from tests.conftest import EQUILATERAL, ISOSCELES, contact_set, point_object


def paper_solution(points) -> Solution:
    """A Solution for the paper's point examples (Mg = 1)."""
    obj = point_object(mass=1 / 9.81)
    contacts = contact_set(points)
    grasp = build_grasp(obj, contacts)
    return Solution(Scene(title="paper"), obj, contacts, grasp, optimal_posture(grasp), None)


def angle(a, b):
    return math.acos(min(1.0, float(direction_from_angles(*a) @ direction_from_angles(*b))))


def test_png_is_written_with_a_sensible_size(tmp_path):
    """The plot is a PNG of at least 800 x 400 pixels."""
    sol = solve(Scene(object="box"))
    plot_posture_map(sol, str(tmp_path / "m.png"))
    img = Image.open(tmp_path / "m.png")
    assert img.format == "PNG" and img.size[0] >= 800 and img.size[1] >= 400


def test_equilateral_map_is_eq21():
    """Equilateral triangle: V depends on phi only, (5 - 2 cos^2 phi)/9, minimum at phi = 0 (eq. 21-22)."""
    pm = posture_map(paper_solution(EQUILATERAL))
    expected = (5 - 2 * np.cos(pm.phi) ** 2) / 9
    np.testing.assert_allclose(pm.cost, np.tile(expected[:, None], (1, len(pm.theta))), rtol=1e-12)
    v, phi, _ = pm.minimum()
    assert v == pytest.approx(1 / 3) and phi == 0.0


def test_isosceles_map_minimum_is_eq29():
    """Isosceles right triangle: the map's minimum is at (theta, phi) = (90, 30) deg (eq. 29)."""
    pm = posture_map(paper_solution(ISOSCELES))
    v, phi, theta = pm.minimum()
    assert v == pytest.approx(1 / 3, rel=1e-12)
    assert math.degrees(theta) == pytest.approx(90.0) and math.degrees(phi) == pytest.approx(30.0)
    assert pm.optimum == pytest.approx((math.pi / 6, math.pi / 2))


@pytest.mark.parametrize("mu", [None, 0.5])
def test_map_minimum_matches_the_optimum(mu):
    """The grid's smallest V is within grid resolution of the solver's optimum, never below it.

    (With friction the kinks of V make the grid's best up to ~2 % above the optimum; planned
    here with a squeeze of one weight per finger and no pushes, whose V is smoother.)
    """
    from handpose.geometry.objects import load_object

    squeeze = {"margin": 2.0, "min_normal": load_object("cylinder").mass * 9.81, "push": 0.0} if mu else {}
    sol = solve(Scene(object="cylinder", mu=mu, **squeeze))
    pm = posture_map(sol)
    v, phi, theta = pm.minimum()
    assert v >= sol.posture.cost * (1 - 1e-9)
    step = float(pm.phi[1] - pm.phi[0])
    assert v <= sol.posture.cost * (1.02 if mu else 1.001)
    off = angle((phi, theta), pm.optimum)
    if mu is None:  # V(u) = V(-u): the antipode is just as good
        off = min(off, math.pi - off)
    assert off < 3 * step
    assert pm.model == ("friction" if mu else "frictionless")
