"""Exceptions raised by mavplan.

Every error a user can cause is a :class:`MavplanError` with a one-line message that
says what was wrong and, where possible, what to do. The CLI prints that line and exits
with :attr:`MavplanError.exit_code`; it never shows a traceback for these.
"""

from __future__ import annotations


class MavplanError(Exception):
    """Base class of all errors mavplan reports to a user."""

    exit_code = 2


class InputError(MavplanError):
    """Bad input: a file that cannot be read, a point off the map, a malformed value."""

    exit_code = 2


class DEMError(InputError):
    """A DEM tile that cannot be opened, has no CRS, or does not cover the mission."""


class ZoneError(InputError):
    """A malformed danger-zone file or a zone that makes the problem meaningless."""


class ScenarioError(InputError):
    """A scenario file that cannot be parsed or misses a required setting."""


class InfeasiblePlanError(MavplanError):
    """The best plan found flies into terrain or a danger zone."""

    exit_code = 1


class IncompleteOutput(MavplanError):
    """Some of a batch's files could not be written (a full disk, a read-only folder); each
    file that was written is whole."""

    exit_code = 1


class CheckFailed(MavplanError):
    """A mission fails ``check`` where it must pass (an upload): ``result`` holds what fails."""

    exit_code = 1

    def __init__(self, message: str, result=None) -> None:
        super().__init__(message)
        self.result = result

    def __reduce__(self):  # picklable for workers: the message and the result
        return (type(self), (str(self), self.result))


class MavplanWarning(UserWarning):
    """Something the user should know that does not stop the plan (e.g. filled nodata)."""
