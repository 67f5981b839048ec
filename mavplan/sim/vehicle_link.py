"""The simulated ArduPlane's MAVLink side (``mavplan sim-vehicle``): a vehicle a ground station can fly.

:class:`VehicleServer` is the sans-IO core: it is told each message that arrived
(:meth:`~VehicleServer.on_message`) and that time passed (:meth:`~VehicleServer.tick`), at a
wall-clock time it is given, and answers with the messages to send. :func:`serve_vehicle` is its
real-time driver over a pymavlink connection (as the vehicle it listens: ``udpin:0.0.0.0:14550``;
every ground station that speaks to it hears it, until it is silent for :data:`FORGET_S` while
another speaks: a ground station sends its HEARTBEAT every second).

What it serves, as ArduPlane does:

* HEARTBEAT every second of sim time (and at once after an arming or mode change): a fixed wing
  (MAV_TYPE_FIXED_WING), MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode CUSTOM_MODE_ENABLED with the mode's
  flags (+ SAFETY_ARMED when armed), custom_mode ArduPlane's mode number (:data:`PLANE_MODES`),
  system_status STANDBY disarmed, ACTIVE armed;
* the mission protocol's vehicle side (:class:`~mavplan.link.serve.MissionServer`) for the
  mission, fence and rally points; a mission uploaded is flown by a new
  :class:`~mavplan.sim.plane.SimPlane` (on the ground; in flight it is loaded into the one flying),
  made with the rally points held then (a plane in flight keeps its own); the fence is held only;
* COMMAND_LONG and COMMAND_INT, each answered with COMMAND_ACK: COMPONENT_ARM_DISARM (refused,
  FAILED with a ``PreArm:`` STATUSTEXT, with no mission or no home; disarming in flight only forced,
  param2 21196), DO_SET_MODE (custom mode in param2), MISSION_START, DO_SET_MISSION_CURRENT,
  NAV_RETURN_TO_LAUNCH, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, GET_HOME_POSITION,
  REQUEST_AUTOPILOT_CAPABILITIES; anything else MAV_RESULT_UNSUPPORTED. The SET_MODE message
  (acknowledged as ArduPilot does, COMMAND_ACK of command 11). REQUEST_DATA_STREAM is taken and its
  rate ignored: one link serves every ground station here, and a second one (MAVProxy asks for
  4 Hz) must not slow the first one's telemetry. TIMESYNC is answered (a ground station times the
  round trip with it); PARAM_REQUEST_LIST / _READ with the simulated autopilot's parameters
  (read only: PARAM_SET is answered with the value unchanged);
* telemetry at 10 Hz of SIM time: GLOBAL_POSITION_INT (time_boot_ms is sim time; hdg the heading,
  as ArduPilot's yaw), ATTITUDE, VFR_HUD (airspeed: the equivalent airspeed, which is what
  ArduPilot's airspeed estimate is and what AIRSPEED_CRUISE is set in), MISSION_CURRENT (seq,
  total, mission_state, mission_mode), NAV_CONTROLLER_OUTPUT; SYS_STATUS at 1 Hz;
  MISSION_ITEM_REACHED and STATUSTEXT for the autopilot's events; HOME_POSITION after arming and
  on request.

Time. Sim time runs ``speedup`` times the wall clock, in fixed steps of :data:`STEP_S` (ten of the
airframe's): the plane is never advanced by a measured wall interval, so the flight does not
depend on the wall clock's jitter, and with the same seed it is the flight ``mavplan simulate``
flies (the same :class:`SimPlane`, the same arguments, set to AUTO, armed and advanced 0.1 s at a
time; the plane is not advanced before it is armed). When the simulation cannot keep up (the
shipped aircraft flies at about 70 x real time on one core here, telemetry included) it runs as
fast as it can, never more than :data:`MAX_LAG_S` of wall time behind. Telemetry is capped at
:data:`MAX_TELEMETRY_WALL_HZ` sets a wall second: up to ``--speedup 100`` every 0.1 s of sim time
is sent; above it every k-th step (k the smallest that keeps under the cap). The mission protocol's
re-requests run on the wall clock (the link is real even when the flight is fast).

Home. ArduPilot SITL is given ``--home``; so is this vehicle (``home``: LAT, LON, its altitude the
DEM's pixel under it, or LAT, LON, ALT). Without one, it takes item 0 of the first mission uploaded
as home (position and altitude as uploaded: the flight is then the one ``simulate`` flies from
that file). Before a mission it sits at home; with no home at all it reports no position.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence

from ..errors import InputError
from ..link.codec import FENCE, MISSION, PLANE_MODES, RALLY, mavlink
from ..link.serve import MissionServer
from ..mission import MissionItem
from .state import AircraftState

#: sim seconds of one step: the plane advances this much at a time (10 airframe steps of 1/100 s)
STEP_S = 0.1
#: telemetry sets a wall second at most (10 Hz of sim time up to a speedup of 100)
MAX_TELEMETRY_WALL_HZ = 1000.0
#: the simulation may lag the wall clock (times speedup) by this many wall seconds; beyond, it gives up catching up
MAX_LAG_S = 1.0
#: steps one :meth:`VehicleServer.tick` runs at most, so that the link is served between them
MAX_STEPS_PER_TICK = 20
#: heartbeat and SYS_STATUS every this many steps (1 Hz of sim time)
SLOW_STEPS = 10
#: over ``udpin`` every ground station heard is sent everything; one silent this long (no HEARTBEAT)
#: is forgotten while another is heard
FORGET_S = 30
#: the vehicle's MAVLink ids (ArduPilot's defaults: SYSID_THISMAV 1, MAV_COMP_ID_AUTOPILOT1)
SYSTEM, COMPONENT = 1, 1
#: COMPONENT_ARM_DISARM's param2 that forces it (ArduPilot's magic number)
FORCE_ARM = 21196
#: ArduPlane's flight modes by number (custom_mode): ArduPlane's mode list (Plane/mode.h)
MODE_NUMBERS = {name: number for number, name in PLANE_MODES.items()}
#: the modes that fly on their own (HEARTBEAT's GUIDED_ENABLED | STABILIZE_ENABLED, as ArduPlane
#: reports them), and the one with the pilot's sticks straight through
_AUTO_MODES = frozenset({"AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "TAKEOFF", "AVOID_ADSB", "THERMAL", "QRTL",
                         "QLAND", "QLOITER"})  # fmt: skip
#: the modes a mission's state counts as running in (MISSION_CURRENT's mission_mode 1)
_MISSION_MODES = frozenset({"AUTO"})
#: the messages streamed at 10 Hz (each every this many steps by default) and at 1 Hz
_STREAMS = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 1,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 1,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1,
    mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 1,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: SLOW_STEPS,
}
_ACCEPTED, _FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED
_DENIED, _UNSUPPORTED = mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED


def _clamp(v: float, lo: int, hi: int) -> int:
    return int(max(lo, min(hi, round(v)))) if math.isfinite(v) else 0


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def statustext_messages(text: str, severity: int = mavlink.MAV_SEVERITY_INFO, chunk_id: int = 0) -> list:
    """STATUSTEXT for ``text``: one message up to 50 characters, else MAVLink 2's chunks (``chunk_id``)."""
    data = text.encode("ascii", "replace")
    if len(data) <= 50:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
    if len(chunks[-1]) == 50:
        chunks.append(b"")  # a short chunk ends the text
    return [mavlink.MAVLink_statustext_message(severity, c, chunk_id, k) for k, c in enumerate(chunks)]


class VehicleServer:
    """A simulated ArduPlane as its MAVLink peers see it (see the module docstring); sans-IO.

    ``now`` in :meth:`on_message` and :meth:`tick` is the wall clock (seconds, any origin); sim
    time (:attr:`sim_time_s`) is derived from it in fixed steps. ``plane_factory(items, **kwargs)``
    makes the plane for a mission (default :class:`mavplan.sim.plane.SimPlane`); ``terrain_amsl``
    is the ground under a point (``(lat, lon) -> m``, NaN off the DEM), or ``terrain_for(items)``
    gives one for each mission uploaded (the DEM's pixels around it).
    """

    def __init__(
        self,
        *,
        home: tuple[float, ...] | None = None,
        terrain_amsl: Callable[[float, float], float] | None = None,
        terrain_for: Callable[[Sequence[MissionItem]], Callable[[float, float], float]] | None = None,
        params: Mapping[str, float] | None = None,
        aircraft: str | None = None,
        wind: tuple[float, float] = (0.0, 0.0),
        turbulence: str | None = None,
        seed: int = 0,
        isa_dev_k: float = 0.0,
        speedup: float = 1.0,
        end_circles: int | None = None,
        source: tuple[int, int] = (SYSTEM, COMPONENT),
        plane_factory: Callable | None = None,
        max_telemetry_wall_hz: float = MAX_TELEMETRY_WALL_HZ,
    ):
        if not (math.isfinite(speedup) and 1 <= speedup <= 1000):
            raise InputError(f"--speedup must be 1-1000, got {speedup:g}")
        self.source = source
        self.speedup = float(speedup)
        self.terrain_amsl, self.terrain_for = terrain_amsl, terrain_for
        self.params = dict(params or {})
        if end_circles is None:
            from .simulate import END_CIRCLES

            end_circles = END_CIRCLES
        #: what every plane is made with besides its items (the same as ``simulate``'s)
        self.plane_kwargs = dict(params=self.params, aircraft=aircraft, wind=tuple(wind), turbulence=turbulence,
                                 seed=seed, isa_dev_k=isa_dev_k, end_circles=end_circles)  # fmt: skip
        self.plane_factory = plane_factory
        self.mission = MissionServer(source, on_upload=self._uploaded, on_set_current=self._set_current)
        self.home: tuple[float, float, float] | None = None
        self.home_given = home is not None
        if home is not None:
            self._set_home(*home)
        self.plane = None
        self.rally: list[MissionItem] = []
        self.fence: list[MissionItem] = []
        self._mode = "MANUAL"  # ArduPlane's INITIAL_MODE; the plane's own once there is one
        self._outbox: list = []  # messages said outside an answer (a mission the simulator cannot fly)
        self.steps = 0  # sim time since boot, in steps
        self.boot_wall: float | None = None  # the wall time of step 0 (moved on when the sim lags)
        self.launched = False  # the plane has been armed since it was made (it advances from then on)
        self.intervals = dict(_STREAMS)  # message id -> steps between sendings (0: off)
        self.decimate = max(1, math.ceil(self.speedup / STEP_S / max_telemetry_wall_hz))
        self._events_seen = 0
        self._last_seq = 0
        self._chunk_id = 0
        self._param_values: dict[str, float] | None = None
        self.statustexts: list[str] = []  # every STATUSTEXT sent, for tests and the driver's log

    # ------------------------------------------------------------------ state

    @property
    def sim_time_s(self) -> float:
        return self.steps * STEP_S

    @property
    def mode(self) -> str:
        """The flight mode: the autopilot's (it changes it itself: RTL at a mission's end), else the one set."""
        return str(self.plane.autopilot.mode) if self.plane is not None else self._mode

    @property
    def armed(self) -> bool:
        return bool(self.plane is not None and self.plane.armed)

    def state(self) -> AircraftState | None:
        """The aircraft now: the plane's, or parked at home (None with no home)."""
        if self.plane is not None:
            return self.plane.state
        if self.home is None:
            return None
        lat, lon, alt = self.home
        return AircraftState(self.sim_time_s, lat, lon, alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _set_home(self, lat_deg: float, lon_deg: float, alt_m: float | None = None) -> None:
        if alt_m is None:
            ground = self.terrain_amsl(lat_deg, lon_deg) if self.terrain_amsl is not None else math.nan
            if not math.isfinite(ground):
                raise InputError(f"home {lat_deg:.6f},{lon_deg:.6f} is not on the DEM (give LAT,LON,ALT)")
            alt_m = ground
        self.home = (float(lat_deg), float(lon_deg), float(alt_m))
        self.mission.home = self.home

    def _flying(self) -> bool:
        """Whether the plane is advanced: from its arming on, until it lands or crashes."""
        p = self.plane
        return p is not None and self.launched and not (p.landed or p.crashed)

    # ------------------------------------------------------------------ the mission

    def _new_plane(self, items: list[MissionItem]):
        factory = self.plane_factory
        if factory is None:
            from .plane import SimPlane

            factory = SimPlane
        terrain = self.terrain_for(items) if self.terrain_for is not None else self.terrain_amsl
        return factory(items, terrain_amsl=terrain, rally=list(self.rally), **self.plane_kwargs)

    def _uploaded(self, mission_type: int, items: list[MissionItem]) -> None:
        if mission_type == RALLY:
            self.rally = list(items)
            return
        if mission_type == FENCE:
            self.fence = list(items)
            return
        if items and self.home is None and (items[0].lat_deg, items[0].lon_deg) != (0.0, 0.0):
            self._set_home(items[0].lat_deg, items[0].lon_deg, items[0].alt_m)
        flying = self._flying()
        if len(items) < 2:  # cleared (home alone): nothing to fly
            if not flying:
                self.plane, self.launched = None, False
            return
        flown = self.mission.items(MISSION)  # item 0 the vehicle's home
        try:
            if flying:
                self.plane.load(flown)
            else:
                self.plane, self.launched = self._new_plane(flown), False
                self._events_seen, self._last_seq = 0, 0
                self._adopt_mode()
        except Exception as exc:  # a mission the simulator cannot fly: still held, as ArduPilot holds any
            if not flying:
                self.plane = None
            self._outbox += self._say(f"sim: cannot fly this mission: {exc}", mavlink.MAV_SEVERITY_ERROR)

    def _adopt_mode(self) -> None:
        """A new plane takes the mode set before it (kept if it does not fly it)."""
        wanted, self._mode = self._mode, str(self.plane.autopilot.mode)
        if wanted != self._mode:
            self._apply_mode(wanted)

    def _set_current(self, seq: int) -> bool:
        if self.plane is None:
            return False
        try:
            self.plane.autopilot.set_current(seq)
        except Exception:  # (an item the autopilot does not have)
            return False
        self._last_seq = self.plane.autopilot.current_seq  # (no MISSION_ITEM_REACHED for a jump we were told)
        return True

    def _mission_status(self) -> None:
        """MISSION_CURRENT's fields, from the autopilot."""
        m = self.mission
        p = self.plane
        m.mission_mode = 1 if self.mode in _MISSION_MODES else 2
        if m.count(MISSION) < 2:
            m.mission_state, m.current_seq = mavlink.MISSION_STATE_NO_MISSION, 0
            return
        if p is None:
            m.mission_state = mavlink.MISSION_STATE_NOT_STARTED
            return
        m.current_seq = int(p.autopilot.current_seq)
        if getattr(p.autopilot, "done", False):
            m.mission_state = mavlink.MISSION_STATE_COMPLETE
        elif not getattr(p, "launched", self.launched):
            m.mission_state = mavlink.MISSION_STATE_NOT_STARTED
        else:
            m.mission_state = mavlink.MISSION_STATE_ACTIVE if self.mode == "AUTO" else mavlink.MISSION_STATE_PAUSED

    # ------------------------------------------------------------------ the link

    def on_message(self, msg, now: float) -> list:
        """The answer to one message from a ground station."""
        out = self._answer(msg, now)
        if self._outbox:
            out, self._outbox = out + self._outbox, []
        return out

    def _answer(self, msg, now: float) -> list:
        kind = msg.get_type()
        if kind.startswith("MISSION_"):
            out = self.mission.on_message(msg, now)
            if kind == "MISSION_SET_CURRENT" and out:
                self._mission_status()
                out = [self.mission.current_message()]
            return out
        if not self._for_us(msg):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, sender)
        if kind == "SET_MODE":
            ok = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._mode_by_number(
                msg.custom_mode
            )
            return [self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, _ACCEPTED if ok else _FAILED, sender),
                    *self._heartbeat()]  # fmt: skip
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return [mavlink.MAVLink_timesync_message(round(self.sim_time_s * 1e9), msg.ts1)]
        if kind == "PARAM_REQUEST_LIST":
            names = sorted(self._params())
            return [self._param_value(n, i, len(names)) for i, n in enumerate(names)]
        if kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            names = sorted(self._params())
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\x00")
            if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
                name = names[msg.param_index] if msg.param_index < len(names) else ""
            if name in names:
                return [self._param_value(name, names.index(name), len(names))]
            return []
        return []  # HEARTBEAT, REQUEST_DATA_STREAM (rates ignored: see the module docstring), the rest

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.source[0]) and tc in (0, self.source[1])

    def _ack(self, command: int, result: int, sender: tuple[int, int]):
        return mavlink.MAVLink_command_ack_message(command, result, 0, 0, *sender)

    def _command(self, msg, sender) -> list:
        cmd = msg.command
        p1, p2 = msg.param1, msg.param2
        extra: list = []
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, extra = self._arm(p1 >= 0.5, int(round(p2)) == FORCE_ARM)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            ok = bool(int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._mode_by_number(int(p2))
            result, extra = (_ACCEPTED, self._heartbeat()) if ok else (_FAILED, [])
        elif cmd == mavlink.MAV_CMD_MISSION_START:
            if self.plane is None:
                result = _FAILED
            else:
                first = int(p1)
                if 0 < first < self.mission.count(MISSION):
                    self._set_current(first)
                ok = self._apply_mode("AUTO")
                result, extra = (_ACCEPTED, self._heartbeat()) if ok else (_FAILED, [])
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p1)
            ok = 0 <= seq < self.mission.count(MISSION) and self._set_current(seq)
            if ok:
                self.mission.current_seq = seq
            self._mission_status()
            result, extra = (_ACCEPTED if ok else _FAILED), [self.mission.current_message()]
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self._apply_mode("RTL")
            result, extra = (_ACCEPTED, self._heartbeat()) if ok else (_FAILED, [])
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p1), p2)
        elif cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_HOME_POSITION,
                     mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):  # fmt: skip
            wanted = {
                mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            }.get(cmd, int(p1))
            extra = self._one_message(wanted)
            result = _ACCEPTED if extra else _DENIED
            return [self._ack(cmd, result, sender), *extra]  # (the ACK first, as ArduPilot)
        else:
            result = _UNSUPPORTED
        return [self._ack(cmd, result, sender), *extra]

    def _arm(self, arm: bool, force: bool) -> tuple[int, list]:
        if not arm:
            if self.plane is None or not self.plane.armed:
                return _ACCEPTED, []
            if self._flying() and not force:
                return _FAILED, self._say("Disarm: in flight (force with param2 21196)")
            self.plane.disarm()
            return _ACCEPTED, self._heartbeat()
        if self.armed:
            return _ACCEPTED, []
        if self.home is None:
            return _FAILED, self._say("PreArm: no home (give --home, or upload a mission)")
        if self.plane is None:
            return _FAILED, self._say("PreArm: no mission to fly")
        if self.launched and (self.plane.landed or self.plane.crashed):  # flown: the next flight starts from home
            self.plane = self._new_plane(self.mission.items(MISSION))
            self._events_seen, self._last_seq = 0, 0
            self._adopt_mode()
        if not self.plane.arm():
            return _FAILED, self._say("Arm: the simulated vehicle refused")
        self.launched = True
        return _ACCEPTED, [*self._heartbeat(), *self._one_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)]

    def _mode_by_number(self, number: int) -> bool:
        name = PLANE_MODES.get(int(number))
        return name is not None and self._apply_mode(name)

    def _apply_mode(self, name: str) -> bool:
        """Switch the plane to ``name``; False (the mode kept) when the simulator does not fly it."""
        if self.plane is not None:
            try:
                self.plane.set_mode(name)
            except Exception:  # (a mode the simulated autopilot has not: ArduPilot answers FAILED)
                return False
        else:
            from .autopilot import MODES

            if name not in MODES:
                return False
        self._mode = name
        return True

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in _STREAMS:
            return _DENIED
        if interval_us < 0:
            self.intervals[msg_id] = 0
        elif interval_us == 0:
            self.intervals[msg_id] = _STREAMS[msg_id]
        else:
            self.intervals[msg_id] = max(1, round(interval_us * 1e-6 / STEP_S))
        return _ACCEPTED

    def _params(self) -> dict[str, float]:
        """The autopilot's parameters (the file's over ArduPlane's defaults), as PARAM_VALUE reports them."""
        if self._param_values is None:
            from .params import sim_params

            self._param_values = sim_params(self.params)
        return self._param_values

    def _param_value(self, name: str, index: int, count: int):
        value = float(self._params()[name])
        return mavlink.MAVLink_param_value_message(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, count, index)

    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> list:
        self.statustexts.append(text)
        if len(text) > 50:
            self._chunk_id = self._chunk_id % 65535 + 1
        return statustext_messages(text, severity, self._chunk_id)

    # ------------------------------------------------------------------ messages

    def _heartbeat(self) -> list:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode == "MANUAL":
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif self.mode in _AUTO_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return [mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                  base, MODE_NUMBERS.get(self.mode, 0), status, 3)]  # fmt: skip

    def _one_message(self, msg_id: int) -> list:
        """The message ``msg_id`` now (REQUEST_MESSAGE); [] for one this vehicle does not send."""
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            if self.home is None:
                return []
            lat, lon, alt = self.home
            return [mavlink.MAVLink_home_position_message(round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                                                          0, 0, 0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0,
                                                          round(self.sim_time_s * 1e6))]  # fmt: skip
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = 0
            for name in ("MISSION_INT", "COMMAND_INT", "MISSION_FENCE", "MISSION_RALLY", "MAVLINK2"):
                caps |= getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{name}")
            return [mavlink.MAVLink_autopilot_version_message(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                              self.source[0], [0] * 18)]  # fmt: skip
        if msg_id in _STREAMS:
            return self._telemetry({msg_id})
        return []

    def _telemetry(self, ids) -> list:
        """The streamed messages of ``ids`` at this instant."""
        s = self.state()
        out = []
        boot_ms = round(self.sim_time_s * 1000) & 0xFFFFFFFF
        if s is not None:
            home_alt = self.home[2] if self.home is not None else 0.0
            hdg_deg = math.degrees(s.heading_rad) % 360.0
            if mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in ids:
                out.append(mavlink.MAVLink_global_position_int_message(
                    boot_ms, round(s.lat_deg * 1e7), round(s.lon_deg * 1e7), round(s.alt_m * 1000),
                    round((s.alt_m - home_alt) * 1000), _clamp(s.vn_mps * 100, -32768, 32767),
                    _clamp(s.ve_mps * 100, -32768, 32767), _clamp(s.vd_mps * 100, -32768, 32767),
                    _clamp(hdg_deg * 100, 0, 35999) % 36000,
                ))  # fmt: skip
            if mavlink.MAVLINK_MSG_ID_ATTITUDE in ids:
                out.append(mavlink.MAVLink_attitude_message(boot_ms, s.roll_rad, s.pitch_rad, _wrap_pi(s.heading_rad),
                                                            s.p_rps, s.q_rps, s.r_rps))  # fmt: skip
            if mavlink.MAVLINK_MSG_ID_VFR_HUD in ids:
                out.append(mavlink.MAVLink_vfr_hud_message(
                    s.eas_mps, s.ground_speed_mps, _clamp(hdg_deg, 0, 359) % 360, _clamp(100 * s.throttle, 0, 100),
                    s.alt_m, s.climb_mps,
                ))  # fmt: skip
            if mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT in ids and self._flying():
                nav = self._nav_output(s)
                if nav is not None:
                    out.append(nav)
        if mavlink.MAVLINK_MSG_ID_MISSION_CURRENT in ids:
            self._mission_status()
            out.append(self.mission.current_message())
        if mavlink.MAVLINK_MSG_ID_SYS_STATUS in ids:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                       | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE)  # fmt: skip
            out.append(mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 0, 0xFFFF, -1, -1, 0, 0, 0, 0,
                                                          0, 0, 0, 0, 0))  # fmt: skip
        return out

    def _nav_output(self, s: AircraftState):
        """NAV_CONTROLLER_OUTPUT from the autopilot's target (:class:`~mavplan.sim.autopilot.NavTarget`)."""
        try:
            t = self.plane.autopilot.target()
        except Exception:  # (nothing to say yet)
            return None
        if t is None:
            return None
        return mavlink.MAVLink_nav_controller_output_message(
            t.nav_roll_deg, t.nav_pitch_deg, _clamp(t.nav_bearing_deg, -180, 360) % 360,
            _clamp(t.target_bearing_deg, -180, 360) % 360, _clamp(t.wp_dist_m, 0, 65535), t.alt_error_m,
            t.aspd_error_mps, t.xtrack_m,
        )  # fmt: skip

    def _reached(self, last: int, seq: int) -> list:
        """MISSION_ITEM_REACHED for the NAV commands completed going from item ``last`` to ``seq``
        (a jump back: ``last`` alone; the mission's start from 0 reaches nothing)."""
        items = self.mission.items(MISSION)
        done = range(max(last, 1), seq) if seq > last else range(max(last, 1), last + 1 if last else 0)
        return [mavlink.MAVLink_mission_item_reached_message(k) for k in done
                if k < len(items) and items[k].command < mavlink.MAV_CMD_NAV_LAST]  # fmt: skip

    # ------------------------------------------------------------------ time

    def next_due(self, now: float) -> float:
        """The wall time at which :meth:`tick` next has something to do."""
        if self.boot_wall is None:
            return now
        step_at = self.boot_wall + (self.steps + 1) * STEP_S / self.speedup
        return min(step_at, self.mission.timer)

    def tick(self, now: float) -> list:
        """Let wall time ``now`` arrive: the mission protocol's re-requests, and the sim steps due
        (at most :data:`MAX_STEPS_PER_TICK`; call again at :meth:`next_due`)."""
        out = self.mission.tick(now)
        if self.boot_wall is None:
            self.boot_wall = now
            out += self._heartbeat()
        target = math.floor((now - self.boot_wall) * self.speedup / STEP_S + 1e-9)
        most = math.ceil(MAX_LAG_S * self.speedup / STEP_S)
        if target - self.steps > most:  # too far behind to catch up: run on from here at full pace
            self.boot_wall += (target - self.steps - most) * STEP_S / self.speedup
            target = self.steps + most
        for _ in range(min(target - self.steps, MAX_STEPS_PER_TICK)):
            out += self.step()
        return out

    def step(self) -> list:
        """One step of :data:`STEP_S` of sim time: the plane advanced (when it flies), and what is due."""
        out = []
        was = (self.armed, self.mode)
        if self._flying():
            self.plane.advance(STEP_S)
        self.steps += 1
        p = self.plane
        if p is not None:
            events = p.autopilot.events
            for _, text in events[self._events_seen :]:
                text = str(text)
                out += self._say(text, mavlink.MAV_SEVERITY_CRITICAL if "crash" in text else mavlink.MAV_SEVERITY_INFO)
            self._events_seen = len(events)
            seq = int(p.autopilot.current_seq)
            if seq != self._last_seq:
                out += self._reached(self._last_seq, seq)
                self._last_seq = seq
        due = {m for m, every in self.intervals.items() if every and self.steps % (every * self.decimate) == 0}
        if due:  # before a heartbeat that says disarmed: the touchdown or crash is the last position sent
            out += self._telemetry(due)
        if (self.armed, self.mode) != was or self.steps % SLOW_STEPS == 0:
            out += self._heartbeat()
        return out


# ----------------------------------------------------------------------------- the real-time driver


def serve_vehicle(
    listen: str,
    *,
    dem=None,
    dem_crs: str | None = None,
    dem_band: int | None = None,
    terrain_amsl: Callable[[float, float], float] | None = None,
    home: tuple[float, ...] | None = None,
    params: Mapping[str, float] | None = None,
    aircraft: str | None = None,
    wind: tuple[float, float] = (0.0, 0.0),
    turbulence: str | None = None,
    seed: int = 0,
    isa_dev_k: float = 0.0,
    speedup: float = 1.0,
    duration_s: float | None = None,
    ready: Callable[[VehicleServer], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    **server_options,
) -> VehicleServer:
    """Be the simulated ArduPlane on ``listen`` (a pymavlink connection string; ``udpin:HOST:PORT``
    listens, and every ground station that sends to it hears it) until ``duration_s`` wall seconds
    have passed (None: until Ctrl-C / SIGTERM, which arrive as KeyboardInterrupt and close the
    connection on the way out). Returns the server (its plane, its messages said).

    The ground under the aircraft: ``terrain_amsl``, or the DEM ``dem`` (paths or an open
    :class:`~mavplan.dem.DemMosaic`) as :class:`~mavplan.terrain_io.RawPixels`: its own pixels
    (the finest tile's), held in memory around each mission uploaded (as ``simulate`` holds them:
    cheap per call at any rate), :func:`~mavplan.terrain_io.pixel_under_m` for home.
    ``ready(server)`` is called once the connection is open.

    Raises:
        InputError: bad options (a connection string, a home off the DEM, a speedup out of range).
        LinkError: the connection cannot be opened (a port in use).
    """
    from ..link.settings import parse_connection

    listen = parse_connection(listen)
    if dem is None:
        return _serve(listen, terrain_amsl, None, home, params, aircraft, wind, turbulence, seed, isa_dev_k,
                      speedup, duration_s, ready, clock, server_options)  # fmt: skip
    from ..dem import mosaic_of
    from ..terrain_io import RawPixels, pixel_under_m
    from .simulate import TERRAIN_MARGIN_M

    with mosaic_of(dem, dem_crs, dem_band=dem_band) as mosaic:

        def ground(lat: float, lon: float) -> float:
            h = pixel_under_m(mosaic, lat, lon)
            return math.nan if h is None else h

        def terrain_for(items: Sequence[MissionItem]):
            pts = [(it.lat_deg, it.lon_deg) for it in items[:1] + [i for i in items if i.lat_deg or i.lon_deg]]
            return RawPixels(mosaic, [p[0] for p in pts], [p[1] for p in pts], TERRAIN_MARGIN_M)

        return _serve(listen, terrain_amsl or ground, None if terrain_amsl else terrain_for, home, params, aircraft,
                      wind, turbulence, seed, isa_dev_k, speedup, duration_s, ready, clock, server_options)  # fmt: skip


def _serve(listen, terrain_amsl, terrain_for, home, params, aircraft, wind, turbulence, seed, isa_dev_k, speedup,
           duration_s, ready, clock, server_options) -> VehicleServer:  # fmt: skip
    server = VehicleServer(home=home, terrain_amsl=terrain_amsl, terrain_for=terrain_for, params=params,
                           aircraft=aircraft, wind=wind, turbulence=turbulence, seed=seed, isa_dev_k=isa_dev_k,
                           speedup=speedup, **server_options)  # fmt: skip
    conn = _open(listen, server.source)
    try:
        if ready is not None:
            ready(server)
        t0 = clock()
        end = math.inf if duration_s is None else t0 + duration_s
        send = conn.mav.send
        while True:
            now = clock()
            if now >= end:
                break
            for m in server.tick(now):
                send(m)
            wait = max(0.0, min(server.next_due(clock()), end) - clock())
            msg = conn.recv_match(blocking=wait > 0, timeout=min(wait, 0.05)) if wait > 0 else conn.recv_match()
            while msg is not None:
                if msg.get_type() != "BAD_DATA":
                    for m in server.on_message(msg, clock()):
                        send(m)
                msg = conn.recv_match()
    finally:
        conn.close()
    return server


def _open(listen: str, source: tuple[int, int]):
    """The pymavlink connection the vehicle serves on, always MAVLink 2 (as the link's transport)."""
    from ..link.errors import LinkError

    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    try:
        return mavutil.mavlink_connection(listen, source_system=source[0], source_component=source[1],
                                          dialect="ardupilotmega", autoreconnect=False, retries=1,
                                          udp_timeout=FORGET_S)  # fmt: skip
    except Exception as exc:  # pymavlink raises many kinds for a port in use or a bad device
        raise LinkError(f"cannot serve on {listen}: {exc}") from None
