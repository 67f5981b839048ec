"""A link's settings: one value, each default written once, refused when out of range.

:class:`LinkSettings` is what a link is told by its user: where the vehicle is (a pymavlink
connection string), who we are and who it is on MAVLink, and how long to wait. The command
line takes its options' defaults from its fields; :meth:`MissionLink.connect
<mavplan.link.session.MissionLink.connect>` opens the connection it names. No pymavlink
here: the command line reads these defaults without loading it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..fileio import shown
from .retry import RETRIES, TIMEOUT_S

_NETWORK = re.compile(r"(udpin|udpout|udp|udpbcast|tcp|tcpin):([A-Za-z0-9._-]+):(\d{1,5})")
#: MAV_COMP_ID_MISSIONPLANNER, our component id (written here so that pymavlink need not load)
MISSIONPLANNER = 190
#: a transfer's default overall deadline: this much, and this much more per item
#: (:func:`~mavplan.link.driver.transfer_deadline_s`; generous for a lossy radio)
DEADLINE_BASE_S = 30.0
DEADLINE_PER_ITEM_S = 2.0


def parse_connection(text: str) -> str:
    """Check a pymavlink connection string; returns it, or raises :class:`InputError` (bad input).

    Accepted: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send), ``udp:``, ``udpbcast:``,
    ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` with a port 1-65535, or a serial device
    (``/dev/ttyACM0``, ``COM3``). A bare ``HOST:PORT`` is refused: it would listen silently.
    """
    t = str(text).strip()
    m = _NETWORK.fullmatch(t)
    if m:
        if not 1 <= int(m[3]) <= 65535:
            raise InputError(f"connection {shown(t, 120)}: port {int(m[3])} is not 1-65535")
        return t
    if re.fullmatch(r"COM\d{1,3}", t):
        return t
    if t.startswith("/"):
        p = Path(t)
        if not p.exists():
            raise InputError(f"connection {shown(t, 120)}: no such serial device")
        if not p.is_char_device():
            raise InputError(f"connection {shown(t, 120)} is not a serial device")
        return t
    if re.fullmatch(r"[A-Za-z0-9._-]+:\d+", t):
        hint = f"say udpin:{t} to listen for the vehicle, udpout:{t} to send to it"
        raise InputError(f"connection {shown(t, 120)}: {hint}")
    raise InputError(
        f"connection {shown(t, 120)} is not udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device"
    )


def check_range(name: str, value, least: float, most: float, integer: bool = False) -> None:
    """Refuse (:class:`InputError`) a ``value`` that is not a finite number from ``least`` to ``most``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and least <= value <= most and (not integer or float(value).is_integer())
    if not ok:
        kind = "an integer" if integer else "a number"
        raise InputError(f"{name} must be {kind} from {least:g} to {most:g}, got {shown(value)}")


def check_deadline(deadline_s: float) -> None:
    """Refuse a transfer deadline outside 0.01 s to a week (``--timeout``)."""
    check_range("--timeout", deadline_s, 0.01, 7 * 86400)


@dataclass(frozen=True)
class LinkSettings:
    """How to reach one vehicle and how long to wait for it; checked when made (:class:`InputError`).

    ``connect`` may be None for a link over a transport given directly (a simulated radio).
    """

    #: the pymavlink connection string (checked by :func:`parse_connection`)
    connect: str | None = None
    #: a serial port's baud rate
    baud: int = 115200
    #: seconds to wait for the vehicle's HEARTBEAT
    heartbeat_timeout_s: float = 10.0
    #: the vehicle's ids (None: from its HEARTBEAT)
    target_system: int | None = None
    target_component: int | None = None
    #: the protocol's resend timeout and retries per step (:class:`~mavplan.link.retry.RetryPolicy`)
    timeout_s: float = TIMEOUT_S
    retries: int = RETRIES
    #: each transfer's overall deadline (None: :func:`~mavplan.link.driver.transfer_deadline_s` of its items)
    deadline_s: float | None = None
    #: our ids: a ground station's system id and MAV_COMP_ID_MISSIONPLANNER
    source_system: int = 255
    source_component: int = MISSIONPLANNER

    def __post_init__(self) -> None:
        # (in the order the command line has always refused them)
        if self.connect is not None:
            object.__setattr__(self, "connect", parse_connection(self.connect))
        check_range("--heartbeat-timeout", self.heartbeat_timeout_s, 0.01, 3600)
        check_range("--baud", self.baud, 1, 10_000_000, integer=True)
        for name, v in (("--target-system", self.target_system), ("--target-component", self.target_component)):
            if v is not None:
                check_range(name, v, 1, 255, integer=True)
        check_range("the resend timeout", self.timeout_s, 0.001, 60)
        check_range("the number of retries", self.retries, 0, 100, integer=True)
        if self.deadline_s is not None:
            check_deadline(self.deadline_s)

    @property
    def name(self) -> str:
        """The link as messages name it: its connection string."""
        return self.connect if self.connect is not None else "the given transport"


def check_link_settings(connect: str, **settings) -> str:
    """Refuse bad link settings before anything is done (:class:`InputError`); returns the connection.

    ``settings``: any other :class:`LinkSettings` field.
    """
    return LinkSettings(connect, **settings).connect
