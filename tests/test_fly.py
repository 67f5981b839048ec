"""``mavplan fly``: the flight's machine (mavplan/link/fly.py) and the command (mavplan/cli/fly.py).

First over a simulated radio in virtual time (tests/sim_radio.py) to :class:`FakePlane`: the
vehicle side of the mission protocol (sim_radio's MAVSDK-like :class:`SimVehicle`), ArduPlane's
answers to the mode, arming and message-interval commands, and a kinematic flight of the mission
(straight legs at a constant speed, then a circle at the end) whose every GLOBAL_POSITION_INT is
kept, so that the recording is compared with what the vehicle sent. Then the command over UDP on
localhost, the same :class:`FakePlane` served by a thread in sped-up time; and, where helper C's
``mavplan sim-vehicle`` exists, against the JSBSim-flown simulated ArduPlane.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

import mavplan.cli.fly  # noqa: F401  (registers the command, until mavplan.cli imports it)
from mavplan.link import LinkError, LinkSettings, VehicleRefused, mavlink
from mavplan.link.fly import ARDUPLANE_AUTO, TELEMETRY, fly_mission, partial_flight
from mavplan.mission import Command
from mavplan.sim.track import GAP_S

from .conftest import east, invoke, mission, north
from .isa import isa_sigma
from .sim_radio import Channel, SimRadio, SimVehicle

CUSTOM, ARMED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.MAV_MODE_FLAG_SAFETY_ARMED
#: a short mission over conftest's flat DEM: take-off to 100 m, 1.5 km north, 1 km east, a loiter there
SHORT = mission([(north(0), east(0), 100), (north(1500), east(0), 100), (north(1500), east(1000), 120)])
M_PER_DEG_LAT = 110_574.0


class FakePlane(SimVehicle):
    """A vehicle in virtual time (see the module docstring). Its options:

    ``refuse_arm``: answer the arming with this STATUSTEXT and MAV_RESULT_FAILED;
    ``pilot_arms_at``: arm by itself at this time (the pilot's switch); ``complete``: send
    MISSION_CURRENT's mission_state COMPLETE once at the end's circle; ``blackouts``: (t0, t1)
    stretches without GLOBAL_POSITION_INT; ``silent_from``: send nothing from then on (the radio
    reads it); ``stuck_mode``: accept the mode command but stay in MANUAL; ``disarm_at_end``: disarm
    at the last point (a landing)."""

    def __init__(self, *, speed_mps: float = 25.0, refuse_arm: str | None = None, pilot_arms_at: float | None = None,
                 complete: bool = False, blackouts=(), silent_from: float | None = None, stuck_mode: bool = False,
                 loiter_radius_m: float = 60.0, climb_gradient: float = 0.25,
                 disarm_at_end: bool = False):  # fmt: skip
        super().__init__()
        self.disarm_at_end, self.disarmed_at = disarm_at_end, None
        self.climb_gradient = climb_gradient
        self.speed_mps, self.refuse_arm, self.pilot_arms_at = speed_mps, refuse_arm, pilot_arms_at
        self.complete, self.blackouts, self.silent_from = complete, list(blackouts), silent_from
        self.stuck_mode, self.loiter_radius_m = stuck_mode, loiter_radius_m
        self.mode, self.armed, self.armed_at = 0, False, None
        self.log: list[tuple[float, str]] = []  # (t, what): mode set, armed, ...
        self.commands: list[tuple[float, int, tuple]] = []
        self.intervals: dict[int, float] = {}
        self.streams: list[int] = []
        self.period_s, self.next_telemetry = 0.5, 0.25  # ArduPilot's own rate until asked
        self.positions: list[tuple[float, int, int, int]] = []  # (t, lat e7, lon e7, alt mm) sent
        self.path: list[tuple[float, float, float, int]] = []  # (x north m, y east m, alt m, seq)
        self.reached = 0

    # ------------------------------------------------------------------ what it answers
    def heartbeat(self):
        base = CUSTOM | (ARMED if self.armed else 0)
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 base, self.mode, 4, 3)  # fmt: skip

    def handle(self, msg, now: float) -> list:
        kind = msg.get_type()
        gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_CLEAR_ALL":
            self.held[msg.mission_type] = []
            return [mavlink.MAVLink_mission_ack_message(*gcs, 0, msg.mission_type)]
        if kind == "REQUEST_DATA_STREAM":
            self.streams.append(msg.req_stream_id)
            return []
        if kind != "COMMAND_LONG":
            return super().handle(msg, now)
        self.commands.append((now, msg.command, (msg.param1, msg.param2)))

        def ack(result: int):
            return mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, *gcs)

        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(msg.param1)] = msg.param2
            self.period_s = min(self.intervals.values()) / 1e6
            self.next_telemetry = min(self.next_telemetry, now + self.period_s)
            return [ack(0)]
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & CUSTOM and not self.stuck_mode:
                if self.mode != int(msg.param2):
                    self.log.append((now, f"mode {int(msg.param2)}"))
                self.mode = int(msg.param2)
            return [ack(0)]
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1:
            if self.refuse_arm:
                text = mavlink.MAVLink_statustext_message(2, self.refuse_arm.encode())
                return [text, ack(mavlink.MAV_RESULT_FAILED)]
            self._arm(now)
            return [ack(0)]
        return [ack(mavlink.MAV_RESULT_UNSUPPORTED)]

    def _arm(self, now: float) -> None:
        if self.armed:
            return
        self.armed, self.armed_at = True, now
        self.log.append((now, "armed"))
        self.path = self._path()

    def due(self) -> float:
        pilot = self.pilot_arms_at if self.pilot_arms_at is not None else math.inf
        return min(super().due(), self.next_telemetry, pilot)

    def tick(self, now: float) -> list:
        out = []
        if self.pilot_arms_at is not None and now >= self.pilot_arms_at:
            self.pilot_arms_at = None
            self._arm(now)
        if self.disarm_at_end and self.armed and self.speed_mps * (now - self.armed_at) >= self._length():
            self.armed, self.disarmed_at = False, now
        if now >= self.next_telemetry:
            out += self._telemetry(now)
            self.next_telemetry = now + self.period_s
        return out + super().tick(now)

    # ------------------------------------------------------------------ its flight
    def _path(self) -> list:
        """Home on the ground, a straight climb-out at ``climb_gradient`` towards the first waypoint
        to the take-off's altitude (NAV_TAKEOFF's item), then straight legs through the waypoints."""
        items = self.held.get(0, [])
        home = items[0]
        lat0, lon0, alt0 = home.x * 1e-7, home.y * 1e-7, home.z
        self.origin = (lat0, lon0)
        pts = [(0.0, 0.0, alt0, 1)]
        for it in items[1:]:
            if it.command > 95 or (it.x == 0 and it.y == 0):
                continue
            x = (it.x * 1e-7 - lat0) * M_PER_DEG_LAT
            y = (it.y * 1e-7 - lon0) * M_PER_DEG_LAT * math.cos(math.radians(lat0))
            alt = it.z + (alt0 if it.frame == 6 else 0.0)
            pts.append((x, y, alt, it.seq))
        if len(pts) > 2 and math.hypot(pts[1][0], pts[1][1]) < 1.0:  # the take-off, at home: climb out
            (_, _, top, seq), (x2, y2, _, _) = pts[1], pts[2]
            run = (top - alt0) / self.climb_gradient
            d = math.hypot(x2, y2)
            pts[1] = (x2 * run / d, y2 * run / d, top, seq)
        return pts

    def where(self, t: float):
        """(north m, east m, alt m, course rad, current seq, the items passed, at the end)."""
        s = self.speed_mps * (t - self.armed_at)
        for (x0, y0, z0, _), (x1, y1, z1, seq) in zip(self.path[:-1], self.path[1:]):
            d = math.hypot(x1 - x0, y1 - y0)
            if s <= d and d > 0:
                f = s / d
                return x0 + f * (x1 - x0), y0 + f * (y1 - y0), z0 + f * (z1 - z0), math.atan2(y1 - y0, x1 - x0), seq
            s -= d
        x, y, z, seq = self.path[-1]
        a = s / self.loiter_radius_m  # clockwise round the last point
        r = self.loiter_radius_m
        return x + r * math.cos(a), y - r * math.sin(a), z, -a - math.pi / 2, seq

    def _telemetry(self, now: float) -> list:
        ms = round(now * 1000)
        if not self.armed or not self.path:
            lat, lon, alt, course, seq, state = *self.origin_or_home(), 0.0, 0, mavlink.MISSION_STATE_NOT_STARTED
            vn = ve = 0.0
        else:
            x, y, alt, course, seq = self.where(now)
            lat = self.origin[0] + x / M_PER_DEG_LAT
            lon = self.origin[1] + y / (M_PER_DEG_LAT * math.cos(math.radians(self.origin[0])))
            vn, ve = self.speed_mps * math.cos(course), self.speed_mps * math.sin(course)
            at_end = seq == self.path[-1][3] and self.speed_mps * (now - self.armed_at) > self._length()
            state = mavlink.MISSION_STATE_COMPLETE if at_end and self.complete else mavlink.MISSION_STATE_ACTIVE
        out = []
        lat7, lon7, alt_mm = round(lat * 1e7), round(lon * 1e7), round(alt * 1000)
        if not any(a <= now < b for a, b in self.blackouts):
            self.positions.append((now, lat7, lon7, alt_mm))
            out.append(mavlink.MAVLink_global_position_int_message(ms, lat7, lon7, alt_mm, 0, round(vn * 100),
                                                                   round(ve * 100), 0, 0))  # fmt: skip
        out.append(mavlink.MAVLink_attitude_message(ms, 0.0, 0.05, course, 0.0, 0.0, 0.0))
        out.append(mavlink.MAVLink_vfr_hud_message(self.speed_mps, self.speed_mps, 0, 55, alt, 0.0))
        out.append(mavlink.MAVLink_mission_current_message(seq, len(self.held.get(0, [])), state, 0))
        return out

    def origin_or_home(self):
        items = self.held.get(0, [])
        if items:
            return items[0].x * 1e-7, items[0].y * 1e-7, items[0].z
        return 10.0, 100.0, 200.0

    def _length(self) -> float:
        return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(self.path[:-1], self.path[1:]))


class PlaneRadio(SimRadio):
    """sim_radio's radio, whose vehicle HEARTBEATs are the :class:`FakePlane`'s own (its mode, armed)
    and which carries nothing from the vehicle once it falls silent."""

    def _vehicle_sends(self, msgs) -> None:
        plane = self.vehicle
        if plane.silent_from is not None and self.clock.t >= plane.silent_from:
            return
        super()._vehicle_sends([plane.heartbeat() if m.get_type() == "HEARTBEAT" else m for m in msgs])


def fly_virtual(plane: FakePlane, items=SHORT, *, loss: float = 0.0, seed: int = 0, heartbeat_timeout_s=5.0, **kw):
    """``fly_mission`` over a :class:`PlaneRadio` in virtual time: (result, lines, radio)."""
    radio = PlaneRadio(plane, Channel(loss=loss), Channel(loss=loss), seed=seed)
    lines: list[str] = []
    kw = {"arm": True, "timeout_s": 3600.0, "linger_s": 20.0, **kw}
    settings = LinkSettings(heartbeat_timeout_s=heartbeat_timeout_s)
    result = fly_mission(settings, items, transport=radio, clock=radio.clock, on_line=lines.append, **kw)
    return result, lines, radio


def sent_at(plane: FakePlane) -> dict[int, tuple]:
    """The vehicle's positions by time_boot_ms."""
    return {round(t * 1000): (lat7, lon7, alt_mm) for t, lat7, lon7, alt_mm in plane.positions}


def assert_track_is_what_was_sent(result, plane: FakePlane) -> None:
    """Every sample is one GLOBAL_POSITION_INT the vehicle sent after arming, at its time_boot_ms,
    in order; with nothing lost on the way, every one of them."""
    sent = sent_at(plane)
    tr = result.track
    assert np.all(np.diff(tr.t_s) > 0)
    for t, lat, lon, alt in zip(tr.t_s, tr.lat_deg, tr.lon_deg, tr.alt_m):
        lat7, lon7, alt_mm = sent[round(t * 1000)]
        assert (round(lat * 1e7), round(lon * 1e7), round(alt * 1000)) == (lat7, lon7, alt_mm)


# ----------------------------------------------------------------------------- the machine, virtual time


def test_mode_set_and_confirmed_then_armed_and_flown_to_the_end():
    plane = FakePlane()
    result, lines, radio = fly_virtual(plane, linger_s=20.0)
    # AUTO before arming, each once: the command with CUSTOM_MODE_ENABLED and ArduPlane's 10
    modes = [(t, p) for t, c, p in plane.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
    arms = [t for t, c, p in plane.commands if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [p for _, p in modes] == [(CUSTOM, ARDUPLANE_AUTO)] and len(arms) == 1
    assert [w for _, w in plane.log] == [f"mode {ARDUPLANE_AUTO}", "armed"]
    # the mode is confirmed by a heartbeat before the arming goes (heartbeats come each second)
    assert arms[0] > modes[0][0]
    assert any("AUTO" in line for line in lines) and any(line.startswith("armed") for line in lines)
    # the telemetry asked at 10 Hz, each message by its id, and the data streams for older firmware
    assert plane.intervals == {getattr(mavlink, f"MAVLINK_MSG_ID_{n}"): 100_000 for n in TELEMETRY}
    assert sorted(plane.streams) == sorted([6, 10, 11, 2])
    assert result.ending == "end of mission" and result.track.ending == "end of mission"
    assert not result.warnings and result.gaps == [] and result.track.gaps == []
    assert_track_is_what_was_sent(result, plane)
    # every position sent from the arming on is recorded, at the vehicle's time
    after = [t for t, *_ in plane.positions if t >= plane.armed_at and t <= result.track.t_s[-1]]
    assert len(result.track) == len(after) and abs(result.track.t_s[0] - after[0]) < 1e-3
    # it ends linger_s after the last item is reached: the loiter point, within ARRIVE_M, after the legs
    legs_s = plane._length() / plane.speed_mps
    end_s = result.track.t_s[-1] - plane.armed_at
    assert legs_s - 150.0 / plane.speed_mps <= end_s - 20.0 <= legs_s + 1.0
    # the columns from the other messages: VFR_HUD's airspeed as EAS (TAS by the ISA density), ATTITUDE's yaw
    tr = result.track
    assert np.allclose(tr.eas_mps, plane.speed_mps) and np.allclose(tr.throttle, 0.55)
    sigma = np.array([isa_sigma(h) for h in tr.alt_m])
    assert np.allclose(tr.tas_mps, plane.speed_mps / np.sqrt(sigma), rtol=1e-4)
    assert np.allclose(tr.ground_speed_mps, plane.speed_mps, atol=0.02) and np.allclose(tr.pitch_rad, 0.05)
    north_leg = (tr.seq == 2) & (tr.t_s > tr.t_s[0] + 1.0)  # (the ATTITUDE is the one before each position)
    assert np.allclose(tr.heading_rad[north_leg] % (2 * math.pi), 0.0, atol=1e-6)
    # the items flown to are the MISSION_CURRENT column (the latest before each position), in order
    seq = result.track.seq
    assert np.all(np.diff(seq) >= 0) and {2, 3, 4} <= set(seq.tolist()) and seq[-1] == 4


def test_the_mission_state_complete_ends_it():
    plane = FakePlane(complete=True)
    result, lines, _ = fly_virtual(plane, linger_s=1e4)  # (no linger end: the state ends it)
    legs_s = plane._length() / plane.speed_mps
    assert result.ending == "end of mission"
    assert legs_s <= result.track.t_s[-1] - plane.armed_at <= legs_s + 0.3
    assert "mission complete" in [e for _, e in result.track.events]


def test_a_landing_ends_when_the_vehicle_disarms():
    items = mission([(north(0), east(0), 100), (north(1500), east(0), 100), (north(2500), east(0), 0)],
                    end=Command.NAV_LAND)  # fmt: skip
    plane = FakePlane(disarm_at_end=True)
    result, lines, _ = fly_virtual(plane, items, linger_s=0.0)
    assert result.ending == "landed" and "disarmed" in [e for _, e in result.track.events]
    # not before the touchdown (no end by nearness for a NAV_LAND), and at the next heartbeat after it
    assert plane.disarmed_at - 0.1 <= result.track.t_s[-1] <= plane.disarmed_at + 1.0 + 0.1


def test_waits_for_the_pilot_to_arm_and_records_from_the_arming():
    plane = FakePlane(pilot_arms_at=30.0)
    result, lines, _ = fly_virtual(plane, arm=False, timeout_s=600.0)
    assert not any(c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM for _, c, _ in plane.commands)
    wait = next(i for i, line in enumerate(lines) if "waiting for the pilot to arm" in line)
    armed = next(i for i, line in enumerate(lines) if line.startswith("armed"))
    assert wait < armed
    # the first sample is the first position sent after the heartbeat that showed it armed (<= 1 s)
    assert 30.0 <= result.track.t_s[0] <= 31.0 + 0.11
    assert result.ending == "end of mission"
    assert_track_is_what_was_sent(result, plane)


def test_a_refused_arm_is_one_line_naming_the_reason_and_exit_1():
    plane = FakePlane(refuse_arm="PreArm: Throttle not zero")
    with pytest.raises(VehicleRefused) as err:
        fly_virtual(plane)
    text = str(err.value)
    assert "\n" not in text and "arm" in text and "MAV_RESULT_FAILED" in text and "PreArm: Throttle not zero" in text
    assert err.value.exit_code == 1
    assert not plane.armed and len(partial_flight(err.value).track) == 0


def test_a_mode_the_heartbeat_never_shows_fails_after_the_retries():
    plane = FakePlane(stuck_mode=True)
    with pytest.raises(LinkError) as err:
        fly_virtual(plane)
    assert "AUTO" in str(err.value) and "heartbeat" in str(err.value)
    modes = [t for t, c, _ in plane.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
    assert len(modes) == 1 + 5  # the first sending and the policy's 5 resends
    assert not plane.armed


def test_a_lost_ack_is_confirmed_by_the_heartbeat():
    plane = FakePlane()
    radio = PlaneRadio(plane, drop_once=("COMMAND_ACK",))  # the first ACK (an interval's) is lost
    lines: list[str] = []
    result = fly_mission(LinkSettings(), SHORT, transport=radio, clock=radio.clock, on_line=lines.append, arm=True,
                         timeout_s=3600, linger_s=5)  # fmt: skip
    assert result.ending == "end of mission"
    first = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert sum(1 for _, c, p in plane.commands if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and p[0] == first) == 2


@pytest.mark.parametrize("blackout_s, reported", [(2.5, True), (0.6, False)])
def test_gaps_in_the_positions_are_reported_when_they_end(blackout_s, reported):
    plane = FakePlane(blackouts=[(40.0, 40.0 + blackout_s)])
    result, lines, _ = fly_virtual(plane)
    track_gaps = result.track.gaps
    assert result.gaps == track_gaps  # every gap in the track is one reported
    notes = [line for line in lines if line.startswith("note:") and "no position" in line]
    if reported:
        ((a, b),) = track_gaps
        # the last position before the blackout and the first after it (0.1 s telemetry)
        assert 39.85 <= a < 40.0 and 40.0 + blackout_s <= b < 40.0 + blackout_s + 0.15
        assert b - a > GAP_S
        assert len(notes) == 1 and f"{b - a:.1f} s" in notes[0] and f"t={a:.1f} s" in notes[0]
    else:
        assert track_gaps == [] and notes == []
    assert result.ending == "end of mission"


def test_a_lost_link_is_a_link_error_with_the_track_so_far():
    plane = FakePlane(silent_from=50.0)
    with pytest.raises(LinkError) as err:
        fly_virtual(plane, heartbeat_timeout_s=4.0)
    assert "no heartbeat" in str(err.value) and err.value.exit_code == 1
    so_far = partial_flight(err.value)
    assert so_far.ending == "link lost" and so_far.track.ending == "link lost"
    # recorded up to the silence, and nothing after it
    assert 49.8 <= so_far.track.t_s[-1] < 50.0
    assert_track_is_what_was_sent(so_far, plane)


def test_the_timeout_ends_the_flight_with_the_track_so_far():
    plane = FakePlane(speed_mps=10.0)
    result, lines, radio = fly_virtual(plane, timeout_s=60.0)
    assert result.ending == "timeout"
    assert any("--timeout" in line for line in lines)
    # 60 s from the upload's end: the upload and the commands took a few seconds, the flight the rest
    assert 50.0 <= result.track.t_s[-1] - plane.armed_at <= 60.0
    assert radio.clock() <= plane.armed_at + 60.0 + 1.0


def test_warnings_are_printed_the_moment_the_judge_gives_them():
    plane = FakePlane()
    seen: list[int] = []

    def judge(index, recorder):  # any callable (index, recorder): warns at the third second of flight
        seen.append(index)
        track = recorder.track()
        return [f"low at sample {index}"] if track.t_s[index] - track.t_s[0] >= 3.0 and len(seen) < 100 else []

    lines: list[str] = []
    result, lines, _ = fly_virtual(plane, judge=judge)
    warned = [line for line in lines if line.startswith("warning:")]
    assert seen == list(range(len(result.track)))
    assert result.warnings == [w.removeprefix("warning: ") for w in warned] and len(warned) > 0
    first = int(warned[0].split()[-1])
    assert result.track.t_s[first] - result.track.t_s[0] >= 3.0 > result.track.t_s[first - 1] - result.track.t_s[0]
    assert ("warning: " + result.warnings[0]) in [e for _, e in result.track.events]


def test_a_live_judge_object_is_fed_every_sample():
    plane = FakePlane()

    class Low:
        def __init__(self):
            self.fed = []

        def feed(self, t_s, state, seq):
            self.fed.append((t_s, state.alt_m, seq))
            return []

    judge = Low()
    result, _, _ = fly_virtual(plane, judge=judge)
    assert [t for t, _, _ in judge.fed] == result.track.t_s.tolist()
    assert [a for _, a, _ in judge.fed] == result.track.alt_m.tolist()


def test_ctrl_c_stops_with_the_track_so_far():
    plane = FakePlane()

    def judge(index, recorder):
        if index == 123:
            raise KeyboardInterrupt
        return []

    with pytest.raises(KeyboardInterrupt) as err:
        fly_virtual(plane, judge=judge)
    so_far = partial_flight(err.value)
    assert so_far.ending == "interrupted" and len(so_far.track) == 124


@pytest.mark.parametrize("seed", [1, 2])
def test_a_20_percent_lossy_radio_completes_and_reports_every_gap(seed):
    plane = FakePlane()
    result, lines, radio = fly_virtual(plane, loss=0.2, seed=seed)
    assert result.ending == "end of mission"
    assert radio.stats.lost["down"] > 0.15 * radio.stats.sent["down"]
    assert result.gaps == result.track.gaps
    assert_track_is_what_was_sent(result, plane)
    # about 80 % of the positions came through
    sent = [t for t, *_ in plane.positions if plane.armed_at <= t <= result.track.t_s[-1]]
    assert 0.72 < len(result.track) / len(sent) < 0.88


# ----------------------------------------------------------------------------- over UDP, the command


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class UdpPlane:
    """A :class:`FakePlane` on ``udpin:127.0.0.1:port`` in a thread, its time ``speedup`` times real time
    from the first message a ground station sends it (its boot, as far as the test is concerned)."""

    def __init__(self, plane: FakePlane, speedup: float = 40.0, max_s: float = 60.0):
        from pymavlink import mavutil

        self.plane, self.speedup = plane, speedup
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=1,
                                               dialect="ardupilotmega")  # fmt: skip
        self.stop = threading.Event()
        self.deadline = time.monotonic() + max_s
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _send(self, msgs) -> None:
        p = self.plane
        for m in msgs:
            if p.silent_from is None or self.now() < p.silent_from:
                try:
                    self.conn.mav.send(m)
                except OSError:
                    pass

    def now(self) -> float:
        return (time.monotonic() - self.t0) * self.speedup if self.t0 is not None else 0.0

    def _loop(self) -> None:
        self.t0 = None
        next_beat = 0.0
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            now = self.now()
            if now >= next_beat:
                self._send([self.plane.heartbeat()])
                next_beat = now + 1.0
            if self.plane.due() <= now:
                self._send(self.plane.tick(now))
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            if msg is not None and self.t0 is None:
                self.t0 = time.monotonic()
            if msg is not None and msg.get_type() != "BAD_DATA":
                self._send(self.plane.handle(msg, self.now()))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.conn.close()


@pytest.fixture
def udp_plane():
    made = []

    def make(plane: FakePlane, **kw) -> UdpPlane:
        made.append(UdpPlane(plane, **kw))
        return made[-1]

    yield make
    for p in made:
        p.close()


@pytest.fixture(scope="module")
def short_file(tmp_path_factory):
    from mavplan.formats import write_mission

    path = tmp_path_factory.mktemp("fly") / "short.waypoints"
    write_mission(SHORT, path)
    return path


def test_the_command_flies_checks_judges_and_writes_the_track(udp_plane, short_file, flat_dem, tmp_path):
    from mavplan.sim.track import COLUMNS

    vehicle = udp_plane(FakePlane())
    out = tmp_path / "flown.csv"
    r = invoke("fly", short_file, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--dem", flat_dem, "--arm",
               "--linger", 20, "--timeout", 60, "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "checked: clears the terrain" in r.output and "verified:" in r.output and "AUTO" in r.output
    assert "warning:" not in r.output
    rows = out.read_text().splitlines()
    assert rows[0] == ",".join(COLUMNS)
    t = np.array([float(row.split(",")[0]) for row in rows[1:]])
    assert len(t) > 100 and np.all(np.diff(t) > 0)
    assert f"wrote {out} ({len(t)} samples)" in r.output
    sent = sent_at(vehicle.plane)
    assert all(round(x * 1000) in sent for x in t)


@pytest.mark.parametrize("offset_m, says", [(40.0, "from the planned altitude"), (-60.0, "above the terrain")])
def test_the_command_warns_live_and_exits_1_when_the_flight_strays(udp_plane, short_file, flat_dem, offset_m, says):
    """The vehicle flies the planned legs, but ``offset_m`` off the planned altitude all the way: 40 m high
    strays from the model (tolerance 30 m); 60 m low passes 40 m over the flat DEM, below the 50 m clearance."""
    plane = FakePlane()
    base = plane._path
    plane._path = lambda: [(x, y, z + offset_m * (k > 0), s) for k, (x, y, z, s) in enumerate(base())]
    vehicle = udp_plane(plane)
    r = invoke("fly", short_file, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--dem", flat_dem, "--arm",
               "--linger", 5, "--timeout", 60, "--tolerance", 30)  # fmt: skip
    assert r.exit_code == 1, r.output
    lines = r.output.splitlines()
    warned = [line for line in lines if line.startswith("warning:")]
    assert any(says in w for w in warned), warned
    # at once: the warning comes before the flight ends, and the error after it
    first = lines.index(warned[0])
    assert first < next(i for i, line in enumerate(lines) if line.startswith("flight ended"))
    assert lines[-1].startswith("mavplan: error: the flight broke")
    if offset_m < 0:  # the height it names is below what it needs there (the climb-out's surface, or 50 m)
        low = next(w for w in warned if says in w)
        height, needed = float(low.split()[1]), float(low.split("below the ")[1].split()[0])
        assert height <= needed <= 50.0  # (each to 0.1 m as printed)


def test_the_command_refused_arm_is_one_line_and_exit_1(udp_plane, short_file, flat_dem):
    vehicle = udp_plane(FakePlane(refuse_arm="PreArm: Hardware safety switch"))
    r = invoke("fly", short_file, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--dem", flat_dem, "--arm",
               "--timeout", 30)  # fmt: skip
    assert r.exit_code == 1
    errors = [line for line in r.output.splitlines() if line.startswith("mavplan: error:")]
    assert len(errors) == 1 and "refused arming" in errors[0] and "Hardware safety switch" in errors[0]
    assert not vehicle.plane.armed


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--timeout", "-1"], "--timeout"),
        (["--out", "t.txt"], ".csv, .geojson or .kml"),
        (["--linger", "nan"], "--linger"),
        (["--no-check", "--tolerance", "20"], "--tolerance"),
    ],
)
def test_bad_input_is_one_line_and_exit_2_before_any_link(short_file, flat_dem, extra, says):
    dem = [] if "--no-check" in extra else ["--dem", flat_dem]
    r = invoke("fly", short_file, "--connect", "udpout:127.0.0.1:9", *dem, *extra)
    assert r.exit_code == 2
    errors = [line for line in r.output.splitlines() if line.startswith("mavplan: error:")]
    assert len(errors) == 1 and says in errors[0] and "vehicle" not in r.output


def test_no_dem_is_refused_unless_no_check(short_file):
    r = invoke("fly", short_file, "--connect", "udpout:127.0.0.1:9")
    assert r.exit_code == 2 and "--dem" in r.output and "--no-check" in r.output


def test_a_lost_link_writes_the_track_so_far_and_exits_1(udp_plane, short_file, flat_dem, tmp_path):
    vehicle = udp_plane(FakePlane(silent_from=40.0))
    out = tmp_path / "so_far.geojson"
    r = invoke("fly", short_file, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--dem", flat_dem, "--arm",
               "--heartbeat-timeout", 1.5, "--timeout", 60, "--out", out)  # fmt: skip
    assert r.exit_code == 1, r.output
    assert "no heartbeat" in r.output.splitlines()[-1]
    import json

    line = json.loads(out.read_text())["features"][0]
    assert line["properties"]["ending"] == "link lost" and len(line["geometry"]["coordinates"]) > 50


def test_ctrl_c_writes_the_track_so_far_and_exits_130(udp_plane, short_file, flat_dem, tmp_path):
    import os
    import signal

    vehicle = udp_plane(FakePlane(), speedup=10.0)
    out = tmp_path / "so_far.csv"

    def interrupt() -> None:  # once the flight is recorded for a while (10 s of the vehicle's time)
        while vehicle.plane.armed_at is None or vehicle.now() < vehicle.plane.armed_at + 10.0:
            time.sleep(0.02)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    r = invoke("fly", short_file, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--dem", flat_dem, "--arm",
               "--timeout", 60, "--out", out)  # fmt: skip
    assert r.exit_code == 130, r.output
    assert r.output.splitlines()[-1] == "mavplan: interrupted"
    rows = out.read_text().splitlines()[1:]
    assert 60 <= len(rows) <= 160  # about 10 s at 10 Hz, the flight so far


def test_the_end_loiter_of_an_rtl_mission_ends_it_over_home():
    """A mission ending in RTL (its item at 0, 0) ends within ARRIVE_M of home (the vehicle's own RTL)."""
    items = mission([(north(0), east(0), 100), (north(1500), east(0), 100)], end=Command.NAV_RETURN_TO_LAUNCH)
    items[-1] = type(items[-1])(items[-1].seq, 3, int(Command.NAV_RETURN_TO_LAUNCH))
    plane = FakePlane()
    plane_path = plane._path

    def home_again():
        pts = plane_path()
        return pts + [(0.0, 0.0, pts[-1][2], items[-1].seq)]  # the RTL flies home

    plane._path = home_again
    result, lines, _ = fly_virtual(plane, items, linger_s=0.0)
    assert result.ending == "end of mission"
    last = result.track
    d = math.hypot((last.lat_deg[-1] - north(0)) * M_PER_DEG_LAT,
                   (last.lon_deg[-1] - east(0)) * M_PER_DEG_LAT * math.cos(math.radians(north(0))))  # fmt: skip
    assert d <= 150.0 + 3.0 and last.seq[-1] == items[-1].seq


# ----------------------------------------------------------------------------- against mavplan sim-vehicle


def _has_sim_plane() -> bool:
    import importlib.util

    return importlib.util.find_spec("mavplan.sim.plane") is not None


needs_sim = pytest.mark.skipif(not _has_sim_plane(), reason="the simulated ArduPlane (mavplan.sim.plane) is not there")
SIM_SPEEDUP = 50


def sim_vehicle(dem, port: int, seconds: float = 50.0):
    """``mavplan sim-vehicle`` in its own process on ``udpin:127.0.0.1:port`` (its ready line read)."""
    import subprocess
    import sys

    code = "import sys; import mavplan.cli.simvehicle; from mavplan.cli import main; main(sys.argv[1:])"
    proc = subprocess.Popen([sys.executable, "-c", code, "sim-vehicle", "--listen", f"udpin:127.0.0.1:{port}", "--dem",
                             str(dem), "--speedup", str(SIM_SPEEDUP), "--duration", str(seconds)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    ready = proc.stdout.readline()
    assert ready.startswith("sim-vehicle:"), ready + proc.stderr.read()
    return proc


def simulated(items, dem) -> np.ndarray:
    """``simulate``'s flight of ``items`` in calm air, seed 0: (t_s, lat, lon, alt) rows."""
    from mavplan.dem import mosaic_of
    from mavplan.sim.simulate import Conditions, FlightJob, fly
    from mavplan.terrain_io import RawPixels

    with mosaic_of([dem]) as mosaic:
        pixels = RawPixels(mosaic, [it.lat_deg for it in items[:1]], [it.lon_deg for it in items[:1]], 5000.0)
    track = fly(FlightJob(tuple(items), (), {}, Conditions(), 0.0, pixels, t_max_s=400.0))
    return np.column_stack([track.t_s, track.lat_deg, track.lon_deg, track.alt_m])


def distance_to_simulated(result, sim: np.ndarray) -> np.ndarray:
    """Each recorded sample's distance (3D, metres) from ``simulate``'s at the same flight time. The
    vehicle's clock starts at its boot, the simulation's at the launch: the offset is the whole number
    of 0.1 s steps that fits the first second of samples best."""
    tr = result.track
    lat0 = math.radians(float(tr.lat_deg[0]))

    def dist(t, lat, lon, alt, offset):
        k = np.clip(np.round((t - offset) / 0.1).astype(int), 0, len(sim) - 1)
        dn = (lat - sim[k, 1]) * M_PER_DEG_LAT
        de = (lon - sim[k, 2]) * M_PER_DEG_LAT * math.cos(lat0)
        return np.sqrt(dn**2 + de**2 + (alt - sim[k, 3]) ** 2)

    head = slice(0, 10)
    base = round(float(tr.t_s[0]) / 0.1) * 0.1
    offsets = [base - 0.1 * j for j in range(0, 30)]
    best = min(offsets, key=lambda o: float(np.max(dist(tr.t_s[head], tr.lat_deg[head], tr.lon_deg[head],
                                                         tr.alt_m[head], o))))  # fmt: skip
    return dist(tr.t_s, tr.lat_deg, tr.lon_deg, tr.alt_m, best)


@needs_sim
def test_fly_against_sim_vehicle_records_the_flight_simulate_flies(flat_dem):
    port = free_udp_port()
    proc = sim_vehicle(flat_dem, port)
    lines: list[str] = []
    try:
        result = fly_mission(LinkSettings(f"udpout:127.0.0.1:{port}"), SHORT, arm=True, timeout_s=40.0,
                             linger_s=20.0, on_line=lines.append)  # fmt: skip
    finally:
        proc.kill()
        proc.wait()
    assert result.ending == "end of mission", lines
    assert result.gaps == [] and result.track.gaps == []
    steps = np.round(np.diff(result.track.t_s) / 0.1)
    assert np.all(steps >= 1) and len(result.track) >= 0.98 * (steps.sum() + 1)  # 10 Hz of sim time
    d = distance_to_simulated(result, simulated(SHORT, flat_dem))
    assert float(d.max()) <= 1.0, float(d.max())


@needs_sim
@pytest.mark.parametrize("seed", [0])
def test_fly_through_the_20_percent_lossy_relay_completes_and_reports_every_gap(flat_dem, seed):
    from .peers import Relay

    port = free_udp_port()
    proc = sim_vehicle(flat_dem, port)
    relay = Relay(port, loss=0.2, seed=seed, max_s=60.0)
    lines: list[str] = []
    try:
        result = fly_mission(LinkSettings(f"udpout:127.0.0.1:{relay.port}"), SHORT, arm=True, timeout_s=40.0,
                             linger_s=20.0, on_line=lines.append)  # fmt: skip
    finally:
        relay.close()
        proc.kill()
        proc.wait()
    assert result.ending == "end of mission", lines
    assert relay.dropped["down"] > 0.15 * (relay.dropped["down"] + relay.passed["down"])
    # no gap longer than GAP_S goes unreported: the reported ones are every one in the track
    assert result.gaps == result.track.gaps
    reported = [line for line in lines if "no position for" in line]
    assert len(reported) == len(result.gaps)
    assert 0.7 < len(result.track) / (result.track.duration_s / 0.1 + 1) < 0.9
