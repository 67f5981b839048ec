"""What the grid search raises when it proves there is no path (every part of the search raises it)."""

from __future__ import annotations

from ..errors import InfeasiblePlanError


class NoPathError(InfeasiblePlanError):
    """The grid search proves there is no path: a start or goal enclosed, or a climb with no room."""


class _NoWayBack(NoPathError):
    """The loiter over home cannot be reached from the climb-out on the route's course (kept
    within :func:`find_seed`, which tries other courses)."""

    def __init__(self, message: str, takeoff_z: float) -> None:
        super().__init__(message)
        self.takeoff_z = takeoff_z
