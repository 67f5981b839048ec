"""Transports: where a link's messages go and come from.

A transport has ``send(message)``, ``recv(timeout_s)`` (the next message, or None when the
time ran out), ``source`` (our system and component ids) and ``close()``. Two kinds:
:class:`PymavlinkTransport` over any pymavlink connection string, and, in the tests, a
simulated radio and vehicle in virtual time. Which messages are the vehicle's and
addressed to us is decided above, in :mod:`mavplan.link.driver`.
"""

from __future__ import annotations

import os
from typing import Protocol

from ..fileio import shown
from .errors import LinkError
from .settings import LinkSettings


class Transport(Protocol):
    source: tuple[int, int]

    def send(self, message) -> None: ...

    def recv(self, timeout_s: float): ...

    def close(self) -> None: ...


class PymavlinkTransport:
    """A pymavlink connection to ``settings.connect`` (at its baud, with our ids), always MAVLink 2,
    whose failures are :class:`LinkError` lines."""

    def __init__(self, settings: LinkSettings):
        # pymavlink picks MAVLink 1 or 2 from this variable when it loads a dialect, for the
        # whole process: ask for 2 here, where a connection is made, not at import
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        self.source = (settings.source_system, settings.source_component)
        self.connect = connect = settings.connect
        try:
            self.conn = mavutil.mavlink_connection(
                connect,
                baud=settings.baud,
                source_system=settings.source_system,
                source_component=settings.source_component,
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
