"""The simulated ArduPlane's MAVLink side: the vehicle side of the mission protocol, the vehicle server, sim-vehicle.

First the mission server (:mod:`mavplan.link.serve`) on a fake clock: driven by the project's own
ground-station machines through the simulated radio of the link tests (tests/sim_radio.py, lossless
and lossy), and by hand for each rule (re-requests, restarts, NACKs, downloads, clear). Then the
vehicle server (:mod:`mavplan.sim.vehicle_link`) on a fake clock with a kinematic stand-in for the
plane (HEARTBEAT, commands, telemetry timing in sim time). Then over real UDP on localhost:
``mavplan sim-vehicle`` with the real JSBSim plane, the project's upload and read-back, pymavlink
arming it in AUTO, telemetry at 10 Hz of sim time along the first leg, and MAVProxy as a second
ground station downloading the mission.
"""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import pytest
from pyproj import Geod

from mavplan.link import (
    FENCE,
    MISSION,
    RALLY,
    LinkSettings,
    MissionLink,
    RetryPolicy,
    compare_missions,
    fetch_mission,
    mavlink,
    result_name,
    send_mission,
    to_wire,
    upload_mission,
)
from mavplan.link.codec import (
    ack_message,
    clear_all_message,
    count_message,
    frame_family,
    item_message,
    request_list_message,
)
from mavplan.link.serve import REREQUEST_S, REREQUESTS, MissionServer, item_result
from mavplan.mission import MissionItem, validate_items
from mavplan.sim.state import AircraftState
from mavplan.sim.vehicle_link import (
    MAX_TELEMETRY_WALL_HZ,
    PLANE_MODES,
    STEP_S,
    VehicleServer,
    serve_vehicle,
)

from .conftest import DEMS, ROOT
from .peers import MAVProxy, free_udp_port
from .sim_radio import Channel, SimRadio

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

GEOD = Geod(ellps="WGS84")
GCS, OTHER = (255, 190), (255, 230)
VEHICLE = (1, 1)
HOME = (13.21, 108.005, 401.0)
#: a mission over the flat ground east of home on daklak.tif (401 m, nothing above 412 m within 3 km)
ITEMS = [
    MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=HOME[2], current=1),
    MissionItem(1, 3, 22, param1=15.0, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=120.0),
    MissionItem(2, 3, 16, lat_deg=13.215, lon_deg=108.03, alt_m=150.0),
    MissionItem(3, 3, 16, lat_deg=13.225, lon_deg=108.05, alt_m=150.0),
    MissionItem(4, 3, 17, lat_deg=13.23, lon_deg=108.06, alt_m=150.0),
]
FENCE_ITEMS = [MissionItem(i, 0, 5004, param1=300.0 + i, lat_deg=13.24 + 0.01 * i, lon_deg=108.07) for i in range(3)]
RALLY_ITEMS = [MissionItem(0, 3, 5100, lat_deg=13.22, lon_deg=108.02, alt_m=150.0)]

_GCS_ENCODERS = {}
_PARSER = mavlink.MAVLink(None)


def wire(msg, src=GCS):
    """``msg`` as it arrives from ``src``: packed to MAVLink 2 bytes and parsed again."""
    enc = _GCS_ENCODERS.setdefault(src, mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    (parsed,) = _PARSER.parse_buffer(msg.pack(enc))
    return parsed


def kinds(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


# ----------------------------------------------------------------------------- the mission server


class ServedVehicle:
    """A :class:`MissionServer` in the place of the radio's simulated vehicle."""

    down_until = -1.0

    def __init__(self, server: MissionServer):
        self.server = server

    def due(self) -> float:
        return self.server.timer

    def tick(self, now: float) -> list:
        return self.server.tick(now)

    def handle(self, msg, now: float) -> list:
        return self.server.on_message(msg, now)


def served(loss: float = 0.0, seed: int = 0, home=HOME):
    uploads = []
    server = MissionServer(VEHICLE, on_upload=lambda t, items: uploads.append((t, items)))
    server.home = home
    radio = SimRadio(ServedVehicle(server), Channel(loss=loss), Channel(loss=loss), seed=seed)
    return server, radio, uploads


def test_the_projects_upload_and_read_back_pass_against_it():
    """Our own uploader's read-back (its compare) passes, and the vehicle holds exactly what was sent,
    told to the owner once per type; item 0 of a download is the vehicle's home, not the one sent."""
    server, radio, uploads = served(home=(13.3, 108.1, 500.0))
    with MissionLink(radio, policy=RetryPolicy(clock=radio.clock)) as link:
        report = upload_mission(link, ITEMS, fence=FENCE_ITEMS, rally=RALLY_ITEMS)
        assert report.verify is not None and report.mission.confirmed
        items, _ = link.download(MISSION)
        link.clear(RALLY)
    assert compare_missions(ITEMS, server.held[MISSION], home_position=True) == []
    assert compare_missions(FENCE_ITEMS, server.held[FENCE], home_position=True) == []
    assert [t for t, _ in uploads] == [MISSION, FENCE, RALLY, RALLY] and uploads[-1][1] == []
    assert server.held[RALLY] == []
    assert (items[0].lat_deg, items[0].lon_deg, items[0].alt_m, items[0].frame) == pytest.approx(
        (13.3, 108.1, 500.0, 0)
    )
    assert compare_missions(ITEMS[1:], items[1:], home_position=True) == []


@pytest.mark.parametrize("seed", range(4))
def test_uploads_through_25_percent_loss_each_way(seed):
    """On a radio that loses a quarter of the datagrams each way, the upload and its read-back
    succeed (the vehicle re-requests what it did not get) and it holds exactly what was sent."""
    server, radio, _ = served(loss=0.25, seed=seed)
    with MissionLink(radio, policy=RetryPolicy(clock=radio.clock)) as link:
        upload_mission(link, ITEMS, fence=FENCE_ITEMS)
    assert compare_missions(ITEMS, server.held[MISSION], home_position=True) == []
    assert compare_missions(FENCE_ITEMS, server.held[FENCE], home_position=True) == []
    assert radio.stats.lost["up"] > 0 and radio.stats.lost["down"] > 0
    print(f"seed {seed}: lost {radio.stats.lost}, vehicle re-requests {server.rerequested}")


def passive_upload(radio: SimRadio, items, mission_type: int = MISSION) -> int:
    """A ground station that answers each request the vehicle makes and resends nothing within the
    vehicle's re-request time (only after 5 s of silence: a lost count or final ACK), so an upload
    through losses completes by the vehicle's own re-requests. The MISSION_ACK's type."""
    last = count_message(VEHICLE, len(items), mission_type)
    radio.send(last)
    heard = radio.clock()
    while radio.clock() < 300:
        m = radio.recv(0.5)
        if radio.clock() - heard > 5.0:  # silent for longer than the vehicle's re-requests: the count, or the ACK, lost
            radio.send(last)
            heard = radio.clock()
        if m is None:
            continue
        if m.get_type() == "MISSION_REQUEST_INT":
            last, heard = item_message(VEHICLE, to_wire(items[m.seq], mission_type)), radio.clock()
            radio.send(last)
        elif m.get_type() == "MISSION_ACK":
            return m.type
    raise AssertionError("the upload did not end")


@pytest.mark.parametrize("seed", range(3))
def test_the_vehicles_rerequests_carry_an_upload_through_20_percent_loss(seed):
    server, radio, uploads = served(loss=0.2, seed=seed)
    items = ITEMS[:2] + [
        MissionItem(k, 3, 16, lat_deg=13.22 + 1e-3 * k, lon_deg=108.03, alt_m=150.0) for k in range(2, 30)
    ]
    assert passive_upload(radio, items) == mavlink.MAV_MISSION_ACCEPTED
    assert compare_missions(items, server.held[MISSION], home_position=True) == [] and len(uploads) == 1
    assert server.rerequested > 0
    print(f"seed {seed}: lost {radio.stats.lost}, vehicle re-requests {server.rerequested} in {radio.clock():.1f} s")


def _start_upload(server: MissionServer, count: int = len(ITEMS), now: float = 0.0, src=GCS) -> list:
    return server.on_message(wire(count_message(VEHICLE, count, MISSION), src), now)


def _send(server: MissionServer, item: MissionItem, now: float, mission_type: int = MISSION, src=GCS) -> list:
    return server.on_message(wire(item_message(VEHICLE, to_wire(item, mission_type)), src), now)


def test_rerequests_after_the_timeout_then_gives_up():
    """An item not had is requested again every 1.5 s, REREQUESTS times; then the upload is given up
    with OPERATION_CANCELLED, and what the vehicle held is kept."""
    server = MissionServer(VEHICLE)
    server.held[MISSION] = list(ITEMS)
    (req,) = _start_upload(server, 3)
    assert (req.get_type(), req.seq, req.target_system, req.target_component) == ("MISSION_REQUEST_INT", 0, *GCS)
    assert server.tick(REREQUEST_S - 0.01) == [] and server.timer == pytest.approx(REREQUEST_S)
    times = []
    t = 0.0
    while True:
        t = server.timer
        out = server.tick(t)
        if kinds(out) != ["MISSION_REQUEST_INT"]:
            break
        assert out[0].seq == 0
        times.append(t)
    assert times == pytest.approx([REREQUEST_S * k for k in range(1, REREQUESTS + 1)])
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert not server.receiving(MISSION) and server.held[MISSION] == ITEMS
    assert _send(server, ITEMS[0], t + 1) == []  # an item of the upload given up: not wanted


def test_a_second_count_restarts_and_another_ground_station_is_denied():
    server = MissionServer(VEHICLE)
    _start_upload(server, 5)
    _send(server, ITEMS[0], 0.1)
    _send(server, ITEMS[1], 0.2)
    (denied,) = _start_upload(server, 2, 0.3, src=OTHER)
    assert (denied.type, denied.target_component) == (mavlink.MAV_MISSION_DENIED, OTHER[1])
    (again,) = _start_upload(server, 2, 0.4)  # the same ground station starts over, with 2 items
    assert again.seq == 0
    _send(server, ITEMS[0], 0.5)
    (ack,) = _send(server, ITEMS[1], 0.6)
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert compare_missions(ITEMS[:2], server.held[MISSION], home_position=True) == []


def test_items_out_of_order_are_ignored_and_a_resent_one_is_answered():
    server = MissionServer(VEHICLE)
    _start_upload(server, 5)
    _send(server, ITEMS[0], 0.0)
    assert _send(server, ITEMS[2], 0.05) == []  # ahead of the one wanted: ignored
    assert _send(server, ITEMS[0], 0.1) == []  # crossed our request on the way: ignored
    (req,) = _send(server, ITEMS[0], 0.5)  # resent later: our request was lost; it goes again
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 1)
    for k in range(1, 4):
        assert _send(server, ITEMS[k], 1.0 + k)[0].seq == k + 1
    (ack,) = _send(server, ITEMS[4], 5.0)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert compare_missions(ITEMS, server.held[MISSION], home_position=True) == []
    # our ACK lost: the ground station sends the last item again and is told again
    (again,) = _send(server, ITEMS[4], 6.0)
    assert again.get_type() == "MISSION_ACK" and again.type == mavlink.MAV_MISSION_ACCEPTED
    assert _send(server, ITEMS[3], 6.1) == []


BAD = [
    (MISSION, replace(ITEMS[2], lat_deg=95.0), "MAV_MISSION_INVALID_PARAM5_X"),
    (MISSION, replace(ITEMS[2], lon_deg=-190.0), "MAV_MISSION_INVALID_PARAM6_Y"),
    (MISSION, replace(ITEMS[2], alt_m=math.nan), "MAV_MISSION_INVALID_PARAM7"),
    (MISSION, replace(ITEMS[2], param1=math.inf), "MAV_MISSION_INVALID_PARAM1"),
    (MISSION, replace(ITEMS[2], param4=-math.inf), "MAV_MISSION_INVALID_PARAM4"),
    (MISSION, replace(ITEMS[2], frame=1), "MAV_MISSION_UNSUPPORTED_FRAME"),
    (MISSION, replace(ITEMS[2], autocontinue=2), "MAV_MISSION_INVALID"),
    (RALLY, replace(RALLY_ITEMS[0], command=16), "MAV_MISSION_UNSUPPORTED"),
    (RALLY, replace(RALLY_ITEMS[0], frame=10), "MAV_MISSION_UNSUPPORTED_FRAME"),
    (FENCE, replace(FENCE_ITEMS[0], command=16), "MAV_MISSION_UNSUPPORTED"),
]


@pytest.mark.parametrize("mission_type, bad, expected", BAD, ids=[b[2] + f"-{b[0]}" for b in BAD])
def test_an_invalid_item_is_nacked_with_its_field_and_nothing_is_kept(mission_type, bad, expected):
    server = MissionServer(VEHICLE)
    kept = {MISSION: ITEMS, FENCE: FENCE_ITEMS, RALLY: RALLY_ITEMS}[mission_type]
    server.held[mission_type] = list(kept)
    first = replace(kept[0], seq=0)
    server.on_message(wire(count_message(VEHICLE, 3, mission_type)), 0.0)
    assert _send(server, first, 0.1, mission_type)[0].seq == 1
    (nack,) = _send(server, replace(bad, seq=1), 0.2, mission_type)
    assert nack.get_type() == "MISSION_ACK" and result_name(nack.type) == expected
    assert not server.receiving(mission_type) and server.held[mission_type] == kept  # the upload ended, unkept
    assert item_result(replace(kept[-1], seq=7), mission_type) == mavlink.MAV_MISSION_ACCEPTED


def test_the_nack_follows_the_projects_validation():
    """An item passes on upload exactly when mavplan's own validation passes it (its frame aside)."""
    rng = random.Random(3)
    for _ in range(300):
        it = replace(ITEMS[2], lat_deg=rng.uniform(-120, 120), lon_deg=rng.uniform(-250, 250),
                     param2=rng.choice([0.0, 1e39, -math.inf, math.nan]))  # fmt: skip
        try:
            validate_items([replace(it, seq=0)])
            valid = True
        except Exception:
            valid = False
        assert (item_result(it) == mavlink.MAV_MISSION_ACCEPTED) == valid


def test_no_space_count_zero_clear_and_denied_while_receiving():
    server = MissionServer(VEHICLE, capacity=4)
    server.home = HOME
    (nack,) = _start_upload(server, 5)
    assert nack.type == mavlink.MAV_MISSION_NO_SPACE and not server.receiving()
    server.held[MISSION] = ITEMS[:4]
    (ack,) = _start_upload(server, 0)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and server.held[MISSION] == []
    assert [it.command for it in server.items(MISSION)] == [16]  # home alone, as ArduPilot keeps it
    _start_upload(server, 3, 1.0)
    for msg in (clear_all_message(VEHICLE, MISSION), request_list_message(VEHICLE, MISSION)):
        (denied,) = server.on_message(wire(msg), 1.1)
        assert denied.get_type() == "MISSION_ACK" and denied.type == mavlink.MAV_MISSION_DENIED
    server.on_message(wire(ack_message(VEHICLE, mavlink.MAV_MISSION_ACCEPTED, MISSION)), 1.15)
    assert server.receiving()  # a late ACK of a download it finished: the upload goes on
    server.on_message(wire(ack_message(VEHICLE, mavlink.MAV_MISSION_OPERATION_CANCELLED, MISSION), OTHER), 1.18)
    assert server.receiving()  # another's cancel is not this upload's
    server.on_message(wire(ack_message(VEHICLE, mavlink.MAV_MISSION_OPERATION_CANCELLED, MISSION)), 1.2)
    assert not server.receiving()  # the ground station cancelled
    (ok,) = server.on_message(wire(clear_all_message(VEHICLE, RALLY)), 1.3)
    assert ok.type == mavlink.MAV_MISSION_ACCEPTED and ok.mission_type == RALLY


def test_download_answers_any_request_and_the_legacy_one_with_item_int():
    server = MissionServer(VEHICLE)
    server.home = (13.3, 108.1, 500.0)
    server.held[MISSION] = list(ITEMS)
    (count,) = server.on_message(wire(request_list_message(VEHICLE, MISSION), OTHER), 0.0)
    assert (count.get_type(), count.count, count.target_component) == ("MISSION_COUNT", len(ITEMS), OTHER[1])
    legacy = mavlink.MAVLink_mission_request_message(*VEHICLE, 3, MISSION)
    (item,) = server.on_message(wire(legacy), 0.1)
    assert item.get_type() == "MISSION_ITEM_INT"
    assert {k: getattr(item, k) for k in to_wire(ITEMS[3])} == pytest.approx(to_wire(ITEMS[3]))
    (home,) = server.on_message(wire(mavlink.MAVLink_mission_request_int_message(*VEHICLE, 0, MISSION)), 0.2)
    assert (home.x, home.y, home.z, home.frame) == (133000000, 1081000000, 500.0, 5)  # frame 0 on the wire
    (bad,) = server.on_message(wire(mavlink.MAVLink_mission_request_int_message(*VEHICLE, 9, MISSION)), 0.3)
    assert bad.get_type() == "MISSION_ACK" and bad.type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    other_vehicle = mavlink.MAVLink_mission_request_list_message(2, 1, MISSION)
    assert server.on_message(wire(other_vehicle), 0.4) == []  # addressed to another vehicle


def test_set_current_reports_mission_current():
    told = []
    server = MissionServer(VEHICLE, on_set_current=lambda seq: told.append(seq) or True)
    server.held[MISSION] = list(ITEMS)
    (cur,) = server.on_message(wire(mavlink.MAVLink_mission_set_current_message(*VEHICLE, 3)), 0.0)
    assert (cur.get_type(), cur.seq, cur.total, told) == ("MISSION_CURRENT", 3, len(ITEMS) - 1, [3])
    (cur,) = server.on_message(wire(mavlink.MAVLink_mission_set_current_message(*VEHICLE, 40)), 0.1)
    assert cur.seq == 3 and told == [3]  # out of range: unchanged


# ----------------------------------------------------------------------------- the vehicle server


class StandInAutopilot:
    MODES = ("MANUAL", "AUTO", "RTL", "LOITER", "FBWA", "CIRCLE", "STABILIZE")

    def __init__(self, items):
        self.items, self.mode, self.current_seq, self.done, self.events = list(items), "MANUAL", 0, False, []

    def set_mode(self, mode, now_s=0.0):
        if mode not in self.MODES:
            raise ValueError(f"no mode {mode}")
        self.mode = mode

    def set_current(self, seq):
        self.current_seq = seq

    def target(self):
        from mavplan.sim.autopilot import NavTarget

        it = self.items[self.current_seq]
        return NavTarget(self.current_seq, it.lat_deg, it.lon_deg, it.alt_m, *[0.0] * 8)


class StandInPlane:
    """SimPlane's interface over a kinematic point: in AUTO, armed, it flies at 22 m/s straight at each
    item in turn (reached within 30 m), level; otherwise it sits. Advances in 0.01 s steps."""

    SPEED = 22.0

    def __init__(self, items, *, terrain_amsl=None, rally=(), **kwargs):
        self.kwargs, self.items, self.rally = kwargs, list(items), list(rally)
        self.autopilot = StandInAutopilot(items)
        self.armed = self.landed = self.crashed = False
        self.t_s, self.advanced = 0.0, []
        h = items[0]
        self.state = AircraftState(0.0, h.lat_deg, h.lon_deg, h.alt_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def load(self, items):
        self.items = self.autopilot.items = list(items)

    def arm(self) -> bool:
        self.armed = True
        return True

    def disarm(self) -> None:
        self.armed = False

    def set_mode(self, mode: str) -> None:
        self.autopilot.set_mode(mode, self.t_s)

    def advance(self, seconds: float) -> list:
        self.advanced.append(seconds)
        s, ap, out = self.state, self.autopilot, []
        for k in range(round(seconds / 0.01)):
            self.t_s = round(self.t_s + 0.01, 9)
            if self.armed and ap.mode == "AUTO":
                ap.current_seq = max(ap.current_seq, 1)
                tgt = ap.items[ap.current_seq]
                az, _, dist = GEOD.inv(s.lon_deg, s.lat_deg, tgt.lon_deg, tgt.lat_deg)
                if dist < 30:
                    ap.events.append((self.t_s, f"Reached waypoint #{ap.current_seq}"))
                    ap.done = ap.current_seq + 1 == len(ap.items)
                    ap.current_seq = min(ap.current_seq + 1, len(ap.items) - 1)
                lon, lat, _ = GEOD.fwd(s.lon_deg, s.lat_deg, az, self.SPEED * 0.01)
                h = math.radians(az)
                v = self.SPEED
                s = replace(s, lat_deg=lat, lon_deg=lon, vn_mps=v * math.cos(h), ve_mps=v * math.sin(h),
                            heading_rad=h % (2 * math.pi), eas_mps=v, tas_mps=v)  # fmt: skip
            s = replace(s, t_s=self.t_s)
            if k % 10 == 9:
                out.append(s)
        self.state = s
        return out


def vehicle(**kwargs) -> VehicleServer:
    kwargs.setdefault("plane_factory", StandInPlane)
    kwargs.setdefault("end_circles", 2)
    return VehicleServer(**kwargs)


def upload(v: VehicleServer, items=ITEMS, now: float = 0.0) -> None:
    v.on_message(wire(count_message(VEHICLE, len(items), MISSION)), now)
    for it in items:
        out = v.on_message(wire(item_message(VEHICLE, to_wire(it))), now)
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_ACCEPTED


def command(v: VehicleServer, cmd: int, *params: float, now: float = 0.0, src=GCS) -> list:
    p = [*params, *[0.0] * (7 - len(params))]
    return v.on_message(wire(mavlink.MAVLink_command_long_message(*VEHICLE, cmd, 0, *p), src), now)


def ack_of(out, cmd: int) -> int:
    (ack,) = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert ack.command == cmd and (ack.target_system, ack.target_component) == GCS
    return ack.result


def test_heartbeat_is_an_arduplane_and_arming_needs_a_mission():
    """HEARTBEAT as ArduPlane's: a fixed wing, ArduPilot, custom mode by ArduPlane's numbers (pymavlink's
    own table is the reference), armed flag and ACTIVE once armed; no arming without a mission."""
    from pymavlink import mavutil

    assert {n: m for n, m in PLANE_MODES.items() if n in mavutil.mode_mapping_apm} == {
        n: m for n, m in mavutil.mode_mapping_apm.items() if n in PLANE_MODES
    }
    v = vehicle(home=HOME[:2], terrain_amsl=lambda lat, lon: 401.0)
    (hb,) = v.tick(0.0)
    assert (hb.type, hb.autopilot, hb.custom_mode, hb.system_status) == (
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, mavlink.MAV_STATE_STANDBY)  # fmt: skip
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & 128
    assert v.home == (HOME[0], HOME[1], 401.0)  # the DEM's ground under --home
    out = command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_of(out, 400) == mavlink.MAV_RESULT_FAILED
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("PreArm") for m in out)
    upload(v)
    out = command(v, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10)
    assert ack_of(out, 176) == mavlink.MAV_RESULT_ACCEPTED and v.plane.autopilot.mode == "AUTO"
    out = command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_of(out, 400) == mavlink.MAV_RESULT_ACCEPTED and v.plane.armed
    hb = [m for m in out if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == 10 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert "HOME_POSITION" in kinds(out)
    # the plane was made with the mission, item 0 the vehicle's home, and simulate's arguments
    assert v.plane.items[0].alt_m == 401.0 and v.plane.kwargs["end_circles"] == 2


def test_no_home_takes_item_0_of_the_first_mission():
    v = vehicle()
    v.tick(0.0)
    assert v.state() is None and "GLOBAL_POSITION_INT" not in kinds(v.tick(1.0))
    out = command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_of(out, 400) == mavlink.MAV_RESULT_FAILED
    upload(v, [replace(ITEMS[0], alt_m=399.5), *ITEMS[1:]])
    assert v.home == pytest.approx((HOME[0], HOME[1], 399.5), abs=1e-9)
    upload(v, [replace(ITEMS[0], lat_deg=1.0, lon_deg=2.0), *ITEMS[1:]])  # a later mission's item 0 moves nothing
    assert v.home == pytest.approx((HOME[0], HOME[1], 399.5), abs=1e-9)


def test_commands_modes_and_requests():
    v = vehicle(home=HOME)
    v.tick(0.0)
    assert ack_of(command(v, mavlink.MAV_CMD_DO_SET_SERVO, 5, 1500), 183) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ack_of(command(v, mavlink.MAV_CMD_MISSION_START), 300) == mavlink.MAV_RESULT_FAILED  # no mission
    upload(v)
    mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert ack_of(command(v, 176, mode, 99), 176) == mavlink.MAV_RESULT_FAILED  # no such mode
    assert ack_of(command(v, 176, mode, 18), 176) == mavlink.MAV_RESULT_FAILED  # QHOVER: not this plane's
    assert ack_of(command(v, 176, 0, 10), 176) == mavlink.MAV_RESULT_FAILED  # no custom mode flag
    assert v.mode == "MANUAL"
    out = v.on_message(wire(mavlink.MAVLink_set_mode_message(1, mode, 11)), 0.0)
    assert ack_of(out, mavlink.MAVLINK_MSG_ID_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED and v.mode == "RTL"
    assert [m.custom_mode for m in out if m.get_type() == "HEARTBEAT"] == [11]
    assert ack_of(command(v, mavlink.MAV_CMD_MISSION_START), 300) == mavlink.MAV_RESULT_ACCEPTED and v.mode == "AUTO"
    assert ack_of(command(v, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH), 20) == mavlink.MAV_RESULT_ACCEPTED
    assert v.plane.autopilot.mode == "RTL"
    out = command(v, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert kinds(out) == ["COMMAND_ACK", "HOME_POSITION"] and out[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert (out[1].latitude, out[1].longitude, out[1].altitude) == (132100000, 1080050000, 401000)
    out = command(v, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert out[1].capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ack_of(command(v, mavlink.MAV_CMD_REQUEST_MESSAGE, 9999), 512) == mavlink.MAV_RESULT_DENIED
    out = command(v, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    assert ack_of(out, 224) == mavlink.MAV_RESULT_ACCEPTED and out[1].seq == 3 and v.plane.autopilot.current_seq == 3
    (sync,) = v.on_message(wire(mavlink.MAVLink_timesync_message(0, 777)), 0.0)
    assert (sync.ts1, sync.tc1) == (777, 0)  # (sim time 0: nothing has run yet)
    params = v.on_message(wire(mavlink.MAVLink_param_request_list_message(*VEHICLE)), 0.0)
    names = {p.param_id for p in params}
    assert {"NAVL1_PERIOD", "WP_LOITER_RAD", "TECS_CLMB_MAX"} <= names and {p.param_count for p in params} == {
        len(names)
    }
    assert command(v, 400, 1, src=OTHER)[0].target_component == OTHER[1]  # answered to whoever asked


def test_telemetry_is_10_hz_of_sim_time_whatever_the_wall_clock_does():
    """At speedup 50, ticked at random wall instants, every 0.1 s of sim time has its GLOBAL_POSITION_INT
    (time_boot_ms exact multiples of 100, none missing); the plane is only ever advanced by 0.1 s, so two
    different wall-clock patterns fly the same track."""
    tracks = []
    for seed in (1, 2):
        rng = random.Random(seed)
        v = vehicle(home=HOME, speedup=50)
        v.tick(0.0)
        upload(v)
        command(v, 176, 1, 10)
        command(v, 400, 1)
        t, out = 0.0, []
        while v.sim_time_s < 60.0 - 1e-9:
            t += rng.choice([0.0005, 0.003, 0.011, 0.04])
            out += v.tick(t)
        pos = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT"]
        stamps = [m.time_boot_ms for m in pos]
        assert stamps == list(range(100, 60001, 100))
        assert set(v.plane.advanced) == {STEP_S}
        assert t == pytest.approx(60.0 / 50, abs=0.05)  # sim time ran 50 x the wall clock
        tracks.append([(m.lat, m.lon) for m in pos])
        hud = [m for m in out if m.get_type() == "VFR_HUD"]
        assert len(hud) == len(pos) and {round(m.airspeed, 3) for m in hud[5:]} == {StandInPlane.SPEED}
        assert sum(m.get_type() == "HEARTBEAT" for m in out) == 60  # 1 Hz of sim time
        assert sum(m.get_type() == "SYS_STATUS" for m in out) == 60
        cur = [m for m in out if m.get_type() == "MISSION_CURRENT"]
        assert cur[-1].mission_state == mavlink.MISSION_STATE_ACTIVE and cur[-1].total == len(ITEMS) - 1
    assert tracks[0] == tracks[1]
    # the stand-in flew from home towards item 2 (reaching the takeoff item at once)
    lat, lon = tracks[0][-1][0] * 1e-7, tracks[0][-1][1] * 1e-7
    az_leg, _, _ = GEOD.inv(HOME[1], HOME[0], ITEMS[2].lon_deg, ITEMS[2].lat_deg)
    az, _, dist = GEOD.inv(HOME[1], HOME[0], lon, lat)
    assert dist == pytest.approx(StandInPlane.SPEED * 60.0, rel=0.02) and az == pytest.approx(az_leg, abs=0.5)


def test_events_intervals_and_the_telemetry_cap():
    v = vehicle(home=HOME, speedup=1)
    v.tick(0.0)
    upload(v)
    command(v, 176, 1, 10)
    command(v, 400, 1)
    assert ack_of(command(v, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6), 511) == 0
    assert ack_of(command(v, 511, mavlink.MAVLINK_MSG_ID_VFR_HUD, -1), 511) == mavlink.MAV_RESULT_ACCEPTED
    out = []
    for k in range(1, 101):
        out += v.tick(k * 1.0)  # (each tick runs at most a few steps: catching up is bounded)
    n = round(v.sim_time_s / STEP_S)
    assert sum(m.get_type() == "ATTITUDE" for m in out) == n // 10 and "VFR_HUD" not in kinds(out)
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in out) == n
    reached = [m.seq for m in out if m.get_type() == "MISSION_ITEM_REACHED"]
    texts = [m.text for m in out if m.get_type() == "STATUSTEXT"]
    assert (
        reached and reached == sorted(reached) and texts[: len(reached)] == [f"Reached waypoint #{s}" for s in reached]
    )
    fast = vehicle(home=HOME, speedup=1000)
    fast.tick(0.0)
    out = []
    for k in range(1, 101):
        while fast.next_due(k * 0.01) <= k * 0.01:  # (as the driver does: again until nothing is due)
            out += fast.tick(k * 0.01)
    sets = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in out)
    assert 0 < sets <= MAX_TELEMETRY_WALL_HZ * 1.0 + 1  # capped at the wall rate
    assert fast.sim_time_s == pytest.approx(1000.0, rel=0.01)


# ----------------------------------------------------------------------------- over UDP


def _cli(*args: str) -> subprocess.Popen:
    code = "import sys, mavplan.cli.simvehicle; from mavplan.cli.app import main; main(sys.argv[1:])"
    return subprocess.Popen([sys.executable, "-c", code, "sim-vehicle", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    import mavplan.cli.simvehicle  # noqa: F401 (registers the command, as mavplan.cli's import of it does)

    from .conftest import invoke

    for args, says in (
        (["--speedup", "5000"], "--speedup must be 1-1000"),
        (["--home", "10.0,108.0"], "is not on the DEM"),
        (["--home", "13.2"], "--home must be LAT,LON"),
        (["--wind", "10"], "SPEED@FROM_DEG"),
        (["--turbulence", "strong"], "strong"),
        (["--duration", "-1"], "--duration"),
        (["--listen", "127.0.0.1:14550"], "say udpin"),
        (["--aircraft", str(tmp_path / "none.xml")], "no such file"),
    ):
        r = invoke("sim-vehicle", "--dem", DEMS / "daklak.tif", "--duration", "1", *args)
        err = r.stderr
        assert r.exit_code == 2 and err.count("\n") == 1 and err.startswith("mavplan: error:") and says in err, err


def _pymavlink(port: int):
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=191,
                                   dialect="ardupilotmega")  # fmt: skip
    c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert c.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
    return c


def _command(c, cmd: int, *params: float) -> int:
    p = [*params, *[0.0] * (7 - len(params))]
    c.mav.command_long_send(*VEHICLE, cmd, 0, *p)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        m = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
        if m is not None and m.command == cmd:
            return m.result
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


def test_udp_driver_serves_two_ground_stations_at_once():
    """The real-time driver over UDP, with the stand-in plane in this process: our upload and read-back,
    while a second ground station (pymavlink) hears the same vehicle; the driver stops on its duration."""
    port = free_udp_port()
    ready = threading.Event()
    done: list = []
    th = threading.Thread(target=lambda: done.append(serve_vehicle(
        f"udpin:127.0.0.1:{port}", terrain_amsl=lambda lat, lon: HOME[2], home=HOME[:2], speedup=10, duration_s=4,
        ready=lambda s: ready.set(), plane_factory=StandInPlane, end_circles=2)), daemon=True)  # fmt: skip
    th.start()
    assert ready.wait(10)
    c = _pymavlink(port)
    report = send_mission(LinkSettings(connect=f"udpout:127.0.0.1:{port}"), ITEMS)
    assert report.verify is not None
    assert _command(c, 176, 1, 10) == mavlink.MAV_RESULT_ACCEPTED
    assert _command(c, 400, 1) == mavlink.MAV_RESULT_ACCEPTED
    got = fetch_mission(LinkSettings(connect=f"udpout:127.0.0.1:{port}"))
    assert compare_missions(ITEMS, got.items) == [] and got.rally == []
    th.join(15)
    assert not th.is_alive() and done and done[0].armed
    c.close()


REAL_PLANE = pytest.mark.skipif(
    subprocess.run([sys.executable, "-c", "import mavplan.sim.plane"], cwd=ROOT, capture_output=True).returncode,
    reason="mavplan.sim.plane (the JSBSim SimPlane) is not there yet",
)


@REAL_PLANE
def test_the_vehicle_flies_what_simulate_flies():
    """The same seed, wind and turbulence: the vehicle's GLOBAL_POSITION_INT, driven by a jittery wall
    clock at speedup 37 with the mission uploaded over the protocol, is the track SimPlane flies when
    set to AUTO, armed and advanced 0.1 s at a time as ``simulate`` flies it (to the telemetry's 1e-7 deg
    and 1 mm)."""
    from mavplan.dem import DemMosaic
    from mavplan.sim.plane import SimPlane
    from mavplan.terrain_io import RawPixels

    with DemMosaic.open([DEMS / "daklak.tif"]) as mosaic:
        terrain = RawPixels(mosaic, [it.lat_deg for it in ITEMS], [it.lon_deg for it in ITEMS], 3000.0)
    air = dict(wind=(6.0, 250.0), turbulence="light", seed=3)
    plane = SimPlane(ITEMS, terrain_amsl=terrain, end_circles=2, **air)
    plane.set_mode("AUTO")
    assert plane.arm()
    ref = {0: plane.state}
    while plane.t_s < 40.0 - 1e-9:
        for st in plane.advance(0.1):
            ref[round(st.t_s * 10)] = st
    rng = random.Random(5)
    v = VehicleServer(terrain_amsl=terrain, speedup=37, **air)
    t = 0.0
    v.tick(t)
    upload(v, now=t)
    for _ in range(7):  # it sits a while before it is flown (its clock runs; the plane waits)
        t += rng.uniform(0.0, 0.05)
        v.tick(t)
    assert ack_of(command(v, 176, 1, 10, now=t), 176) == 0 and ack_of(command(v, 400, 1, now=t), 400) == 0
    armed_at = v.steps
    out = []
    while v.steps < armed_at + 400:
        t += rng.choice([0.0003, 0.002, 0.013])
        out += v.tick(t)
    pos = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms // 100 - armed_at <= 400]
    worst_m = worst_alt_m = 0.0
    for m in pos:
        st = ref[m.time_boot_ms // 100 - armed_at]
        _, _, d = GEOD.inv(st.lon_deg, st.lat_deg, m.lon * 1e-7, m.lat * 1e-7)
        worst_m, worst_alt_m = max(worst_m, d), max(worst_alt_m, abs(m.alt / 1000 - st.alt_m))
    print(f"{len(pos)} samples over {len(pos) / 10:.0f} s of flight: largest difference {worst_m:.3f} m, "
          f"{worst_alt_m:.4f} m in altitude")  # fmt: skip
    assert len(pos) == 400 and worst_m < 0.05 and worst_alt_m < 0.002


@REAL_PLANE
def test_sim_vehicle_over_udp_flies_the_uploaded_mission(tmp_path):
    """``mavplan sim-vehicle`` in its own process, with the JSBSim plane: the project's upload is read
    back equal; pymavlink sets AUTO and arms; GLOBAL_POSITION_INT comes at 10 Hz of sim time and the
    aircraft climbs out along the first leg; MAVProxy, a second ground station, downloads the same
    mission."""
    port, speedup = free_udp_port(), 20
    proc = _cli("--dem", str(DEMS / "daklak.tif"), "--listen", f"udpin:127.0.0.1:{port}", "--speedup",
                str(speedup), "--duration", "45")  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.startswith("sim-vehicle: ArduPlane") and f"udpin:127.0.0.1:{port}" in line, proc.stderr.read()
        assert "item 0 of the first mission" in line
        report = send_mission(LinkSettings(connect=f"udpout:127.0.0.1:{port}"), ITEMS)
        assert report.verify is not None  # read back and compared by our own link: equal
        got = fetch_mission(LinkSettings(connect=f"udpout:127.0.0.1:{port}"))
        assert compare_missions(ITEMS, got.items) == []
        home = got.items[0]  # the vehicle's home: item 0 as uploaded
        assert (home.lat_deg, home.lon_deg, home.alt_m) == pytest.approx(HOME, abs=1e-7)
        c = _pymavlink(port)
        assert _command(c, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10) == 0
        assert _command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        t_end = time.monotonic() + 2.5
        pos, beats = [], []
        while time.monotonic() < t_end:
            m = c.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=1)
            if m is not None:
                (pos if m.get_type() == "GLOBAL_POSITION_INT" else beats).append(m)
        assert beats and beats[-1].custom_mode == 10 and beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        stamps = [m.time_boot_ms for m in pos]
        steps = {b - a for a, b in zip(stamps, stamps[1:])}
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000)
        print(f"{len(stamps)} GLOBAL_POSITION_INT over {(stamps[-1] - stamps[0]) / 1000:.1f} s of sim time "
              f"({rate:.2f} Hz), steps {sorted(steps)} ms")  # fmt: skip
        assert steps == {100} and rate == pytest.approx(10.0)
        # along the first leg (home -> item 2, the course NAV_TAKEOFF launches on), climbing
        az_leg, _, _ = GEOD.inv(HOME[1], HOME[0], ITEMS[2].lon_deg, ITEMS[2].lat_deg)
        along, across = [], []
        for m in pos:
            az, _, d = GEOD.inv(HOME[1], HOME[0], m.lon * 1e-7, m.lat * 1e-7)
            along.append(d * math.cos(math.radians(az - az_leg)))
            across.append(d * math.sin(math.radians(az - az_leg)))
        moving = [k for k in range(len(pos)) if along[k] > 20]
        assert moving, f"the aircraft did not move out: {along[-1]:.0f} m"
        print(f"along the first leg {along[moving[0]]:.0f} .. {along[-1]:.0f} m, across at most "
              f"{max(abs(across[k]) for k in moving):.1f} m, height {pos[-1].relative_alt / 1000:.1f} m")  # fmt: skip
        assert along[-1] > 300 and all(b >= a - 0.5 for a, b in zip(along, along[1:]))
        assert max(abs(across[k]) for k in moving) < 30
        assert pos[-1].relative_alt > pos[moving[0]].relative_alt + 10
        c.close()
        # MAVProxy as a second ground station reads the same mission back
        from mavplan.formats import read_wpl

        if subprocess.run([sys.executable, "-c", "import MAVProxy"], capture_output=True).returncode:
            pytest.skip("MAVProxy is not installed: the second ground station's download was not tried")

        gcs = MAVProxy(port, tmp_path)
        try:
            assert gcs.wait_for("online system"), "".join(gcs.lines)
            gcs.command(f"wp save {tmp_path / 'theirs.waypoints'}")
            assert gcs.wait_for("Saved 5 waypoints"), "".join(gcs.lines)
        finally:
            gcs.close()
        theirs = read_wpl(tmp_path / "theirs.waypoints")
        assert len(theirs) == len(ITEMS)
        for a, b in zip(ITEMS[1:], theirs[1:]):
            # MAVProxy saves the wire's frame (6 for 3)
            assert (a.command, a.frame, a.params, a.alt_m) == (b.command, frame_family(b.frame), b.params, b.alt_m)
            assert abs(a.lat_deg - b.lat_deg) <= 1.01e-7 and abs(a.lon_deg - b.lon_deg) <= 1.01e-7
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the one line and exit 130
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130 and err.strip().splitlines() == ["mavplan: interrupted"], err
    finally:
        proc.kill()
        proc.wait(10)
