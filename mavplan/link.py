"""The MAVLink link to an autopilot: mission upload, download and verification.

Speaks the MAVLink mission protocol (https://mavlink.io/en/services/mission.html) over any
pymavlink connection string (``udpout:127.0.0.1:14550``, ``tcp:127.0.0.1:5760``,
``udpin:0.0.0.0:14550``, ``/dev/ttyACM0``), always as MAVLink 2:

* upload: MISSION_COUNT, then answer each MISSION_REQUEST_INT *or* legacy MISSION_REQUEST
  (ArduPilot sends the latter) with MISSION_ITEM_INT, until MISSION_ACK;
* download: MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT per item, MISSION_ACK.

On the wire the file frames 0/3/10 become their ``_INT`` twins 5/6/11, and latitude and
longitude are ``round(deg * 1e7)`` (for the few commands whose x/y are not a position,
:data:`~mavplan.mission.RAW_XY_COMMANDS`, they go as they are, as ArduPilot expects). When
an expected answer does not come within 1.5 s the last message is sent again, at most 5
times (the protocol's defaults), then the transfer fails with :class:`LinkError`. A NACK
names its MAV_MISSION_RESULT.

Bounded, whatever the vehicle does: nothing is sent unless it passes
:func:`~mavplan.mission.validate_items`; every transfer has an overall deadline
(:func:`transfer_deadline_s`, or ``deadline_s``); a vehicle that requests an item more
than :data:`MAX_REQUESTS` times, or one outside the mission, is given up on; and after any
failure of ours the vehicle is sent MISSION_ACK ``MAV_MISSION_OPERATION_CANCELLED`` so that
it returns to idle instead of waiting out its own timeouts.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

# pymavlink chooses MAVLink 1 or 2 process-wide, from this variable, when a dialect is
# loaded; set it and reload the dialect so that every pymavlink user in the process agrees.
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .errors import InputError, MavplanError  # noqa: E402
from .fileio import shown  # noqa: E402
from .mission import MAX_ITEMS, Frame, MissionItem, validate_items, x_is_degrees  # noqa: E402

TIMEOUT_S = 1.5
RETRIES = 5
#: A vehicle gives up on a transfer after its own retries (MAVSDK after about 2.5 s of
#: silence); then the whole transfer is started again, at most this many times.
RESTARTS = 2
#: A vehicle that requests one item more often than this in one transfer is looping.
MAX_REQUESTS = 2 * (RETRIES + 1)
MISSION, FENCE = mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE
#: file frame -> wire frame; the inverse maps both back to the file's
TO_INT_FRAME = {
    Frame.GLOBAL: Frame.GLOBAL_INT,
    Frame.GLOBAL_RELATIVE_ALT: Frame.GLOBAL_RELATIVE_ALT_INT,
    Frame.GLOBAL_TERRAIN_ALT: Frame.GLOBAL_TERRAIN_ALT_INT,
}
FROM_INT_FRAME = {int(v): int(k) for k, v in TO_INT_FRAME.items()}


class LinkError(MavplanError):
    """No heartbeat, a timeout, a NACK, or a vehicle that holds another mission."""

    exit_code = 1


class LinkTimeout(LinkError):
    """The vehicle stopped answering; ``started``: after the transfer had begun (worth a restart)."""

    started = False


class DeadlineExceeded(LinkError):
    """A transfer did not finish within its overall deadline."""


class VehicleRefused(LinkError):
    """The vehicle ended the transfer with a NACK (it is idle again: no cancel is needed)."""


def transfer_deadline_s(count: int) -> float:
    """The default overall deadline of one transfer of ``count`` items: 30 s plus 2 s an item.

    Generous for a lossy radio (at 20 % loss each way a 9-item upload takes 5-25 s), yet a
    vehicle that never finishes is given up on.
    """
    return 30.0 + 2.0 * count


_NETWORK = re.compile(r"(udpin|udpout|udp|udpbcast|tcp|tcpin):([A-Za-z0-9._-]+):(\d{1,5})")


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
    _check_range("--heartbeat-timeout", heartbeat_timeout_s, 0.01, 3600)
    _check_range("--baud", baud, 1, 10_000_000, integer=True)
    for name, v in (("--target-system", target_system), ("--target-component", target_component)):
        if v is not None:
            _check_range(name, v, 1, 255, integer=True)
    _check_range("the resend timeout", timeout_s, 0.001, 60)
    _check_range("the number of retries", retries, 0, 100, integer=True)
    if deadline_s is not None:
        _check_range("--timeout", deadline_s, 0.01, 7 * 86400)
    return connect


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


def _check_range(name: str, value, least: float, most: float, integer: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and least <= value <= most and (not integer or float(value).is_integer())
    if not ok:
        kind = "an integer" if integer else "a number"
        raise InputError(f"{name} must be {kind} from {least:g} to {most:g}, got {shown(value)}")


class MissionMismatch(LinkError):
    """The mission read back from the vehicle is not the one sent; ``differences`` says how."""

    def __init__(self, what: str, differences: list[str]):
        super().__init__(f"the vehicle's {what} differs from the one sent ({len(differences)} difference(s))")
        self.differences = differences


@dataclass
class TransferStats:
    """What a transfer took: seconds, messages sent, and how many of them were resends."""

    elapsed_s: float = 0.0
    sent: int = 0
    resent: int = 0
    restarts: int = 0

    def add(self, other: TransferStats) -> None:
        self.elapsed_s += other.elapsed_s
        self.sent += other.sent
        self.resent += other.resent
        self.restarts += other.restarts


def result_name(code: int) -> str:
    """The MAV_MISSION_RESULT name of a MISSION_ACK type (e.g. ``MAV_MISSION_NO_SPACE``)."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry else f"MAV_MISSION_RESULT {code}"


def frame_family(frame: int) -> int:
    """The file frame of a wire or file frame (5 -> 0, 6 -> 3, 11 -> 10)."""
    return FROM_INT_FRAME.get(int(frame), int(frame))


def to_wire(item: MissionItem, mission_type: int = MISSION) -> dict:
    """The fields of MISSION_ITEM_INT for a (validated) mission item."""
    scale = 1e7 if x_is_degrees(item.command) else 1.0
    return dict(
        seq=item.seq,
        frame=int(TO_INT_FRAME.get(item.frame, item.frame)),
        command=int(item.command),
        current=int(item.current),
        autocontinue=int(item.autocontinue),
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        x=round(item.lat_deg * scale),
        y=round(item.lon_deg * scale),
        z=item.alt_m,
        mission_type=mission_type,
    )


def from_wire(msg) -> MissionItem:
    """A mission item (file frame, degrees) from MISSION_ITEM_INT or legacy MISSION_ITEM."""
    scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" and x_is_degrees(msg.command) else 1.0
    return MissionItem(
        msg.seq,
        frame_family(msg.frame),
        msg.command,
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        msg.x * scale,
        msg.y * scale,
        msg.z,
        msg.current,
        msg.autocontinue,
    )


def _close(a: float, b: float, tol: float) -> bool:
    """Within ``tol``; two NaNs are equal (MAVLink's "unset"), a NaN and a number are not."""
    if a != a or b != b:
        return a != a and b != b
    return abs(a - b) <= tol


def compare_missions(
    sent: Sequence[MissionItem], held: Sequence[MissionItem], *, home_position: bool = False
) -> list[str]:
    """Differences between two missions, item by item; empty when they are the same.

    Commands, frame families, lat/lon to 1e-7 deg, altitude to 0.01 m, params to float32
    precision. Item 0 is home: an autopilot replaces it with its own home position, so
    only its command is compared unless ``home_position``.
    """
    if len(sent) != len(held):
        return [f"the vehicle holds {len(held)} items, the file has {len(sent)}"]
    diffs = []
    for a, b in zip(sent, held):
        what = []
        if a.command != b.command:
            what.append(f"command {a.command} != {b.command}")
        if a.seq == 0 and not home_position:
            if what:
                diffs.append(f"item 0: {', '.join(what)}")
            continue
        if frame_family(a.frame) != frame_family(b.frame):
            what.append(f"frame {a.frame} != {b.frame}")
        if round(a.lat_deg * 1e7) != round(b.lat_deg * 1e7) or round(a.lon_deg * 1e7) != round(b.lon_deg * 1e7):
            what.append(f"position {a.lat_deg:.7f},{a.lon_deg:.7f} != {b.lat_deg:.7f},{b.lon_deg:.7f}")
        if not _close(a.alt_m, b.alt_m, 0.01):
            what.append(f"altitude {a.alt_m:.2f} != {b.alt_m:.2f}")
        for i, (p, q) in enumerate(zip(a.params, b.params), start=1):
            if not _close(p, q, 1e-6 * max(1.0, abs(p)) if p == p else 0.0):
                what.append(f"param{i} {p:g} != {q:g}")
        if a.current != b.current or a.autocontinue != b.autocontinue:
            what.append("current/autocontinue differ")
        if what:
            diffs.append(f"item {a.seq}: {', '.join(what)}")
    return diffs


class MissionLink:
    """A MAVLink connection to one vehicle, found by its HEARTBEAT.

    Use as a context manager. ``progress(done, total)`` is called as items move.
    """

    def __init__(
        self,
        connect: str,
        *,
        baud: int = 115200,
        heartbeat_timeout_s: float = 10.0,
        target_system: int | None = None,
        target_component: int | None = None,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        timeout_s: float = TIMEOUT_S,
        retries: int = RETRIES,
        deadline_s: float | None = None,
        progress: Callable[[int, int], None] | None = None,
    ):
        connect = check_link_settings(
            connect, baud=baud, heartbeat_timeout_s=heartbeat_timeout_s, target_system=target_system,
            target_component=target_component, timeout_s=timeout_s, retries=retries, deadline_s=deadline_s,
        )  # fmt: skip
        #: each transfer's overall deadline (None: :func:`transfer_deadline_s` of its items)
        self.deadline_s = deadline_s
        self.timeout_s = timeout_s
        self.retries = retries
        self.progress = progress
        self._deadline = math.inf  # of the transfer under way (monotonic seconds)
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
        self.connect_string = connect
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
        try:
            self.target_system, self.target_component = self._wait_heartbeat(heartbeat_timeout_s)
        except BaseException:
            self.close()
            raise
        if target_system is not None:
            self.target_system = target_system
        if target_component is not None:
            self.target_component = target_component

    def __enter__(self) -> MissionLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ basics

    def _send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _wait_heartbeat(self, timeout_s: float) -> tuple[int, int]:
        """The (system, component) of the first vehicle (not a GCS) that sends a HEARTBEAT."""
        deadline = time.monotonic() + timeout_s
        next_beat = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_beat:  # a udpout vehicle learns our address from this
                self._send_heartbeat()
                next_beat = time.monotonic() + 1.0
            msg = self._read(["HEARTBEAT"], 0.2)
            # an autopilot: not a GCS, nor a camera or gimbal (autopilot "invalid")
            if msg is not None and msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                return msg.get_srcSystem(), msg.get_srcComponent()
        raise LinkError(f"no heartbeat from a vehicle on {self.connect_string} within {timeout_s:g} s")

    def _recv(self, types: Sequence[str], timeout_s: float):
        """The next message of ``types`` from the target addressed to us (or None on timeout).

        Raises:
            DeadlineExceeded: the transfer's overall deadline has passed.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            if now >= self._deadline:
                raise DeadlineExceeded(f"the transfer did not finish within its deadline of {self._deadline_s:g} s")
            left = min(deadline, self._deadline) - now
            if deadline - now <= 0:
                return None
            msg = self._read(types, left)
            if msg is None:
                return None
            if msg.get_srcSystem() != self.target_system or msg.get_srcComponent() != self.target_component:
                continue
            # addressed to us or broadcast (MAVLink routing): another GCS's traffic is not ours
            if getattr(msg, "target_system", 0) not in (0, self.conn.mav.srcSystem):
                continue
            if getattr(msg, "target_component", 0) not in (0, self.conn.mav.srcComponent):
                continue
            return msg

    def _read(self, types, timeout_s: float):
        try:
            return self.conn.recv_match(type=list(types), blocking=True, timeout=timeout_s)
        except (OSError, ValueError) as exc:
            raise LinkError(f"the connection {self.connect_string} failed: {exc}") from None

    def _exchange(
        self, send: Callable[[], None], types: Sequence[str], accept: Callable, stats: TransferStats, what: str
    ):
        """Send, wait for an accepted answer, resend on timeout up to ``retries`` times."""
        for attempt in range(self.retries + 1):
            send()
            stats.sent += 1
            stats.resent += attempt > 0
            deadline = time.monotonic() + self.timeout_s
            while True:
                msg = self._recv(types, deadline - time.monotonic())
                if msg is None:
                    break
                if accept(msg):
                    return msg
        raise LinkTimeout(f"timeout: no answer to {what} after {self.retries} resends of {self.timeout_s:g} s")

    # ------------------------------------------------------------------ transfers

    def _transfer(self, run: Callable[[], object], deadline_s: float, mission_type: int):
        """Run one transfer under an overall deadline; after a failure of ours, cancel it on the vehicle."""
        _check_range("--timeout", deadline_s, 0.01, 7 * 86400)
        self._deadline_s = deadline_s
        self._deadline = time.monotonic() + deadline_s
        try:
            return run()
        except VehicleRefused:
            raise  # the vehicle ended it; it is idle
        except BaseException:  # our timeout, a bad request, Ctrl-C: tell the vehicle to return to idle
            self._cancel(mission_type)
            raise
        finally:
            self._deadline = math.inf

    def _cancel(self, mission_type: int) -> None:
        """MISSION_ACK with MAV_MISSION_OPERATION_CANCELLED (the protocol's cancel), best effort."""
        try:
            self.conn.mav.mission_ack_send(
                self.target_system, self.target_component, mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type
            )
        except Exception:  # the link may be what failed
            pass

    def upload(
        self, items: Sequence[MissionItem], mission_type: int = MISSION, deadline_s: float | None = None
    ) -> TransferStats:
        """Send ``items`` to the vehicle; returns when it has ACCEPTED all of them.

        A transfer that times out is started again from MISSION_COUNT (:data:`RESTARTS`).
        The whole upload must finish within ``deadline_s`` (default: the link's ``deadline_s``,
        else :func:`transfer_deadline_s` of the items).

        Raises:
            InputError: items MAVLink cannot carry (nothing is sent).
            LinkError: timeout, deadline, a looping vehicle, or its NACK by MAV_MISSION_RESULT name.
        """
        validate_items(items, "the mission to upload")
        if not items:
            raise InputError("the mission to upload is empty")
        total = TransferStats()
        t0 = time.monotonic()

        def run() -> None:
            for restart in range(RESTARTS + 1):
                try:
                    stats = self._upload_once(items, mission_type)
                except LinkTimeout as err:
                    if restart == RESTARTS or not err.started:
                        raise
                    total.restarts += 1
                    continue
                total.add(stats)
                return

        deadline_s = deadline_s if deadline_s is not None else self.deadline_s
        self._transfer(run, transfer_deadline_s(len(items)) if deadline_s is None else deadline_s, mission_type)
        total.elapsed_s = time.monotonic() - t0
        return total

    def _upload_once(self, items: Sequence[MissionItem], mission_type: int) -> TransferStats:
        """One upload transfer.

        The vehicle leads: it requests items by number (again, if it missed one). When it is
        silent for ``timeout_s`` the last message (the count, or the last item) is sent again.

        Raises:
            LinkError: timeout, a request outside the mission or repeated beyond
                :data:`MAX_REQUESTS`, or the vehicle's NACK by its MAV_MISSION_RESULT name.
        """
        stats = TransferStats()
        t0 = time.monotonic()
        n = len(items)
        wire = [to_wire(it, mission_type) for it in items]
        requests = [0] * n
        types = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]

        def send_count() -> None:
            self.conn.mav.mission_count_send(self.target_system, self.target_component, n, mission_type)

        def send_item(seq: int) -> Callable[[], None]:
            return lambda: self.conn.mav.mission_item_int_send(self.target_system, self.target_component, **wire[seq])

        last, what, attempts = send_count, "MISSION_COUNT", 0
        last()
        stats.sent += 1
        deadline = time.monotonic() + self.timeout_s
        while True:
            msg = self._recv(types, deadline - time.monotonic())
            if msg is None:
                if attempts >= self.retries:
                    err = LinkTimeout(
                        f"timeout: the vehicle did not answer {what} after {self.retries} resends "
                        f"({self.timeout_s:g} s each)"
                    )
                    err.started = any(requests)
                    raise err
                attempts += 1
                last()
                stats.sent += 1
                stats.resent += 1
                deadline = time.monotonic() + self.timeout_s
                continue
            if getattr(msg, "mission_type", MISSION) != mission_type:
                continue
            requested = sum(1 for r in requests if r)
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and requested < n:
                    continue  # ArduPilot's answer to a resent item it already has: it keeps requesting
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise VehicleRefused(f"the vehicle refused the mission: {result_name(msg.type)}")
                if requested < n:
                    raise LinkError(f"the vehicle accepted the mission after only {requested} of {n} items")
                break
            if not 0 <= msg.seq < n:
                raise LinkError(f"the vehicle asked for item {msg.seq} of a {n}-item mission")
            requests[msg.seq] += 1
            if requests[msg.seq] > MAX_REQUESTS:
                raise LinkError(
                    f"the vehicle requested item {msg.seq} {requests[msg.seq]} times in one transfer; it is looping"
                )
            if self.progress:
                self.progress(sum(1 for r in requests if r), n)
            last, what, attempts = send_item(msg.seq), f"item {msg.seq}", 0
            last()
            stats.sent += 1
            deadline = time.monotonic() + self.timeout_s
        stats.elapsed_s = time.monotonic() - t0
        return stats

    def download(
        self, mission_type: int = MISSION, deadline_s: float | None = None
    ) -> tuple[list[MissionItem], TransferStats]:
        """Read the vehicle's mission (or fence) item by item, then acknowledge it.

        A transfer that times out is started again from MISSION_REQUEST_LIST (:data:`RESTARTS`);
        from its first item, since a strict vehicle (MAVSDK) serves a new transfer in order only.
        The whole download must finish within ``deadline_s`` (default: :func:`transfer_deadline_s`
        of the count the vehicle gives).

        Raises:
            LinkError: timeout, deadline, the vehicle's NACK, or items MAVLink cannot carry.
        """
        stats = TransferStats()
        t0 = time.monotonic()
        ts, tc = self.target_system, self.target_component
        deadline_s = deadline_s if deadline_s is not None else self.deadline_s

        def ours(msg) -> bool:
            if getattr(msg, "mission_type", MISSION) != mission_type:
                return False
            if msg.get_type() == "MISSION_ACK":  # the vehicle refuses the download
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    return False  # a late ACK of an earlier transfer
                raise VehicleRefused(f"the vehicle refused the download: {result_name(msg.type)}")
            return True

        def run() -> list[MissionItem]:
            for restart in range(RESTARTS + 1):
                count = self._exchange(
                    lambda: self.conn.mav.mission_request_list_send(ts, tc, mission_type),
                    ["MISSION_COUNT", "MISSION_ACK"],
                    ours,
                    stats,
                    "MISSION_REQUEST_LIST",
                ).count
                if deadline_s is None:  # now that the size is known
                    self._deadline_s = transfer_deadline_s(count)
                    self._deadline = t0 + self._deadline_s
                items: list[MissionItem] = []
                try:
                    for seq in range(count):
                        msg = self._exchange(
                            lambda seq=seq: self.conn.mav.mission_request_int_send(ts, tc, seq, mission_type),
                            ["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                            lambda m, seq=seq: ours(m) and m.seq == seq,
                            stats,
                            f"the request for item {seq}",
                        )
                        items.append(from_wire(msg))
                        if self.progress:
                            self.progress(seq + 1, count)
                    break
                except LinkTimeout:
                    if restart == RESTARTS:
                        raise
                    stats.restarts += 1
            try:
                validate_items(items, "the vehicle's mission")
            except InputError as exc:
                raise LinkError(f"the vehicle sent an item MAVLink cannot carry: {exc}") from None
            return items

        items = self._transfer(run, transfer_deadline_s(MAX_ITEMS) if deadline_s is None else deadline_s, mission_type)
        self.conn.mav.mission_ack_send(ts, tc, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        stats.sent += 1
        stats.elapsed_s = time.monotonic() - t0
        return items, stats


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

    ``deadline_s`` bounds each transfer (default: :func:`transfer_deadline_s` of its items).
    Both are validated before anything is sent.

    Raises:
        InputError: items MAVLink cannot carry.
        LinkError: a failed transfer; :class:`MissionMismatch` when the vehicle holds
            something else than what was sent.
    """
    validate_items(items, "the mission to upload")
    validate_items(fence, "the fence to upload")
    report = UploadReport(link.upload(items, MISSION, deadline_s))
    if fence:
        report.fence = link.upload(fence, FENCE, deadline_s)
    if not verify:
        return report
    held, report.verify = link.download(MISSION, deadline_s)
    differences = compare_missions(items, held)
    if differences:
        raise MissionMismatch("mission", differences)
    if fence:
        held_fence, stats = link.download(FENCE, deadline_s)
        report.verify.add(stats)
        differences = compare_missions(fence, held_fence, home_position=True)
        if differences:
            raise MissionMismatch("fence", differences)
    return report
