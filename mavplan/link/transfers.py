"""One explicit state machine per transfer: upload, download and clear, of a mission, fence or rally points.

A machine does no I/O and reads no clock: it is told what arrived (:meth:`Transfer.on_message`)
or that its timer ran out (:meth:`Transfer.on_timeout`), at a time it is given, and answers
with the messages to send. :func:`mavplan.link.driver.run_transfer` drives it over a
transport; tests drive it over a simulated radio in virtual time. The steps follow QGC's
``PlanManager`` and MAVSDK's ``MavlinkMissionTransferClient``:

* upload: ``COUNT`` (MISSION_COUNT sent, waiting for the first request) -> ``ITEMS`` (each
  MISSION_REQUEST_INT or legacy MISSION_REQUEST answered with its MISSION_ITEM_INT) ->
  ``DONE`` (MISSION_ACK ACCEPTED after every item was requested);
* download: ``LIST`` (MISSION_REQUEST_LIST sent, waiting for MISSION_COUNT) -> ``ITEMS``
  (MISSION_REQUEST_INT for each item in turn) -> ``DONE`` (our MISSION_ACK sent);
* clear: ``CLEAR`` (MISSION_CLEAR_ALL sent) -> ``DONE`` (its ACK).

(the :class:`State` names; a transfer has :attr:`~Transfer.began` once past its first step)

Resends are early (:class:`~mavplan.link.retry.RetryPolicy`), so vehicles see duplicates;
each duplicate is harmless on the autopilots' side (measured against MAVSDK's server, read
in ArduPilot's ``MissionItemProtocol`` and PX4's ``mavlink_mission.cpp``: an item or a
request for a number already handled is answered again, dropped, or NACKed with
MAV_MISSION_INVALID_SEQUENCE), and on ours:

* a request for an item below the highest requested is stale (reordered or duplicated on
  the way: every autopilot requests in order) and is not answered again; one for the item
  just sent, within :data:`DUPLICATE_S`, is the same request twice;
* MISSION_ACK INVALID_SEQUENCE during an upload is the vehicle's word on a duplicate item;
  an ACCEPTED one before anything was requested is a late ACK of an earlier transfer; a
  message of another mission type is another transfer's;
* an item or a count arriving twice in a download is kept once.

The one ambiguity: an error ACK after the last item was sent more than once may be
ArduPilot answering the duplicate of an upload it already accepted (its ACCEPTED lost).
The transfer is then started again (:class:`Restart`), never reported as a success or a
failure it was not.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .codec import (
    ACCEPTED,
    ITEMS,
    REQUESTS,
    ack_message,
    cancel_message,
    clear_all_message,
    count_message,
    from_wire,
    item_message,
    mavlink,
    request_list_message,
    request_message,
    result_name,
    type_name,
)
from .errors import LinkError, LinkTimeout, VehicleRefused
from .retry import RetryPolicy

#: A vehicle that requests one item more often than this in one transfer is looping.
MAX_REQUESTS = 12
#: a second request for the item just sent, sooner than this, is the first one duplicated on
#: the way (autopilots re-request after 0.25 s at the soonest: PX4)
DUPLICATE_S = 0.2
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
#: resends of an upload's last item without an ACK after which the upload starts again
UNCONFIRMED_RESENDS = 2
#: protocol timeouts of silence after which a vehicle that answered a transfer's first step
#: has given it up, or rebooted: a vehicle still in it re-requests (or answers) within one
SILENT_TIMEOUTS = 2
#: items beyond the last requested that go with a resend: this many next to it, and as many
#: of the furthest sent
AHEAD = 4
#: copies of a download's final MISSION_ACK
FINAL_ACKS = 3


class State(enum.Enum):
    """Where a transfer is (the module docstring has each machine's steps)."""

    NEW = "new"  # not started
    COUNT = "count"
    LIST = "list"
    CLEAR = "clear"
    ITEMS = "items"
    DONE = "done"


#: the first step of each transfer: a vehicle that never answered it is not known to be there
FIRST_STEPS = frozenset({State.NEW, State.COUNT, State.LIST, State.CLEAR})


@dataclass
class TransferStats:
    """What a transfer took: seconds, messages sent, resends of ours, and restarts."""

    elapsed_s: float = 0.0
    sent: int = 0
    resent: int = 0
    restarts: int = 0
    #: False: an upload ended without the vehicle's ACK (a read-back decides)
    confirmed: bool = True

    def add(self, other: TransferStats) -> None:
        self.elapsed_s += other.elapsed_s
        self.sent += other.sent
        self.resent += other.resent
        self.restarts += other.restarts
        self.confirmed = self.confirmed and other.confirmed


class Restart(Exception):
    """The vehicle abandoned the transfer, or its outcome is unknown: start it again.

    A signal from a machine to :func:`~mavplan.link.driver.run_transfer`, never the user's
    error: when the restarts are spent, its message goes on as a :class:`LinkTimeout`."""


class Unconfirmed(Restart):
    """Every item of an upload was sent, and no ACK came: the vehicle may hold it (its ACK
    lost) or not. A read-back decides (:func:`~mavplan.link.verify.upload_mission`), or the
    upload starts again."""


class Transfer:
    """The steps common to every transfer: one outstanding message, resent on its timer."""

    #: the transfer's name in messages ("upload of the mission")
    what = "transfer"

    def __init__(self, target: tuple[int, int], mission_type: int, policy: RetryPolicy):
        self.target, self.mission_type, self.policy = target, mission_type, policy
        self.state = State.NEW
        self.stats = TransferStats()
        self.timer = float("inf")  # when on_timeout is due
        self._last = None  # the outstanding message, and a description of it for errors
        self._last_what = ""
        self._sent_at = self._first_sent_at = 0.0  # when it was last and first sent
        self._attempts = 0  # resends of it
        self._timed = False  # whether its answer times the round trip (sent once, Karn's rule)
        self._heard = 0.0  # when the vehicle last said anything about this transfer
        self._resends_unheard = 0  # our resends since then
        self._cancelled = False  # a cancel went out; the first message follows it after a pause
        self.result = None

    @property
    def done(self) -> bool:
        return self.state is State.DONE

    @property
    def began(self) -> bool:
        """Past its first step: the vehicle answered it (a download's count is known)."""
        return self.state not in FIRST_STEPS

    def _send(self, message, what: str, now: float, timed: bool = True) -> list:
        """Make ``message`` the outstanding one: sent now, resent when its timer runs out."""
        self._last, self._last_what, self._sent_at, self._attempts = message, what, now, 0
        self._timed, self._first_sent_at, self._cancelled = timed, now, False
        self.timer = now + self.policy.rto_s(0)
        self.stats.sent += 1
        return [message]

    def _answered(self, now: float) -> None:
        """The outstanding message was answered: time the round trip from its last sending.

        (Not Karn's rule: on a lossy radio nearly every early message is resent, and the
        policy would never learn. An answer to an earlier copy can only make the sample
        shorter, which costs at worst a harmless early resend.)"""
        if self._timed and self._last is not None:
            self.policy.sample(now - self._sent_at)
        self._last, self.timer, self._timed = None, float("inf"), False

    def _hear(self, now: float) -> None:
        self._heard, self._resends_unheard = now, 0

    def retime(self) -> None:
        """The policy learnt of a round trip while a message was outstanding: its timer follows
        (not during the pause after a cancel, which keeps the cancel ahead of the resend)."""
        if self._last is not None and not self._cancelled:
            self.timer = min(self.timer, self._sent_at + self.policy.rto_s(self._attempts))

    #: the resend of the first message from which a cancel goes ahead of it (see _cancel_first)
    cancel_from = 1

    def _cancel_first(self, now: float) -> list | None:
        """From resend :attr:`cancel_from` + 1 of a transfer's first message on, a cancel goes
        first, and the message a pause later (the next timeout); None when it is not yet time.

        A vehicle still serving an earlier transfer (one whose end it missed, or whose reply we
        lost: MAVSDK's server, measured, ignores a new MISSION_COUNT or MISSION_REQUEST_LIST
        then until its own timeout) returns to idle on it; an idle one ignores it. The pause
        keeps a reordering radio from delivering the cancel after the new request."""
        if self.state not in (State.COUNT, State.LIST) or self._last is None or self._cancelled:
            self._cancelled = False
            return None
        if not self.cancel_from <= self._attempts < self.policy.retries:
            return None
        self._cancelled = True
        self.timer = now + self.policy.settle_s()
        self.stats.sent += 1
        return [cancel_message(self.target, self.mission_type)]

    def _finish(self, result=None) -> None:
        self.state, self.result, self.timer, self._last = State.DONE, result, float("inf"), None

    def _ours(self, msg) -> bool:
        return getattr(msg, "mission_type", 0) == self.mission_type

    def on_timeout(self, now: float) -> list:
        """The outstanding message went unanswered: resend it, or give up after the retries."""
        if self._last is None:
            return []
        # (and not before the latest resend had its own timeout to be answered in)
        silent_until = max(self._heard + SILENT_TIMEOUTS * self.policy.timeout_s,
                           self._sent_at + self.policy.rto_s(self._attempts))  # fmt: skip
        silent = self._resends_unheard >= UNCONFIRMED_RESENDS and now >= silent_until - 1e-9
        if self.began and silent:
            raise Restart(f"the vehicle fell silent during {self.what} (it gave it up, or rebooted)")
        window_end = self._first_sent_at + self.policy.window_s()
        if self._attempts >= self.policy.retries and now < window_end - 1e-9:  # (woken to check the silence)
            checks = self.began and self._resends_unheard >= UNCONFIRMED_RESENDS
            self.timer = min(window_end, silent_until) if checks else window_end
            return []
        if self._attempts >= self.policy.retries:
            raise LinkTimeout(
                f"timeout: the vehicle did not answer {self._last_what} after {self.policy.retries} resends"
                f" (the last after {self.policy.rto_s(self._attempts):.2g} s)"
            )
        self._attempts += 1
        self._sent_at = now
        self.timer = now + self.policy.rto_s(self._attempts)
        if self._attempts == self.policy.retries:  # the last resend: wait out the protocol's whole window
            self.timer = max(self.timer, window_end)
        self._resends_unheard += 1
        if self.began and self._resends_unheard >= UNCONFIRMED_RESENDS:
            heard_by = self._heard + SILENT_TIMEOUTS * self.policy.timeout_s
            check_at = max(heard_by, now + self.policy.rto_s(self._attempts))
            self.timer = min(self.timer, check_at)
        self.stats.sent += 1
        self.stats.resent += 1
        return [self._last]

    def start(self, now: float) -> list:
        raise NotImplementedError

    def on_message(self, msg, now: float) -> list:
        raise NotImplementedError


class Upload(Transfer):
    """Send ``items`` (MISSION_ITEM_INT fields, :func:`~mavplan.link.codec.to_wire`)."""

    def __init__(self, target, wire: Sequence[dict], mission_type: int, policy: RetryPolicy,
                 progress: Callable[[int, int], None] | None = None):  # fmt: skip
        super().__init__(target, mission_type, policy)
        self.wire, self.progress = list(wire), progress
        self.requests = [0] * len(self.wire)
        self.highest = -1  # the highest item requested
        self.sent_upto = -1  # the highest item sent (the next one goes with a resend)
        self.what = f"the upload of the {type_name(mission_type)}"

    def start(self, now: float) -> list:
        self.state = State.COUNT
        self._hear(now)
        return self._send(count_message(self.target, len(self.wire), self.mission_type), "MISSION_COUNT", now)

    def on_message(self, msg, now: float) -> list:
        kind, n = msg.get_type(), len(self.wire)
        if self.done or not self._ours(msg) or kind not in (*REQUESTS, "MISSION_ACK"):
            return []
        self._hear(now)
        if kind in REQUESTS:
            seq = msg.seq
            if not 0 <= seq < n:
                raise LinkError(f"the vehicle asked for item {seq} of a {n}-item {type_name(self.mission_type)}")
            if seq < self.highest:
                return []  # stale: the vehicle has asked for a later item since
            if seq == self.highest and now - self._sent_at < DUPLICATE_S:
                return []  # the request just answered, duplicated on the way
            self.requests[seq] += 1
            if self.requests[seq] > MAX_REQUESTS:
                raise LinkError(f"the vehicle requested item {seq} {self.requests[seq]} times in one transfer; "
                                "it is looping")  # fmt: skip
            again = seq == self.highest  # the vehicle's own resend: our item was lost
            if not again:
                self._answered(now)
                self.highest = seq
            self.state = State.ITEMS
            if self.progress:
                self.progress(seq + 1, n)
            self.sent_upto = max(self.sent_upto, seq)
            return self._send(item_message(self.target, self.wire[seq]), f"item {seq}", now, timed=not again)
        if kind == "MISSION_ACK":
            complete = self.sent_upto == n - 1
            if msg.type == ACCEPTED:
                if complete:
                    self._answered(now)
                    self._finish()
                    return []
                if self.highest < 0:
                    return []  # a late ACK of an earlier transfer
                raise LinkError(f"the vehicle accepted the {type_name(self.mission_type)} after only "
                                f"{self.highest + 1} of {n} items")  # fmt: skip
            if msg.type == INVALID_SEQUENCE and not (complete and self._attempts):
                return []  # ArduPilot's answer to a duplicate item: it requests the one it wants
            if msg.type == mavlink.MAV_MISSION_ERROR and self.highest < 0 and self.sent_upto >= 0:
                return []  # ArduPilot's answer to item 0 sent before it had the count: the count is resent
            if complete and self._attempts:
                raise Restart(f"the vehicle answered a resent last item with {result_name(msg.type)}")
            raise VehicleRefused(f"the vehicle refused the {type_name(self.mission_type)}: {result_name(msg.type)}")
        return []

    def on_timeout(self, now: float) -> list:
        """Resend the last message (MISSION_COUNT or an item), and send the next items with it: a
        lost request for them is the other half of the losses, and a vehicle that wants none
        drops it (MAVSDK), NACKs it without ending the transfer (ArduPilot) or ignores it (PX4). With
        every item sent, :data:`UNCONFIRMED_RESENDS` resends and the protocol's timeout
        without a word, the vehicle's ACK was lost or it gave up: :class:`Unconfirmed`."""
        if (cancel := self._cancel_first(now)) is not None:
            return cancel
        n = len(self.wire)
        # (the last item may have gone with a resend: the vehicle then accepted it unasked). A
        # vehicle still receiving re-requests within the protocol's timeout, so only a silence
        # that long means it is done (measured: MAVSDK's server, still receiving after a
        # shorter one, ignores the read-back and the cancel until it gives up)
        quiet_until = self._heard + self.policy.timeout_s
        if self.sent_upto == n - 1 and self._attempts >= UNCONFIRMED_RESENDS and self.highest >= 0:  # (it answered)
            if now >= quiet_until - 1e-9:
                raise Unconfirmed(f"no MISSION_ACK after the last item of the {type_name(self.mission_type)} "
                                  f"was sent {self._attempts + 1} times")  # fmt: skip
            if self._attempts >= self.policy.retries:  # every resend spent: only the silence is awaited
                self.timer = quiet_until
                return []
        out = super().on_timeout(now)
        # the items after it, one more each time: the AHEAD next to it (the vehicle most likely
        # wants the next one: its request was lost) and the AHEAD furthest sent (a vehicle that
        # took some sent unasked, its requests for the next lost too, is further on than its
        # last request says, by as many as its answers lost in a row)
        upto = min(self.sent_upto + 1, n - 1)
        if out:  # (with MISSION_COUNT: from item 0, for a lost first request)
            near = range(self.highest + 1, min(self.highest + AHEAD, upto) + 1)
            far = range(max(self.highest + AHEAD + 1, upto - AHEAD + 1), upto + 1)
            for seq in (*near, *far):
                out.append(item_message(self.target, self.wire[seq]))
                self.stats.sent += 1
            self.sent_upto = max(self.sent_upto, upto)
        if self.sent_upto == n - 1:  # be there when the silence that decides it is long enough
            self.timer = min(self.timer, max(self._heard + self.policy.timeout_s, now + self.policy.floor_s))
        return out


class Download(Transfer):
    """Read the vehicle's items; :attr:`result` is the list of :class:`~mavplan.mission.MissionItem`."""

    def __init__(self, target, mission_type: int, policy: RetryPolicy,
                 progress: Callable[[int, int], None] | None = None):  # fmt: skip
        super().__init__(target, mission_type, policy)
        self.progress = progress
        self.count = 0
        self.items: list = []
        self.what = f"the download of the {type_name(mission_type)}"

    def start(self, now: float) -> list:
        self.state = State.LIST
        self._hear(now)
        return self._send(request_list_message(self.target, self.mission_type), "MISSION_REQUEST_LIST", now)

    #: a download's count is the one answer lost most often with a cost (the vehicle serving
    #: it ignores a new request): the cancel goes from the first resend on (a count it brings
    #: that was only slow is ignored in the pause, so nothing is lost but a round trip)
    cancel_from = 0

    def on_timeout(self, now: float) -> list:
        """Resend the outstanding message (MISSION_REQUEST_LIST after a cancel:
        :meth:`Transfer._cancel_first`)."""
        if (cancel := self._cancel_first(now)) is not None:
            return cancel
        return super().on_timeout(now)

    def _request_next(self, now: float) -> list:
        if len(self.items) == self.count:
            self._finish(self.items)
            # our ACK ends the transfer on the vehicle, and nothing confirms it: a lost one leaves
            # MAVSDK's server serving this download (deaf to the next) until its own timeouts
            # run out, so it is sent three times (a duplicate ACK is ignored by an idle vehicle)
            self.stats.sent += FINAL_ACKS
            return [ack_message(self.target, ACCEPTED, self.mission_type)] * FINAL_ACKS
        seq = len(self.items)
        return self._send(request_message(self.target, seq, self.mission_type), f"the request for item {seq}", now)

    def on_message(self, msg, now: float) -> list:
        if self.done or not self._ours(msg):
            return []
        kind = msg.get_type()
        if kind in ("MISSION_COUNT", *ITEMS):
            self._hear(now)
        if kind == "MISSION_COUNT":
            if self.state is not State.LIST:
                return []  # the answer to a resent MISSION_REQUEST_LIST, already had
            if self._cancelled:
                return []  # the download it begins ends with the cancel on its way: the next one counts
            self._answered(now)
            self.state, self.count = State.ITEMS, int(msg.count)
            return self._request_next(now)
        if kind in ITEMS:
            if self.state is not State.ITEMS or msg.seq != len(self.items):
                return []  # an item already had, sent again
            self._answered(now)
            self.items.append(from_wire(msg))
            if self.progress:
                self.progress(len(self.items), self.count)
            return self._request_next(now)
        if kind == "MISSION_ACK":
            if msg.type == ACCEPTED:
                return []  # a late ACK of an earlier transfer
            if self.state is State.LIST:
                raise VehicleRefused(f"the vehicle refused the download: {result_name(msg.type)}")
            raise Restart(f"the vehicle ended the download with {result_name(msg.type)}")
        return []


class Clear(Transfer):
    """MISSION_CLEAR_ALL: the vehicle holds no items of the type afterwards."""

    def __init__(self, target, mission_type: int, policy: RetryPolicy):
        super().__init__(target, mission_type, policy)
        self.what = f"clearing the {type_name(mission_type)}"

    def start(self, now: float) -> list:
        self.state = State.CLEAR
        return self._send(clear_all_message(self.target, self.mission_type), "MISSION_CLEAR_ALL", now)

    def on_message(self, msg, now: float) -> list:
        if self.done or not self._ours(msg) or msg.get_type() != "MISSION_ACK":
            return []
        if msg.type != ACCEPTED:
            raise VehicleRefused(f"the vehicle refused to clear the {type_name(self.mission_type)}: "
                                 f"{result_name(msg.type)}")  # fmt: skip
        self._answered(now)
        self._finish()
        return []
