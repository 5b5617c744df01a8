"""Coulomb friction: the force model with margins and disturbances, its posture search, the cone solvers.

Modules, in the order data flows through them:

- :mod:`~handpose.friction.response`: how the forces answer a push (minimum-norm or stiffness);
- :mod:`~handpose.friction.cones`: the friction cones as rows on the forces;
- :mod:`~handpose.friction.program`: the checked inputs and the reduced cone program;
- :mod:`~handpose.friction.socp`: the cone solvers (Clarabel for one, batched numpy for many);
- :mod:`~handpose.friction.tangent`, :mod:`~handpose.friction.feasibility`: the refinement's
  tangent-plane step, the exact feasibility test and its certificates;
- :mod:`~handpose.friction.diagnostics`, :mod:`~handpose.friction.capacity`: per-contact
  quantities of a force distribution, the push capacity;
- :mod:`~handpose.friction.model`: :class:`FrictionModel`, the program solved at postures;
- :mod:`~handpose.friction.directions`, :mod:`~handpose.friction.search`: the global posture
  search (and the planner's batched screen, ``least_costs``);
- :mod:`~handpose.friction.result`: ``friction_result``, the answer as a posture result.
"""
