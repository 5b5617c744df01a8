"""Choosing grasps: the planner and the batch over many objects."""
