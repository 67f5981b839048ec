"""QGroundControl's ``.plan`` (JSON): mission, geofence and rally points in one file.

Written as QGroundControl's file-format documentation describes it: ``fileType`` "Plan",
``version`` 1; a ``mission`` of version 2 for ArduPilot (``firmwareType`` 3) fixed-wing
(``vehicleType`` 1) with ``cruiseSpeed``, ``plannedHomePosition`` ``[lat, lon, AMSL]`` and
``SimpleItem`` entries; ``geoFence`` version 2 with each danger zone as an exclusion circle;
``rallyPoints`` version 2. Item 0 of a mission (home) is the planned home position.

An unset param (NaN, MAVLink's "unset") is ``null`` in the file, as QGroundControl writes
it; the JSON never holds a bare ``NaN``. Reading is strict: integers where QGC writes
integers, numbers or ``null`` in params 1-4, numbers in params 5-7.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import as_integer, as_number, load_json, read_text, shown
from ..mission import Frame, MissionItem, validate_items
from ..vehicle import VehicleLimits

#: MAV_FRAME -> QGroundControl AltitudeMode (1 relative, 2 absolute, 4 terrain frame)
ALTITUDE_MODES = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}
FIRMWARE_ARDUPILOT, VEHICLE_FIXED_WING = 3, 1


def _null(v: float):
    return None if math.isnan(v) else v


def plan_document(
    items: Sequence[MissionItem], zones: Sequence = (), cruise_speed_mps: float = VehicleLimits.airspeed_mps
) -> dict:
    """The .plan JSON object of a mission (item 0 = home) and its danger zones."""
    if not items:
        raise InputError("an empty mission cannot be written as a .plan")
    validate_items(items)
    home, rest = items[0], items[1:]
    simple = []
    for n, it in enumerate(rest, start=1):
        entry = {
            "type": "SimpleItem",
            "autoContinue": bool(it.autocontinue),
            "command": int(it.command),
            "doJumpId": n,
            "frame": int(it.frame),
            "params": [*(_null(p) for p in it.params), it.lat_deg, it.lon_deg, it.alt_m],
        }
        if int(it.frame) in ALTITUDE_MODES:
            entry.update(
                {"Altitude": it.alt_m, "AltitudeMode": ALTITUDE_MODES[int(it.frame)], "AMSLAltAboveTerrain": None}
            )
        simple.append(entry)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "mavplan",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_ARDUPILOT,
            "vehicleType": VEHICLE_FIXED_WING,
            # whole m/s: Mission Planner reads both as integers and refuses 22.0
            "cruiseSpeed": round(cruise_speed_mps),
            "hoverSpeed": 5,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "items": simple,
        },
        "geoFence": {
            "version": 2,
            "polygons": [],
            "circles": [
                {"version": 1, "inclusion": False, "circle": {"center": [z.lat_deg, z.lon_deg], "radius": z.radius_m}}
                for z in zones
            ],
        },
        "rallyPoints": {"version": 2, "points": []},
    }


def plan_text(
    items: Sequence[MissionItem], zones: Sequence = (), cruise_speed_mps: float = VehicleLimits.airspeed_mps
) -> str:
    """The text of a .plan file (strict JSON: no NaN or Infinity)."""
    return json.dumps(plan_document(items, zones, cruise_speed_mps), indent=4, allow_nan=False) + "\n"


def parse_plan(doc, name: str = "plan") -> list[MissionItem]:
    """The mission of a .plan object: home as item 0, then its SimpleItems."""
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or not isinstance(doc.get("mission"), dict):
        raise InputError(f"{name}: not a QGroundControl plan (fileType 'Plan' with a mission)")
    mission = doc["mission"]
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3):
        raise InputError(f"{name}: mission.plannedHomePosition must be [lat, lon, alt]")
    lat, lon, alt = (as_number(v, f"{name}: plannedHomePosition[{i}]") for i, v in enumerate(home))
    items = [MissionItem(0, Frame.GLOBAL, 16, lat_deg=lat, lon_deg=lon, alt_m=alt, current=1)]
    entries = mission.get("items", [])
    if not isinstance(entries, list):
        raise InputError(f"{name}: mission.items must be a list")
    for n, entry in enumerate(entries, start=1):
        where = f"{name}: item {n}"
        if not isinstance(entry, dict) or entry.get("type") != "SimpleItem":
            raise InputError(f"{where} is not a SimpleItem (complex items such as surveys are not read)")
        params = entry.get("params")
        if not (isinstance(params, list) and len(params) == 7):
            raise InputError(f"{where} needs 7 params")
        for key in ("frame", "command"):
            if key not in entry:
                raise InputError(f"{where} has no {key}")
        frame = as_integer(entry["frame"], f"{where}: frame", 0, 255, InputError)
        command = as_integer(entry["command"], f"{where}: command", 0, 65535, InputError)
        auto = entry.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise InputError(f"{where}: autoContinue must be true or false, got {shown(auto)}")
        p = [math.nan if v is None else as_number(v, f"{where}: param{k}") for k, v in enumerate(params[:4], start=1)]
        pos = [as_number(v, f"{where}: param{k}") for k, v in enumerate(params[4:], start=5)]
        items.append(MissionItem(len(items), frame, command, *p, *pos, 0, int(auto)))
    validate_items(items, name)
    _refuse_rally_points(doc, name)
    return items


def _refuse_rally_points(doc: dict, name: str) -> None:
    """Rally points change where a failsafe RTL flies (ArduPlane goes to the nearest one, at its
    altitude), which the check does not judge: a plan holding them is refused, not passed."""
    rally = doc.get("rallyPoints")
    if rally is None:
        return
    points = rally.get("points", []) if isinstance(rally, dict) else None
    if not isinstance(points, list):
        raise InputError(f"{name}: rallyPoints.points must be a list")
    if points:
        raise InputError(
            f"{name}: it holds {len(points)} rally point{'s' * (len(points) != 1)}; ArduPlane's RTL flies to the "
            "nearest one at its altitude, which mavplan does not judge: remove them from the plan to check it"
        )


def parse_plan_fence(doc, name: str = "plan") -> list:
    """The exclusion circles of a .plan object's geofence, as danger zones ([] without a fence).

    Raises:
        InputError: inclusion circles or polygons, which mavplan does not model (pass
            ``--zones`` to check against circles of your own instead).
    """
    from ..zones import DangerZone

    fence = doc.get("geoFence") if isinstance(doc, dict) else None
    if not isinstance(fence, dict) or fence.get("version") in (None, 1):  # QGC ignores such a fence too
        return []
    circles, polygons = fence.get("circles", []), fence.get("polygons", [])
    if not isinstance(circles, list) or not isinstance(polygons, list):
        raise InputError(f"{name}: geoFence circles and polygons must be lists")
    if polygons:
        raise InputError(f"{name}: its geofence has polygons, which mavplan does not model; give --zones instead")
    zones = []
    for n, c in enumerate(circles, start=1):
        where = f"{name}: geofence circle {n}"
        circle = c.get("circle") if isinstance(c, dict) else None
        centre = circle.get("center") if isinstance(circle, dict) else None
        if not (isinstance(centre, list) and len(centre) == 2) or "radius" not in circle:
            raise InputError(f"{where} needs circle.center [lat, lon] and circle.radius")
        if c.get("inclusion") is not False:
            raise InputError(f"{where} is an inclusion fence, which mavplan does not model; give --zones instead")
        lat, lon = (as_number(v, f"{where}: center") for v in centre)
        radius = as_number(circle["radius"], f"{where}: radius")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and 0 < radius < 1e6):
            raise InputError(f"{where}: centre {lat:g},{lon:g} or radius {radius:g} m is out of range")
        zones.append(DangerZone(lat, lon, 2 * radius, f"fence {n}"))
    return zones


def read_plan_fence(path: str | Path) -> list:
    """The exclusion circles of a .plan file's geofence (:func:`parse_plan_fence`)."""
    p = Path(path)
    return parse_plan_fence(load_json(read_text(p, "plan file"), p.name), p.name)


def read_plan(path: str | Path) -> list[MissionItem]:
    """Read the mission of a .plan file."""
    p = Path(path)
    return parse_plan(load_json(read_text(p, "plan file"), p.name), p.name)
