"""A link to one vehicle: find it by its HEARTBEAT, then run transfers over a transport.

:func:`run_transfer` is the one driver of every :mod:`~mavplan.link.transfers` machine: it
passes the vehicle's messages addressed to us (MAVLink routing: another ground station's
traffic is not ours) to the machine, fires its timer, and sends what it answers. A step
that runs out of retries after the transfer began, or a vehicle that abandoned it, starts
the transfer again from its first message (at most the policy's ``restarts``): a vehicle
gives up on a transfer after its own retries, or reboots. A vehicle that never answered
at all is not there: no restart. Every transfer has an overall deadline
(:func:`transfer_deadline_s`); after any failure of ours the vehicle is sent the protocol's
cancel so that it returns to idle instead of waiting out its own timeouts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..errors import InputError
from ..mission import MAX_ITEMS, MissionItem, validate_items
from .codec import FENCE, MISSION, cancel_message, compare_missions, mavlink, to_wire
from .errors import DeadlineExceeded, LinkError, LinkTimeout, MissionMismatch, VehicleRefused
from .retry import RETRIES, TIMEOUT_S, RetryPolicy
from .transfers import Clear, Download, Restart, Transfer, TransferStats, Unconfirmed, Upload
from .transport import PymavlinkTransport, Transport, check_link_settings, check_range

#: the longest pause between one transfer's end and the next one's start
SETTLE_MAX_S = 0.25


def transfer_deadline_s(count: int) -> float:
    """The default overall deadline of one transfer of ``count`` items: 30 s plus 2 s an item.

    Generous for a lossy radio, yet a vehicle that never finishes is given up on.
    """
    return 30.0 + 2.0 * count


def is_vehicle(msg) -> bool:
    """A HEARTBEAT of an autopilot: not a ground station, nor a camera or gimbal (autopilot "invalid")."""
    return msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID


def discover(transport: Transport, policy: RetryPolicy, timeout_s: float, name: str) -> tuple[int, int]:
    """The (system, component) of the first vehicle that sends a HEARTBEAT within ``timeout_s``.

    Our own HEARTBEAT goes out every second meanwhile: a ``udpout`` vehicle learns our address from it.
    """
    deadline = policy.now() + timeout_s
    next_beat = policy.now()
    while policy.now() < deadline:
        if policy.now() >= next_beat:
            transport.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                             0, 0, 0, 3))  # fmt: skip
            next_beat = policy.now() + 1.0
        msg = transport.recv(min(0.2, max(deadline - policy.now(), 0.0)))
        if msg is not None and msg.get_type() == "HEARTBEAT" and is_vehicle(msg):
            return msg.get_srcSystem(), msg.get_srcComponent()
    raise LinkError(f"no heartbeat from a vehicle on {name} within {timeout_s:g} s")


def addressed_to_us(msg, target: tuple[int, int], source: tuple[int, int]) -> bool:
    """From the target vehicle, and to us or to everyone (MAVLink routing)."""
    if (msg.get_srcSystem(), msg.get_srcComponent()) != target:
        return False
    return getattr(msg, "target_system", 0) in (0, source[0]) and getattr(msg, "target_component", 0) in (0, source[1])


def run_transfer(
    transport: Transport,
    make: Callable[[], Transfer],
    policy: RetryPolicy,
    deadline_s: float,
    unconfirmed_ok: bool = False,
) -> tuple[object, TransferStats]:
    """Run the machine ``make()`` builds to its end; returns its result and what it took.

    ``unconfirmed_ok``: an upload whose every item was sent but whose ACK never came ends
    there, ``stats.confirmed`` False, for a read-back to decide; otherwise it starts again.

    Raises:
        LinkTimeout, VehicleRefused, LinkError: as the machine raises them, once the restarts are spent.
        DeadlineExceeded: the transfer did not end within ``deadline_s``.
    """
    t0 = policy.now()
    deadline = t0 + deadline_s
    total = TransferStats()
    machine, began = None, False
    try:
        while True:
            machine = make()
            try:
                _drive(transport, machine, policy, deadline, deadline_s)
                total.add(machine.stats)
                break
            except (LinkTimeout, Restart) as exc:
                total.add(machine.stats)
                if isinstance(exc, Unconfirmed) and unconfirmed_ok:
                    total.confirmed = False
                    break
                began = began or machine.state not in ("count", "list", "clear") or isinstance(exc, Restart)
                if total.restarts >= policy.restarts or not began:
                    raise LinkTimeout(str(exc)) from None
                total.restarts += 1
                # end the vehicle's side of the old attempt first: one still receiving would
                # ignore the new MISSION_COUNT until its own timeouts ran out
                transport.send(cancel_message(machine.target, machine.mission_type))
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


def _drive(transport: Transport, machine: Transfer, policy: RetryPolicy, deadline: float, deadline_s: float) -> None:
    for message in machine.start(policy.now()):
        transport.send(message)
    while not machine.done:
        now = policy.now()
        if now >= deadline:
            raise DeadlineExceeded(f"{machine.what} did not finish within its deadline of {deadline_s:g} s")
        wait = min(machine.timer, deadline) - now
        msg = transport.recv(wait) if wait > 0 else None
        now = policy.now()
        out = []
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
        try:
            found = discover(self.transport, self.policy, heartbeat_timeout_s, connect)
        except BaseException:
            self.close()
            raise
        self.target_system = target_system if target_system is not None else found[0]
        self.target_component = target_component if target_component is not None else found[1]
        self._settle_until = 0.0

    def __enter__(self) -> MissionLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.transport.close()

    @property
    def target(self) -> tuple[int, int]:
        return (self.target_system, self.target_component)

    def _run(self, make: Callable[[], Transfer], deadline_s: float, unconfirmed_ok: bool = False):
        """Run one transfer, not before the last one's final message has had time to arrive.

        (A download ends with our MISSION_ACK; MAVSDK's server ends whatever transfer it is
        serving on any ACK, so on a radio that reorders, the next transfer's first message
        must not overtake it.)"""
        while (left := self._settle_until - self.policy.now()) > 0:
            self.transport.recv(left)
        result, stats = run_transfer(self.transport, make, self.policy, deadline_s, unconfirmed_ok)
        srtt = self.policy.srtt_s or 0.0
        self._settle_until = self.policy.now() + min(SETTLE_MAX_S, 0.25 * srtt + 4.0 * self.policy.rttvar_s)
        return result, stats

    def _deadline(self, deadline_s: float | None, count: int) -> float:
        deadline_s = deadline_s if deadline_s is not None else self.deadline_s
        deadline_s = transfer_deadline_s(count) if deadline_s is None else deadline_s
        check_range("--timeout", deadline_s, 0.01, 7 * 86400)
        return deadline_s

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
            self._deadline(deadline_s, MAX_ITEMS),  # (the count is not known before)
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
        held, stats = link.download(mission_type, deadline_s)
        report.verify.add(stats)
        differences = compare_missions(sent, held, home_position=home)
        if differences and not upload_stats.confirmed:  # it never arrived whole: send it again, then judge
            upload_stats.add(link.upload(sent, mission_type, deadline_s))
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare_missions(sent, held, home_position=home)
        if differences:
            raise MissionMismatch("mission" if mission_type == MISSION else "fence", differences)
    return report
