"""Mission items: the planned path as the MAVLink commands an ArduPlane autopilot flies.

A mission is a list of :class:`MissionItem`, the fields of MAVLink's MISSION_ITEM (the
twelve columns of a QGC WPL 110 file). For ArduPilot, item 0 is the home position.
:func:`build_mission` lays out: home (frame GLOBAL, the ground at the start), NAV_TAKEOFF
to the path's first altitude, NAV_WAYPOINT for each optimised waypoint and the goal, and
an end action.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum


class Frame(IntEnum):
    """MAV_FRAME values used in mission files (and their ``_INT`` twins on the wire)."""

    GLOBAL = 0  # altitude AMSL
    GLOBAL_RELATIVE_ALT = 3  # altitude above home
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10  # altitude above terrain
    GLOBAL_TERRAIN_ALT_INT = 11


class Command(IntEnum):
    """MAV_CMD values mavplan writes."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_FENCE_CIRCLE_EXCLUSION = 5004


#: ``--frame`` names to the frame written in files.
FRAMES = {"amsl": Frame.GLOBAL, "relative": Frame.GLOBAL_RELATIVE_ALT, "terrain": Frame.GLOBAL_TERRAIN_ALT}
END_ACTIONS = ("loiter", "rtl", "land")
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
) -> list[MissionItem]:
    """The mission for a path from start (index 0) to goal (last index).

    Args:
        lat_deg, lon_deg, alt_amsl_m: the path's points, start and goal included.
        home_alt_amsl_m: ground elevation at the start; home is placed there.
        terrain_amsl_m: ``f(lat, lon)`` -> terrain height, needed for ``frame="terrain"``.
        frame: ``"amsl"`` (0), ``"relative"`` (3, above home) or ``"terrain"`` (10).
        end: ``"loiter"`` (unlimited at the goal), ``"rtl"`` or ``"land"`` (at the goal).
        goal_ground_amsl_m: ground at the goal, for ``end="land"``.
    """
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {sorted(FRAMES)}, got {frame!r}")
    if end not in END_ACTIONS:
        raise ValueError(f"end must be one of {END_ACTIONS}, got {end!r}")
    if frame == "terrain" and terrain_amsl_m is None:
        raise ValueError("frame 'terrain' needs terrain heights")
    # what MISSION_ITEM_INT carries: 1e-7 deg (about 1 cm); altitudes to the centimetre
    lat = [round(float(v), 7) for v in lat_deg]
    lon = [round(float(v), 7) for v in lon_deg]
    alt = [round(float(v), 2) for v in alt_amsl_m]
    home_alt_amsl_m = round(float(home_alt_amsl_m), 2)
    f = FRAMES[frame]

    def to_frame(la: float, lo: float, a: float) -> float:
        if frame == "relative":
            return round(a - home_alt_amsl_m, 2)
        if frame == "terrain":
            return round(a - terrain_amsl_m(la, lo), 2)
        return a

    items = [
        MissionItem(
            0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=lat[0], lon_deg=lon[0], alt_m=home_alt_amsl_m, current=1
        )
    ]
    # ArduPlane takes NAV_TAKEOFF's altitude as height above home and does not resolve a
    # terrain-relative one there, so in a terrain-frame mission the takeoff is written above home.
    takeoff_frame, takeoff_alt = (
        (Frame.GLOBAL_RELATIVE_ALT, round(alt[0] - home_alt_amsl_m, 2))
        if frame == "terrain"
        else (f, to_frame(lat[0], lon[0], alt[0]))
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
    for la, lo, a in zip(lat[1:], lon[1:], alt[1:]):
        items.append(
            MissionItem(len(items), f, Command.NAV_WAYPOINT, lat_deg=la, lon_deg=lo, alt_m=to_frame(la, lo, a))
        )

    def at_goal(command: int, alt_amsl: float) -> MissionItem:
        return MissionItem(
            len(items), f, command, lat_deg=lat[-1], lon_deg=lon[-1], alt_m=to_frame(lat[-1], lon[-1], alt_amsl)
        )

    if end == "loiter":  # param3 = 0: loiter radius from the autopilot's WP_LOITER_RAD
        items.append(at_goal(Command.NAV_LOITER_UNLIM, alt[-1]))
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
