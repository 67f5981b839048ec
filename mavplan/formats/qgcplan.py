"""QGroundControl's ``.plan`` (JSON): mission, geofence and rally points in one file.

Written as QGroundControl's file-format documentation describes it: ``fileType`` "Plan",
``version`` 1; a ``mission`` of version 2 for ArduPilot (``firmwareType`` 3) fixed-wing
(``vehicleType`` 1) with ``cruiseSpeed``, ``plannedHomePosition`` ``[lat, lon, AMSL]`` and
``SimpleItem`` entries; ``geoFence`` version 2 with each danger zone as an exclusion circle;
``rallyPoints`` version 2. Item 0 of a mission (home) is the planned home position.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import read_text, write_text_atomic
from ..mission import Frame, MissionItem

#: MAV_FRAME -> QGroundControl AltitudeMode (1 relative, 2 absolute, 4 terrain frame)
ALTITUDE_MODES = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}
FIRMWARE_ARDUPILOT, VEHICLE_FIXED_WING = 3, 1


def plan_document(items: Sequence[MissionItem], zones: Sequence = (), cruise_speed_mps: float = 22.0) -> dict:
    """The .plan JSON object of a mission (item 0 = home) and its danger zones."""
    if not items:
        raise InputError("an empty mission cannot be written as a .plan")
    home, rest = items[0], items[1:]
    simple = []
    for n, it in enumerate(rest, start=1):
        entry = {
            "type": "SimpleItem",
            "autoContinue": bool(it.autocontinue),
            "command": int(it.command),
            "doJumpId": n,
            "frame": int(it.frame),
            "params": [it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.alt_m],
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
            "cruiseSpeed": cruise_speed_mps,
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


def write_plan(items: Sequence[MissionItem], path: str | Path, zones: Sequence = (), cruise_speed_mps: float = 22.0):
    """Write a .plan atomically."""
    write_text_atomic(path, json.dumps(plan_document(items, zones, cruise_speed_mps), indent=4) + "\n")


def parse_plan(doc, name: str = "plan") -> list[MissionItem]:
    """The mission of a .plan object: home as item 0, then its SimpleItems."""
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or not isinstance(doc.get("mission"), dict):
        raise InputError(f"{name}: not a QGroundControl plan (fileType 'Plan' with a mission)")
    mission = doc["mission"]
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3 and all(isinstance(v, (int, float)) for v in home)):
        raise InputError(f"{name}: mission.plannedHomePosition must be [lat, lon, alt]")
    items = [
        MissionItem(
            0, Frame.GLOBAL, 16, lat_deg=float(home[0]), lon_deg=float(home[1]), alt_m=float(home[2]), current=1
        )
    ]
    for n, entry in enumerate(mission.get("items", []), start=1):
        if not isinstance(entry, dict) or entry.get("type") != "SimpleItem":
            raise InputError(f"{name}: item {n} is not a SimpleItem (complex items such as surveys are not read)")
        params = entry.get("params")
        if not (isinstance(params, list) and len(params) == 7):
            raise InputError(f"{name}: item {n} needs 7 params")
        try:
            p = [float("nan") if v is None else float(v) for v in params]
            items.append(
                MissionItem(
                    len(items),
                    int(entry["frame"]),
                    int(entry["command"]),
                    *p[:4],
                    p[4],
                    p[5],
                    p[6],
                    0,
                    int(bool(entry.get("autoContinue", True))),
                )
            )
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{name}: item {n} has a missing or non-numeric field") from None
    return items


def read_plan(path: str | Path) -> list[MissionItem]:
    """Read the mission of a .plan file."""
    p = Path(path)
    try:
        doc = json.loads(read_text(p, "plan file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{p.name}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return parse_plan(doc, p.name)
