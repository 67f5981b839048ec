"""Transports: where a link's messages go and come from.

A transport has ``send(message)``, ``recv(timeout_s)`` (the next message, or None when the
time ran out), ``source`` (our system and component ids) and ``close()``. Two kinds:
:class:`PymavlinkTransport` over any pymavlink connection string, and, in the tests, a
simulated radio and vehicle in virtual time. Which messages are the vehicle's and
addressed to us is decided above, in :mod:`mavplan.link.session`.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Protocol

from ..errors import InputError
from ..fileio import shown
from .codec import mavlink
from .errors import LinkError
from .retry import RETRIES, TIMEOUT_S


class Transport(Protocol):
    source: tuple[int, int]

    def send(self, message) -> None: ...

    def recv(self, timeout_s: float): ...

    def close(self) -> None: ...


_NETWORK = re.compile(r"(udpin|udpout|udp|udpbcast|tcp|tcpin):([A-Za-z0-9._-]+):(\d{1,5})")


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
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and least <= value <= most and (not integer or float(value).is_integer())
    if not ok:
        kind = "an integer" if integer else "a number"
        raise InputError(f"{name} must be {kind} from {least:g} to {most:g}, got {shown(value)}")


def check_link_settings(
    connect: str,
    *,
    baud: int = 115200,
    heartbeat_timeout_s: float = 10.0,
    target_system: int | None = None,
    target_component: int | None = None,
    timeout_s: float = TIMEOUT_S,
    retries: int = RETRIES,
    deadline_s: float | None = None,
) -> str:
    """Refuse bad link settings before anything is done (:class:`InputError`); returns the connection."""
    connect = parse_connection(connect)
    check_range("--heartbeat-timeout", heartbeat_timeout_s, 0.01, 3600)
    check_range("--baud", baud, 1, 10_000_000, integer=True)
    for name, v in (("--target-system", target_system), ("--target-component", target_component)):
        if v is not None:
            check_range(name, v, 1, 255, integer=True)
    check_range("the resend timeout", timeout_s, 0.001, 60)
    check_range("the number of retries", retries, 0, 100, integer=True)
    if deadline_s is not None:
        check_range("--timeout", deadline_s, 0.01, 7 * 86400)
    return connect


class PymavlinkTransport:
    """A pymavlink connection, always MAVLink 2, whose failures are :class:`LinkError` lines."""

    def __init__(self, connect: str, *, baud: int = 115200, source_system: int = 255,
                 source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER):  # fmt: skip
        # pymavlink picks MAVLink 1 or 2 from this variable when it loads a dialect, for the
        # whole process: ask for 2 here, where a connection is made, not at import
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        self.source = (source_system, source_component)
        self.connect = connect
        try:
            self.conn = mavutil.mavlink_connection(
                connect,
                baud=baud,
                source_system=source_system,
                source_component=source_component,
                dialect="ardupilotmega",
                autoreconnect=False,
                retries=1,  # one connection attempt: no "sleeping" retries printed by pymavlink
            )
        except Exception as exc:  # pymavlink raises many kinds for a bad string or port
            raise LinkError(f"cannot open {shown(connect)}: {exc}") from None
        write = self.conn.write

        def guarded_write(buf) -> None:  # every send: a dead port or socket is a link failure, one line
            try:
                write(buf)
            except (OSError, ValueError, OverflowError) as exc:
                raise LinkError(f"cannot send on {connect}: {getattr(exc, 'strerror', None) or exc}") from None

        self.conn.write = guarded_write  # pymavlink's encoder writes through this attribute
        if isinstance(self.conn, mavutil.mavtcp):  # pymavlink would print and retry forever on a closed peer

            def closed() -> None:
                raise LinkError(f"the vehicle closed the connection {connect}")

            self.conn.handle_eof = self.conn.handle_disconnect = closed

    def send(self, message) -> None:
        self.conn.mav.send(message)

    def recv(self, timeout_s: float):
        try:
            return self.conn.recv_match(blocking=True, timeout=max(timeout_s, 0.0))
        except (OSError, ValueError) as exc:
            raise LinkError(f"the connection {self.connect} failed: {exc}") from None

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass
