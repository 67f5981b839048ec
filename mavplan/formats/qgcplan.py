"""QGroundControl's ``.plan`` (JSON): mission, geofence and rally points in one file.

Written as QGroundControl's file-format documentation describes it: ``fileType`` "Plan",
``version`` 1; a ``mission`` of version 2 for ArduPilot (``firmwareType`` 3) fixed-wing
(``vehicleType`` 1) with ``cruiseSpeed``, ``plannedHomePosition`` ``[lat, lon, AMSL]`` and
``SimpleItem`` entries; ``geoFence`` version 2 with each danger zone as an exclusion circle;
``rallyPoints`` version 2, each point ``[lat, lon, altitude above home]`` (the rally list of
MAV_CMD_NAV_RALLY_POINT items, frame 3). Item 0 of a mission (home) is the planned home position.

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
from ..mission import RALLY_POINT, Frame, MissionItem, validate_items, validate_rally
from ..vehicle import VehicleLimits

#: MAV_FRAME -> QGroundControl AltitudeMode (1 relative, 2 absolute, 4 terrain frame)
ALTITUDE_MODES = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}
FIRMWARE_ARDUPILOT, VEHICLE_FIXED_WING = 3, 1
#: the ``rallyPoints`` version written: QGroundControl's 2, points ``[lat, lon, alt above home]``
RALLY_VERSION = 2
AXES = ("latitude", "longitude", "altitude")


def _null(v: float):
    return None if math.isnan(v) else v


def plan_document(
    items: Sequence[MissionItem],
    zones: Sequence = (),
    cruise_speed_mps: float = VehicleLimits.airspeed_mps,
    rally: Sequence[MissionItem] = (),
) -> dict:
    """The .plan JSON object of a mission (item 0 = home), its danger zones and its ``rally``
    points (5100 items above home, frame 3 or 6: QGroundControl's version 2 holds no other).

    Raises:
        InputError: an empty mission, items MAVLink cannot carry, or rally items that are not
            rally points above home.
    """
    if not items:
        raise InputError("an empty mission cannot be written as a .plan")
    validate_items(items)
    validate_rally(rally)
    for it in rally:
        if it.frame not in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
            raise InputError(
                f"rally points: item {it.seq} is AMSL (frame {it.frame}); a .plan holds rally points above home "
                "(frame 3) only"
            )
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
        "rallyPoints": {"version": RALLY_VERSION, "points": [[it.lat_deg, it.lon_deg, it.alt_m] for it in rally]},
    }


def plan_text(
    items: Sequence[MissionItem],
    zones: Sequence = (),
    cruise_speed_mps: float = VehicleLimits.airspeed_mps,
    rally: Sequence[MissionItem] = (),
) -> str:
    """The text of a .plan file (strict JSON: no NaN or Infinity); see :func:`plan_document`."""
    return json.dumps(plan_document(items, zones, cruise_speed_mps, rally), indent=4, allow_nan=False) + "\n"


def parse_plan(doc, name: str = "plan", *, rally_ok: bool = False) -> list[MissionItem]:
    """The mission of a .plan object: home as item 0, then its SimpleItems.

    A plan holding rally points is refused unless ``rally_ok`` (the caller reads them with
    :func:`parse_plan_rally` and takes them into account)."""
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
    if not rally_ok:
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


def parse_plan_rally(doc, name: str = "plan") -> list[MissionItem]:
    """The rally points of a .plan object as a rally list (5100 items; [] without ``rallyPoints``).

    ``rallyPoints`` version 2 (QGroundControl's): ``points`` of ``[lat, lon, alt above home]``,
    read as frame 3. Version 3: ``points`` of ``{"coordinate": [lat, lon, alt], "frame": F}``,
    F one of :data:`~mavplan.mission.RALLY_FRAMES`. Every value a finite number (no ``null``).

    Raises:
        InputError: one line naming the first thing that does not pass.
    """
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise InputError(f"{name}: not a QGroundControl plan (fileType 'Plan')")
    rally = doc.get("rallyPoints")
    if rally is None:
        return []
    if not isinstance(rally, dict) or "points" not in rally or "version" not in rally:
        raise InputError(f"{name}: rallyPoints must be an object with a version and points")
    version = as_integer(rally["version"], f"{name}: rallyPoints.version", 0, 2**31, InputError)
    if version not in (2, 3):
        raise InputError(f"{name}: rallyPoints version {version} is not read (2: [lat, lon, alt above home], or 3)")
    points = rally["points"]
    if not isinstance(points, list):
        raise InputError(f"{name}: rallyPoints.points must be a list")
    items = []
    for n, point in enumerate(points):
        where = f"{name}: rally point {n}"
        frame = Frame.GLOBAL_RELATIVE_ALT
        if version == 3:
            if not (isinstance(point, dict) and "coordinate" in point and "frame" in point):
                raise InputError(f"{where} must be an object with coordinate [lat, lon, alt] and frame")
            frame = as_integer(point["frame"], f"{where}: frame", 0, 255, InputError)
            point = point["coordinate"]
        if not (isinstance(point, list) and len(point) == 3):
            raise InputError(f"{where} must be [lat, lon, alt]")
        lat, lon, alt = (as_number(v, f"{where}: {key}") for key, v in zip(AXES, point))
        items.append(MissionItem(n, int(frame), RALLY_POINT, lat_deg=lat, lon_deg=lon, alt_m=alt))
    validate_rally(items, f"{name}: rallyPoints")
    return items


def read_plan_rally(path: str | Path) -> list[MissionItem]:
    """The rally points of a .plan file (:func:`parse_plan_rally`)."""
    p = Path(path)
    return parse_plan_rally(load_json(read_text(p, "plan file"), p.name), p.name)


def read_plan(path: str | Path, *, rally_ok: bool = False) -> list[MissionItem]:
    """Read the mission of a .plan file (:func:`parse_plan`)."""
    p = Path(path)
    return parse_plan(load_json(read_text(p, "plan file"), p.name), p.name, rally_ok=rally_ok)
