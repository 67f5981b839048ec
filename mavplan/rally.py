"""Rally points as ArduPilot keeps them: MAV_CMD_NAV_RALLY_POINT items, whole metres above home.

ArduPilot stores a rally point's altitude as a whole number of metres (int16) above home by
default (``AP_Rally``'s RallyLocation); over MAVLink they are the rally list
(MAV_MISSION_TYPE_RALLY) of MAV_CMD_NAV_RALLY_POINT (5100) items in frame 3/6. A point is
given back AMSL (:func:`rally_points_amsl`) for the failsafe to be judged against the terrain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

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


def choose_rally(to_rally_m: np.ndarray, to_home_m: np.ndarray, rally_limit_km: float, incl_home: bool) -> np.ndarray:
    """Where an RTL from each of ``S`` points goes, as ArduPlane's ``AP_Rally`` chooses: the index
    of the nearest rally point, or -1 for home. ``to_rally_m`` ``(S, R)``: the distances to the
    rally points; ``to_home_m`` ``(S,)``: to home. The nearest rally point is taken if it lies
    within RALLY_LIMIT_KM (0: any distance) and, with RALLY_INCL_HOME, only if nearer than home.
    The one rule of it, for a mission's RTL (:func:`mavplan.flight.resolve_mission`) and the
    failsafe's (:mod:`mavplan.failsafe`)."""
    to_rally_m = np.asarray(to_rally_m, float).reshape(len(to_home_m), -1)
    which = np.full(len(to_home_m), -1, np.int64)
    if to_rally_m.shape[1] == 0:
        return which
    nearest = to_rally_m.argmin(axis=1)
    dn = to_rally_m[np.arange(len(nearest)), nearest]
    use = np.ones(len(nearest), bool)
    if rally_limit_km > 0:
        use &= dn <= rally_limit_km * 1000.0
    if incl_home:
        use &= dn < np.asarray(to_home_m, float)
    which[use] = nearest[use]
    return which
