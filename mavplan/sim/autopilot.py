"""ArduPlane's AUTO mode, and RTL and LOITER, sans-IO: mission items in, attitude demands out.

Written for the simulator from ArduPlane's documentation (mission commands, parameters, the
landing and RTL pages); the guidance is :mod:`mavplan.sim.guidance`. :class:`Autopilot` is
stepped with the aircraft's state at the navigation rate and returns the roll, pitch and
throttle the attitude loops are to hold.

The mission as ArduPlane runs it:

* item 0 is home (its altitude AMSL, or, with the terrain known, the lower of it and the ground
  there, as :mod:`mavplan.flight` takes it: ArduPlane's home is where it arms). Frames 0, 2 and 5
  are AMSL, 3 and 6 above home, 10 and 11 above the terrain (``terrain_amsl``), which the aircraft
  then follows along the leg: its target is the terrain under it plus the height above terrain
  interpolated along the leg, raised where the terrain ahead (TERRAIN_LOOKAHEAD) needs an earlier
  climb at half TECS_CLMB_MAX;
* the DO commands between two nav commands run when the first completes (DO_JUMP: param 1 the
  item, param 2 the repeats, -1 forever; DO_CHANGE_SPEED: an airspeed, or a least ground speed;
  DO_SET_HOME; DO_LAND_START a marker); :data:`mavplan.flight.NO_PATH_EFFECT` commands are passed
  over. Any other command is refused;
* NAV_TAKEOFF: full throttle, at least the item's pitch (param 1), on the launch heading with
  the wings within LEVEL_ROLL_LIMIT below TKOFF_LVL_ALT, to the item's altitude above home;
* NAV_WAYPOINT: the leg from the previous target, reached within the item's acceptance radius
  (param 2, whole metres), else within ArduPlane's turn distance (WP_RADIUS at sea level scaled
  by EAS2TAS^2, at most the L1 distance, scaled down by the turn angle below 90 degrees), or
  once past the line through the waypoint square to the leg. The altitude follows the line
  between the two targets (ArduPlane's glide slope; a climb from within 20 m of home's height
  is made at once);
* loiters on WP_LOITER_RAD or their radius (:mod:`mavplan.flight` reads them the same way), the
  sign their direction, the radius scaled by EAS2TAS^2 as ArduPlane does; the altitude follows the
  line in as a leg's does, and is the loiter's own once on the circle. LOITER_UNLIM for ever,
  LOITER_TURNS for param 1 turns and LOITER_TIME for param 1 seconds once on the circle,
  LOITER_TO_ALT until within 5 m of its altitude and then heading (within 10 degrees) for the next
  waypoint. The next leg starts at the loiter's centre, or where it left the circle with
  param 4 = 1;
* NAV_CONTINUE_AND_CHANGE_ALT: on along the previous leg's course to the altitude (param 1: 1
  climb, 2 descend, else within 5 m);
* NAV_RETURN_TO_LAUNCH and RTL mode: home, or the rally point :func:`mavplan.rally.choose_rally`
  picks (at its altitude), at RTL_ALTITUDE above home (-1: the altitude it has), climbing at once
  and descending along the way, then loitering on RTL_RADIUS (or WP_LOITER_RAD). With RTL_AUTOLAND
  and a DO_LAND_START the RTL goes on to the landing sequence (2: at once, else from home);
* NAV_LAND: the approach on the line from the previous target descending to the touchdown point
  at TECS_LAND_ARSPD (negative: halfway between AIRSPEED_MIN and AIRSPEED_CRUISE); the flare at
  LAND_FLARE_ALT above the landing point, or LAND_FLARE_SEC before it at the sink rate then (on
  the second half of the approach), holding the course, throttle off, sinking at TECS_LAND_SINK;
  touchdown (:meth:`Autopilot.touchdown`, from the flight model). The abort altitude (param 1)
  is not modelled;
* the mission's last item completed, ArduPlane switches to RTL.

Not modelled: a waypoint's pass-by distance (param 3, refused), CONDITION commands' delays,
the TECS_LAND_SPDWGT schedule (TECS_SPDWEIGHT throughout), a loiter's "unable to reach the
altitude" exit, NAV_LAND's abort altitude, DO_CHANGE_SPEED's throttle (param 3). Modes other
than AUTO, RTL and LOITER (CIRCLE and GUIDED loiter where they are; MANUAL, STABILIZE and FBWA
hold the wings and the pitch level at trim throttle, there being no pilot). A parameter left
unset (NaN) reads as 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from ..errors import InputError
from ..flight import NO_PATH_EFFECT, FlownMission, _home_altitude, _loiter_radius, rally_for
from ..flown import AT_ONCE_HEIGHT_M
from ..mission import Command, MissionItem, command_name, validate_items
from ..rally import rally_points_amsl
from .guidance import APPROACH, FLARE, NORMAL, TAKEOFF, TECS, L1Controller, wrap_pi
from .params import sim_limits, sim_params
from .state import AircraftState, AttitudeDemand

C = Command
LOITER_COMMANDS = frozenset({C.NAV_LOITER_UNLIM, C.NAV_LOITER_TURNS, C.NAV_LOITER_TIME, C.NAV_LOITER_TO_ALT})
NAV_COMMANDS = frozenset(
    {C.NAV_WAYPOINT, C.NAV_RETURN_TO_LAUNCH, C.NAV_LAND, C.NAV_TAKEOFF, C.NAV_CONTINUE_AND_CHANGE_ALT} | LOITER_COMMANDS
)
DO_COMMANDS = frozenset({C.DO_JUMP, C.DO_CHANGE_SPEED, C.DO_SET_HOME, C.DO_LAND_START})
#: navigation commands flown to a position
POSITION_COMMANDS = frozenset({C.NAV_WAYPOINT, C.NAV_LAND, C.NAV_TAKEOFF} | LOITER_COMMANDS)
ABSOLUTE_FRAMES = frozenset({0, 2, 5})
RELATIVE_FRAMES = frozenset({3, 6})
TERRAIN_FRAMES = frozenset({10, 11})
MODES = ("AUTO", "RTL", "LOITER", "CIRCLE", "GUIDED", "MANUAL", "STABILIZE", "FBWA")
#: modes with no pilot here: the wings held level, the pitch at zero, the throttle at trim
MANUAL_MODES = frozenset({"MANUAL", "STABILIZE", "FBWA"})
#: LOITER_TO_ALT's and CONTINUE_AND_CHANGE_ALT's altitude tolerance, and its heading window to the next waypoint
ALT_REACHED_M = 5.0
HEADING_OUT_RAD = math.radians(10.0)
#: below this height above home a climb in AUTO is made at once, not along the leg
GLIDE_MIN_HEIGHT_M = AT_ONCE_HEIGHT_M
#: how often the terrain under the aircraft and ahead of it is looked up (s)
TERRAIN_PERIOD_S = 0.1
LOOKAHEAD_PERIOD_S = 1.0
LOOKAHEAD_SAMPLES = 10

# WGS84, for the local frame's scale
_A = 6378137.0
_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


def _num(v: float, default: float = 0.0) -> float:
    """A parameter's value, or ``default`` where it is unset (NaN, MAVLink's "unset")."""
    return v if math.isfinite(v) else default


@dataclass(frozen=True)
class NavTarget:
    """Where the autopilot flies now, for telemetry (NAV_CONTROLLER_OUTPUT, POSITION_TARGET)."""

    seq: int
    lat_deg: float
    lon_deg: float
    #: the altitude target now, AMSL
    alt_m: float
    wp_dist_m: float
    target_bearing_deg: float
    nav_bearing_deg: float
    xtrack_m: float
    alt_error_m: float
    aspd_error_mps: float
    nav_roll_deg: float
    nav_pitch_deg: float


class _Nav:
    """The active navigation: the kind of flight, its target (local metres, AMSL) and its progress."""

    __slots__ = (
        "kind", "seq", "cmd", "n", "e", "alt", "agl", "prev_n", "prev_e", "prev_alt", "prev_agl", "glide",
        "radius", "direction", "accept", "accept_full", "turns", "seconds", "param1", "xtrack_exit",
        "sweep", "last_theta", "since", "stage", "course", "alt_reached", "rtl_land", "heading", "turn_angle",
    )  # fmt: skip

    def __init__(self, kind: str, seq: int, cmd: int) -> None:
        self.kind, self.seq, self.cmd = kind, seq, cmd
        self.n = self.e = self.alt = 0.0
        self.agl = None
        self.prev_n = self.prev_e = self.prev_alt = 0.0
        self.prev_agl = None
        self.glide = False
        self.radius, self.direction = 0.0, 1
        self.accept, self.accept_full = 0.0, False
        self.turns, self.seconds, self.param1 = 0.0, 0.0, 0.0
        self.xtrack_exit = False
        self.sweep, self.last_theta, self.since = 0.0, None, None
        self.stage = "approach"
        self.course = 0.0
        self.alt_reached = False
        self.rtl_land = 0
        self.heading = 0.0
        self.turn_angle = 0.5 * math.pi


class Autopilot:
    """ArduPlane AUTO (and RTL) mode, sans-IO: mission items in, attitude demands out.

    ``items[0]`` is home. ``terrain_amsl(lat, lon)`` gives the ground (m AMSL): needed for items
    above terrain (frames 10/11), and home's ground. ``rally``: the vehicle's rally points.
    ``end_circles``: how many full circles of the end's loiter make the mission :attr:`done`.

    Attributes: ``mode``; ``current_seq`` (MISSION_CURRENT); ``done`` (landed, or the end's loiter
    held for ``end_circles`` circles); ``landed``; ``events``: ``(t_s, text)``.

    Raises:
        InputError: items MAVLink cannot carry, a command or frame the simulator does not fly, a
            terrain frame without ``terrain_amsl``, a jump to an item that does not exist.
    """

    def __init__(
        self,
        items: Sequence[MissionItem],
        params: Mapping[str, float] | None = None,
        terrain_amsl: Callable[[float, float], float] | None = None,
        *,
        rally: Sequence[MissionItem] = (),
        end_circles: int = 2,
    ) -> None:
        self.params = sim_params(params)
        self.limits = sim_limits(self.params)
        self.terrain_amsl = terrain_amsl
        self.end_circles = end_circles
        self.rally = list(rally)
        self.mode = "AUTO"
        self.events: list[tuple[float, str]] = []
        p = self.params
        self.l1 = L1Controller(
            p["NAVL1_PERIOD"], p["NAVL1_DAMPING"], p["NAVL1_XTRACK_I"], math.radians(p["ROLL_LIMIT_DEG"])
        )
        self.tecs = TECS(p)
        self._roll_limit = math.radians(p["ROLL_LIMIT_DEG"])
        self._level_roll = math.radians(p["LEVEL_ROLL_LIMIT"])
        self._state = None
        self.load(items)

    # ------------------------------------------------------------------ the mission

    def load(self, items: Sequence[MissionItem], *, keep_home: bool = False) -> None:
        """A new mission (an upload): home and the items, from item 1, jump counts cleared.

        ``keep_home``: in flight, as ArduPlane takes an upload then: home stays where it armed and
        the mission goes on at the same item number (restarted from where the aircraft is).

        Raises:
            InputError: as the constructor (the mission flown until then is kept).
        """
        items = list(items)
        if not items:
            raise InputError("the mission is empty")
        validate_items(items)
        first = items[0]
        if (first.lat_deg, first.lon_deg) == (0.0, 0.0) and not keep_home:
            raise InputError("item 0 (home) has no position")
        for it in items[1:]:
            self._check_item(it, len(items))
        if keep_home and self._state is not None:
            self.items = items
            self._jumps = {}
            self._complete = False
            self.done = False
            self.current_seq = min(max(self.current_seq, 1), len(items) - 1) if len(items) > 1 else 0
            if self.mode == "AUTO" and self._flying:
                self._last_target = None
                self._advance(self.current_seq, self._state.t_s)
            return
        if self.terrain_amsl is not None:
            home_alt = _home_altitude(first, self.terrain_amsl, FlownMission([]))
        elif first.frame in ABSOLUTE_FRAMES:
            home_alt = first.alt_m
        else:
            raise InputError("item 0 (home) is given above home: its altitude needs the terrain")
        self.items = items
        self.home = (first.lat_deg, first.lon_deg, float(home_alt))
        self._known_ground = self.home[2]
        self._origin = (first.lat_deg, first.lon_deg)
        phi = math.radians(first.lat_deg)
        w = 1.0 - _E2 * math.sin(phi) ** 2
        self._k_n = math.radians(_A * (1.0 - _E2) / w**1.5)  # metres per degree north (meridian radius)
        self._k_e = math.radians(_A / math.sqrt(w) * math.cos(phi))  # ... east
        self._rally_amsl = rally_points_amsl(self.rally, self.home[2]) if self.rally else []
        self.current_seq = 1 if len(items) > 1 else 0
        self.done = False
        self.landed = False
        self._complete = False
        self._jumps: dict[int, int] = {}
        self._nav: _Nav | None = None
        self._last_target: tuple[float, float, float, float | None] | None = None
        self._cruise = self.params["AIRSPEED_CRUISE"]
        self._eas_dem = self._cruise
        self._min_gs = self.params["MIN_GROUNDSPD"]
        self._flying = False
        self._state: AircraftState | None = None
        self._pending_start = True
        self._ground_t = -1e9
        self._ground = None
        self._ahead_t = -1e9
        self._ahead_m = 0.0
        self._h_target = self.home[2]
        self._demand = AttitudeDemand(0.0, 0.0, 0.0)

    def _check_item(self, it: MissionItem, count: int) -> None:
        cmd = int(it.command)
        if cmd in NO_PATH_EFFECT:
            return
        if cmd not in NAV_COMMANDS and cmd not in DO_COMMANDS:
            raise InputError(f"item {it.seq}: {command_name(cmd)} is not flown by the simulator")
        if cmd in POSITION_COMMANDS or cmd == C.NAV_CONTINUE_AND_CHANGE_ALT:
            if it.frame not in ABSOLUTE_FRAMES | RELATIVE_FRAMES | TERRAIN_FRAMES:
                raise InputError(f"item {it.seq} uses frame {it.frame}, which an autopilot does not fly to")
            if it.frame in TERRAIN_FRAMES and self.terrain_amsl is None and cmd != C.NAV_TAKEOFF:
                raise InputError(f"item {it.seq} is given above terrain (frame {it.frame}): the simulator needs a DEM")
        if cmd == C.NAV_WAYPOINT and it.param3 != 0 and not math.isnan(it.param3):
            raise InputError(
                f"item {it.seq}: NAV_WAYPOINT with a pass-by distance (param 3 = {it.param3:g} m) is not flown by the "
                "simulator"
            )
        if cmd == C.DO_JUMP:
            target = it.param1
            if not (math.isfinite(target) and float(target).is_integer() and 1 <= target < count):
                raise InputError(f"item {it.seq}: DO_JUMP to item {target:g}, which is not in the mission")
        if cmd == C.DO_SET_HOME and it.param1 != 1:
            if (it.lat_deg, it.lon_deg) == (0.0, 0.0):
                raise InputError(f"item {it.seq}: DO_SET_HOME without a position is not flown by the simulator")
            if it.frame in TERRAIN_FRAMES and self.terrain_amsl is None:
                raise InputError(f"item {it.seq} is given above terrain (frame {it.frame}): the simulator needs a DEM")

    # ------------------------------------------------------------------ frames

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) metres from home's position."""
        return (lat_deg - self._origin[0]) * self._k_n, (lon_deg - self._origin[1]) * self._k_e

    def to_geo(self, n_m: float, e_m: float) -> tuple[float, float]:
        return self._origin[0] + n_m / self._k_n, self._origin[1] + e_m / self._k_e

    def _terrain_at(self, n: float, e: float) -> float:
        """The terrain at a local point; off the DEM (NaN), the last height known (home's at first)."""
        lat, lon = self.to_geo(n, e)
        g = float(self.terrain_amsl(lat, lon))
        if math.isfinite(g):
            self._known_ground = g
            return g
        return self._known_ground

    def _altitude(self, it: MissionItem, lat: float, lon: float) -> tuple[float, float | None]:
        """An item's altitude AMSL, and its height above the terrain if it is given so (frame 10/11)."""
        if it.frame in RELATIVE_FRAMES:
            return self.home[2] + it.alt_m, None
        if it.frame in TERRAIN_FRAMES:
            if it.command == C.NAV_TAKEOFF or self.terrain_amsl is None:  # ArduPlane takes it above home there
                return self.home[2] + it.alt_m, None
            n, e = self.to_local(lat, lon)
            return self._terrain_at(n, e) + it.alt_m, it.alt_m
        return it.alt_m, None

    # ------------------------------------------------------------------ commands from the link

    def set_mode(self, mode: str, now_s: float) -> None:
        """Change the flight mode (one of :data:`MODES`, case-insensitive).

        Raises:
            InputError: a mode the simulator does not fly.
        """
        mode = str(mode).upper()
        if mode not in MODES:
            raise InputError(f"mode {mode} is not flown by the simulator (one of {', '.join(MODES)})")
        if mode == self.mode and self._flying:
            return
        self.mode = mode
        self.events.append((now_s, f"mode {mode}"))
        if self._flying:
            self._enter_mode(now_s)
        else:
            self._pending_start = True

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT: go on from item ``seq`` (0 means 1, as ArduPilot takes it).

        Raises:
            InputError: no such item.
        """
        if not 0 <= seq < len(self.items):
            raise InputError(f"item {seq} is not in the mission (0-{len(self.items) - 1})")
        self.current_seq = max(seq, 1) if len(self.items) > 1 else 0
        self._complete = False
        self.done = False
        if self.mode == "AUTO" and self._flying and self._state is not None:
            self._last_target = None  # the next leg starts where the aircraft is
            self._advance(self.current_seq, self._state.t_s)

    def touchdown(self, now_s: float, state: AircraftState) -> None:
        """The flight model's wheels (or belly) meet the ground on a landing: the mission is done."""
        nav = self._nav
        if self.landed:
            return
        self.landed = True
        self.done = True
        if nav is not None and nav.kind == "land":
            pn, pe = self.to_local(state.lat_deg, state.lon_deg)
            tn, te = nav.n - nav.prev_n, nav.e - nav.prev_e
            leg = math.hypot(tn, te) or 1.0
            dn, de = pn - nav.n, pe - nav.e
            along, cross = (dn * tn + de * te) / leg, (tn * de - te * dn) / leg
            self.events.append(
                (now_s, f"item {nav.seq}: touchdown {along:+.1f} m along and {cross:+.1f} m across the landing point")
            )
        else:
            self.events.append((now_s, "touchdown"))

    @property
    def landing(self) -> bool:
        """On a NAV_LAND's approach or flare (ground contact is a touchdown only in the flare: :attr:`flaring`)."""
        nav = self._nav
        return nav is not None and nav.kind == "land" and self.mode == "AUTO"

    @property
    def flaring(self) -> bool:
        nav = self._nav
        return nav is not None and nav.kind == "land" and nav.stage == "flare"

    # ------------------------------------------------------------------ mission sequencing

    def _event(self, now_s: float, text: str) -> None:
        self.events.append((now_s, text))

    def _advance(self, index: int, now_s: float) -> None:
        """Start the first nav command at or after ``index``, running DO commands and jumps on the way;
        past the end, the mission is complete and ArduPlane flies RTL."""
        items = self.items
        i, guard = index, 0
        while 0 < i < len(items):
            guard += 1
            if guard > 4 * len(items) + 64:  # jumps with no nav command between them
                self._event(now_s, f"item {i}: jumps without a navigation command; the mission stops")
                break
            it = items[i]
            cmd = int(it.command)
            if cmd == C.DO_JUMP:
                target, repeats = int(it.param1), int(_num(it.param2))
                done = self._jumps.get(i, 0)
                if repeats < 0 or done < repeats:
                    self._jumps[i] = done + 1
                    times = "for ever" if repeats < 0 else f"{done + 1} of {repeats}"
                    self._event(now_s, f"item {i}: DO_JUMP to item {target} ({times})")
                    i = target
                    continue
                i += 1
                continue
            if cmd in NAV_COMMANDS:
                self.current_seq = i
                self._start(it, now_s)
                return
            self._do(it, now_s)
            i += 1
        self._complete = True
        self._event(now_s, "the mission is complete: RTL")
        self.mode = "RTL"
        keep = self._nav if self._nav is not None and self._nav.kind == "rtl" else None
        if keep is None:
            self._start_rtl(now_s)
        else:
            keep.seq = self.current_seq

    def _do(self, it: MissionItem, now_s: float) -> None:
        cmd = int(it.command)
        s = self._state
        if cmd == C.DO_CHANGE_SPEED:
            kind, speed = it.param1, it.param2
            if speed > 0 and kind in (0, 1):
                if kind == 0:
                    self._eas_dem = speed
                else:
                    self._min_gs = speed
                what = "airspeed" if kind == 0 else "least ground speed"
                self._event(now_s, f"item {it.seq}: DO_CHANGE_SPEED {what} {speed:g} m/s")
        elif cmd == C.DO_SET_HOME:
            if it.param1 == 1 and s is not None:
                self.home = (s.lat_deg, s.lon_deg, s.alt_m)
            else:
                alt, _ = self._altitude(it, it.lat_deg, it.lon_deg)
                self.home = (it.lat_deg, it.lon_deg, alt)
            self._event(now_s, f"item {it.seq}: DO_SET_HOME {self.home[0]:.6f},{self.home[1]:.6f} {self.home[2]:.1f} m")

    def _next_position(self, after: int) -> tuple[float, float] | None:
        """The position of the next nav command after item ``after`` (jumps followed, not counted)."""
        items = self.items
        i, guard, jumps = after + 1, 0, dict(self._jumps)
        while 0 < i < len(items) and guard < 4 * len(items) + 64:
            guard += 1
            it = items[i]
            cmd = int(it.command)
            if cmd == C.DO_JUMP:
                done = jumps.get(i, 0)
                if _num(it.param2) < 0 or done < _num(it.param2):
                    jumps[i] = done + 1
                    i = int(it.param1)
                    continue
            elif cmd in POSITION_COMMANDS:
                if (it.lat_deg, it.lon_deg) == (0.0, 0.0):
                    return None
                return self.to_local(it.lat_deg, it.lon_deg)
            elif cmd in NAV_COMMANDS:
                return None
            i += 1
        return None

    def _prev_point(self) -> tuple[float, float, float, float | None]:
        """Where a new leg starts: the last target, or the aircraft."""
        if self._last_target is not None:
            return self._last_target
        s = self._state
        pn, pe = self.to_local(s.lat_deg, s.lon_deg)
        return pn, pe, s.alt_m, None

    def _start(self, it: MissionItem, now_s: float) -> None:
        """Begin a nav command."""
        s = self._state
        cmd = int(it.command)
        pn, pe = self.to_local(s.lat_deg, s.lon_deg)
        here = (it.lat_deg, it.lon_deg) == (0.0, 0.0)
        lat, lon = (s.lat_deg, s.lon_deg) if here else (it.lat_deg, it.lon_deg)
        prev = self._prev_point()
        if cmd == C.NAV_RETURN_TO_LAUNCH:
            self._start_rtl(now_s, seq=it.seq)
            return
        kinds = {C.NAV_TAKEOFF: "takeoff", C.NAV_WAYPOINT: "wp", C.NAV_LAND: "land"}
        kind = kinds.get(cmd, "continue" if cmd == C.NAV_CONTINUE_AND_CHANGE_ALT else "loiter")
        nav = _Nav(kind, it.seq, cmd)
        nav.param1 = _num(it.param1)
        alt, agl = self._altitude(it, lat, lon)
        if here and it.alt_m == 0.0 and cmd != C.NAV_TAKEOFF:  # "here", and its altitude too
            alt, agl = s.alt_m, None
        nav.prev_n, nav.prev_e, nav.prev_alt, nav.prev_agl = prev
        if kind == "takeoff":
            nav.n, nav.e = pn, pe
            nav.alt = max(alt, self.home[2])
            nav.heading = s.heading_rad
            self.tecs.reset(s.alt_m, s.tas_mps, s.pitch_rad, s.climb_mps)
        elif kind == "continue":
            nav.alt, nav.agl = alt, agl
            if self._nav is not None and self._nav.kind in ("wp", "land", "continue"):
                last = self._nav
                course = math.atan2(last.e - last.prev_e, last.n - last.prev_n)
            else:
                course = math.atan2(s.ve_mps, s.vn_mps)
            nav.course = course
            nav.prev_n, nav.prev_e = pn, pe
            nav.n, nav.e = pn + 100_000.0 * math.cos(course), pe + 100_000.0 * math.sin(course)
            nav.prev_alt, nav.prev_agl = s.alt_m, None
        else:
            nav.n, nav.e = self.to_local(lat, lon)
            nav.alt, nav.agl = alt, agl
        if kind in ("wp", "loiter", "land"):
            above = s.alt_m - self.home[2]
            nav.glide = kind == "land" or above > GLIDE_MIN_HEIGHT_M or nav.alt < s.alt_m
        if kind == "wp":
            if it.param2 >= 1:
                nav.accept, nav.accept_full = float(int(it.param2)), True
            else:
                nxt = self._next_position(it.seq)
                angle = math.pi / 2
                if nxt is not None:
                    a1 = math.atan2(nav.e - nav.prev_e, nav.n - nav.prev_n)
                    a2 = math.atan2(nxt[1] - nav.e, nxt[0] - nav.n)
                    if (
                        math.hypot(nav.e - nav.prev_e, nav.n - nav.prev_n) > 0.1
                        and math.hypot(nxt[1] - nav.e, nxt[0] - nav.n) > 0.1
                    ):
                        angle = abs(wrap_pi(a2 - a1))
                nav.turn_angle = angle
        if kind == "loiter":
            radius = _loiter_radius(it, self.limits, lambda *a: None)
            given = it.param2 if cmd == C.NAV_LOITER_TO_ALT else it.param3
            nav.direction = self._direction(given, self.params["WP_LOITER_RAD"])
            nav.radius = radius
            if cmd == C.NAV_LOITER_TURNS:
                nav.turns = max(math.floor(_num(it.param1)), 0)
            elif cmd == C.NAV_LOITER_TIME:
                nav.seconds = max(_num(it.param1), 0.0)
            nav.xtrack_exit = it.param4 == 1
        if kind == "land":
            nav.stage = "approach"
            if math.hypot(nav.n - nav.prev_n, nav.e - nav.prev_e) < 1.0:  # no approach line: from the aircraft
                nav.prev_n, nav.prev_e, nav.prev_alt = pn, pe, s.alt_m
        self._nav = nav
        self._ahead_t = -1e9
        self.l1.reset()

    @staticmethod
    def _direction(given: float, default: float) -> int:
        if math.isfinite(given) and given < 0:
            return -1
        if math.isfinite(given) and given > 0:
            return 1
        return -1 if default < 0 else 1

    def _start_rtl(self, now_s: float, seq: int | None = None) -> None:
        s = self._state
        p = self.params
        pn, pe = self.to_local(s.lat_deg, s.lon_deg)
        nav = _Nav("rtl", self.current_seq if seq is None else seq, C.NAV_RETURN_TO_LAUNCH)
        to = rally_for(s.lat_deg, s.lon_deg, (self.home[0], self.home[1]), self._rally_amsl, self.limits)
        if to is not None:
            nav.n, nav.e = self.to_local(to[0], to[1])
            nav.alt = to[2]
            self._event(now_s, f"RTL to the rally point at {to[0]:.5f},{to[1]:.5f}")
        else:
            nav.n, nav.e = self.to_local(self.home[0], self.home[1])
            nav.alt = s.alt_m if p["RTL_ALTITUDE"] < 0 else self.home[2] + p["RTL_ALTITUDE"]
        nav.prev_n, nav.prev_e, nav.prev_alt = pn, pe, s.alt_m
        nav.glide = nav.alt < s.alt_m  # descend along the way, climb at once
        rtl_radius = p["RTL_RADIUS"]
        nav.radius = abs(rtl_radius) or abs(p["WP_LOITER_RAD"])
        nav.direction = self._direction(rtl_radius, p["WP_LOITER_RAD"])
        autoland = int(p["RTL_AUTOLAND"])
        start = self._land_start()
        if autoland and start is not None:
            nav.rtl_land = autoland
        self._nav = nav
        self.l1.reset()
        if nav.rtl_land == 2:  # straight to the landing sequence
            self._to_landing(now_s)

    def _land_start(self) -> int | None:
        for it in self.items[1:]:
            if it.command == C.DO_LAND_START:
                return it.seq
        return None

    def _to_landing(self, now_s: float) -> None:
        start = self._land_start()
        self._event(now_s, f"RTL_AUTOLAND: on to the landing sequence at item {start}")
        self.mode = "AUTO"
        self._last_target = None
        self._advance(start, now_s)

    def _enter_mode(self, now_s: float) -> None:
        s = self._state
        mode = self.mode
        if mode == "AUTO":
            if self._complete:  # a finished mission starts again
                self._complete = False
                self._jumps.clear()
                self.current_seq = 1
            self._last_target = None
            self._advance(self.current_seq, now_s)
        elif mode == "RTL":
            self._start_rtl(now_s)
        elif mode in ("LOITER", "CIRCLE", "GUIDED"):
            nav = _Nav("loiter", self.current_seq, C.NAV_LOITER_UNLIM)
            nav.n, nav.e = self.to_local(s.lat_deg, s.lon_deg)
            nav.alt = s.alt_m
            nav.prev_n, nav.prev_e, nav.prev_alt = nav.n, nav.e, nav.alt
            nav.radius = abs(self.params["WP_LOITER_RAD"])
            nav.direction = -1 if self.params["WP_LOITER_RAD"] < 0 else 1
            self._nav = nav
        else:
            self._nav = _Nav("manual", self.current_seq, 0)
        self.l1.reset()

    # ------------------------------------------------------------------ the step

    def update(self, state: AircraftState, dt_s: float) -> AttitudeDemand:
        """Navigate one step (at the navigation rate) and return the attitude demand."""
        now = state.t_s
        self._state = state
        if not self._flying:
            self._flying = True
            self.tecs.reset(state.alt_m, state.tas_mps, state.pitch_rad, state.climb_mps)
        if self._pending_start:
            self._pending_start = False
            self._enter_mode(now)
        if self.landed:
            self._demand = AttitudeDemand(0.0, 0.0, self.tecs.thr_min)
            return self._demand
        pn, pe = self.to_local(state.lat_deg, state.lon_deg)
        vn, ve = state.vn_mps, state.ve_mps
        gs = math.hypot(vn, ve)
        tas = state.tas_mps if state.tas_mps > 1.0 else max(gs, 1.0)
        eas = state.eas_mps if state.eas_mps > 1.0 else tas
        eas2tas = tas / eas
        h = state.alt_m
        self._verify(state, pn, pe, gs, eas2tas, now)
        nav = self._nav
        stage, pitch_min, roll_limit, hagl = NORMAL, -0.5 * math.pi, None, 0.0
        eas_dem = self._eas_dem
        kind = nav.kind
        if kind == "takeoff":
            roll_limit = self._level_roll if h - self.home[2] < self.params["TKOFF_LVL_ALT"] else None
            self.l1.heading(nav.heading, state.heading_rad, gs, roll_limit)
            stage, pitch_min = TAKEOFF, math.radians(nav.param1)
            h_target = nav.alt
        elif kind in ("wp", "continue"):
            self.l1.waypoint(pn, pe, vn, ve, nav.prev_n, nav.prev_e, nav.n, nav.e, dt_s)
            h_target = self._leg_altitude(nav, pn, pe, now)
        elif kind in ("loiter", "rtl"):
            r = self._radius(nav, eas2tas)
            self.l1.loiter(pn, pe, vn, ve, nav.n, nav.e, r, nav.direction)
            # along the way in, then (once on the circle) the loiter's own altitude
            glide = nav.glide and nav.since is None
            h_target = self._leg_altitude(nav, pn, pe, now) if glide else self._target_alt(nav, pn, pe, now)
        elif kind == "land":
            eas_dem = self._land_speed()
            hagl = h - nav.alt
            if nav.stage == "flare":
                course = math.atan2(ve, vn)
                self.l1.heading(nav.course, course, gs, self._level_roll)
                stage = FLARE
                h_target = nav.alt
            else:
                self.l1.waypoint(pn, pe, vn, ve, nav.prev_n, nav.prev_e, nav.n, nav.e, dt_s)
                stage = APPROACH
                h_target = self._leg_altitude(nav, pn, pe, now)
        else:  # a manual mode: wings level, pitch level, trim throttle
            self.l1._roll(0.0, None)
            self._h_target = h
            self._demand = AttitudeDemand(0.0, 0.0, self.tecs.thr_trim)
            return self._demand
        if self._min_gs > 0 and gs < self._min_gs and stage != FLARE:  # MIN_GROUNDSPD / DO_CHANGE_SPEED type 1
            eas_dem = max(eas_dem, eas + self._min_gs - gs)
        self._h_target = h_target
        pitch, thr = self.tecs.update(
            h_target, eas_dem, h, state.climb_mps, tas, eas2tas, state.roll_rad, dt_s, stage, pitch_min, hagl
        )
        self._demand = AttitudeDemand(self.l1.roll_rad, pitch, thr)
        return self._demand

    def _radius(self, nav: _Nav, eas2tas: float) -> float:
        """A loiter's radius as flown: scaled by EAS2TAS^2, as ArduPlane holds it at altitude."""
        return nav.radius * eas2tas * eas2tas

    def _land_speed(self) -> float:
        p = self.params
        v = p["TECS_LAND_ARSPD"]
        return v if v >= 0 else 0.5 * (p["AIRSPEED_MIN"] + self._cruise)

    def _proportion(self, nav: _Nav, pn: float, pe: float) -> float:
        tn, te = nav.n - nav.prev_n, nav.e - nav.prev_e
        leg2 = tn * tn + te * te
        if leg2 < 1.0:
            return 1.0
        return min(max(((pn - nav.prev_n) * tn + (pe - nav.prev_e) * te) / leg2, 0.0), 1.0)

    def _ground_under(self, pn: float, pe: float, now: float) -> float:
        if self._ground is None or now - self._ground_t >= TERRAIN_PERIOD_S or now < self._ground_t:
            self._ground = self._terrain_at(pn, pe)
            self._ground_t = now
        return self._ground

    def _target_alt(self, nav: _Nav, pn: float, pe: float, now: float) -> float:
        """The target's altitude where the aircraft is: AMSL, or the terrain under it plus its height above it."""
        if nav.agl is None:
            return nav.alt
        return self._ground_under(pn, pe, now) + nav.agl + self._lookahead(nav, pn, pe, now)

    def _leg_altitude(self, nav: _Nav, pn: float, pe: float, now: float) -> float:
        """The altitude target along a leg: the line between its ends (ArduPlane's glide slope), or the end's."""
        if not nav.glide:
            return self._target_alt(nav, pn, pe, now)
        f = self._proportion(nav, pn, pe)
        if nav.agl is None:
            return nav.prev_alt + (nav.alt - nav.prev_alt) * f
        prev_agl = nav.prev_agl
        if prev_agl is None:
            prev_agl = nav.prev_alt - self._terrain_at(nav.prev_n, nav.prev_e)
            nav.prev_agl = prev_agl
        agl = prev_agl + (nav.agl - prev_agl) * f
        return self._ground_under(pn, pe, now) + agl + self._lookahead(nav, pn, pe, now)

    def _lookahead(self, nav: _Nav, pn: float, pe: float, now: float) -> float:
        """How much earlier than the terrain under it the aircraft must climb for the terrain ahead
        on the leg (TERRAIN_LOOKAHEAD), at half TECS_CLMB_MAX over the ground speed."""
        reach = self.params["TERRAIN_LOOKAHEAD"]
        if reach <= 0:
            return 0.0
        if now - self._ahead_t < LOOKAHEAD_PERIOD_S and now >= self._ahead_t:
            return self._ahead_m
        self._ahead_t = now
        s = self._state
        gs = max(math.hypot(s.vn_mps, s.ve_mps), 1.0)
        ratio = 0.5 * self.params["TECS_CLMB_MAX"] / gs
        wn, we = nav.n - pn, nav.e - pe
        dist = math.hypot(wn, we)
        span = min(reach, dist)
        here = self._ground_under(pn, pe, now)
        need = 0.0
        if span > 1.0:
            for k in range(1, LOOKAHEAD_SAMPLES + 1):
                d = span * k / LOOKAHEAD_SAMPLES
                ground = self._terrain_at(pn + wn / dist * d, pe + we / dist * d)
                need = max(need, ground - here - d * ratio)
        self._ahead_m = need
        return need

    # ------------------------------------------------------------------ completion

    def _verify(self, s: AircraftState, pn: float, pe: float, gs: float, eas2tas: float, now: float) -> None:
        nav = self._nav
        if nav is None:
            return
        kind = nav.kind
        if kind == "manual":
            return
        if kind == "takeoff":
            if s.alt_m >= nav.alt:
                self._event(now, f"item {nav.seq}: takeoff complete at {s.alt_m - self.home[2]:.0f} m above home")
                self._last_target = (nav.n, nav.e, nav.alt, None)
                self._advance(nav.seq + 1, now)
            return
        if kind == "wp":
            dist = math.hypot(nav.n - pn, nav.e - pe)
            if nav.accept_full:
                accept = nav.accept
            else:
                turn = min(self.params["WP_RADIUS"] * eas2tas * eas2tas, self.l1.l1_distance(gs))
                accept = turn * min(nav.turn_angle / (0.5 * math.pi), 1.0)
            tn, te = nav.n - nav.prev_n, nav.e - nav.prev_e
            past = (tn != 0.0 or te != 0.0) and (pn - nav.n) * tn + (pe - nav.e) * te > 0.0
            if dist <= accept or past:
                how = "passed" if dist > accept else f"reached ({dist:.0f} m)"
                self._event(now, f"item {nav.seq}: NAV_WAYPOINT {how}")
                self._last_target = (nav.n, nav.e, nav.alt, nav.agl)
                self._advance(nav.seq + 1, now)
            return
        if kind == "continue":
            target = self._target_alt(nav, pn, pe, now)
            h = s.alt_m
            mode = int(nav.param1)
            ok = h >= target if mode == 1 else h <= target if mode == 2 else abs(h - target) <= ALT_REACHED_M
            if ok:
                self._event(now, f"item {nav.seq}: NAV_CONTINUE_AND_CHANGE_ALT at {h:.0f} m")
                self._last_target = (pn, pe, h, None)
                self._advance(nav.seq + 1, now)
            return
        if kind == "land":
            if nav.stage == "approach":
                hagl = s.alt_m - nav.alt
                sink = -s.climb_mps
                p = self.params
                late = self._proportion(nav, pn, pe) > 0.5
                if hagl <= p["LAND_FLARE_ALT"] or (late and sink > 0.1 and hagl <= p["LAND_FLARE_SEC"] * sink):
                    nav.stage = "flare"
                    nav.course = math.atan2(s.ve_mps, s.vn_mps)
                    self._event(now, f"item {nav.seq}: flare at {hagl:.1f} m, sinking {sink:.1f} m/s")
            return
        # loiters and the RTL: the way round the centre since the circle was first reached (in a wind
        # too strong to hold the circle, the capture may take over for part of each turn)
        if nav.since is None and self.l1.on_circle:
            nav.since = now
        if nav.since is not None:
            theta = math.atan2(pe - nav.e, pn - nav.n)
            if nav.last_theta is not None:
                nav.sweep += nav.direction * wrap_pi(theta - nav.last_theta)
            nav.last_theta = theta
        circles = nav.sweep / (2.0 * math.pi)
        cmd = nav.cmd
        if kind == "rtl":
            if nav.since is not None and nav.rtl_land == 1:
                self._to_landing(now)
                return
            if nav.since is not None and self.mode == "AUTO" and not self._complete:
                self._event(now, f"item {nav.seq}: NAV_RETURN_TO_LAUNCH home")
                self._advance(nav.seq + 1, now)
                return
            if circles >= self.end_circles and not self.done:
                self.done = True
                self._event(now, f"{self.end_circles} circles over home: the end")
            return
        if cmd == C.NAV_LOITER_UNLIM:
            if circles >= self.end_circles and not self.done and self.mode == "AUTO":
                self.done = True
                self._event(now, f"item {nav.seq}: {self.end_circles} circles of NAV_LOITER_UNLIM: the end")
            return
        finished = False
        if cmd == C.NAV_LOITER_TURNS:
            finished = circles >= nav.turns and nav.since is not None
            heading_needed = _num(self.items[nav.seq].param2) != 0
        elif cmd == C.NAV_LOITER_TIME:
            finished = nav.since is not None and now - nav.since >= nav.seconds
            heading_needed = _num(self.items[nav.seq].param2) != 0
        else:  # LOITER_TO_ALT: at the altitude, then heading for the next waypoint
            if not nav.alt_reached and abs(s.alt_m - self._target_alt(nav, pn, pe, now)) <= ALT_REACHED_M:
                nav.alt_reached = True
            finished = nav.alt_reached and nav.since is not None
            heading_needed = True
        if finished and heading_needed and not self._heading_out(nav, s, pn, pe, eas2tas):
            finished = False
        if finished:
            self._event(now, f"item {nav.seq}: {command_name(cmd)} done at {s.alt_m:.0f} m")
            self._last_target = (pn, pe, s.alt_m, None) if nav.xtrack_exit else (nav.n, nav.e, nav.alt, nav.agl)
            self._advance(nav.seq + 1, now)

    def _heading_out(self, nav: _Nav, s: AircraftState, pn: float, pe: float, eas2tas: float) -> bool:
        """Heading (over the ground) within 10 degrees of the next waypoint, or no waypoint to head for."""
        nxt = self._next_position(nav.seq)
        if nxt is None:
            return True
        if math.hypot(nxt[0] - nav.n, nxt[1] - nav.e) <= self._radius(nav, eas2tas) * 1.05:
            return True  # inside the circle: any heading leads there
        bearing = math.atan2(nxt[1] - pe, nxt[0] - pn)
        return abs(wrap_pi(bearing - math.atan2(s.ve_mps, s.vn_mps))) <= HEADING_OUT_RAD

    # ------------------------------------------------------------------ telemetry

    def target(self) -> NavTarget:
        """Where it is flying to now (NAV_CONTROLLER_OUTPUT's fields, and the target's position)."""
        s = self._state
        nav = self._nav
        if s is None or nav is None:
            lat, lon, alt = self.home
            return NavTarget(self.current_seq, lat, lon, alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        pn, pe = self.to_local(s.lat_deg, s.lon_deg)
        lat, lon = self.to_geo(nav.n, nav.e) if nav.kind != "manual" else (s.lat_deg, s.lon_deg)
        dist = math.hypot(nav.n - pn, nav.e - pe) if nav.kind != "manual" else 0.0
        bearing = math.degrees(math.atan2(nav.e - pe, nav.n - pn)) % 360.0
        eas = s.eas_mps or s.tas_mps
        eas2tas = s.tas_mps / eas if eas > 1.0 else 1.0
        return NavTarget(
            seq=self.current_seq,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=self._h_target,
            wp_dist_m=dist,
            target_bearing_deg=bearing,
            nav_bearing_deg=math.degrees(self.l1.nav_bearing_rad) % 360.0,
            xtrack_m=self.l1.xtrack_m,
            alt_error_m=self._h_target - s.alt_m,
            aspd_error_mps=self.tecs.tas_dem_mps / eas2tas - eas,
            nav_roll_deg=math.degrees(self._demand.roll_rad),
            nav_pitch_deg=math.degrees(self._demand.pitch_rad),
        )
