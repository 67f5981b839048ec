"""A radio and a vehicle simulated in virtual time, for the link's fault tests (milliseconds each).

:class:`SimRadio` is a transport (``send``, ``recv``, ``source``, ``close``) whose clock is
virtual: ``recv(timeout)`` advances it to the next delivery or the timeout. Every message
is packed to MAVLink 2 bytes and parsed again on the far side (pymavlink's own codec), and
the radio between can lose, duplicate, delay, reorder and garble datagrams, each way, from
one seed. :class:`SimVehicle` is the vehicle side of the mission protocol as MAVSDK's
MissionRawServer behaves (measured in this repository against mavsdk 4.1): it requests
items in order and re-requests after its own timeout, at most 5 times, then abandons the
transfer silently; it ignores a duplicate MISSION_COUNT or an item it does not want, answers
every request for an item while a download runs, and ignores them once it has abandoned it.
While it serves a download it ignores another MISSION_REQUEST_LIST (its own timer resends the
count); while it receives an upload it ignores a cancel, and answers a MISSION_REQUEST_LIST only
once the upload has ended (its work queue).
It answers a PING request, and can reboot mid-transfer (silent for a while, then idle, its
uncommitted upload lost).
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass, field

from mavplan.link import mavlink

GCS = (255, 190)
VEHICLE = (1, 1)


class VirtualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Channel:
    """What the radio does to each datagram one way."""

    loss: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0005
    #: each datagram is delayed by up to this much more, at random: later ones can overtake it
    jitter_s: float = 0.0
    #: the chance that a burst of random bytes arrives before a datagram
    garbage: float = 0.0


@dataclass
class Stats:
    sent: dict = field(default_factory=lambda: {"up": 0, "down": 0})
    lost: dict = field(default_factory=lambda: {"up": 0, "down": 0})


class SimVehicle:
    """The vehicle side of the mission protocol (see the module docstring)."""

    def __init__(self, timeout_s: float = 1.5, retries: int = 5):
        self.timeout_s, self.retries = timeout_s, retries
        self.held: dict[int, list] = {}  # mission type -> committed items (MISSION_ITEM_INT messages)
        self.state = "idle"
        self.timer = float("inf")
        self.down_until = -1.0
        self.reboot_at: float | None = None
        self.boots = 0
        self.counts_received = 0
        self.tries, self.last, self.down_s = 0, None, 2.0
        self.queued = None  # a MISSION_REQUEST_LIST that came during an upload

    def due(self) -> float:
        reboot = self.reboot_at if self.reboot_at is not None else float("inf")
        return min(self.timer, reboot, self.down_until if self.down_until > 0 else float("inf"))

    def reboot(self, now: float, down_s: float) -> None:
        self.state, self.timer, self.down_until, self.queued = "idle", float("inf"), now + down_s, None
        self.boots += 1

    def tick(self, now: float) -> list:
        """Timers due at ``now``: a reboot, coming back up, or a resend of the vehicle's own."""
        if self.reboot_at is not None and now >= self.reboot_at:
            self.reboot_at = None
            self.reboot(now, self.down_s)
            return []
        if 0 < self.down_until <= now:
            self.down_until = -1.0
            return []
        if now < self.timer:
            return []
        if self.last is None or self.tries >= self.retries:  # MAVSDK gives up silently
            return self._idle(now)
        self.tries += 1
        self.timer = now + self.timeout_s
        return [self.last]

    def _out(self, msg, now: float) -> list:
        self.last, self.tries, self.timer = msg, 0, now + self.timeout_s
        return [msg]

    def handle(self, msg, now: float) -> list:
        if self.down_until > now:
            return []  # rebooting
        kind, gcs = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if kind == "PING" and msg.target_system == 0:  # MAVSDK answers a PING request
            return [mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, *gcs)]
        if kind == "MISSION_COUNT":
            self.counts_received += 1
            if self.state == "receiving":
                return []  # busy: the transfer under way goes on
            self.state, self.mtype, self.count, self.got = "receiving", mtype, msg.count, []
            if msg.count == 0:
                self.held[mtype], self.state, self.timer = [], "idle", float("inf")
                return [mavlink.MAVLink_mission_ack_message(*gcs, 0, mtype)]
            return self._out(mavlink.MAVLink_mission_request_int_message(*gcs, 0, mtype), now)
        if kind == "MISSION_ITEM_INT" and self.state == "receiving" and mtype == self.mtype:
            if msg.seq != len(self.got):
                return []  # not the one it wants
            self.got.append(msg)
            if len(self.got) == self.count:
                self.held[mtype] = list(self.got)
                return [mavlink.MAVLink_mission_ack_message(*gcs, 0, mtype), *self._idle(now)]
            return self._out(mavlink.MAVLink_mission_request_int_message(*gcs, len(self.got), mtype), now)
        if kind == "MISSION_REQUEST_LIST":
            if self.state == "sending":
                return []  # busy with the download it began
            if self.state == "receiving":
                self.queued = msg
                return []
            items = self.held.get(mtype, [])
            self.state, self.mtype, self.sending = "sending", mtype, items
            return self._out(mavlink.MAVLink_mission_count_message(*gcs, len(items), mtype), now)
        if kind == "MISSION_REQUEST_INT" and self.state == "sending" and mtype == self.mtype:
            if 0 <= msg.seq < len(self.sending):
                item = self.sending[msg.seq]
                # then it waits for the next request, and abandons the download after its retries' worth
                self.timer, self.last = now + self.timeout_s * (self.retries + 1), None
                return [mavlink.MAVLink_mission_item_int_message(*gcs, *[getattr(item, f) for f in _ITEM_FIELDS])]
            return []
        if kind == "MISSION_ACK" and self.state == "sending":
            self.state, self.timer = "idle", float("inf")
        return []

    def _idle(self, now: float) -> list:
        """The transfer under way ended: the next one queued, if any, begins."""
        self.state, self.timer = "idle", float("inf")
        queued, self.queued = self.queued, None
        return self.handle(queued, now) if queued is not None else []


_ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
                "x", "y", "z", "mission_type")  # fmt: skip


class SimRadio:
    """A transport to a :class:`SimVehicle` over two :class:`Channel`\\ s, in virtual time."""

    def __init__(self, vehicle: SimVehicle, up: Channel | None = None, down: Channel | None = None,
                 seed: int = 0, heartbeat_s: float = 1.0, drop_once: tuple[str, ...] = ()):  # fmt: skip
        self.vehicle, self.up, self.down = vehicle, up or Channel(), down or Channel()
        #: message types whose first sending (either way) is lost
        self.drop_once = set(drop_once)
        self.rng = random.Random(seed)
        self.clock = VirtualClock()
        self.source = GCS
        self.stats = Stats()
        self._events: list = []  # (time, order, way, bytes)
        self._order = itertools.count()
        self._gcs_enc = mavlink.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self._veh_enc = mavlink.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1])
        self._veh_parser = mavlink.MAVLink(None)
        self._gcs_parser = mavlink.MAVLink(None)
        self._gcs_parser.robust_parsing = True
        self._inbox: list = []
        self.heartbeat_s, self._next_beat = heartbeat_s, 0.0
        self.sent_types: list[str] = []

    # the radio
    def _transmit(self, way: str, data: bytes) -> None:
        ch = self.up if way == "up" else self.down
        self.stats.sent[way] += 1
        if self.rng.random() < ch.loss:
            self.stats.lost[way] += 1
            return
        copies = 2 if self.rng.random() < ch.duplicate else 1
        for _ in range(copies):
            if self.rng.random() < ch.garbage:
                junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 40)))
                heapq.heappush(self._events, (self.clock.t + ch.delay_s, next(self._order), way, junk))
            at = self.clock.t + ch.delay_s + self.rng.random() * ch.jitter_s
            heapq.heappush(self._events, (at, next(self._order), way, data))

    def _dropped_once(self, message) -> bool:
        if message.get_type() in self.drop_once:
            self.drop_once.discard(message.get_type())
            return True
        return False

    def _vehicle_sends(self, msgs) -> None:
        for m in msgs:
            if not self._dropped_once(m):
                self._transmit("down", m.pack(self._veh_enc))

    # the transport
    def send(self, message) -> None:
        self.sent_types.append(message.get_type())
        if not self._dropped_once(message):
            self._transmit("up", message.pack(self._gcs_enc))

    def recv(self, timeout_s: float):
        end = self.clock.t + max(timeout_s, 0.0)
        while True:
            if self._inbox:
                return self._inbox.pop(0)
            v = self.vehicle
            beat = self._next_beat if v.down_until <= self.clock.t else max(self._next_beat, v.down_until)
            nxt = min(self._events[0][0] if self._events else float("inf"), v.due(), beat)
            if nxt > end:
                self.clock.t = end
                return None
            self.clock.t = max(self.clock.t, nxt)
            if beat <= self.clock.t:
                self._next_beat = self.clock.t + self.heartbeat_s
                if v.down_until <= self.clock.t:
                    self._vehicle_sends([mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)])  # fixed wing, ArduPilot
            if v.due() <= self.clock.t:
                self._vehicle_sends(v.tick(self.clock.t))
            while self._events and self._events[0][0] <= self.clock.t:
                _, _, way, data = heapq.heappop(self._events)
                if way == "up":
                    for m in self._parse(self._veh_parser, data):
                        self._vehicle_sends(v.handle(m, self.clock.t))
                else:
                    self._inbox += self._parse(self._gcs_parser, data)

    @staticmethod
    def _parse(parser, data: bytes) -> list:
        try:
            return [m for m in (parser.parse_buffer(data) or []) if m is not None]
        except mavlink.MAVError:
            return []

    def close(self) -> None:
        pass
