"""What can go wrong on a link, each a :class:`~mavplan.errors.MavplanError` (exit 1)."""

from __future__ import annotations

from ..errors import MavplanError


class LinkError(MavplanError):
    """No heartbeat, a timeout, a NACK, or a vehicle that holds another mission."""

    exit_code = 1


class LinkTimeout(LinkError):
    """The vehicle stopped answering one step of a transfer after every resend."""


class DeadlineExceeded(LinkError):
    """A transfer did not finish within its overall deadline."""


class VehicleRefused(LinkError):
    """The vehicle ended the transfer with a NACK (it is idle again: no cancel is needed)."""


class MissionMismatch(LinkError):
    """The mission read back from the vehicle is not the one sent; ``differences`` says how."""

    def __init__(self, what: str, differences: list[str]):
        super().__init__(f"the vehicle's {what} differs from the one sent ({len(differences)} difference(s))")
        self.differences = differences
