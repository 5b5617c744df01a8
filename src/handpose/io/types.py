"""What the writers read of a solution and of a plan.

:class:`handpose.Solution` and :class:`handpose.Plan` are made above this layer (by
:mod:`handpose.pipeline` and :mod:`handpose.planning.planner`); the JSON, the summaries,
the views and the plots need only these fields, so they are typed against these protocols
and never import the layers that make the results.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from handpose.core.contacts import ContactSet
from handpose.core.grasp import Grasp
from handpose.core.posture import PostureResult
from handpose.geometry.objects import RigidObject
from handpose.hand.ik import HandResult
from handpose.io.scene import Scene


class SolutionLike(Protocol):
    """A solved grasp (:class:`handpose.Solution`)."""

    @property
    def scene(self) -> Scene: ...
    @property
    def object(self) -> RigidObject: ...
    @property
    def contacts(self) -> ContactSet: ...
    @property
    def grasp(self) -> Grasp: ...
    @property
    def posture(self) -> PostureResult: ...
    @property
    def hand(self) -> HandResult | None: ...
    @property
    def check(self) -> Any: ...
    @property
    def timings(self) -> dict[str, float]: ...
    @property
    def realized(self) -> bool: ...
    @property
    def reason(self) -> str | None: ...


class PlanLike(Protocol):
    """A ranked plan of grasps (:class:`handpose.Plan`)."""

    @property
    def scene(self) -> Scene: ...
    @property
    def object(self) -> RigidObject: ...
    @property
    def settings(self) -> dict[str, Any]: ...
    @property
    def stages(self) -> dict[str, int | None]: ...
    @property
    def grasps(self) -> Sequence[SolutionLike]: ...
    @property
    def reason(self) -> str | None: ...
    @property
    def realized(self) -> bool: ...
    @property
    def notes(self) -> tuple[str, ...]: ...
    @property
    def timings(self) -> dict[str, float]: ...
