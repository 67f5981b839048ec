"""What ArduPlane flies for a mission: its items resolved into flown points, in order.

:func:`resolve_mission` follows a mission from any tool as ArduPlane runs it and returns
the points the aircraft flies to, each with its altitude AMSL and the aircraft's limits in
force there. It is the one reading of mission semantics: :mod:`mavplan.check` judges the
geometry between these points, and the GeoJSON/KML writers draw them.

Modelled commands (ArduPlane's behaviour, from its ``commands_logic.cpp``):

* NAV_TAKEOFF climbs over home, whatever its lat/lon;
* NAV_WAYPOINT, with its acceptance radius (param 2) replacing WP_RADIUS in its turn;
* the loiters (UNLIM, TURNS, TIME, TO_ALT) on their radius (param 3; param 2 for TO_ALT);
* NAV_CONTINUE_AND_CHANGE_ALT: straight on along the previous leg's course until the new
  altitude is reached at the climb or sink gradient (param 1 = 1 or 2 may skip it);
* NAV_RETURN_TO_LAUNCH: back to home at RTL_ALTITUDE (the end); NAV_LAND (the end);
* DO_SET_HOME (param 1 = 1: where the aircraft is; else the item's position): later frame-3
  altitudes and RTL use the new home;
* DO_CHANGE_SPEED: a speed above the cruise airspeed widens the turns and flattens the
  climb and sink gradients from the leg where it takes effect; a slower one is not credited;
* DO_LAND_START: a marker; with RTL_AUTOLAND set, an RTL would divert to it (refused).

Commands that only work the payload or bookkeeping (:data:`NO_PATH_EFFECT`) are passed over.
Every other command makes the mission fail with "item N: COMMAND is not modelled": the
check never passes a mission whose path it cannot follow.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pyproj import Geod

from .errors import InputError
from .mission import MissionItem, command_name, validate_items
from .vehicle import VehicleLimits

GEOD = Geod(ellps="WGS84")

NAV_WAYPOINT, LOITER_UNLIM, LOITER_TURNS, LOITER_TIME = 16, 17, 18, 19
RTL, LAND, TAKEOFF, CONTINUE_AND_CHANGE_ALT, LOITER_TO_ALT = 20, 21, 22, 30, 31
DO_CHANGE_SPEED, DO_SET_HOME, DO_LAND_START = 178, 179, 189
LOITERS = frozenset({LOITER_UNLIM, LOITER_TURNS, LOITER_TIME, LOITER_TO_ALT})
#: commands flown to a position
NAV_POSITION = frozenset({NAV_WAYPOINT, LAND, TAKEOFF, *LOITERS})
#: commands with no effect on the path, altitude, home or speed: conditions, camera, gimbal,
#: servos and relays, ROI, fence enable, resume distance, jump tags
NO_PATH_EFFECT = frozenset(
    {112, 113, 114, 115, 181, 182, 183, 184, 195, 196, 197, 200, 201, 202, 203, 205, 206, 207, 211, 214, 215}
    | {600, 1000, 2000, 2001, 2500, 2501}
)
#: frames a position may be given in: GLOBAL (2 = MISSION, read as GLOBAL as ArduPilot does),
#: above home, above terrain, and their _INT twins
POSITION_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})
RELATIVE_FRAMES = frozenset({3, 6})
#: ArduPlane keeps a loiter radius in a uint16 (AP_Mission)
MAX_LOITER_RADIUS_M = 65535.0
TERRAIN_FRAMES = frozenset({10, 11})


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
    #: the radius at which the autopilot starts the turn here (WP_RADIUS, or the item's param 2)
    accept_m: float


@dataclass
class FlownMission:
    """The flown points (home first), and what the resolution could not model."""

    points: list[FlownPoint]
    #: "item N: COMMAND is not modelled" and the like: the mission must fail
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def resolve_mission(
    items: Sequence[MissionItem], terrain_amsl: Callable[[float, float], float], limits: VehicleLimits
) -> FlownMission:
    """Follow a mission as ArduPlane flies it (see the module docstring).

    ``terrain_amsl(lat, lon)`` gives the terrain for frame-10 altitudes (and a home written
    above home). Stops at RTL or NAV_LAND; what follows is noted, not flown.

    Raises:
        InputError: items MAVLink cannot carry (:func:`~mavplan.mission.validate_items`), a
            position in a frame an autopilot does not fly to, a home without position.
    """
    if not items:
        raise InputError("the mission is empty")
    validate_items(items)
    home_item = items[0]
    if (home_item.lat_deg, home_item.lon_deg) == (0.0, 0.0):
        raise InputError("item 0 (home) has no position")
    # home's altitude is item 0's when absolute; a home written "0 m above home" (some tools)
    # is taken to be on the ground the DEM gives there
    home_alt = home_item.alt_m if home_item.frame in (0, 2, 5) else terrain_amsl(home_item.lat_deg, home_item.lon_deg)
    home = (home_item.lat_deg, home_item.lon_deg, home_alt)
    out = FlownMission([FlownPoint(0, *home, "home", 0.0, limits, limits.wp_radius_m)])
    now = limits  # the limits in force: a DO_CHANGE_SPEED changes them from the next leg on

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

    for k, it in enumerate(items[1:], start=1):
        last = out.points[-1]
        cmd = int(it.command)
        if cmd in NO_PATH_EFFECT:
            continue
        if cmd == DO_CHANGE_SPEED:
            now = _changed_speed(it, now, limits, not_modelled)
            continue
        if cmd == DO_SET_HOME:
            if it.param1 == 1:
                home = (last.lat_deg, last.lon_deg, last.alt_m)
            elif (it.lat_deg, it.lon_deg) == (0.0, 0.0):
                not_modelled(it, " without a position (ArduPilot ignores or misreads it)")
            else:
                home = (it.lat_deg, it.lon_deg, altitude(it, it.lat_deg, it.lon_deg))
            continue
        if cmd == DO_LAND_START:
            if limits.rtl_autoland and any(i.command == RTL for i in items):
                not_modelled(it, f": with RTL_AUTOLAND {limits.rtl_autoland:g} the RTL would divert to it")
            continue
        if cmd == RTL:
            alt = last.alt_m if limits.rtl_altitude_m < 0 else home[2] + limits.rtl_altitude_m
            out.points.append(
                FlownPoint(it.seq, home[0], home[1], alt, "rtl", limits.loiter_radius_m, now, now.wp_radius_m)
            )
            _note_rest(out, items, k)
            break
        if cmd == CONTINUE_AND_CHANGE_ALT:
            point = _continue(it, out.points, altitude(it, last.lat_deg, last.lon_deg), now)
            if point is None:
                not_modelled(it, " without a previous leg to continue along")
            elif point is not last:
                out.points.append(point)
            continue
        if cmd not in NAV_POSITION:
            not_modelled(it, " (the check does not follow jumps)" if cmd == 177 else "")
            continue
        if cmd == TAKEOFF:
            lat, lon = home[0], home[1]
        elif (it.lat_deg, it.lon_deg) == (0.0, 0.0):  # "here": the previous position
            lat, lon = last.lat_deg, last.lon_deg
        else:
            lat, lon = it.lat_deg, it.lon_deg
        kind = {TAKEOFF: "takeoff", LAND: "landing"}.get(cmd, "loiter" if cmd in LOITERS else "wp")
        radius = 0.0
        if cmd in LOITERS:  # LOITER_TO_ALT keeps its radius in param 2, the others in param 3
            given = it.param2 if cmd == LOITER_TO_ALT else it.param3
            radius = abs(given) if math.isfinite(given) and given != 0 else limits.loiter_radius_m
            if radius > MAX_LOITER_RADIUS_M:
                not_modelled(it, f" with a {radius:g} m radius (ArduPlane stores at most {MAX_LOITER_RADIUS_M:g} m)")
                radius = limits.loiter_radius_m
        accept = now.wp_radius_m
        if cmd == NAV_WAYPOINT:
            if it.param3 != 0 and not math.isnan(it.param3):
                not_modelled(it, f" with a pass-by distance (param 3 = {it.param3:g} m)")
            if it.param2 > 0:
                accept = it.param2
        out.points.append(FlownPoint(it.seq, lat, lon, altitude(it, lat, lon), kind, radius, now, accept))
        if cmd == LAND:
            _note_rest(out, items, k)
            break
    return out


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
    gradient = limits.climb_gradient if dz > 0 else limits.sink_gradient
    lon, lat, _ = GEOD.fwd(last.lon_deg, last.lat_deg, course, abs(dz) / gradient)
    return FlownPoint(it.seq, float(lat), float(lon), target_m, "continue", 0.0, limits, limits.wp_radius_m)


def _note_rest(out: FlownMission, items: Sequence[MissionItem], k: int) -> None:
    if k + 1 < len(items):
        out.notes.append(
            f"items {items[k + 1].seq}-{items[-1].seq} come after the {command_name(items[k].command)} and are not "
            "flown in sequence; they are not checked"
        )
