"""Flying a mission on a MAVLink vehicle and recording it: the ground station's side of ``mavplan fly``.

:func:`fly_mission` connects, uploads the mission as ``upload`` does
(:func:`~mavplan.link.verify.upload_mission`: validated, sent, read back), then hands the link
to :class:`Flight`, a sans-IO machine in the style of :mod:`~mavplan.link.transfers`: it is told
what arrived (:meth:`Flight.on_message`) or that its timer ran out (:meth:`Flight.on_timeout`),
at a time it is given, and answers with the messages to send. :func:`run_flight` drives it over
a :class:`~mavplan.link.transport.Transport` with an injectable clock. The machine:

* asks for the telemetry at :data:`TELEMETRY_HZ` (REQUEST_DATA_STREAM for older firmware first,
  then MAV_CMD_SET_MESSAGE_INTERVAL for each of :data:`TELEMETRY`, which wins where both are known);
* switches the vehicle to AUTO (MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and
  ArduPlane's custom mode :data:`ARDUPLANE_AUTO`), confirmed by the HEARTBEAT's custom_mode;
* arms it (MAV_CMD_COMPONENT_ARM_DISARM), confirmed by COMMAND_ACK and the HEARTBEAT's
  MAV_MODE_FLAG_SAFETY_ARMED, or waits for the pilot to arm;
* records one sample per GLOBAL_POSITION_INT from the arming on into a
  :class:`~mavplan.sim.track.TrackRecorder`, with the latest ATTITUDE, VFR_HUD and MISSION_CURRENT,
  at ``t_s`` = the vehicle's ``time_boot_ms`` / 1000 (a simulated vehicle's own time comes through
  exactly); STATUSTEXT and MISSION_ITEM_REACHED become track events;
* judges each sample through the caller's judge, whose warnings are printed at once;
* reports each stretch longer than :data:`~mavplan.sim.track.GAP_S` with no position when it ends;
* ends at the mission's end (MISSION_CURRENT's mission_state COMPLETE; the vehicle disarmed after
  flying; or the last item reached and ``linger_s`` more seconds), on the timeout, or raises
  :class:`~mavplan.link.errors.LinkError` when no HEARTBEAT came for the link's heartbeat timeout.

Commands go one at a time (a COMMAND_ACK names only its command, so two of one kind outstanding
could not be told apart), each resent under the link's :class:`~mavplan.link.retry.RetryPolicy`.

An interruption (KeyboardInterrupt) or a lost link during the flight leaves :func:`run_flight`
with the track so far attached to the exception as ``exc.flight`` (:func:`partial_flight`), for
the caller to write before it exits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from ..mission import Command, MissionItem, fence_items
from ..sim.state import AircraftState
from ..sim.track import GAP_S, Track, TrackRecorder
from .codec import PLANE_MODES, heartbeat_message, mavlink
from .driver import addressed_to_us
from .errors import LinkError, LinkTimeout, VehicleRefused
from .probe import HEARTBEAT_S
from .retry import RetryPolicy
from .session import MissionLink
from .settings import LinkSettings
from .transport import Transport
from .verify import UploadReport, _validate, upload_mission

ARDUPLANE_AUTO = 10
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
#: the telemetry asked for, and how often
TELEMETRY_HZ = 10.0
TELEMETRY = ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "MISSION_CURRENT")
#: the same as the data streams older firmware knows (ArduPilot's SRn_POSITION, _EXTRA1, _EXTRA2, _EXT_STAT)
STREAMS = (
    mavlink.MAV_DATA_STREAM_POSITION,
    mavlink.MAV_DATA_STREAM_EXTRA1,
    mavlink.MAV_DATA_STREAM_EXTRA2,
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
)
#: after an ACCEPTED mode or arm command, how long the HEARTBEATs (1 Hz) have to show its effect
#: before the command is sent again: two of them and a round trip
CONFIRM_S = 2.5
#: the last item counts as reached, when the vehicle sends no MISSION_ITEM_REACHED for it (ArduPlane
#: sends none for a NAV_LOITER_UNLIM), once it is current and the aircraft is within this of it:
#: ArduPlane's WP_RADIUS default (90 m) and its WP_LOITER_RAD (60 m)
ARRIVE_M = 150.0
#: a time_boot_ms this much below the last one is a reboot (a smaller step back is a reordered datagram)
REBOOT_STEP_S = 5.0
#: MAV_CMD_NAV_* commands are numbered below this (MAV_CMD_NAV_LAST is 95)
NAV_LAST = 95
#: the longest the driver waits on the transport at once (the machine's timer is the real bound)
MAX_WAIT_S = 1.0
#: after a refusal, how long a STATUSTEXT saying why may still come (ArduPilot sends its "PreArm: ..."
#: before the COMMAND_ACK; a vehicle may send it after)
REASON_WAIT_S = 0.5

_RESULTS = mavlink.enums["MAV_RESULT"]
_ACCEPTED, _TEMPORARILY_REJECTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
_COMPLETE, _ACTIVE = mavlink.MISSION_STATE_COMPLETE, mavlink.MISSION_STATE_ACTIVE


def result_text(code: int) -> str:
    """The MAV_RESULT name of a COMMAND_ACK's result (``MAV_RESULT_DENIED``)."""
    entry = _RESULTS.get(code)
    return entry.name if entry is not None and not entry.name.endswith("ENUM_END") else f"MAV_RESULT {code}"


class LiveJudge(Protocol):
    """A judge that is fed each sample as it comes, returning the warnings it gives for it."""

    def feed(self, t_s: float, state: AircraftState, seq: int) -> list[str]: ...


#: either a :class:`LiveJudge`, or ``judge(sample_index, recorder) -> warnings``
Judge = LiveJudge | Callable[[int, TrackRecorder], list[str]]


@dataclass
class FlightResult:
    """What a flight gave: its track, the judge's warnings, the gaps reported, and how it ended."""

    track: Track
    #: the judge's warnings, in order, as printed (without the ``warning:`` prefix)
    warnings: list[str] = field(default_factory=list)
    #: (t0_s, t1_s) of each stretch longer than GAP_S with no position, as reported
    gaps: list[tuple[float, float]] = field(default_factory=list)
    #: 'end of mission', 'landed' (disarmed on its last item), 'disarmed' (before it), 'timeout', 'interrupted'
    #: or 'link lost' (as :attr:`Track.ending`)
    ending: str = ""
    #: the upload's transfers (None when the flight ran over a link already holding the mission)
    upload: UploadReport | None = None


def partial_flight(exc: BaseException) -> FlightResult | None:
    """The flight so far that an exception out of :func:`run_flight` carries (None: none began)."""
    return getattr(exc, "flight", None)


# ----------------------------------------------------------------------------- one command


class _Command:
    """One COMMAND_LONG until it is done: its COMMAND_ACK, and when ``confirm`` is given, a HEARTBEAT
    for which ``confirm(heartbeat)`` is true (which alone also confirms it: its ACK may be lost).

    Resent on the policy's timeout (``confirmation`` counting up, as the command protocol asks),
    at most ``policy.retries`` times, and failed only after the policy's whole window without an
    answer. ``failure`` says why it failed (a refusal's MAV_RESULT, or a timeout), else None."""

    def __init__(self, target: tuple[int, int], command: int, params: Sequence[float], what: str,
                 policy: RetryPolicy, confirm: Callable[[object], bool] | None = None,
                 required: bool = True):  # fmt: skip
        self.target, self.command, self.what, self.policy = target, command, what, policy
        self.params = tuple(params) + (0.0,) * (7 - len(params))
        self.confirm, self.required = confirm, required
        self.attempts = 0
        self.first_sent_at = self.sent_at = 0.0
        self.accepted = self.done = False
        self.failure: str | None = None
        self.refused: int | None = None  # the MAV_RESULT of a refusal
        self.timer = math.inf

    def _message(self):
        return mavlink.MAVLink_command_long_message(*self.target, self.command, min(self.attempts, 255), *self.params)

    def start(self, now: float) -> list:
        self.first_sent_at = self.sent_at = now
        self.timer = now + self.policy.rto_s(0)
        return [self._message()]

    def _finish(self, failure: str | None = None) -> None:
        self.done, self.failure, self.timer = True, failure, math.inf

    def on_ack(self, msg, now: float) -> None:
        if self.done or msg.command != self.command:
            return
        if msg.result == _ACCEPTED:
            if not self.accepted and self.attempts == 0:  # (a first sending's answer times the round trip)
                self.policy.sample(now - self.sent_at)
            self.accepted = True
            if self.confirm is None:
                self._finish()
            else:  # the heartbeats will tell; if they never do, it is sent again
                self.timer = now + CONFIRM_S
        elif msg.result == _IN_PROGRESS:
            self.timer = max(self.timer, now + CONFIRM_S)
        elif msg.result != _TEMPORARILY_REJECTED:  # (that one is sent again on the timer)
            self.refused = msg.result
            self._finish(result_text(msg.result))

    def on_heartbeat(self, msg) -> None:
        if not self.done and self.confirm is not None and self.confirm(msg):
            self._finish()

    def on_timeout(self, now: float) -> list:
        if self.done or now < self.timer:
            return []
        window_end = self.first_sent_at + self.policy.window_s()
        if self.attempts >= self.policy.retries:
            if now < window_end - 1e-9:
                self.timer = window_end
                return []
            seen = "its heartbeat never showed it" if self.accepted else f"no answer after {self.attempts} resends"
            self._finish(f"timeout: {seen}")
            return []
        self.attempts += 1
        self.sent_at = now
        self.timer = now + (CONFIRM_S if self.accepted else self.policy.rto_s(self.attempts))
        if self.attempts == self.policy.retries:
            self.timer = max(self.timer, window_end)
        return [self._message()]


def _in_auto(heartbeat) -> bool:
    return bool(heartbeat.base_mode & CUSTOM_MODE_ENABLED) and heartbeat.custom_mode == ARDUPLANE_AUTO


def _armed(heartbeat) -> bool:
    return bool(heartbeat.base_mode & SAFETY_ARMED)


def _density_ratio(alt_m: float) -> float:
    """ISA density over sea level's at ``alt_m`` (troposphere): for the true airspeed of VFR_HUD's airspeed."""
    return max(1.0 - 2.25577e-5 * min(alt_m, 11_000.0), 0.1) ** 4.25588


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Horizontal distance on a sphere: ample for "within a few hundred metres"."""
    dlat = math.radians(lat2 - lat1)
    dlon = math.radians(lon2 - lon1) * math.cos(math.radians(0.5 * (lat1 + lat2)))
    return 6_371_000.0 * math.hypot(dlat, dlon)


# ----------------------------------------------------------------------------- the flight


class Flight:
    """The flight of a mission already on the vehicle: telemetry, AUTO, arming, recording, judging
    and its end (see the module docstring). Sans-IO: :meth:`start`, :meth:`on_message` and
    :meth:`on_timeout` return the messages to send; :attr:`timer` is when :meth:`on_timeout` is
    due; :attr:`done` once it has ended (:attr:`ending` says how).

    ``items`` is the mission on board (its last navigation item ends it; item 0 is home, where an
    RTL at the end goes, or to one of ``rally``). ``timeout_s`` (None: none) counts from
    :meth:`start` on the caller's clock; ``linger_s`` is vehicle time after the last item is reached.
    ``on_line`` gets each line to show (``warning: ...``, ``note: ...``, progress).

    Raises (from :meth:`on_message` / :meth:`on_timeout`):
        LinkError: no HEARTBEAT for ``heartbeat_timeout_s``; :class:`VehicleRefused` when the vehicle
            refuses AUTO or arming; :class:`LinkTimeout` when it never takes either.
    """

    def __init__(self, target: tuple[int, int], items: Sequence[MissionItem], policy: RetryPolicy, *,
                 arm: bool, timeout_s: float | None, linger_s: float = 0.0, heartbeat_timeout_s: float = 10.0,
                 judge: Judge | None = None, on_line: Callable[[str], None] = print,
                 rally: Sequence[MissionItem] = (), arrive_m: float = ARRIVE_M,
                 source: tuple[int, int] = (255, 190)):  # fmt: skip
        self.target, self.source, self.items, self.policy = target, source, list(items), policy
        self.rally = tuple(rally)
        self.arm, self.timeout_s, self.linger_s = arm, timeout_s, float(linger_s)
        self.heartbeat_timeout_s, self.judge, self.on_line = heartbeat_timeout_s, judge, on_line
        self.arrive_m = arrive_m
        self.recorder = TrackRecorder()
        self.warnings: list[str] = []
        self.gaps: list[tuple[float, float]] = []
        self.ending = ""
        self.done = False
        self.recording = False  # from the arming on
        self.armed_seen = False  # a HEARTBEAT showed the vehicle armed
        self.mode: int | None = None  # the HEARTBEAT's custom_mode
        self.seq = 0  # MISSION_CURRENT's
        self.furthest_seq = 0  # the furthest item MISSION_CURRENT showed while recording
        self.active_seen = False  # mission_state ACTIVE since the arming
        self.reached_last_at: float | None = None  # vehicle time the last item was reached
        self.last_seq, self.ends_at = self._last_item()
        navs = [it for it in self.items[1:] if it.command <= NAV_LAST and (it.lat_deg, it.lon_deg) != (0.0, 0.0)]
        #: where the last item flown to is (a disarm near it is a landing there)
        self.last_position = (navs[-1].lat_deg, navs[-1].lon_deg) if navs else None
        self.been_near_end = False  # the aircraft came within arrive_m of the last item's position
        self._attitude = self._hud = None
        self._t_raw = self._t = None  # the last position's time_boot_ms (s) and its track time
        self._t_offset = 0.0  # added to time_boot_ms after a reboot, so that the track's time goes on
        self._vehicle_t = 0.0  # the vehicle's latest time, for events
        self._last_position_at = 0.0  # our clock at the last position
        self._texts: list[str] = []  # STATUSTEXTs since the command under way was sent
        self._queue: list[_Command] = []
        self._command: _Command | None = None
        self._heard = self._next_beat = self._deadline = 0.0
        self._refused: tuple[_Command, float] | None = None  # a refusal, raised once its reason came or at the time

    # ------------------------------------------------------------------ the machine's interface

    @property
    def timer(self) -> float:
        if self.done:
            return math.inf
        due = [self._next_beat, self._heard + self.heartbeat_timeout_s, self._deadline]
        if self._refused is not None:
            due.append(self._refused[1])
        if self._command is not None:
            due.append(self._command.timer)
        return min(due)

    def start(self, now: float) -> list:
        """The telemetry requests, AUTO, and (with ``arm``) the arming, queued; our HEARTBEAT."""
        self._heard = now  # the vehicle was just found (its HEARTBEAT)
        self._deadline = now + self.timeout_s if self.timeout_s is not None else math.inf
        self._next_beat = now + HEARTBEAT_S
        period_us = 1e6 / TELEMETRY_HZ
        out = [heartbeat_message()]
        out += [mavlink.MAVLink_request_data_stream_message(*self.target, s, round(TELEMETRY_HZ), 1) for s in STREAMS]
        for name in TELEMETRY:
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            self._queue.append(_Command(self.target, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, period_us),
                                        f"SET_MESSAGE_INTERVAL for {name}", self.policy, required=False))  # fmt: skip
        self._queue.append(_Command(self.target, mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM_MODE_ENABLED, ARDUPLANE_AUTO),
                                    "AUTO mode", self.policy, confirm=_in_auto))  # fmt: skip
        if self.arm:
            self._queue.append(_Command(self.target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "arming",
                                        self.policy, confirm=_armed))  # fmt: skip
        return out + self._next_command(now)

    def on_message(self, msg, now: float) -> list:
        """A message from the link (any: what is not the vehicle's, or not for us, is ignored)."""
        if self.done or msg is None or msg.get_type() == "BAD_DATA":
            return []
        if not addressed_to_us(msg, self.target, self.source):
            return []
        kind = msg.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg, now)
        if self._refused is not None and kind == "STATUSTEXT":
            self._raise_refusal()
        out = self._command_done(now) if self._command is not None and self._command.done else []
        self._check_end(now)
        return out

    def on_timeout(self, now: float) -> list:
        """Our HEARTBEAT, a command's resend, the link's loss, or the timeout."""
        if self.done:
            return []
        if self._refused is not None and now >= self._refused[1]:
            self._raise_refusal()
        out = []
        if now >= self._next_beat:
            out.append(heartbeat_message())
            self._next_beat = now + HEARTBEAT_S
        if now - self._heard >= self.heartbeat_timeout_s:
            raise LinkError(f"lost the link: no heartbeat from the vehicle for {now - self._heard:.1f} s"
                            + (f" (track time {self._t:.1f} s)" if self._t is not None else ""))  # fmt: skip
        if self._command is not None:
            out += self._command.on_timeout(now)
            if self._command.done:
                out += self._command_done(now)
        if not self.done and now >= self._deadline:
            self.on_line(f"note: --timeout: the flight did not end within {self.timeout_s:g} s")
            self._finish("timeout", now)
        return out

    def result(self, ending: str | None = None) -> FlightResult:
        """The flight so far (``ending`` given: as it ended otherwise, e.g. 'interrupted')."""
        ending = ending if ending is not None else self.ending
        return FlightResult(self.recorder.track(ending), list(self.warnings), list(self.gaps), ending)

    # ------------------------------------------------------------------ commands

    def _next_command(self, now: float) -> list:
        self._command = self._queue.pop(0) if self._queue else None
        if self._command is None:
            return []
        self._texts = []
        return self._command.start(now)

    def _command_done(self, now: float) -> list:
        cmd = self._command
        if cmd.failure is not None:
            if cmd.required and cmd.refused is not None:
                self._refused, self._command = (cmd, now + REASON_WAIT_S), None
                if self._texts:
                    self._raise_refusal()
                return []
            if cmd.required:
                raise LinkTimeout(f"the vehicle did not take {cmd.what} ({cmd.failure})")
            self.on_line(f"note: the vehicle did not take {cmd.what} ({cmd.failure}): its own rates apply")
        elif cmd.command == mavlink.MAV_CMD_DO_SET_MODE:
            self.on_line("the vehicle is in AUTO (its heartbeat says so)")
            if not self.arm and not self.recording:
                bound = f"; --timeout {self.timeout_s:g} s" if self.timeout_s is not None else ""
                self.on_line(f"note: waiting for the pilot to arm (the mission starts when it is armed in AUTO){bound}")
        elif cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._start_recording("armed (COMMAND_ACK and heartbeat)" if cmd.accepted else "armed (heartbeat)")
        return self._next_command(now)

    def _raise_refusal(self) -> None:
        cmd = self._refused[0]
        reason = f" ({'; '.join(self._texts[-2:])})" if self._texts else ""
        raise VehicleRefused(f"the vehicle refused {cmd.what}: {cmd.failure}{reason}")

    def _on_command_ack(self, msg, now: float) -> None:
        if self._command is not None:
            self._command.on_ack(msg, now)
            if (self._command.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and self._command.accepted
                    and not self.recording):  # fmt: skip
                self._start_recording("armed (COMMAND_ACK)")

    def _on_heartbeat(self, msg, now: float) -> None:
        self._heard = now
        if self._command is not None:
            self._command.on_heartbeat(msg)
        mode = int(msg.custom_mode) if msg.base_mode & CUSTOM_MODE_ENABLED else None
        if self.recording and mode != self.mode and mode is not None:
            name = PLANE_MODES.get(mode, f"mode {mode}")
            self.recorder.event(self._vehicle_t, f"mode {name}")
            self.on_line(f"t={self._vehicle_t:.1f} s: mode {name}")
        self.mode = mode
        if _armed(msg):
            self.armed_seen = True
            if not self.recording:
                self._start_recording("armed (heartbeat)")
        elif self.armed_seen and self.recording:
            self.recorder.event(self._vehicle_t, "disarmed")
            self.on_line(f"t={self._vehicle_t:.1f} s: the vehicle disarmed")
            # on (or after) the last item it has landed; before it, the mission was cut short (or it crashed)
            ended = self.furthest_seq >= self.last_seq or self.reached_last_at is not None or self.been_near_end
            self._finish("landed" if ended else "disarmed", now)

    def _start_recording(self, how: str) -> None:
        if self.recording:
            return
        self.recording = True
        self.on_line(f"{how}: recording the flight")

    # ------------------------------------------------------------------ telemetry

    def _on_attitude(self, msg, now: float) -> None:
        self._attitude = msg

    def _on_vfr_hud(self, msg, now: float) -> None:
        self._hud = msg

    def _on_mission_current(self, msg, now: float) -> None:
        self.seq = int(msg.seq)
        if self.recording:
            self.furthest_seq = max(self.furthest_seq, self.seq)
        state = getattr(msg, "mission_state", 0)
        if not self.recording:
            return
        if state == _ACTIVE:
            self.active_seen = True
        elif state == _COMPLETE and self.active_seen:
            self.recorder.event(self._vehicle_t, "mission complete")
            self._finish("end of mission", now)

    def _on_mission_item_reached(self, msg, now: float) -> None:
        if not self.recording:
            return
        self.recorder.event(self._vehicle_t, f"item {msg.seq} reached")
        self.on_line(f"t={self._vehicle_t:.1f} s: item {msg.seq} reached")
        if msg.seq >= self.last_seq:
            self._reached_last()

    def _on_statustext(self, msg, now: float) -> None:
        text = str(msg.text).rstrip("\x00").strip()
        if not text:
            return
        self._texts.append(text)
        self.recorder.event(self._vehicle_t, f"vehicle: {text}")
        self.on_line(f"vehicle: {text}")

    def _on_global_position_int(self, msg, now: float) -> None:
        t_raw = msg.time_boot_ms / 1000.0
        if self._t_raw is not None and t_raw <= self._t_raw:
            if t_raw >= self._t_raw - REBOOT_STEP_S:
                return  # a duplicate, or a datagram overtaken by a later one
            self._t_offset = self._t + max(now - self._last_position_at, 0.0) - t_raw  # rebooted: time goes on
            self.recorder.event(self._t, "the vehicle's clock went back: it rebooted")
            self.on_line(f"note: t={self._t:.1f} s: the vehicle's clock went back (it rebooted?)")
        self._t_raw = t_raw
        t = t_raw + self._t_offset
        self._vehicle_t = t
        if not self.recording:
            return
        if self._t is not None and t - self._t > GAP_S:
            self.gaps.append((self._t, t))
            self.recorder.event(t, f"no position for {t - self._t:.1f} s")
            self.on_line(f"note: t={self._t:.1f} s: no position for {t - self._t:.1f} s (a gap in the track)")
        self._t, self._last_position_at = t, now
        state = self._state(msg, t)
        self.recorder.add(t, state, self.seq)
        if not self.been_near_end and self.last_position is not None:
            self.been_near_end = _distance_m(state.lat_deg, state.lon_deg, *self.last_position) <= self.arrive_m
        self._judge(len(self.recorder) - 1, t, state)
        if self.reached_last_at is None and self.seq >= self.last_seq and self._arrived(state):
            self._reached_last()

    def _state(self, gpi, t: float) -> AircraftState:
        att, hud = self._attitude, self._hud
        alt_m = gpi.alt / 1000.0
        if att is not None:
            roll, pitch, heading = att.roll, att.pitch, att.yaw % (2 * math.pi)
            rates = (att.rollspeed, att.pitchspeed, att.yawspeed)
        else:
            heading = math.radians(gpi.hdg / 100.0) if gpi.hdg != 65535 else 0.0
            roll = pitch = 0.0
            rates = (0.0, 0.0, 0.0)
        eas = float(hud.airspeed) if hud is not None else 0.0
        return AircraftState(
            t_s=t, lat_deg=gpi.lat * 1e-7, lon_deg=gpi.lon * 1e-7, alt_m=alt_m,
            vn_mps=gpi.vx / 100.0, ve_mps=gpi.vy / 100.0, vd_mps=gpi.vz / 100.0,
            roll_rad=roll, pitch_rad=pitch, heading_rad=heading, p_rps=rates[0], q_rps=rates[1], r_rps=rates[2],
            eas_mps=eas, tas_mps=eas / math.sqrt(_density_ratio(alt_m)),
            throttle=(hud.throttle / 100.0) if hud is not None else 0.0,
        )  # fmt: skip

    def _judge(self, index: int, t: float, state: AircraftState) -> None:
        if self.judge is None:
            return
        feed = getattr(self.judge, "feed", None)
        texts = feed(t, state, self.seq) if feed is not None else self.judge(index, self.recorder)
        for text in texts or ():
            self.warnings.append(text)
            self.recorder.event(t, f"warning: {text}")
            self.on_line(f"warning: {text}")

    # ------------------------------------------------------------------ the end

    def _last_item(self) -> tuple[int, list[tuple[float, float]]]:
        """The last navigation item's seq, and where it ends (its position; home's or a rally
        point's for an RTL; none for an item at 0, 0, which flies where the aircraft is, nor for a
        NAV_LAND, which ends with the vehicle disarmed on the ground)."""
        navs = [it for it in self.items[1:] if it.command <= NAV_LAST]
        if not navs:
            return (len(self.items) - 1, [])
        last = navs[-1]
        if last.command == Command.NAV_RETURN_TO_LAUNCH:
            home = self.items[0]
            return last.seq, [(home.lat_deg, home.lon_deg)] + [(r.lat_deg, r.lon_deg) for r in self.rally]
        if last.command == Command.NAV_LAND or (last.lat_deg == 0.0 and last.lon_deg == 0.0):
            return last.seq, []
        return last.seq, [(last.lat_deg, last.lon_deg)]

    def _arrived(self, s: AircraftState) -> bool:
        return any(_distance_m(s.lat_deg, s.lon_deg, la, lo) <= self.arrive_m for la, lo in self.ends_at)

    def _reached_last(self) -> None:
        if self.reached_last_at is not None:
            return
        self.reached_last_at = self._vehicle_t
        if self.linger_s > 0:
            self.on_line(f"t={self._vehicle_t:.1f} s: the last item ({self.last_seq}) is reached; "
                         f"{self.linger_s:g} s more")  # fmt: skip

    def _check_end(self, now: float) -> None:
        """The last item reached, and ``linger_s`` of the vehicle's time since."""
        if (not self.done and self.reached_last_at is not None and self._t is not None
                and self._t >= self.reached_last_at + self.linger_s):  # fmt: skip
            self._finish("end of mission", now)

    def _finish(self, ending: str, now: float) -> None:
        if self.done:
            return
        if self.recording and self._t is not None and now - self._last_position_at > GAP_S:
            self.on_line(f"note: t={self._t:.1f} s: no position since, for {now - self._last_position_at:.1f} s "
                         "(on this computer's clock)")  # fmt: skip
        self.done, self.ending = True, ending
        self.on_line(f"flight ended: {ending}" + (f" at t={self._t:.1f} s" if self._t is not None else ""))


# ----------------------------------------------------------------------------- the drivers


def run_flight(transport: Transport, flight: Flight, clock: Callable[[], float]) -> FlightResult:
    """Drive ``flight`` over ``transport`` to its end; returns its result.

    Raises:
        LinkError: as the machine raises it (a lost link, a refused or untaken command), with the
            flight so far as ``exc.flight``.
        KeyboardInterrupt: Ctrl-C, with the flight so far as ``exc.flight``.
    """
    try:
        for message in flight.start(clock()):
            transport.send(message)
        while not flight.done:
            now = clock()
            wait = min(flight.timer - now, MAX_WAIT_S)
            msg = transport.recv(wait) if wait > 0 else None
            now = clock()
            out = flight.on_message(msg, now) if msg is not None else []
            if not flight.done and now >= flight.timer:
                out += flight.on_timeout(now)
            for message in out:
                transport.send(message)
    except KeyboardInterrupt as exc:
        exc.flight = flight.result("interrupted")
        raise
    except LinkError as exc:
        lost = not isinstance(exc, VehicleRefused | LinkTimeout)
        exc.flight = flight.result("link lost" if lost else "refused")
        raise
    return flight.result()


def fly_mission(
    settings: LinkSettings,
    items: Sequence[MissionItem],
    *,
    rally: Sequence[MissionItem] = (),
    fence_zones: Sequence = (),
    arm: bool,
    timeout_s: float | None,
    linger_s: float = 0.0,
    judge: Judge | None = None,
    on_line: Callable[[str], None] = print,
    clock: Callable[[], float] | None = None,
    transport: Transport | None = None,
    verify: bool = True,
    arrive_m: float = ARRIVE_M,
    progress: Callable[[int, int], None] | None = None,
    connected: Callable[[MissionLink], None] | None = None,
    uploaded: Callable[[UploadReport], None] | None = None,
) -> FlightResult:
    """Upload ``items`` (and ``fence_zones`` as exclusion circles, and the ``rally`` list) to the
    vehicle ``settings`` names, read them back (unless not ``verify``), switch it to AUTO, arm it
    (``arm``) or wait for the pilot to, and record and judge the flight to its end (:class:`Flight`).

    ``transport``: run over it instead of opening ``settings.connect`` (a simulated radio); ``clock``:
    the seconds every timer reads (default ``time.monotonic``; a simulated radio's virtual clock).
    ``connected(link)`` is told the link once the vehicle is found; ``uploaded(report)`` the upload's
    transfers before the flight begins; ``progress`` the upload's items.

    Raises:
        InputError: bad settings, or items MAVLink cannot carry (nothing is opened).
        LinkError: the upload failed (no ``exc.flight``), or the flight's link did (``exc.flight``:
            the flight so far); :class:`VehicleRefused` for a refused AUTO or arming.
        KeyboardInterrupt: with ``exc.flight``, once the flight began.
    """
    clock = clock or time.monotonic
    fence = fence_items(fence_zones)
    _validate(items, fence, rally)
    policy = RetryPolicy(timeout_s=settings.timeout_s, retries=settings.retries, clock=clock)
    if transport is not None:
        link = MissionLink(transport, settings, progress=progress, policy=policy)
    else:
        link = MissionLink.connect(settings, progress=progress, policy=policy)
    with link:
        if connected is not None:
            connected(link)
        report = upload_mission(link, items, fence=fence, rally=rally, verify=verify)
        if uploaded is not None:
            uploaded(report)
        flight = Flight(link.target, items, link.policy, arm=arm, timeout_s=timeout_s, linger_s=linger_s,
                        heartbeat_timeout_s=settings.heartbeat_timeout_s, judge=judge, on_line=on_line,
                        rally=rally, arrive_m=arrive_m, source=link.transport.source)  # fmt: skip
        result = run_flight(link.transport, flight, clock)
    result.upload = report
    return result
