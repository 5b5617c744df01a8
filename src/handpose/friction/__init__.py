"""Coulomb friction: the force model with margins and disturbances, its posture search, the cone solvers."""
