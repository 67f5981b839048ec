"""What ArduPlane flies for a mission: its items resolved into flown points, in order.

:func:`resolve_mission` follows a mission from any tool as ArduPlane runs it and returns
the points the aircraft flies to, each with its altitude AMSL and the aircraft's limits in
force there. It is the one reading of mission semantics: :mod:`mavplan.check` judges the
geometry between these points, and the GeoJSON/KML writers draw them.

Modelled (ArduPlane's ``commands_logic.cpp``; radii as AP_Mission stores them):

* home: item 0's position, at the *lower* of item 0's altitude and the DEM's ground there,
  since ArduPlane's home is where it arms: relative (frame 3/6) altitudes, RTL_ALTITUDE and
  the climb-out start from it;
* NAV_TAKEOFF, as the first command flown, climbs over home whatever its lat/lon (later
  in a mission it is not modelled); without one the first leg is checked as a climb-out;
* NAV_WAYPOINT; an acceptance radius in param 2 (whole metres, at most 255) replaces
  WP_RADIUS as where its turn starts;
* loiters: UNLIM on its param-3 radius, TURNS on param 3 (whole metres up to 255, then tens
  of metres up to 2550), TO_ALT on param 2, TIME always on WP_LOITER_RAD; 0 means WP_LOITER_RAD;
* NAV_CONTINUE_AND_CHANGE_ALT: straight on along the previous leg's course until the new
  altitude is reached at the climb or sink gradient (param 1 = 1 or 2 may skip it);
* NAV_RETURN_TO_LAUNCH: back to home at RTL_ALTITUDE, to loiter there on RTL_RADIUS (or
  WP_LOITER_RAD); NAV_LAND. Either ends the mission;
  so does the last item completing (a waypoint, a timed loiter, ...), after which ArduPlane
  switches to RTL: that return is added. Only LOITER_UNLIM holds the aircraft at the end.
  A NAV_LAND more than :data:`LAND_ABOVE_GROUND_M` above the ground is refused (ArduPlane
  would flare there and fall);
* DO_SET_HOME (param 1 = 1: where the aircraft is; else the item's position): later frame-3
  altitudes and RTL use the new home;
* DO_CHANGE_SPEED: a speed above the cruise airspeed widens the turns and flattens the
  climb and sink gradients from the leg where it takes effect; a slower one is not credited
  (airspeeds are equivalent airspeeds, ground speeds are taken as such too: conservative);
* DO_LAND_START: a marker. With RTL_AUTOLAND set, an RTL (explicit or at the end) would
  divert to the landing sequence, which is not followed: refused.

Commands that only work the payload or bookkeeping (:data:`NO_PATH_EFFECT`) are passed over.
A DO_SET_HOME or DO_CHANGE_SPEED after a CONDITION command may run late or never (ArduPilot
holds the DO commands behind it until it is met): refused.
Every other command makes the mission fail with "item N: COMMAND is not modelled": the
check never passes a mission whose path it cannot follow.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pyproj import Geod

from .errors import InputError
from .mission import Command, MissionItem, command_name, validate_items
from .rally import choose_rally, rally_points_amsl
from .vehicle import VehicleLimits

GEOD = Geod(ellps="WGS84")
#: the clearance above terrain a plan keeps and a check asks for unless told, metres
DEFAULT_CLEARANCE_M = 50.0

C = Command
LOITERS = frozenset({C.NAV_LOITER_UNLIM, C.NAV_LOITER_TURNS, C.NAV_LOITER_TIME, C.NAV_LOITER_TO_ALT})
#: commands flown to a position
NAV_POSITION = frozenset({C.NAV_WAYPOINT, C.NAV_LAND, C.NAV_TAKEOFF, *LOITERS})
#: commands whose altitude is where the aircraft flies (not RTL's, whose altitude is a parameter)
ALTITUDE_COMMANDS = NAV_POSITION | {C.NAV_CONTINUE_AND_CHANGE_ALT}
#: commands with no effect on the path, altitude, home or speed: conditions, camera, gimbal,
#: servos and relays, ROI, fence enable, resume distance, jump tags
NO_PATH_EFFECT = frozenset(
    {112, 113, 114, 115, 181, 182, 183, 184, 195, 196, 197, 200, 201, 202, 203, 205, 206, 207, 211, 214, 215}
    | {600, 1000, 2000, 2001, 2500, 2501}
)
#: CONDITION_DELAY, _CHANGE_ALT, _DISTANCE, _YAW: ArduPilot runs the DO commands after one
#: only once it is met, and drops them if the next waypoint comes first
CONDITIONS = frozenset({112, 113, 114, 115})
#: commands that are not nav commands (ArduPilot's "do" and "condition" commands run between them)
DO_COMMANDS = frozenset({C.DO_CHANGE_SPEED, C.DO_SET_HOME, C.DO_LAND_START, C.DO_JUMP}) | NO_PATH_EFFECT
#: frames a position may be given in: GLOBAL (2 = MISSION, read as GLOBAL as ArduPilot does),
#: above home, above terrain, and their _INT twins
ABSOLUTE_FRAMES = frozenset({0, 2, 5})
RELATIVE_FRAMES = frozenset({3, 6})
TERRAIN_FRAMES = frozenset({10, 11})
POSITION_FRAMES = ABSOLUTE_FRAMES | RELATIVE_FRAMES | TERRAIN_FRAMES
#: item 0 and the DEM may disagree this much about home's altitude before it is noted, metres
HOME_DISAGREEMENT_M = 10.0
#: a NAV_LAND higher than this above the DEM's ground lands in the air (beyond a DEM's error)
LAND_ABOVE_GROUND_M = 15.0


@dataclass
class FlownPoint:
    """A point the aircraft flies to: mission item ``seq``, its position AMSL, and what it does there."""

    seq: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    #: "home", "takeoff", "wp", "loiter", "continue", "rtl" or "landing"
    kind: str
    #: loiter radius (0: none)
    radius_m: float
    #: the aircraft's limits on the leg to this point and in its turn
    limits: VehicleLimits
    #: where the autopilot starts the turn here: WP_RADIUS (scaled by the turn angle), or an
    #: item's own acceptance radius, used in full (``accept_given``)
    accept_m: float
    accept_given: bool = False


@dataclass
class FlownMission:
    """The flown points (home first), and what the resolution could not model."""

    points: list[FlownPoint]
    #: "item N: COMMAND is not modelled" and the like: the mission must fail
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def resolve_mission(
    items: Sequence[MissionItem],
    terrain_amsl: Callable[[float, float], float] | None,
    limits: VehicleLimits,
    rally: Sequence[MissionItem] = (),
) -> FlownMission:
    """Follow a mission as ArduPlane flies it (see the module docstring).

    ``rally``: the vehicle's rally points (:mod:`mavplan.rally`); an RTL goes to the nearest
    within RALLY_LIMIT_KM (with RALLY_INCL_HOME, only if nearer than home) at its altitude.

    ``terrain_amsl(lat, lon)`` gives the terrain (for frame-10 altitudes and the ground at
    home); without it (None) home is item 0 as written and frame-10 items are refused.
    Ends at RTL, NAV_LAND or the last item; what follows an RTL or a landing is noted, not
    flown.

    Raises:
        InputError: items MAVLink cannot carry (:func:`~mavplan.mission.validate_items`), a
            position in a frame an autopilot does not fly to, a home without position.
    """
    if not items:
        raise InputError("the mission is empty")
    validate_items(items)
    first = items[0]
    if (first.lat_deg, first.lon_deg) == (0.0, 0.0):
        raise InputError("item 0 (home) has no position")
    out = FlownMission([])
    terrain_known = terrain_amsl is not None
    if terrain_known:
        home = (first.lat_deg, first.lon_deg, _home_altitude(first, terrain_amsl, out))
    else:
        terrain_amsl = _no_terrain
        home = (first.lat_deg, first.lon_deg, first.alt_m if first.frame in ABSOLUTE_FRAMES else _no_terrain(0, 0))
    limits = limits.at_home(home[2])  # the air at home (where it arms), whatever DO_SET_HOME does later
    rally_amsl = rally_points_amsl(rally, home[2])  # (above the home it arms at)
    out.points.append(FlownPoint(0, *home, "home", 0.0, limits, limits.wp_radius_m))
    now = limits  # the limits in force: a DO_CHANGE_SPEED changes them from the next leg on
    has_land_start = any(it.command == C.DO_LAND_START for it in items)

    def altitude(it: MissionItem, lat: float, lon: float) -> float:
        if it.frame not in POSITION_FRAMES:
            raise InputError(f"item {it.seq} uses frame {it.frame}, which an autopilot does not fly to")
        if it.frame in RELATIVE_FRAMES:
            return it.alt_m + home[2]
        if it.frame in TERRAIN_FRAMES:
            return it.alt_m + terrain_amsl(lat, lon)
        return it.alt_m

    def not_modelled(it: MissionItem, why: str = "") -> None:
        out.problems.append(f"item {it.seq}: {command_name(it.command)} is not modelled{why}")

    def return_home(it: MissionItem) -> None:
        if limits.rtl_autoland and has_land_start:
            not_modelled(
                it, f": with RTL_AUTOLAND {limits.rtl_autoland:g} its RTL diverts to the DO_LAND_START sequence"
            )
        last = out.points[-1]
        alt = last.alt_m if limits.rtl_at_current_altitude else home[2] + limits.rtl_altitude_m
        circle = limits.rtl_radius_m or limits.loiter_radius_m  # RTL_RADIUS, else WP_LOITER_RAD
        to = rally_for(last.lat_deg, last.lon_deg, (home[0], home[1]), rally_amsl, limits)
        if to is not None:  # ArduPlane's RTL flies to the rally point, at its altitude
            out.points.append(FlownPoint(it.seq, to[0], to[1], to[2], "rtl", circle, now, now.wp_radius_m))
            out.notes.append(f"the RTL (item {it.seq}) goes to the rally point at {to[0]:.5f},{to[1]:.5f}")
            return
        out.points.append(FlownPoint(it.seq, home[0], home[1], alt, "rtl", circle, now, now.wp_radius_m))

    ended = False
    waiting = None  # a CONDITION command since the last nav command: the DO commands after it may run late, or never
    for k, it in enumerate(items[1:], start=1):
        last = out.points[-1]
        cmd = int(it.command)
        if cmd in CONDITIONS:
            waiting = it
            continue
        if cmd in NO_PATH_EFFECT or cmd == C.DO_LAND_START:
            continue
        if waiting is not None and cmd in (C.DO_CHANGE_SPEED, C.DO_SET_HOME):
            not_modelled(it, f" after {command_name(waiting.command)} (item {waiting.seq}): it may run late, or never")
            continue
        if cmd not in DO_COMMANDS:
            waiting = None  # a nav command: the next DO commands start with it
        if cmd == C.DO_CHANGE_SPEED:
            now = _changed_speed(it, now, limits, not_modelled)
            continue
        if cmd == C.DO_SET_HOME:
            if it.param1 == 1:
                home = (last.lat_deg, last.lon_deg, last.alt_m)
            elif (it.lat_deg, it.lon_deg) == (0.0, 0.0):
                not_modelled(it, " without a position (ArduPilot ignores or misreads it)")
            else:
                home = (it.lat_deg, it.lon_deg, altitude(it, it.lat_deg, it.lon_deg))
            continue
        if cmd == C.NAV_RETURN_TO_LAUNCH:
            return_home(it)
            _note_rest(out, items, k)
            ended = True
            break
        if cmd == C.NAV_CONTINUE_AND_CHANGE_ALT:
            point = _continue(it, out.points, altitude(it, last.lat_deg, last.lon_deg), now)
            if point is None:
                not_modelled(it, " without a previous leg to continue along")
            elif point is not last:
                out.points.append(point)
            continue
        if cmd not in NAV_POSITION:
            not_modelled(it, " (the check does not follow jumps)" if cmd == C.DO_JUMP else "")
            continue
        if cmd == C.NAV_TAKEOFF:
            if len(out.points) > 1:  # in the air, ArduPlane climbs on its heading: not followed
                not_modelled(it, " after the mission has begun")
                continue
            lat, lon = home[0], home[1]
        elif (it.lat_deg, it.lon_deg) == (0.0, 0.0):  # "here": the previous position
            lat, lon = last.lat_deg, last.lon_deg
        else:
            lat, lon = it.lat_deg, it.lon_deg
        kind = {C.NAV_TAKEOFF: "takeoff", C.NAV_LAND: "landing"}.get(cmd, "loiter" if cmd in LOITERS else "wp")
        radius = _loiter_radius(it, limits, not_modelled) if cmd in LOITERS else 0.0
        accept, given = now.wp_radius_m, False
        if cmd == C.NAV_WAYPOINT:
            if it.param3 != 0 and not math.isnan(it.param3):
                not_modelled(it, f" with a pass-by distance (param 3 = {it.param3:g} m)")
            if it.param2 >= 256:
                not_modelled(it, f" with a {it.param2:g} m acceptance radius (ArduPilot keeps it in one byte)")
            elif it.param2 >= 1:
                accept, given = float(int(it.param2)), True
        alt = altitude(it, lat, lon)
        if cmd == C.NAV_LAND and terrain_known and alt - terrain_amsl(lat, lon) > LAND_ABOVE_GROUND_M:
            # ArduPlane flares and cuts the motor at the landing altitude: above the ground, it falls
            not_modelled(it, f" {alt - terrain_amsl(lat, lon):.0f} m above the ground")
        out.points.append(FlownPoint(it.seq, lat, lon, alt, kind, radius, now, accept, given))
        if cmd == C.NAV_LAND:
            _note_rest(out, items, k)
            ended = True
            break
    last_nav = next((it for it in reversed(items[1:]) if it.command in NAV_POSITION), None)
    if not ended and not (last_nav is not None and last_nav.command == C.NAV_LOITER_UNLIM):
        # the last item completes (a waypoint, a timed loiter, ...) and ArduPlane flies home
        out.notes.append(f"the mission ends after item {items[-1].seq}: ArduPlane then returns home (RTL)")
        return_home(items[-1])
    return out


def rally_for(lat_deg: float, lon_deg: float, home, rally_amsl, limits: VehicleLimits):
    """The rally point ``(lat, lon, alt)`` an RTL from here goes to (:func:`mavplan.rally.choose_rally`,
    by geodesic distance); None: home."""
    if not rally_amsl:
        return None
    lats, lons = [p[0] for p in rally_amsl], [p[1] for p in rally_amsl]
    _, _, d = GEOD.inv([lon_deg] * len(lats), [lat_deg] * len(lats), lons, lats)
    to_home = GEOD.inv(lon_deg, lat_deg, home[1], home[0])[2]
    k = int(choose_rally([d], [to_home], limits.rally_limit_km, bool(limits.rally_incl_home))[0])
    return None if k < 0 else rally_amsl[k]


def _no_terrain(lat_deg: float, lon_deg: float) -> float:
    raise InputError("this mission's altitudes need the terrain (frame 10, or a home given above home)")


def _home_altitude(first: MissionItem, terrain_amsl, out: FlownMission) -> float:
    """Home's altitude AMSL: the lower of item 0's and the DEM's ground there.

    ArduPlane takes home where it arms, on the ground, not from item 0: the climb-out starts
    there, and altitudes above home and RTL_ALTITUDE are measured from it. A home written
    above home (frame 3, some tools) is the ground itself.
    """
    ground = terrain_amsl(first.lat_deg, first.lon_deg)
    if first.frame not in ABSOLUTE_FRAMES:
        return ground
    if abs(first.alt_m - ground) > HOME_DISAGREEMENT_M:
        out.notes.append(
            f"item 0 puts home at {first.alt_m:.1f} m AMSL, the DEM's ground there is {ground:.1f} m: home is taken "
            f"at the lower, {min(first.alt_m, ground):.1f} m"
        )
    return min(first.alt_m, ground)


def _loiter_radius(it: MissionItem, limits: VehicleLimits, not_modelled) -> float:
    """The radius ArduPlane flies a loiter on (as AP_Mission stores it); WP_LOITER_RAD for 0."""
    if it.command == C.NAV_LOITER_TIME:
        return limits.loiter_radius_m  # param 3 only gives the direction
    given = it.param2 if it.command == C.NAV_LOITER_TO_ALT else it.param3
    r = abs(given) if math.isfinite(given) else 0.0
    if it.command == C.NAV_LOITER_TURNS and r > 255:
        r = min(int(r * 0.1), 255) * 10.0  # tens of metres in one byte
    elif r > 65535:
        not_modelled(it, f" with a {r:g} m radius (ArduPlane stores at most 65535 m)")
        return limits.loiter_radius_m
    r = float(int(r))  # whole metres; ArduPlane's update_loiter takes 1 m or less for "the default"
    return r if r > 1 else limits.loiter_radius_m


def _changed_speed(it: MissionItem, now: VehicleLimits, base: VehicleLimits, not_modelled) -> VehicleLimits:
    """The limits after a DO_CHANGE_SPEED: param1 0 airspeed / 1 ground speed, param2 m/s (<= 0: no change)."""
    kind, speed = it.param1, it.param2
    if kind not in (0, 1, 2, 3) or math.isnan(speed):
        not_modelled(it, f" with speed type {kind:g}")
        return now
    if kind in (2, 3) or speed <= 0:  # climb/descent speed types: ArduPlane ignores them
        return now
    fastest = max(speed, base.airspeed_mps)  # a slower speed is not credited: turns stay as wide
    try:
        return now.updated(airspeed_mps=max(fastest, now.airspeed_mps) if kind == 1 else fastest)
    except InputError:
        not_modelled(it, f" at {speed:g} m/s")
        return now


def _continue(it: MissionItem, points: list[FlownPoint], target_m: float, limits: VehicleLimits):
    """Where NAV_CONTINUE_AND_CHANGE_ALT reaches its altitude: along the previous leg's course, at the gradient."""
    last = points[-1]
    dz = target_m - last.alt_m
    if (it.param1 == 1 and dz <= 0) or (it.param1 == 2 and dz >= 0) or dz == 0:
        return last  # already there: the command completes at once
    if len(points) < 2:
        return None
    prev = points[-2]
    course, _, run = GEOD.inv(prev.lon_deg, prev.lat_deg, last.lon_deg, last.lat_deg)
    if run < 1.0:
        return None
    # at the true airspeed of the higher end, over the ground along the course (east, north)
    unit = (math.sin(math.radians(course)), math.cos(math.radians(course)))
    h = max(last.alt_m, target_m)
    gradient = limits.climb_gradient_at(h, unit) if dz > 0 else limits.sink_gradient_at(h, unit)
    lon, lat, _ = GEOD.fwd(last.lon_deg, last.lat_deg, course, abs(dz) / gradient)
    return FlownPoint(it.seq, float(lat), float(lon), target_m, "continue", 0.0, limits, limits.wp_radius_m)


def _note_rest(out: FlownMission, items: Sequence[MissionItem], k: int) -> None:
    if k + 1 < len(items):
        out.notes.append(
            f"items {items[k + 1].seq}-{items[-1].seq} come after the {command_name(items[k].command)} and are not "
            "flown in sequence; they are not checked"
        )
