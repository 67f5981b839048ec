"""A link to one vehicle: find it by its HEARTBEAT, then run its transfers over a transport.

:class:`MissionLink` is the facade the rest of mavplan uses: :meth:`MissionLink.connect` opens
the connection a :class:`~mavplan.link.settings.LinkSettings` names; given a transport instead
(a simulated radio in the tests), it runs over that. Finding the vehicle and timing the round
trip are :mod:`~mavplan.link.probe`'s, running one transfer :mod:`~mavplan.link.driver`'s,
and uploading a mission and verifying it by a read-back :mod:`~mavplan.link.verify`'s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

from ..errors import InputError
from ..mission import MAX_ITEMS, MissionItem, validate_items
from .codec import MISSION, cancel_message, mavlink, to_wire
from .driver import run_transfer, transfer_deadline_s, wait
from .errors import LinkError
from .probe import RoundTripProbe, discover
from .retry import RetryPolicy
from .settings import LinkSettings, check_deadline
from .transfers import Clear, Download, Transfer, TransferStats, Upload
from .transport import PymavlinkTransport, Transport


class MissionLink:
    """A MAVLink link to one vehicle over ``transport``, found by its HEARTBEAT.

    :meth:`connect` opens the pymavlink connection ``settings.connect`` names; a transport
    given here directly (tests: a simulated radio) needs no connection string. Use as a
    context manager (the transport is closed on leaving). ``progress(done, total)`` is called
    as items move; ``policy`` replaces the retry policy ``settings`` gives (its clock too).
    """

    def __init__(
        self,
        transport: Transport,
        settings: LinkSettings | None = None,
        *,
        progress: Callable[[int, int], None] | None = None,
        policy: RetryPolicy | None = None,
    ):
        if isinstance(transport, str):  # (the old call, MissionLink("udp:..."), names a connection)
            raise TypeError(f"MissionLink takes a transport; for {transport!r} use MissionLink.connect(...)")
        self.settings = settings = settings if settings is not None else LinkSettings()
        self.policy = policy or RetryPolicy(timeout_s=settings.timeout_s, retries=settings.retries)
        self.progress = progress
        self.transport = transport
        self._probe = probe = RoundTripProbe(self.transport.source)
        try:
            found = discover(self.transport, self.policy, settings.heartbeat_timeout_s, settings.name, probe)
            given = (settings.target_system, settings.target_component)
            self.target_system = given[0] if given[0] is not None else found[0]
            self.target_component = given[1] if given[1] is not None else found[1]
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

    @classmethod
    def connect(
        cls,
        settings: LinkSettings | str,
        *,
        progress: Callable[[int, int], None] | None = None,
        policy: RetryPolicy | None = None,
        **overrides,
    ) -> MissionLink:
        """Open the connection ``settings`` names (a connection string: :class:`LinkSettings` of it and
        ``overrides``, the other fields) and find the vehicle on it.

        Raises:
            InputError: bad settings (before anything is opened).
            LinkError: the connection cannot be opened, or no vehicle's HEARTBEAT came in time.
        """
        if isinstance(settings, LinkSettings):
            settings = replace(settings, **overrides) if overrides else settings
        else:
            settings = LinkSettings(settings, **overrides)
        if settings.connect is None:
            raise InputError("a link needs a connection string to open (LinkSettings.connect)")
        return cls(PymavlinkTransport(settings), settings, progress=progress, policy=policy)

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
        deadline_s = deadline_s if deadline_s is not None else self.settings.deadline_s
        if deadline_s is not None:
            check_deadline(deadline_s)
            return deadline_s
        if count is None:
            return lambda m: transfer_deadline_s(min(m.count, MAX_ITEMS) if m.began else MAX_ITEMS)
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
        return self._upload(items, mission_type, deadline_s, unconfirmed_ok)

    def _upload(self, items: Sequence[MissionItem], mission_type: int, deadline_s: float | None,
                unconfirmed_ok: bool = False) -> TransferStats:  # fmt: skip
        """:meth:`upload` of items already validated (:mod:`~mavplan.link.verify` validates a
        mission and its fence together, before either is sent)."""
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
