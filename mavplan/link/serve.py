"""The vehicle side of the MAVLink mission protocol: what an autopilot answers to a ground station.

:class:`MissionServer` holds a vehicle's mission, fence and rally points and serves them as
https://mavlink.io/en/services/mission.html asks of a drone, built on this project's codec
(:mod:`mavplan.link.codec`) and in the style of :mod:`mavplan.link.transfers`: it does no I/O and
reads no clock; it is told what arrived (:meth:`MissionServer.on_message`) or that time passed
(:meth:`MissionServer.tick`), at a time it is given, and answers with the messages to send.

* upload: MISSION_COUNT -> MISSION_REQUEST_INT for each item in order, re-requested after
  :data:`REREQUEST_S` without it (:data:`REREQUESTS` times, then the transfer is given up with a
  MISSION_ACK OPERATION_CANCELLED, as ArduPilot does after its upload timeout) -> MISSION_ACK
  ACCEPTED. A MISSION_COUNT from the same ground station during an upload starts it again (the
  ground station restarted); one from another is DENIED. An item out of order is ignored; the
  duplicate of the item just received is answered with the request for the next one (our request
  was lost). An item that fails :func:`mavplan.mission.validate_items` (a rally point also
  :func:`~mavplan.mission.validate_rally`, a fence item a fence command) is NACKed with the
  MAV_MISSION_RESULT of its field, and the upload ends. A count above the capacity is
  MAV_MISSION_NO_SPACE; MISSION_COUNT 0 clears. The items are committed together when the last
  one arrives (ArduPilot writes each as it comes; a partial upload never flies either way), and
  ``on_upload(mission_type, items)`` is told them. The last item of an upload already accepted,
  sent again by its ground station (our ACK was lost), is ACCEPTED again.
* download, without state, as ArduPilot serves it: MISSION_REQUEST_LIST -> MISSION_COUNT; each
  MISSION_REQUEST_INT or legacy MISSION_REQUEST -> its MISSION_ITEM_INT (a request out of range:
  MISSION_ACK INVALID_SEQUENCE); the ground station's final MISSION_ACK needs no answer. While an
  upload of the same type is under way, a download is DENIED (ArduPilot).
* MISSION_CLEAR_ALL -> MISSION_ACK ACCEPTED (DENIED during an upload).
* a MISSION_ACK other than ACCEPTED from the ground station uploading (its cancel) ends its upload.
* MISSION_SET_CURRENT -> ``on_set_current(seq)``, then MISSION_CURRENT.

ArduPilot keeps item 0 of the mission as home: the item uploaded there is stored, but a download
gives the vehicle's current :attr:`MissionServer.home` in its place (frame 0, AMSL), and with a
home and no mission the vehicle holds one item, home.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from ..errors import InputError
from ..mission import MAX_ITEMS, Command, Frame, MissionItem, validate_items, validate_rally
from .codec import (
    ACCEPTED,
    FENCE,
    MISSION,
    RALLY,
    ack_message,
    count_message,
    from_wire,
    item_message,
    mavlink,
    request_message,
    to_wire,
)

#: the vehicle's re-request of an item it has not had, seconds (the protocol's timeout)
REREQUEST_S = 1.5
#: re-requests of one item after which the upload is given up
REREQUESTS = 5
#: the item before the one requested, arriving sooner than this after the request, crossed it on
#: the way; later, the request was lost and goes again
DUPLICATE_S = 0.2
#: the frames (file families: :func:`~mavplan.link.codec.frame_family`) ArduPilot takes in a
#: mission: AMSL, MAV_FRAME_MISSION (for DO commands), above home, above terrain
MISSION_FRAMES = frozenset({0, 2, 3, 10})
#: MAV_CMD_NAV_FENCE_RETURN_POINT .. MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: the commands of a fence
FENCE_COMMANDS = frozenset(range(5000, 5005))
TYPES = (MISSION, FENCE, RALLY)
DENIED = mavlink.MAV_MISSION_DENIED
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

#: the field a validation message names first -> the MAV_MISSION_RESULT of its NACK
_FIELD_RESULTS = (
    ("param1", mavlink.MAV_MISSION_INVALID_PARAM1),
    ("param2", mavlink.MAV_MISSION_INVALID_PARAM2),
    ("param3", mavlink.MAV_MISSION_INVALID_PARAM3),
    ("param4", mavlink.MAV_MISSION_INVALID_PARAM4),
    ("param5", mavlink.MAV_MISSION_INVALID_PARAM5_X),
    ("latitude", mavlink.MAV_MISSION_INVALID_PARAM5_X),
    ("param6", mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    ("longitude", mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    ("altitude", mavlink.MAV_MISSION_INVALID_PARAM7),
    ("frame", mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    ("command", mavlink.MAV_MISSION_UNSUPPORTED),
    ("current", mavlink.MAV_MISSION_INVALID),
    ("autocontinue", mavlink.MAV_MISSION_INVALID),
)
_PREFIX = "item: item 0: "


def item_result(item: MissionItem, mission_type: int = MISSION) -> int:
    """The MAV_MISSION_RESULT a vehicle answers one uploaded item with: ACCEPTED, or the NACK of
    the first field that fails mavplan's validation for its mission type (its ``seq`` is the
    protocol's business, not checked here)."""
    one = [replace(item, seq=0)]
    try:
        if mission_type == RALLY:
            validate_rally(one, "item")
        else:
            validate_items(one, "item")
    except InputError as exc:
        text = str(exc).removeprefix(_PREFIX)
        return next((result for name, result in _FIELD_RESULTS if text.startswith(name)), mavlink.MAV_MISSION_ERROR)
    if mission_type == FENCE and item.command not in FENCE_COMMANDS:
        return mavlink.MAV_MISSION_UNSUPPORTED
    if mission_type == MISSION and item.frame not in MISSION_FRAMES:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    return ACCEPTED


def home_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    """Item 0 as ArduPilot gives it back: home, a NAV_WAYPOINT in frame 0 (altitude AMSL)."""
    return MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m)


@dataclass
class _Upload:
    """One upload being received: from whom, how many, what has come, and its re-request timer."""

    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    due: float = math.inf  # when the outstanding request is sent again
    rerequests: int = 0
    last_request_at: float = -math.inf


class MissionServer:
    """The vehicle side of the mission protocol for one vehicle (``source``: its system and
    component ids), for mission, fence and rally points (see the module docstring).

    ``on_upload(mission_type, items)``: a completed upload (or a clear: the items left, ``[]``;
    for a mission home alone when there is one). ``on_set_current(seq) -> bool``: MISSION_SET_CURRENT
    (False: refused). ``capacity``: the most items of each type (MAV_MISSION_NO_SPACE above).
    The owner keeps :attr:`home`, :attr:`current_seq`, :attr:`mission_state` and
    :attr:`mission_mode` up to date; :meth:`current_message` reports them.
    """

    def __init__(
        self,
        source: tuple[int, int] = (1, 1),
        *,
        on_upload: Callable[[int, list[MissionItem]], None] | None = None,
        on_set_current: Callable[[int], bool] | None = None,
        capacity: int | dict[int, int] = MAX_ITEMS,
        rerequest_s: float = REREQUEST_S,
        rerequests: int = REREQUESTS,
    ):
        self.source = source
        self.on_upload, self.on_set_current = on_upload, on_set_current
        self.capacity = capacity if isinstance(capacity, dict) else dict.fromkeys(TYPES, capacity)
        self.rerequest_s, self.rerequests = rerequest_s, rerequests
        #: what the vehicle holds, per mission type (the mission's item 0 as uploaded)
        self.held: dict[int, list[MissionItem]] = {t: [] for t in TYPES}
        #: (lat_deg, lon_deg, alt_m AMSL), or None before the vehicle has one
        self.home: tuple[float, float, float] | None = None
        self.current_seq = 0
        self.mission_state = mavlink.MISSION_STATE_NO_MISSION
        self.mission_mode = 0
        #: re-requests sent (on the timer, and for an item resent before the one requested)
        self.rerequested = 0
        self._uploads: dict[int, _Upload] = {}
        #: per type, the partner and last item of the upload last accepted (to ACK its duplicate again)
        self._accepted: dict[int, tuple[tuple[int, int], MissionItem]] = {}

    # ------------------------------------------------------------------ what is held

    def items(self, mission_type: int = MISSION) -> list[MissionItem]:
        """The items a download gives: for the mission, item 0 is the current home."""
        held = list(self.held[mission_type])
        if mission_type != MISSION or self.home is None:
            return held
        home = home_item(*self.home)
        return [home, *held[1:]]

    def count(self, mission_type: int = MISSION) -> int:
        """How many items a download gives (:meth:`items`' length, without the copy)."""
        n = len(self.held[mission_type])
        return max(n, 1) if mission_type == MISSION and self.home is not None else n

    def item(self, seq: int, mission_type: int = MISSION) -> MissionItem:
        """Item ``seq`` of :meth:`items`."""
        if seq == 0 and mission_type == MISSION and self.home is not None:
            return home_item(*self.home)
        return self.held[mission_type][seq]

    @property
    def timer(self) -> float:
        """When :meth:`tick` next has something to do (inf: nothing)."""
        return min((u.due for u in self._uploads.values()), default=math.inf)

    def receiving(self, mission_type: int = MISSION) -> bool:
        return mission_type in self._uploads

    def current_message(self):
        """MISSION_CURRENT: the active item, the total (the last seq: home is not counted, as the
        message asks), the mission state and whether the vehicle is in a mission mode."""
        n = self.count(MISSION)
        total = n - 1 if n else 0xFFFF
        return mavlink.MAVLink_mission_current_message(self.current_seq, total, self.mission_state, self.mission_mode)

    # ------------------------------------------------------------------ the protocol

    def tick(self, now: float) -> list:
        """Re-request an item not had within :attr:`rerequest_s`; give up an upload after the re-requests."""
        out = []
        for mission_type, up in list(self._uploads.items()):
            if now < up.due:
                continue
            if up.rerequests >= self.rerequests:
                del self._uploads[mission_type]
                out.append(ack_message(up.partner, CANCELLED, mission_type))
                continue
            up.rerequests += 1
            self.rerequested += 1
            out += self._request(up, now)
        return out

    def on_message(self, msg, now: float) -> list:
        """The answer to one message from a ground station (none when it is not for us)."""
        kind = msg.get_type()
        if kind not in _HANDLERS or not self._for_us(msg):
            return []
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if mission_type not in TYPES and kind != "MISSION_SET_CURRENT":
            return [ack_message(partner, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        return getattr(self, _HANDLERS[kind])(msg, partner, mission_type, now)

    def _for_us(self, msg) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.source[0]) and getattr(msg, "target_component", 0) in (
            0,
            self.source[1],
        )

    def _request(self, up: _Upload, now: float) -> list:
        up.due, up.last_request_at = now + self.rerequest_s, now
        return [request_message(up.partner, len(up.items), up.mission_type)]

    def _count(self, msg, partner, mission_type, now) -> list:
        busy = self._uploads.get(mission_type)
        if busy is not None and busy.partner != partner:
            return [ack_message(partner, DENIED, mission_type)]  # another ground station's upload is under way
        count = int(msg.count)
        if count > self.capacity.get(mission_type, MAX_ITEMS):
            self._uploads.pop(mission_type, None)
            return [ack_message(partner, mavlink.MAV_MISSION_NO_SPACE, mission_type)]
        if count == 0:
            self._uploads.pop(mission_type, None)
            return self._commit(partner, mission_type, [])
        up = self._uploads[mission_type] = _Upload(partner, mission_type, count)  # (a duplicate count restarts)
        return self._request(up, now)

    def _item(self, msg, partner, mission_type, now) -> list:
        up = self._uploads.get(mission_type)
        item = from_wire(msg)
        if up is None or up.partner != partner:
            last = self._accepted.get(mission_type)
            if up is None and last is not None and last == (partner, item):
                return [ack_message(partner, ACCEPTED, mission_type)]  # our ACK was lost: it sends the last again
            return []
        expected = len(up.items)
        if msg.seq != expected:
            if msg.seq == expected - 1 and now - up.last_request_at >= DUPLICATE_S:
                self.rerequested += 1
                return self._request(up, now)  # it resent the one before: our request for this one was lost
            return []
        result = item_result(item, mission_type)
        if result != ACCEPTED:
            del self._uploads[mission_type]
            return [ack_message(partner, result, mission_type)]
        up.items.append(item)
        up.rerequests = 0
        if len(up.items) < up.count:
            return self._request(up, now)
        del self._uploads[mission_type]
        return self._commit(partner, mission_type, up.items)

    def _commit(self, partner, mission_type, items: list[MissionItem]) -> list:
        self.held[mission_type] = list(items)
        if items:
            self._accepted[mission_type] = (partner, items[-1])
        else:
            self._accepted.pop(mission_type, None)
        if self.on_upload is not None:
            self.on_upload(mission_type, list(items))
        return [ack_message(partner, ACCEPTED, mission_type)]

    def _request_list(self, msg, partner, mission_type, now) -> list:
        if mission_type in self._uploads:
            return [ack_message(partner, DENIED, mission_type)]
        return [count_message(partner, self.count(mission_type), mission_type)]

    def _send_item(self, msg, partner, mission_type, now) -> list:
        if mission_type in self._uploads:
            return [ack_message(partner, DENIED, mission_type)]
        if not 0 <= msg.seq < self.count(mission_type):
            return [ack_message(partner, INVALID_SEQUENCE, mission_type)]
        return [item_message(partner, to_wire(self.item(msg.seq, mission_type), mission_type))]

    def _clear(self, msg, partner, mission_type, now) -> list:
        if mission_type in self._uploads:
            return [ack_message(partner, DENIED, mission_type)]
        return self._commit(partner, mission_type, [])

    def _ack(self, msg, partner, mission_type, now) -> list:
        up = self._uploads.get(mission_type)
        if up is not None and up.partner == partner and msg.type != ACCEPTED:
            del self._uploads[mission_type]  # the ground station cancelled its upload (an ACCEPTED is a late
            # one of a download it finished: the upload goes on)
        return []

    def _set_current(self, msg, partner, mission_type, now) -> list:
        seq = int(msg.seq)
        if 0 <= seq < self.count(MISSION) and (self.on_set_current is None or self.on_set_current(seq)):
            self.current_seq = seq
        return [self.current_message()]


#: message name -> its handler
_HANDLERS = {
    "MISSION_COUNT": "_count",
    "MISSION_ITEM_INT": "_item",
    "MISSION_ITEM": "_item",
    "MISSION_REQUEST_LIST": "_request_list",
    "MISSION_REQUEST_INT": "_send_item",
    "MISSION_REQUEST": "_send_item",
    "MISSION_CLEAR_ALL": "_clear",
    "MISSION_ACK": "_ack",
    "MISSION_SET_CURRENT": "_set_current",
}
