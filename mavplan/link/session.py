"""A link to one vehicle: find it by its HEARTBEAT, then run transfers over a transport.

:func:`run_transfer` is the one driver of every :mod:`~mavplan.link.transfers` machine: it
passes the vehicle's messages addressed to us (MAVLink routing: another ground station's
traffic is not ours) to the machine, fires its timer, and sends what it answers. A step
that runs out of retries after the transfer began, or a vehicle that abandoned it, starts
the transfer again from its first message (at most the policy's ``restarts``): a vehicle
gives up on a transfer after its own retries, or reboots. A vehicle that never answered
on this link is not there: no restart of a transfer it never answered (one that answered
before gets :data:`UNANSWERED_RESTARTS`). Every transfer has an overall deadline
(:func:`transfer_deadline_s`); after any failure of ours the vehicle is sent the protocol's
cancel so that it returns to idle instead of waiting out its own timeouts.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..errors import InputError
from ..mission import MAX_ITEMS, MissionItem, validate_items
from .codec import (
    FENCE,
    MISSION,
    cancel_message,
    compare_missions,
    heartbeat_message,
    mavlink,
    ping_message,
    timesync_message,
    to_wire,
)
from .errors import DeadlineExceeded, LinkError, LinkTimeout, MissionMismatch, VehicleRefused
from .retry import RETRIES, TIMEOUT_S, RetryPolicy
from .transfers import Clear, Download, Restart, Transfer, TransferStats, Unconfirmed, Upload
from .transport import PymavlinkTransport, Transport, check_link_settings, check_range

#: our HEARTBEAT's period, as MAVLink asks of every component
HEARTBEAT_S = 1.0
#: restarts of a transfer whose first message no try got answered, on a link whose vehicle
#: answered before (a vehicle that does not serve the mission type fails after 3 windows)
UNANSWERED_RESTARTS = 2


def transfer_deadline_s(count: int) -> float:
    """The default overall deadline of one transfer of ``count`` items: 30 s plus 2 s an item.

    Generous for a lossy radio, yet a vehicle that never finishes is given up on.
    """
    return 30.0 + 2.0 * count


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


def addressed_to_us(msg, target: tuple[int, int], source: tuple[int, int]) -> bool:
    """From the target vehicle, and to us or to everyone (MAVLink routing)."""
    if (msg.get_srcSystem(), msg.get_srcComponent()) != target:
        return False
    return getattr(msg, "target_system", 0) in (0, source[0]) and getattr(msg, "target_component", 0) in (0, source[1])


def wait(transport: Transport, policy: RetryPolicy, seconds: float,
         on_message: Callable[[object, float], None] | None = None) -> None:  # fmt: skip
    """Let ``seconds`` pass on the transport (what arrives meanwhile belongs to no transfer,
    but may be shown to ``on_message``)."""
    end = policy.now() + seconds
    while (left := end - policy.now()) > 0:
        msg = transport.recv(left)
        if msg is not None and on_message is not None:
            on_message(msg, policy.now())


def cancel(transport: Transport, policy: RetryPolicy, target: tuple[int, int], mission_type: int) -> None:
    """The protocol's cancel, and time for it to arrive before anything sent after it.

    A vehicle still serving a transfer whose end it missed (MAVSDK's server keeps one open
    after a ground station went away, or after an attempt of ours that failed) ignores a new
    one until its own timeouts run out; the cancel ends it, and an idle vehicle ignores it.
    """
    transport.send(cancel_message(target, mission_type))
    wait(transport, policy, policy.settle_s())


def run_transfer(
    transport: Transport,
    make: Callable[[], Transfer],
    policy: RetryPolicy,
    deadline_s: float | Callable[[Transfer], float],
    unconfirmed_ok: bool = False,
    answered_before: bool = False,
    probe: RoundTripProbe | None = None,
) -> tuple[object, TransferStats]:
    """Run the machine ``make()`` builds to its end; returns its result and what it took.

    ``deadline_s``: seconds for the whole transfer, restarts included, or a function of the
    machine giving them (a download's default depends on the count the vehicle gives).

    ``unconfirmed_ok``: an upload whose every item was sent but whose ACK never came ends
    there, ``stats.confirmed`` False, for a read-back to decide; otherwise it starts again.

    ``probe``: answers to it that come during the transfer (a slow radio) are round trips
    too, and the outstanding message's timer follows them.

    ``answered_before``: the vehicle answered an earlier transfer on this link, so one that
    goes unanswered from its first message is restarted, :data:`UNANSWERED_RESTARTS` times at
    most (the vehicle may still be busy with the earlier one: MAVSDK's server ignores a new
    transfer until it gives that up; or every try was lost on a bad radio).

    Raises:
        LinkTimeout, VehicleRefused, LinkError: as the machine raises them, once the restarts are spent.
        DeadlineExceeded: the transfer did not end within ``deadline_s``.
    """
    t0 = policy.now()
    limit_s = deadline_s if callable(deadline_s) else (lambda machine: deadline_s)
    total = TransferStats()
    machine, began = None, False
    unanswered_restarts = 0  # restarts of a transfer never answered (answered_before)
    try:
        while True:
            machine = make()
            try:
                _drive(transport, machine, policy, t0, limit_s, probe)
                total.add(machine.stats)
                break
            except (LinkTimeout, Restart) as exc:
                total.add(machine.stats)
                if isinstance(exc, Unconfirmed) and unconfirmed_ok:
                    total.confirmed = False
                    break
                began = began or machine.state not in ("count", "list", "clear") or isinstance(exc, Restart)
                if not began:  # never answered: the vehicle is not there, or may still be busy
                    if not answered_before or unanswered_restarts >= UNANSWERED_RESTARTS:
                        raise LinkTimeout(str(exc)) from None
                    unanswered_restarts += 1
                if total.restarts >= policy.restarts:
                    raise LinkTimeout(str(exc)) from None
                total.restarts += 1
                cancel(transport, policy, machine.target, machine.mission_type)
                total.sent += 1
    except VehicleRefused:
        raise  # the vehicle ended it; it is idle
    except BaseException:  # our timeout, a bad request, Ctrl-C: tell the vehicle to return to idle
        try:
            if machine is not None:
                transport.send(cancel_message(machine.target, machine.mission_type))
        except Exception:  # the link may be what failed
            pass
        raise
    total.elapsed_s = policy.now() - t0
    return machine.result, total


def _drive(transport: Transport, machine: Transfer, policy: RetryPolicy, t0: float,
           limit_s: Callable[[Transfer], float], probe: RoundTripProbe | None) -> None:  # fmt: skip
    for message in machine.start(policy.now()):
        transport.send(message)
    next_beat = policy.now() + HEARTBEAT_S
    while not machine.done:
        now = policy.now()
        deadline_s = limit_s(machine)
        deadline = t0 + deadline_s
        if now >= deadline:
            raise DeadlineExceeded(f"{machine.what} did not finish within its deadline of {deadline_s:g} s")
        if now >= next_beat:
            transport.send(heartbeat_message())
            next_beat = now + HEARTBEAT_S
        wait = min(machine.timer, deadline, next_beat) - now
        msg = transport.recv(wait) if wait > 0 else None
        now = policy.now()
        out = []
        if msg is not None and probe is not None:
            probe.on_message(msg, now)
            if probe.feed(policy, machine.target):
                machine.retime()
        if msg is not None and msg.get_type() != "BAD_DATA" and addressed_to_us(msg, machine.target, transport.source):
            out = machine.on_message(msg, now)
        if not machine.done and now >= machine.timer:  # (even while other traffic keeps arriving)
            out += machine.on_timeout(now)
        for message in out:
            transport.send(message)


class MissionLink:
    """A MAVLink connection to one vehicle, found by its HEARTBEAT.

    Use as a context manager. ``progress(done, total)`` is called as items move. ``transport``
    replaces the pymavlink connection (tests: a simulated radio); ``policy`` the retry policy
    (its clock too).
    """

    def __init__(
        self,
        connect: str,
        *,
        baud: int = 115200,
        heartbeat_timeout_s: float = 10.0,
        target_system: int | None = None,
        target_component: int | None = None,
        timeout_s: float = TIMEOUT_S,
        retries: int = RETRIES,
        deadline_s: float | None = None,
        progress: Callable[[int, int], None] | None = None,
        transport: Transport | None = None,
        policy: RetryPolicy | None = None,
    ):
        connect = check_link_settings(
            connect, baud=baud, heartbeat_timeout_s=heartbeat_timeout_s, target_system=target_system,
            target_component=target_component, timeout_s=timeout_s, retries=retries, deadline_s=deadline_s,
        )  # fmt: skip
        #: each transfer's overall deadline (None: :func:`transfer_deadline_s` of its items)
        self.deadline_s = deadline_s
        self.policy = policy or RetryPolicy(timeout_s=timeout_s, retries=retries)
        self.progress = progress
        self.connect_string = connect
        self.transport = transport or PymavlinkTransport(connect, baud=baud)
        self._probe = probe = RoundTripProbe(self.transport.source)
        try:
            found = discover(self.transport, self.policy, heartbeat_timeout_s, connect, probe)
            self.target_system = target_system if target_system is not None else found[0]
            self.target_component = target_component if target_component is not None else found[1]
            # a transfer some earlier ground station left open on the vehicle ends here (MAVSDK's
            # server ignores a new one until its timeout; ArduPilot and an idle MAVSDK ignore the
            # cancel; PX4 answers a cancel from another partner with a critical warning, so it
            # gets none: its transfers restart on a new MISSION_COUNT); the probe's answers may
            # still come meanwhile
            if found[2] != mavlink.MAV_AUTOPILOT_PX4:
                self.transport.send(cancel_message(self.target, MISSION))
            wait(self.transport, self.policy, self.policy.settle_s(), probe.on_message)
        except BaseException:
            self.close()
            raise
        probe.feed(self.policy, self.target)
        self._settle_until = 0.0
        self._answered = False  # whether a transfer on this link was answered

    def __enter__(self) -> MissionLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.transport.close()

    @property
    def target(self) -> tuple[int, int]:
        return (self.target_system, self.target_component)

    def _run(self, make: Callable[[], Transfer], deadline_s, unconfirmed_ok: bool = False):
        """Run one transfer, not before the last one's final message has had time to arrive.

        (A download ends with our MISSION_ACK; MAVSDK's server ends whatever transfer it is
        serving on any ACK, so on a radio that reorders, the next transfer's first message
        must not overtake it.)"""
        wait(self.transport, self.policy, self._settle_until - self.policy.now())
        result, stats = run_transfer(self.transport, make, self.policy, deadline_s, unconfirmed_ok,
                                     answered_before=self._answered, probe=self._probe)  # fmt: skip
        self._settle_until = self.policy.now() + self.policy.settle_s()
        self._answered = True
        return result, stats

    def _deadline(self, deadline_s: float | None, count: int | None):
        """The given deadline, else the link's, else :func:`transfer_deadline_s` of ``count``
        (None: of the count the vehicle gives, once it has)."""
        deadline_s = deadline_s if deadline_s is not None else self.deadline_s
        if deadline_s is not None:
            check_range("--timeout", deadline_s, 0.01, 7 * 86400)
            return deadline_s
        if count is None:
            return lambda m: transfer_deadline_s(min(m.count, MAX_ITEMS) if m.state != "list" else MAX_ITEMS)
        return transfer_deadline_s(count)

    def upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int = MISSION,
        deadline_s: float | None = None,
        unconfirmed_ok: bool = False,
    ) -> TransferStats:
        """Send ``items``; returns when the vehicle has ACCEPTED all of them (or, with
        ``unconfirmed_ok``, when all were sent and the ACK never came: ``confirmed`` False).

        Raises:
            InputError: items MAVLink cannot carry (nothing is sent).
            LinkError: timeout, deadline, a looping vehicle, or its NACK by MAV_MISSION_RESULT name.
        """
        validate_items(items, "the mission to upload")
        if not items:
            raise InputError("the mission to upload is empty")
        wire = [to_wire(it, mission_type) for it in items]
        _, stats = self._run(
            lambda: Upload(self.target, wire, mission_type, self.policy, self.progress),
            self._deadline(deadline_s, len(items)),
            unconfirmed_ok,
        )
        return stats

    def download(
        self, mission_type: int = MISSION, deadline_s: float | None = None
    ) -> tuple[list[MissionItem], TransferStats]:
        """Read the vehicle's mission (or fence) item by item, then acknowledge it.

        Raises:
            LinkError: timeout, deadline, the vehicle's NACK, or items MAVLink cannot carry.
        """
        items, stats = self._run(
            lambda: Download(self.target, mission_type, self.policy, self.progress),
            self._deadline(deadline_s, None),
        )
        try:
            validate_items(items, "the vehicle's mission")
        except InputError as exc:
            raise LinkError(f"the vehicle sent an item MAVLink cannot carry: {exc}") from None
        return items, stats

    def clear(self, mission_type: int = MISSION, deadline_s: float | None = None) -> TransferStats:
        """Remove every item of ``mission_type`` from the vehicle."""
        _, stats = self._run(lambda: Clear(self.target, mission_type, self.policy), self._deadline(deadline_s, 0))
        return stats


@dataclass
class UploadReport:
    """Transfers of one upload: the mission, the fence, and the read-back verification."""

    mission: TransferStats
    fence: TransferStats | None = None
    verify: TransferStats | None = None


def upload_mission(
    link: MissionLink,
    items: Sequence[MissionItem],
    *,
    fence: Sequence[MissionItem] = (),
    verify: bool = True,
    deadline_s: float | None = None,
) -> UploadReport:
    """Upload a mission (and a fence), then read both back and compare them item by item.

    Success is reported only when the read-back matches: a vehicle that holds anything else
    raises :class:`MissionMismatch`. Both are validated before anything is sent.

    Raises:
        InputError: items MAVLink cannot carry.
        LinkError: a failed transfer; :class:`MissionMismatch` when the vehicle holds
            something else than what was sent.
    """
    validate_items(items, "the mission to upload")
    validate_items(fence, "the fence to upload")
    # with a read-back to come, an upload whose ACK was lost need not be sent again first
    report = UploadReport(link.upload(items, MISSION, deadline_s, unconfirmed_ok=verify))
    if fence:
        report.fence = link.upload(fence, FENCE, deadline_s, unconfirmed_ok=verify)
    if not verify:
        return report
    report.verify = TransferStats()
    for sent, mission_type, upload_stats, home in ((items, MISSION, report.mission, False),
                                                   (fence, FENCE, report.fence, True)):  # fmt: skip
        if not sent:
            continue
        try:
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare_missions(sent, held, home_position=home)
        except VehicleRefused:
            if upload_stats.confirmed:
                raise
            differences = ["the vehicle refused the read-back"]  # ArduPilot, still receiving: DENIED
        if differences and not upload_stats.confirmed:  # it never arrived whole: send it again, then judge
            upload_stats.add(link.upload(sent, mission_type, deadline_s))
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare_missions(sent, held, home_position=home)
        if differences:
            raise MissionMismatch("mission" if mission_type == MISSION else "fence", differences)
    return report
