"""Rally points as ArduPilot keeps them: MAV_CMD_NAV_RALLY_POINT items, whole metres above home.

ArduPilot stores a rally point's altitude as a whole number of metres (int16) above home by
default (``AP_Rally``'s RallyLocation); over MAVLink they are the rally list
(MAV_MISSION_TYPE_RALLY) of MAV_CMD_NAV_RALLY_POINT (5100) items in frame 3/6. A point is
given back AMSL (:func:`rally_points_amsl`) for the failsafe to be judged against the terrain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .errors import InputError
from .mission import RALLY_POINT, Frame, MissionItem, validate_rally

#: the altitude ArduPilot can store (int16 metres)
MAX_ALT_M = 32767


def rally_items(points_amsl: Sequence[tuple[float, float, float]], home_alt_m: float) -> list[MissionItem]:
    """Rally items (frame 3, whole metres above home, rounded up: never lower than asked) of
    points ``(lat, lon, alt AMSL)``."""
    items = []
    for seq, (lat, lon, alt) in enumerate(points_amsl):
        above = math.ceil(alt - home_alt_m - 1e-9)
        if not -MAX_ALT_M <= above <= MAX_ALT_M:
            raise InputError(f"rally point {seq}: {above} m above home does not fit ArduPilot's int16 metres")
        items.append(
            MissionItem(seq, Frame.GLOBAL_RELATIVE_ALT, RALLY_POINT, lat_deg=lat, lon_deg=lon, alt_m=float(above))
        )
    validate_rally(items)
    return items


def rally_points_amsl(items: Sequence[MissionItem], home_alt_m: float) -> list[tuple[float, float, float]]:
    """``(lat, lon, alt AMSL)`` of rally items (frames 0/5 AMSL, 3/6 above home).

    Raises:
        InputError: not a rally list (:func:`~mavplan.mission.validate_rally`).
    """
    validate_rally(items)
    return [(it.lat_deg, it.lon_deg, it.alt_m if it.frame in (0, 5) else home_alt_m + it.alt_m) for it in items]
