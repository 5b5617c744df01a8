"""The push capacity: the largest push the planned forces hold in the real friction cones.

What fails under a push in simulation is a contact, not friction: a finger's normal force
goes to zero and it separates (bench/capacity_egg_points.txt). So the capacity ends where
the first contact would slip or where its normal force falls below the push floor
``delta M g / n`` (the plan's, :attr:`ReducedProgram.floor`), whichever comes first.
"""

from __future__ import annotations

import math

import numpy as np

from handpose.friction.cones import normal_block
from handpose.friction.program import ReducedProgram
from handpose.friction.response import push_vectors
from handpose.tolerances import tol


def push_capacity(p: ReducedProgram, u: np.ndarray, forces: np.ndarray) -> float | None:
    """The largest push P [Mg] the planned forces hold in the real friction cones.

    The rest forces fixed, each push ``+-P M g`` along a world axis answered by the
    model's response (``Phi_d``) must keep every contact in its real cone (mu, not the
    planned mu / S: the margin is reserve, and this measures it), its normal force at
    least the push floor ``delta M g / n`` (when the plan has one; the cone alone keeps it
    >= 0) and, with a hand, every joint within its torque limit: per state a ray ``x0 + P x1`` in a product of
    cones, whose exit is exact (:func:`ray_exit`). So at a least-force optimum with
    S > 1 it exceeds the planned P unless a torque limit binds; with S = 1 it is the
    planned P. 0 when the rest forces already sit on a cone's edge and a push moves
    them out; None when no push makes anything slip; 0 when frictionless contacts
    cannot balance a push at all.
    """
    if not p.push_balanced:
        return 0.0
    u = np.asarray(u, dtype=float)
    f = np.ravel(forces) / p.Mg
    C, dims = p.cone_block(p.mu)
    units = push_vectors(u[None], 1.0)[0]  # (6, 3)
    x0, x1 = C @ f, -(C @ p.Phi_d) @ units.T  # (m,), (m, 6): rows per unit P
    if p.floor > 0:  # f_n - delta / n >= 0 in every pushed state: the contact stays on
        Sn = normal_block(p.inward)
        x0 = np.concatenate([x0, Sn @ f - p.floor])
        x1 = np.vstack([x1, -(Sn @ p.Phi_d) @ units.T])
        dims = dims + [1] * p.n
    if p.torques is not None:
        scale = p.Mg * p.grasp.object.size
        tau = p.torques.torques(u, p.g, forces) / scale
        limit = p.torques.limits / scale
        x0 = np.concatenate([x0, limit - tau, limit + tau])
        x1 = np.vstack([x1, p.torque_push_rows(p.torques) @ units.T])
        dims = dims + [1] * (2 * len(limit))
    found = min(ray_exit(x0, x1[:, k], dims) for k in range(6))
    return None if math.isinf(found) else found


def ray_exit(x0: np.ndarray, x1: np.ndarray, dims: list[int]) -> float:
    """The largest s >= 0 with ``x0 + s x1`` in every cone (inf: the whole ray; 0: none beyond 0).

    Per second-order cone, ``phi(s) = t(s) - |v(s)|`` is concave, so the feasible s form an
    interval and its right end is the largest root of ``t^2 - |v|^2`` (a quadratic) where
    t >= 0; a half-line ends where its linear row reaches 0.
    """
    end, o = math.inf, 0
    for q in dims:
        t0, t1 = float(x0[o]), float(x1[o])
        block = np.concatenate([x0[o : o + q], x1[o : o + q]])
        size = tol.ray_boundary * max(1.0, float(np.abs(block).max()))
        if q == 1:
            if t0 < -size:
                end = 0.0  # already outside at s = 0 (e.g. a joint over its limit at rest)
            elif t1 < 0:
                end = min(end, max(0.0, -t0 / t1))
        else:
            v0, v1 = x0[o + 1 : o + q], x1[o + 1 : o + q]
            a = t1 * t1 - float(v1 @ v1)
            b = 2.0 * (t0 * t1 - float(v0 @ v1))
            c = t0 * t0 - float(v0 @ v0)
            roots = quadratic_roots(a, b, c, size)
            ahead = [r for r in roots if r >= 0.0 and t0 + r * t1 >= -size]
            if ahead:
                end = min(end, max(ahead))
            elif not t1 >= math.sqrt(max(0.0, float(v1 @ v1))) - size:
                end = 0.0  # neither a root ahead nor a ray inside: x0 itself is outside
        o += q
    return end


def quadratic_roots(a: float, b: float, c: float, small: float) -> list[float]:
    """Real roots of ``a s^2 + b s + c`` (the numerically stable formula; linear when a ~ 0)."""
    if abs(a) <= small * small:
        return [] if abs(b) <= small * small else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0:
        return []
    r = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    roots = [r / a]
    if r != 0.0:
        roots.append(c / r)
    return roots
