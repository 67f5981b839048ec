"""Mission items: the planned path as the MAVLink commands an ArduPlane autopilot flies.

A mission is a list of :class:`MissionItem`, the fields of MAVLink's MISSION_ITEM (the
twelve columns of a QGC WPL 110 file). For ArduPilot, item 0 is the home position.
:func:`build_mission` lays out: home (frame GLOBAL, the ground at the start), NAV_TAKEOFF
(then, where the path starts higher, a NAV_LOITER_TO_ALT climb over home), NAV_WAYPOINT
for each optimised waypoint and the goal, and an end action (a LOITER_UNLIM at the goal
may descend to its own altitude).

:func:`validate_items` is the one validation of mission items: every reader calls it on
what it read, every writer and the MAVLink link on what they are about to write or send.
It holds the items to what MISSION_ITEM_INT can carry and what the fields mean;
:func:`validate_rally` holds a rally list to it and to rally points.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from .errors import InputError
from .fileio import shown
from .geodesy import DEG_DECIMALS, ceil_cm


class Frame(IntEnum):
    """MAV_FRAME values used in mission files (and their ``_INT`` twins on the wire)."""

    GLOBAL = 0  # altitude AMSL
    GLOBAL_RELATIVE_ALT = 3  # altitude above home
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10  # altitude above terrain
    GLOBAL_TERRAIN_ALT_INT = 11


class Command(IntEnum):
    """MAV_CMD values mavplan writes or models (:mod:`mavplan.flight`)."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_CONTINUE_AND_CHANGE_ALT = 30
    NAV_LOITER_TO_ALT = 31
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_LAND_START = 189
    NAV_FENCE_CIRCLE_EXCLUSION = 5004


#: ``--frame`` names to the frame written in files.
FRAMES = {"amsl": Frame.GLOBAL, "relative": Frame.GLOBAL_RELATIVE_ALT, "terrain": Frame.GLOBAL_TERRAIN_ALT}
END_ACTIONS = ("loiter", "rtl", "land", "return")
#: NAV_TAKEOFF's param 1: minimum pitch during the climb-out, degrees (ArduPlane's usual 15).
TAKEOFF_PITCH_DEG = 15.0


@dataclass(frozen=True)
class MissionItem:
    """One row of a mission; ``alt_m`` is in the units and reference of ``frame``."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    current: int = 0
    autocontinue: int = 1

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)


# ----------------------------------------------------------------------------- validation

#: MISSION_COUNT.count is a uint16
MAX_ITEMS = 65535
INT_FIELDS = ("seq", "frame", "command", "current", "autocontinue")
FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "lat_deg", "lon_deg", "alt_m")
#: largest float32: params 1-4 and the altitude travel as float32
FLOAT32_MAX = 3.4028234663852886e38
INT32_MAX = 2**31 - 1
#: commands whose x/y are not latitude/longitude: ArduPilot passes them through MISSION_ITEM_INT
#: unscaled (AP_Mission's MISSION_ITEM conversions); every other command's are degrees, sent * 1e7
RAW_XY_COMMANDS = frozenset({202, 203, 1000, 42703})  # DIGICAM_CONFIGURE/CONTROL, GIMBAL_PITCHYAW, ATTITUDE_TIME


def command_name(command: int) -> str:
    """MAV_CMD name without its prefix (``NAV_WAYPOINT``), or ``command 1234`` for an unknown one."""
    try:
        from pymavlink.dialects.v20 import ardupilotmega  # names only; loaded on first use

        entry = ardupilotmega.enums["MAV_CMD"].get(int(command))
    except (ImportError, ValueError, OverflowError):
        entry = None
    if entry is None or entry.name.endswith("ENUM_END"):
        return f"command {command}"
    return entry.name.removeprefix("MAV_CMD_")


def x_is_degrees(command: int) -> bool:
    """True when a command's x/y are latitude/longitude in degrees (scaled by 1e7 on the wire)."""
    return int(command) not in RAW_XY_COMMANDS


def validate_items(items: Sequence[MissionItem], name: str = "mission") -> None:
    """Refuse, with one line naming the item and field, a mission MAVLink cannot carry as it is.

    * at most :data:`MAX_ITEMS` items, numbered 0..N-1 in order;
    * ``frame``, ``current``, ``autocontinue`` uint8 (``current`` and ``autocontinue`` 0 or 1),
      ``command`` uint16;
    * params 1-4 float32: finite, or NaN (MAVLink's "unset"), never infinite;
    * altitude finite float32; latitude within +-90 and longitude within +-180 degrees, or, for
      the commands whose x/y are raw integers, int32 integers.

    Raises:
        InputError: the first field that does not pass.
    """
    if len(items) > MAX_ITEMS:
        raise InputError(f"{name}: {len(items)} items; a MAVLink mission holds at most {MAX_ITEMS}")
    for index, it in enumerate(items):
        where = f"{name}: item {index}"
        for field_name in INT_FIELDS:
            v = getattr(it, field_name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"{where}: {field_name} must be an integer, got {shown(v)}")
        for field_name in FLOAT_FIELDS:
            v = getattr(it, field_name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{where}: {field_name} must be a number, got {shown(v)}")
        if it.seq != index:
            raise InputError(f"{where} has seq {it.seq}; items must be numbered 0..{len(items) - 1} in order")
        if not 0 <= it.frame <= 255:
            raise InputError(f"{where}: frame {it.frame} is not a MAVLink frame (0-255)")
        if not 0 <= it.command <= 65535:
            raise InputError(f"{where}: command {it.command} is not a MAVLink command (0-65535)")
        for field_name in ("current", "autocontinue"):
            if getattr(it, field_name) not in (0, 1):
                raise InputError(f"{where}: {field_name} must be 0 or 1, got {getattr(it, field_name)}")
        for k, p in enumerate(it.params, start=1):
            if math.isinf(p) or (math.isfinite(p) and abs(p) > FLOAT32_MAX):
                raise InputError(f"{where}: param{k} {p:g} is out of float32 range")
        if not math.isfinite(it.alt_m) or abs(it.alt_m) > FLOAT32_MAX:
            raise InputError(f"{where}: altitude {it.alt_m:g} is not a finite float32")
        if x_is_degrees(it.command):
            if not (math.isfinite(it.lat_deg) and abs(it.lat_deg) <= 90):
                raise InputError(f"{where}: latitude {it.lat_deg:g} is outside -90..90 degrees")
            if not (math.isfinite(it.lon_deg) and abs(it.lon_deg) <= 180):
                raise InputError(f"{where}: longitude {it.lon_deg:g} is outside -180..180 degrees")
        else:
            for label, v in (("param5 (x)", it.lat_deg), ("param6 (y)", it.lon_deg)):
                if not (math.isfinite(v) and float(v).is_integer() and abs(v) <= INT32_MAX):
                    raise InputError(f"{where}: {label} of {command_name(it.command)} must be an int32, got {v:g}")


#: MAV_CMD_NAV_RALLY_POINT, the one command of a rally list (MAV_MISSION_TYPE_RALLY)
RALLY_POINT = 5100
#: the frames a rally point may be given in: AMSL (0, 5) or above home (3, 6)
RALLY_FRAMES = (0, 3, 5, 6)


def validate_rally(rally: Sequence[MissionItem], name: str = "rally points") -> None:
    """Refuse, in one line, a rally list MAVLink cannot carry or that holds anything but rally
    points: :func:`validate_items`, then MAV_CMD_NAV_RALLY_POINT (5100) items in a frame of
    :data:`RALLY_FRAMES`. The one validation of a rally list: the file formats on what they
    read and write, the link on what it sends and reads back.

    Raises:
        InputError: the first item that does not pass.
    """
    validate_items(rally, name)
    for it in rally:
        if it.command != RALLY_POINT:
            raise InputError(
                f"{name}: item {it.seq}: command {it.command} is not a rally point (MAV_CMD_NAV_RALLY_POINT, 5100)"
            )
        if it.frame not in RALLY_FRAMES:
            raise InputError(
                f"{name}: item {it.seq}: frame {it.frame}; a rally point is given AMSL (frame 0) or above home (3)"
            )


def build_mission(
    lat_deg: Sequence[float],
    lon_deg: Sequence[float],
    alt_amsl_m: Sequence[float],
    *,
    home_alt_amsl_m: float,
    terrain_amsl_m: Callable[[float, float], float] | None = None,
    frame: str = "amsl",
    end: str = "loiter",
    goal_ground_amsl_m: float | None = None,
    takeoff_alt_amsl_m: float | None = None,
    goal_loiter_alt_amsl_m: float | None = None,
    turn_at: int | None = None,
    turn_alt_amsl_m: float | None = None,
    loiter_radius_m: Callable[[float], float] | None = None,
) -> list[MissionItem]:
    """The mission for a path from start (index 0) to goal (last index).

    Args:
        lat_deg, lon_deg, alt_amsl_m: the path's points, start and goal included.
        home_alt_amsl_m: ground elevation at the start; home is placed there.
        terrain_amsl_m: ``f(lat, lon)`` -> terrain height, needed for ``frame="terrain"``.
        frame: ``"amsl"`` (0), ``"relative"`` (3, above home) or ``"terrain"`` (10).
        end: ``"loiter"`` (unlimited at the goal), ``"rtl"`` or ``"land"`` (at the goal).
        goal_ground_amsl_m: ground at the goal, for ``end="land"``.
        takeoff_alt_amsl_m: NAV_TAKEOFF's altitude (default: the start's); below the start's,
            a NAV_LOITER_TO_ALT over home climbs on to it before the first leg.
        goal_loiter_alt_amsl_m: the loiter's altitude at the goal (default: the goal's).
        turn_at, turn_alt_amsl_m: a NAV_LOITER_TO_ALT at point ``turn_at`` (after its waypoint)
            to ``turn_alt_amsl_m``: where a way home turns back on a circle (``end="return"``
            passes the goal's index; the last point is then home, loitered over as for "loiter").
        loiter_radius_m: ``f(highest altitude AMSL)`` -> the radius a loiter there is written with,
            0 for WP_LOITER_RAD (where the air and the wind widen the circle the aircraft can hold,
            the file says so); None: 0 everywhere.
    """
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {sorted(FRAMES)}, got {frame!r}")
    if end not in END_ACTIONS:
        raise ValueError(f"end must be one of {END_ACTIONS}, got {end!r}")
    if frame == "terrain" and terrain_amsl_m is None:
        raise ValueError("frame 'terrain' needs terrain heights")
    # what MISSION_ITEM_INT carries: 1e-7 deg (about 1 cm); altitudes to the centimetre
    lat = [round(float(v), DEG_DECIMALS) for v in lat_deg]
    lon = [round(float(v), DEG_DECIMALS) for v in lon_deg]
    alt = [ceil_cm(v) for v in alt_amsl_m]  # rounded up: never below the altitude planned
    # home as ArduPlane (and check) takes it: the lower of item 0 as written and the ground; the
    # altitudes above it are rounded up from that home, so none falls below the one planned
    home_written_m = round(float(home_alt_amsl_m), 2)
    home_m = min(float(home_alt_amsl_m), home_written_m)
    f = FRAMES[frame]

    def to_frame(la: float, lo: float, a: float) -> float:
        if frame == "relative":
            return ceil_cm(a - home_m)
        if frame == "terrain":
            return ceil_cm(a - terrain_amsl_m(la, lo))
        return a

    items = [
        MissionItem(
            0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=lat[0], lon_deg=lon[0], alt_m=home_written_m, current=1
        )
    ]
    takeoff = alt[0] if takeoff_alt_amsl_m is None else min(ceil_cm(takeoff_alt_amsl_m), alt[0])
    # ArduPlane takes NAV_TAKEOFF's altitude as height above home and does not resolve a
    # terrain-relative one there, so in a terrain-frame mission the takeoff is written above home.
    takeoff_frame, takeoff_alt = (
        (Frame.GLOBAL_RELATIVE_ALT, ceil_cm(takeoff - home_m))
        if frame == "terrain"
        else (f, to_frame(lat[0], lon[0], takeoff))
    )
    items.append(
        MissionItem(
            1,
            takeoff_frame,
            Command.NAV_TAKEOFF,
            param1=TAKEOFF_PITCH_DEG,
            lat_deg=lat[0],
            lon_deg=lon[0],
            alt_m=takeoff_alt,
        )
    )

    def radius(*alts: float) -> float:
        return 0.0 if loiter_radius_m is None else float(loiter_radius_m(max(alts)))

    if alt[0] > takeoff:  # climb on over home (param2: its radius, 0 WP_LOITER_RAD), then set off on the first leg
        items.append(
            MissionItem(
                len(items), f, Command.NAV_LOITER_TO_ALT, param2=radius(takeoff, alt[0]), lat_deg=lat[0],
                lon_deg=lon[0], alt_m=to_frame(lat[0], lon[0], alt[0]),
            )
        )  # fmt: skip
    for k, (la, lo, a) in enumerate(zip(lat[1:], lon[1:], alt[1:]), start=1):
        items.append(
            MissionItem(len(items), f, Command.NAV_WAYPOINT, lat_deg=la, lon_deg=lo, alt_m=to_frame(la, lo, a))
        )
        if k == turn_at:  # param2: its radius (0: WP_LOITER_RAD)
            z = ceil_cm(turn_alt_amsl_m)
            items.append(
                MissionItem(
                    len(items),
                    f,
                    Command.NAV_LOITER_TO_ALT,
                    param2=radius(a, z),
                    lat_deg=la,
                    lon_deg=lo,
                    alt_m=to_frame(la, lo, z),
                )  # fmt: skip
            )

    def at_goal(command: int, alt_amsl: float, param3: float = 0.0) -> MissionItem:
        return MissionItem(
            len(items), f, command, param3=param3, lat_deg=lat[-1], lon_deg=lon[-1],
            alt_m=to_frame(lat[-1], lon[-1], alt_amsl),
        )  # fmt: skip

    if end in ("loiter", "return"):  # param3: the loiter radius (0: the autopilot's WP_LOITER_RAD)
        loiter = alt[-1] if goal_loiter_alt_amsl_m is None else ceil_cm(goal_loiter_alt_amsl_m)
        items.append(at_goal(Command.NAV_LOITER_UNLIM, loiter, radius(alt[-1], loiter)))
    elif end == "rtl":
        items.append(MissionItem(len(items), f, Command.NAV_RETURN_TO_LAUNCH))
    else:
        items.append(at_goal(Command.NAV_LAND, alt[-1] if goal_ground_amsl_m is None else goal_ground_amsl_m))
    return items


def fence_items(zones: Sequence) -> list[MissionItem]:
    """The danger zones as exclusion circles (mission type FENCE): param1 = radius in metres."""
    return [
        MissionItem(
            i, Frame.GLOBAL, Command.NAV_FENCE_CIRCLE_EXCLUSION, param1=z.radius_m, lat_deg=z.lat_deg, lon_deg=z.lon_deg
        )
        for i, z in enumerate(zones)
    ]
