"""The object posture that minimizes grasp contact forces, and a hand that holds it.

The public API, by concept (each name is importable from here; the modules are listed in
the docs' architecture page). Heavy optional libraries (MuJoCo, Dask, meshcat, matplotlib)
load only inside the functions that need them.
"""

from __future__ import annotations

from handpose._version import __version__
from handpose.core.contacts import ContactSet, contact_frame, project_contacts
from handpose.core.grasp import Grasp, build_grasp
from handpose.core.posture import PostureResult, evaluate_posture, optimal_posture
from handpose.exceptions import (
    ContactError,
    HandposeError,
    HandposeWarning,
    InputError,
    MeshError,
    NumericalError,
    UnknownName,
    Unrealizable,
)
from handpose.friction.model import FrictionModel
from handpose.friction.result import friction_result
from handpose.friction.solution import ForceBatch, ForceSolution
from handpose.geometry.objects import RigidObject, load_object, shipped_objects
from handpose.hand.ik import HandResult, solve_hand
from handpose.hand.reach import hand_reach
from handpose.hand.torques import torque_map
from handpose.io.plot import plot_posture_map
from handpose.io.scene import Scene, load_scene
from handpose.io.viewer import export_html, export_plan_html
from handpose.pipeline import Solution, check, solve
from handpose.planning.batch import run_batch
from handpose.planning.planner import Plan, plan
from handpose.tolerances import tol

__all__ = [
    "ContactError",
    "ContactSet",
    "ForceBatch",
    "ForceSolution",
    "FrictionModel",
    "Grasp",
    "HandResult",
    "HandposeError",
    "HandposeWarning",
    "InputError",
    "MeshError",
    "NumericalError",
    "Plan",
    "PostureResult",
    "RigidObject",
    "Scene",
    "Solution",
    "UnknownName",
    "Unrealizable",
    "__version__",
    "build_grasp",
    "check",
    "contact_frame",
    "evaluate_posture",
    "export_html",
    "export_plan_html",
    "friction_result",
    "hand_reach",
    "load_object",
    "load_scene",
    "optimal_posture",
    "plan",
    "plot_posture_map",
    "project_contacts",
    "run_batch",
    "shipped_objects",
    "solve",
    "solve_hand",
    "tol",
    "torque_map",
]
