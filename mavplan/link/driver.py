"""The driver of every transfer: messages to the machine, its timer, and the restart policy.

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

from collections.abc import Callable

from .codec import cancel_message, heartbeat_message
from .errors import DeadlineExceeded, LinkTimeout, VehicleRefused
from .probe import HEARTBEAT_S, RoundTripProbe
from .retry import RetryPolicy
from .settings import DEADLINE_BASE_S, DEADLINE_PER_ITEM_S
from .transfers import Restart, Transfer, TransferStats, Unconfirmed
from .transport import Transport

#: restarts of a transfer whose first message no try got answered, on a link whose vehicle
#: answered before (a vehicle that does not serve the mission type fails after 3 windows)
UNANSWERED_RESTARTS = 2


def transfer_deadline_s(count: int) -> float:
    """The default overall deadline of one transfer of ``count`` items (:data:`~mavplan.link.settings.DEADLINE_BASE_S`
    plus :data:`~mavplan.link.settings.DEADLINE_PER_ITEM_S` an item).

    Generous for a lossy radio, yet a vehicle that never finishes is given up on.
    """
    return DEADLINE_BASE_S + DEADLINE_PER_ITEM_S * count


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
        LinkTimeout, VehicleRefused, LinkError: as the machine raises them, once the restarts are spent
            (a :class:`~mavplan.link.transfers.Restart` never leaves: the last one is a LinkTimeout).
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
                began = began or machine.began or isinstance(exc, Restart)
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
