"""Finding the vehicle and timing the round trip before any transfer.

:func:`discover` waits for a vehicle's HEARTBEAT while sending ours; a :class:`RoundTripProbe`
rides along with it (and with every transfer after it), so that the first message of the
first transfer is resent after the measured round trip, not the protocol's 1.5 s.
"""

from __future__ import annotations

import itertools

from .codec import heartbeat_message, mavlink, ping_message, timesync_message
from .errors import LinkError
from .retry import RetryPolicy
from .transport import Transport

#: our HEARTBEAT's period, as MAVLink asks of every component
HEARTBEAT_S = 1.0


def is_vehicle(msg) -> bool:
    """A HEARTBEAT of an autopilot: not a ground station, nor a camera or gimbal (autopilot "invalid")."""
    return msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID


class RoundTripProbe:
    """Times the round trip before any transfer: a PING (MAVSDK and PX4 answer it) and a
    TIMESYNC request (ArduPilot and PX4 do) go out with each HEARTBEAT while the vehicle is
    looked for, and each answer is a sample. Without one, a transfer's first message would be
    resent only after the protocol's 1.5 s (a 200 ms radio must not see an early resend).

    An answer counts once per sender, and only if it carries what we sent (a PING's seq and
    time, a TIMESYNC's ts1), so another ground station's PING answered is not ours."""

    def __init__(self, source: tuple[int, int]):
        self.source = source
        self._seq = itertools.count()
        self._pings: dict[tuple[int, int], float] = {}  # (seq, time_usec) -> when sent
        self._syncs: dict[int, float] = {}  # ts1 -> when sent
        self._counted: set = set()  # (sender, what) already a sample
        self.samples: list[tuple[tuple[int, int], float]] = []  # (who answered, seconds)

    def messages(self, now: float) -> list:
        seq = next(self._seq)
        usec = int(now * 1e6) & (2**63 - 1)
        ts1 = (int(now * 1e9) * 8 + seq % 8) & (2**63 - 1)  # unique, and not a vehicle's own clock
        self._pings[(seq & 0xFFFFFFFF, usec)], self._syncs[ts1] = now, now
        return [ping_message(seq & 0xFFFFFFFF, usec), timesync_message(ts1)]

    def on_message(self, msg, now: float) -> None:
        kind, sender = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "PING" and (msg.target_system, msg.target_component) == self.source:
            what = ("ping", msg.seq, msg.time_usec)
            sent = self._pings.get(what[1:])
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            what = ("sync", msg.ts1)
            sent = self._syncs.get(msg.ts1)
        else:
            return
        if sent is not None and (sender, what) not in self._counted:
            self._counted.add((sender, what))
            self.samples.append((sender, now - sent))

    def feed(self, policy: RetryPolicy, target: tuple[int, int]) -> int:
        """Give the policy the samples of ``target`` (once each); returns how many."""
        fed = 0
        for sender, rtt_s in self.samples:
            if sender == target:
                policy.sample(rtt_s)
                fed += 1
        self.samples.clear()
        return fed


def discover(transport: Transport, policy: RetryPolicy, timeout_s: float, name: str,
             probe: RoundTripProbe | None = None) -> tuple[int, int, int]:  # fmt: skip
    """The (system, component, MAV_AUTOPILOT) of the first vehicle that sends a HEARTBEAT
    within ``timeout_s``.

    Our own HEARTBEAT goes out every second meanwhile (a ``udpout`` vehicle learns our
    address from it), with the ``probe``'s messages.
    """
    deadline = policy.now() + timeout_s
    next_beat = policy.now()
    while policy.now() < deadline:
        if policy.now() >= next_beat:
            transport.send(heartbeat_message())
            for message in probe.messages(policy.now()) if probe else ():
                transport.send(message)
            next_beat = policy.now() + HEARTBEAT_S
        msg = transport.recv(min(0.2, max(deadline - policy.now(), 0.0)))
        if msg is None:
            continue
        if probe:
            probe.on_message(msg, policy.now())
        if msg.get_type() == "HEARTBEAT" and is_vehicle(msg):
            return msg.get_srcSystem(), msg.get_srcComponent(), msg.autopilot
    raise LinkError(f"no heartbeat from a vehicle on {name} within {timeout_s:g} s")
