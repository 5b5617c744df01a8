"""Independent references and helpers shared by the friction tests: the physics written directly."""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.core.posture import rotation_to_world
from handpose.geometry.objects import load_object
from tests.conftest import contact_set, point_object

G = 9.81


P = 0.3


# the plain Coulomb model (the classes default to inputs.py's margins)
PLAIN = {"margin": 1.0, "min_normal": 0.0, "push": 0.0}


class Reference:
    """The fixed-posture problem in cvxpy + Clarabel, written from the physics directly.

    Variables: all contact forces f (3n). Constraints: L f = w (force and torque balance
    against gravity), f_i . (-n_i) >= 0 and |f_i - f_in (-n_i)| <= mu_i f_in. Objective:
    sum |f_i|^2. Parametrized by the wrench, so one problem serves every posture.
    """

    def __init__(self, grasp, mu):
        n = grasp.n
        self.grasp = grasp
        self.f = cp.Variable(3 * n)
        self.w = cp.Parameter(6)
        normals = np.asarray(grasp.contacts.normals)
        cons = [np.asarray(grasp.L) @ self.f == self.w]
        for i in range(n):
            fi = self.f[3 * i : 3 * i + 3]
            fn = -normals[i] @ fi
            ft = fi + fn * normals[i]
            cons += [fn >= 0, ft == 0] if mu[i] == 0 else [fn >= 0, cp.SOC(mu[i] * fn, ft)]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.f)), cons)

    def solve(self, u):
        """(feasible, optimal value) at push direction u; (None, None) if Clarabel gives up."""
        self.w.value = np.asarray(self.grasp.wrench(u, G))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # cvxpy's 'may be inaccurate': the status says it
                self.problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:  # near-degenerate random problems, not handpose's
            return None, None
        if self.problem.status.endswith("inaccurate"):  # the reference is unsure: no verdict
            return None, None
        ok = self.problem.status == "optimal"
        return ok, (self.problem.value if ok else math.inf)


class MarginReference(Reference):
    """The reference with margins: |f_t| <= (mu / S) f_n and f_n >= FN, from the physics directly."""

    def __init__(self, grasp, mu, margin, min_normal):
        n = grasp.n
        self.grasp = grasp
        self.f = cp.Variable(3 * n)
        self.w = cp.Parameter(6)
        normals = np.asarray(grasp.contacts.normals)
        cons = [np.asarray(grasp.L) @ self.f == self.w]
        for i in range(n):
            fi = self.f[3 * i : 3 * i + 3]
            fn = -normals[i] @ fi
            cons += [fn >= min_normal, cp.SOC(mu[i] / margin * fn, fi + fn * normals[i])]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.f)), cons)


class RobustReference:
    """The robust program in cvxpy + Clarabel on all 3n forces, written from the physics.

    minimize |f|^2 s.t. L f = w(u); every contact in its cone |f_t| <= (mu / S) f_n at rest
    and in each disturbed state f + L^+ (-p_k, -c x p_k), p_k = +-P M g R(u)^T e_j the push
    on the object at its COM c (R the reported rotation mesh -> world); with a torque map, |tau| <= limits in
    every state, tau = gravity (-g u) + contact f; with a floor delta, f_n >= delta M g / n
    in each disturbed state.
    """

    def __init__(self, grasp, mu, margin, push, torques=None, stiffness=None, floor=0.0):
        self.grasp, self.mu, self.push, self.torques = grasp, mu / margin, push, torques
        self.floor = floor * grasp.weight(G) / grasp.n  # f_n >= delta M g / n under each push
        self.L = np.asarray(grasp.L)
        if stiffness is None:
            self.Lp = np.linalg.pinv(self.L)
        else:  # springs K at the contacts: the object's twist x with L K L^T x = w, forces K L^T x
            K = stiffness
            self.Lp = K @ self.L.T @ np.linalg.inv(self.L @ K @ self.L.T)
        self.inward = -np.asarray(grasp.contacts.normals)

    def states(self, u):
        """The forces' change in each state: 0 at rest, then the response to each of the six pushes."""
        Mg = self.grasp.weight(G)
        R = rotation_to_world(u)
        arm = np.asarray(self.grasp.object.com) - np.asarray(self.grasp.reference)  # the push acts at the COM
        out = [np.zeros(self.L.shape[1])]
        for sign in (1.0, -1.0):
            for j in range(3):
                p = sign * self.push * Mg * R[j]  # world axis j in the mesh frame
                out.append(self.Lp @ np.concatenate([-p, np.cross(arm, -p)]))
        return out

    def solve(self, u):
        """(optimal value, (n, 3) forces) at push direction u, or (None, None)."""
        f = cp.Variable(self.L.shape[1])
        cons = [self.L @ f == np.asarray(self.grasp.wrench(u, G))]
        for k, d in enumerate(self.states(u)):
            x = f + d
            for i in range(self.grasp.n):
                xi = x[3 * i : 3 * i + 3]
                fn = self.inward[i] @ xi
                cons.append(cp.SOC(self.mu * fn, xi - fn * self.inward[i]))
                if k > 0 and self.floor > 0:  # the push floor: pushed states only
                    cons.append(fn >= self.floor)
            if self.torques is not None:
                tau = self.torques.gravity @ (-G * u) + self.torques.contact @ x
                cons += [tau <= self.torques.limits, -tau <= self.torques.limits]
        prob = cp.Problem(cp.Minimize(cp.sum_squares(f)), cons)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL)
        if prob.status != "optimal":
            return None, None
        return prob.value, f.value.reshape(-1, 3)


def random_grasp(rng, n=3):
    """Contacts on a ball of radius 4 cm around an offset COM, outward normals."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    com = rng.uniform(-0.01, 0.01, 3)
    obj = point_object(mass=rng.uniform(0.1, 1.0), com=com)
    return build_grasp(obj, contact_set(0.04 * d, normals=d))


def shipped(name):
    """The grasp of a shipped object on its default contacts."""
    obj = load_object(name)
    return build_grasp(obj, project_contacts(obj, obj.default_contacts))


def agreeing(model, ref, U):
    """(solution, reference value) at each direction both find feasible; the verdicts must agree."""
    for u in U:
        sol = model.solve(u)
        ok, value = ref.solve(u)
        if ok is None:  # the reference gave no verdict
            continue
        assert sol.feasible == ok
        if ok:
            yield sol, value


def spd(rng, n):
    """A random (3n, 3n) symmetric positive definite stiffness."""
    A = rng.normal(size=(3 * n, 3 * n))
    return A @ A.T + 3 * n * np.eye(3 * n)
