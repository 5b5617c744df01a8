"""The object posture that minimizes grasp contact forces, and a hand that holds it."""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# name -> module; resolved on first use so `import handpose` stays fast (trimesh,
# Pinocchio and scipy load only when a function that needs them is called)
_EXPORTS = {
    "ContactError": "exceptions",
    "ForceBatch": "friction",
    "ForceSolution": "friction",
    "HandResult": "ik",
    "NumericalError": "exceptions",
    "Plan": "planner",
    "check": "pipeline",
    "export_plan_html": "viewer",
    "hand_reach": "planner",
    "plan": "planner",
    "run_batch": "batch",
    "torque_map": "torques",
    "ContactSet": "contacts",
    "FrictionModel": "friction",
    "Grasp": "grasp",
    "HandposeError": "exceptions",
    "HandposeWarning": "exceptions",
    "InputError": "exceptions",
    "MeshError": "exceptions",
    "PostureResult": "posture",
    "RigidObject": "objects",
    "Scene": "scene",
    "Solution": "pipeline",
    "UnknownName": "exceptions",
    "Unrealizable": "exceptions",
    "build_grasp": "grasp",
    "contact_frame": "contacts",
    "evaluate_posture": "posture",
    "export_html": "viewer",
    "friction_result": "friction",
    "load_object": "objects",
    "load_scene": "scene",
    "optimal_posture": "posture",
    "plot_posture_map": "plot",
    "project_contacts": "contacts",
    "shipped_objects": "objects",
    "solve_hand": "ik",
    "solve": "pipeline",
    "tol": "tolerances",
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'handpose' has no attribute '{name}'")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
