"""The .plan files mavplan writes, loaded by the rules of QGroundControl's and Mission Planner's readers.

Neither ground station runs here. Their readers' rules are re-implemented below from their public
sources (written anew from what the code does, not copied). The .plan TEXT that
:func:`mavplan.formats.qgcplan.plan_text` writes is parsed by a strict JSON parser and then checked.

Strict JSON (both stations)
    Qt's ``QJsonDocument::fromJson`` (QGC's ``JsonHelper::isJsonFile``) accepts RFC 8259 JSON only.
    ``NaN``, ``Infinity`` and ``-Infinity`` are not JSON values, so Qt stops with
    ``QJsonParseError::IllegalValue`` (doc.qt.io/qt-6/qjsonparseerror.html). The parser below
    refuses them too: ``json.loads(parse_constant=...)`` raises.

QGroundControl (mavlink/qgroundcontrol)
    * ``src/Utilities/JsonHelper.cc`` (commit 00d5b5e0): ``validateKeys`` first checks that every
      required key is there (``validateRequiredKeys``). Then ``validateKeyTypes`` checks the
      ``QJsonValue`` type of each key that is present. A key typed ``Double`` must be a JSON number
      (an integer is a Double to Qt). A key typed ``Null`` means "a double that may be NaN": a number
      or ``null``. An older JsonHelper (commit 3ff11c8d) also let ``null`` through where ``Double``
      was expected. The rule here is the current, stricter one.
      ``loadGeoCoordinate``: an array of exactly 3 values (2 without altitude), each Double or Null;
      ``possibleNaNJsonValue`` reads ``null`` as NaN.
      ``validateExternalQGCJsonFile``: ``groundStation`` (String), ``fileType`` (String) and
      ``version`` (Double) are required.
    * ``src/MissionManager/PlanMasterController.cc`` (commit 00d5b5e0) / ``PlanMasterController.h``:
      ``fileType`` must be ``"Plan"`` (``kPlanFileType``) and ``version`` must be 1
      (``kPlanFileVersion`` is both the minimum and the maximum). ``mission``, ``geoFence`` and
      ``rallyPoints`` are required Objects.
    * ``src/MissionManager/MissionController.cc`` ``_loadJsonMissionFileV2`` (commit 00d5b5e0):
      ``plannedHomePosition`` (Array), ``items`` (Array) and ``firmwareType`` (Double) are required.
      ``vehicleType``, ``cruiseSpeed``, ``hoverSpeed`` and ``globalPlanAltitudeMode`` are optional
      Doubles, and the mission's own ``version`` is not checked. Every item must be an Object with a
      String ``type``; ``"SimpleItem"`` goes to ``SimpleMissionItem::load``. A DO_JUMP (177) whose
      ``int(param1)`` names no item's ``doJumpId`` fails the load ("Could not find doJumpId").
    * ``src/MissionManager/MissionItem.cc`` ``MissionItem::load`` (commit 00f162c0): ``type`` (String), ``frame``
      (Double), ``command`` (Double), ``params`` (Array) and ``autoContinue`` (Bool) are required;
      ``doJumpId`` (Double) is optional. ``params`` must hold exactly 7 values. Params 1-4 must be
      Double or Null (null = NaN, MAVLink's "unset"). Params 5-7 are read with
      ``possibleNaNJsonValue``. ``command`` and ``frame`` are read with ``QJsonValue::toInt``, so they
      must be whole numbers.
    * ``src/MissionManager/SimpleMissionItem.cc`` ``SimpleMissionItem::load``: if any of
      ``AltitudeMode``, ``Altitude`` or ``AMSLAltAboveTerrain`` is present, all three are required.
      ``AltitudeMode`` and ``Altitude`` are Doubles. ``AMSLAltAboveTerrain`` was typed Double at
      commit 1ea4654e. mavlink/qgroundcontrol PR #13762 ("The json value for AMSLAltAboveTerrain in
      Plan files should support NaN", merged 2025-12-17) retyped it Null, so ``null`` is accepted.
      A QGC built with the strict JsonHelper but before that PR refuses ``"AMSLAltAboveTerrain":
      null``. QGC checks these keys only for commands that specify an altitude; this re-implementation
      checks them on every item.
    * ``src/MissionManager/GeoFenceController.cc`` ``load``: with no ``version``, or version 1, the
      fence is silently ignored. Otherwise ``version`` (Double), ``circles`` (Array) and ``polygons``
      (Array) are required, ``breachReturn`` (Array) is optional, and the version must be 2
      (``_jsonCurrentVersion``). Circles: ``QGCMapCircle::loadFromJson`` (``QGCMapCircle.cc``,
      commit 22952d8c: ``circle`` Object with ``center``, a 2-value coordinate, and ``radius``, a
      Double) and ``QGCFenceCircle::loadFromJson`` (``QGCFenceCircle.cc``, commit 25ac9251:
      ``inclusion``, a Bool).
    * ``src/MissionManager/RallyPointController.cc`` ``load``: version 1 is ignored. Otherwise
      ``version`` (Double) and ``points`` (Array) are required, the version must be 2, and each point
      is a 3-value coordinate.

Mission Planner (ArduPilot/MissionPlanner)
    * ``ExtLibs/Utilities/MissionFile.cs`` (commits 699bcb9b, 403428d6): ``MissionFile.ReadFile`` is
      ``JsonConvert.DeserializeObject<RootObject>`` (Newtonsoft.Json) into json2csharp classes.
      ``RootObject``: fileType string, version int, groundStation string, mission, geoFence,
      rallyPoints. ``Mission``: cruiseSpeed int, firmwareType int, hoverSpeed int, items List<Item>,
      plannedHomePosition List<double>, vehicleType int, version int. ``Item``: autoContinue bool,
      command int, doJumpId int, frame int, params, type string (plus nullable complex-item fields).
      ``RallyPoints``: points List<List<double>>, version int. In those two commits ``params`` is
      ``List<double>``: no ``null`` anywhere. A later revision of the same file (stored text id
      1436780971; the index does not name its repository) has ``List<double?> params`` and a
      ``GeoFence`` with circles (``circle`` {center List<double>, radius double}, inclusion bool,
      version int), polygons and an int version.
    * Mission Planner's ``Locationwp`` struct (``MissionPlanner.Utilities``; stored text id
      3797036603, path not named by the index): ``implicit operator Locationwp(MissionFile.Item)``
      reads ``params[0..6]`` by position, so there must be 7 of them. It reads a ``null`` param as
      **0**, not NaN (``params[k] ?? 0``).
    * Newtonsoft.Json: a number with a fraction or an exponent (``22.0``, ``22.5``) for an ``int``
      property throws "Input string '22.0' is not a valid integer" (JamesNK/Newtonsoft.Json #2019,
      #654: "later versions of Json.NET throw an error when deserializing a floating point value onto
      an integer property"). An integer beyond int32 throws "is too large or small for an Int32".
      ``null`` for a non-nullable value type (int, double, bool) throws "Error converting value
      {null}". Unknown keys are ignored (the default ``MissingMemberHandling.Ignore``). Two things are
      stricter here than Newtonsoft: strings are required where the class has strings, and booleans
      where it has bools.

What is checked
    A mission planned on the shipped Daklak scenario, a hand-made mission, and (hypothesis) random
    valid missions are written with ``plan_text``. Each one must parse as strict JSON, load by QGC's
    rules, and read back in QGC as the same items, home, fence circles and rally points (params 1-4
    null only where the item had NaN). The items, fence and rally points must also bind to Mission
    Planner's types. The mission header (``cruiseSpeed``, ``hoverSpeed``, ``firmwareType``,
    ``vehicleType``, ``version``) must bind to Mission Planner's ints: the writer's float
    ``cruiseSpeed`` (e.g. 22.0) fails that until the writer rounds it. Known-bad documents check that
    these re-implemented rules are not vacuous.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavplan.formats.qgcplan import plan_document, plan_text
from mavplan.mission import Command, Frame, MissionItem
from mavplan.planner import PlanSettings, plan_mission
from mavplan.scenario import load_scenario
from mavplan.zones import DangerZone

from .conftest import MISSIONS

# ----------------------------------------------------------------------------- strict JSON (Qt, RFC 8259)


class NotJson(ValueError):
    """Text a strict JSON parser (Qt's QJsonDocument) refuses."""


def _refuse_constant(token: str):
    raise NotJson(f"{token} is not a JSON value (Qt: QJsonParseError::IllegalValue)")


def strict_load(text: str):
    """Parse JSON as Qt does: NaN, Infinity and -Infinity are errors, not numbers."""
    return json.loads(text, parse_constant=_refuse_constant)


def qt_type(value) -> str:
    """The ``QJsonValue::Type`` Qt gives a parsed value (every JSON number is a Double)."""
    if value is None:
        return "Null"
    if isinstance(value, bool):
        return "Bool"
    if isinstance(value, (int, float)):
        return "Double"
    if isinstance(value, str):
        return "String"
    if isinstance(value, list):
        return "Array"
    if isinstance(value, dict):
        return "Object"
    raise TypeError(f"not a parsed JSON value: {value!r}")


# ----------------------------------------------------------------------------- QGroundControl's loader


class QGCRefused(Exception):
    """QGroundControl's loader stops here with this message."""


def validate_keys(obj: dict, where: str, spec: list[tuple[str, str, bool]]) -> None:
    """JsonHelper::validateKeys: required keys present, then each present key of the expected type.

    An expected "Null" means a double that may be NaN: a number or null.
    """
    missing = [key for key, _, required in spec if required and key not in obj]
    if missing:
        raise QGCRefused(f"{where}: the following required keys are missing: {', '.join(missing)}")
    for key, expected, _ in spec:
        if key not in obj:
            continue
        got = qt_type(obj[key])
        if expected == "Null" and got in ("Null", "Double"):
            continue
        if got != expected:
            raise QGCRefused(f"{where}: incorrect value type - key:type:expected {key}:{got}:{expected}")


def qt_to_int(value, default: int = 0) -> int:
    """QJsonValue::toInt: a Double with no fraction that fits an int, else the default."""
    if qt_type(value) == "Double" and math.isfinite(value) and float(value).is_integer():
        if -(2**31) <= value < 2**31:
            return int(value)
    return default


def possible_nan(value) -> float:
    """JsonHelper::possibleNaNJsonValue: null is NaN; otherwise toDouble (0 for a non-number)."""
    if value is None:
        return math.nan
    return float(value) if qt_type(value) == "Double" else 0.0


def load_geo_coordinate(value, altitude_required: bool, where: str) -> tuple[float, ...]:
    """JsonHelper::loadGeoCoordinate (not the GeoJSON order): [lat, lon(, alt)], Doubles or nulls."""
    if qt_type(value) != "Array":
        raise QGCRefused(f"{where}: value for coordinate is not array")
    count = 3 if altitude_required else 2
    if len(value) != count:
        raise QGCRefused(f"{where}: coordinate array must contain {count} values")
    for v in value:
        if qt_type(v) not in ("Double", "Null"):
            raise QGCRefused(f"{where}: coordinate array may only contain double values, found {qt_type(v)}")
    return tuple(possible_nan(v) for v in value)


@dataclass
class QGCItem:
    """A SimpleItem as QGroundControl holds it after loading."""

    command: int
    frame: int
    params: list[float]  # 7 values, NaN where the file had null
    auto_continue: bool
    do_jump_id: int


@dataclass
class QGCPlan:
    firmware_type: int
    vehicle_type: int | None
    cruise_speed: float | None
    hover_speed: float | None
    home: tuple[float, ...]
    items: list[QGCItem]
    fence_read: bool  # False: QGC ignored the geoFence object (no version, or version 1)
    circles: list[tuple[float, float, float, bool]]  # lat, lon, radius, inclusion
    rally_points: list[tuple[float, ...]]


ALTITUDE_KEYS = ("AltitudeMode", "Altitude", "AMSLAltAboveTerrain")


def qgc_load_simple_item(obj: dict, where: str) -> QGCItem:
    """MissionItem::load, then SimpleMissionItem::load's altitude keys."""
    if "params" not in obj:  # the V1 format has param1..param4 keys instead, which mavplan never writes
        validate_keys(obj, where, [("type", "String", True)] + [(f"param{k}", "Double", True) for k in range(1, 5)])
    if "coordinate" in obj:  # the V2 format: params 5-7 stored as a coordinate
        coordinate = load_geo_coordinate(obj["coordinate"], True, f"{where}.coordinate")
        obj = {**obj, "params": [*obj.get("params", []), *coordinate]}
    validate_keys(
        obj,
        where,
        [
            ("type", "String", True),
            ("frame", "Double", True),
            ("command", "Double", True),
            ("params", "Array", True),
            ("autoContinue", "Bool", True),
            ("doJumpId", "Double", False),
        ],
    )
    if obj["type"] != "SimpleItem":
        raise QGCRefused(f"{where}: type found: {obj['type']} must be: SimpleItem")
    params = obj["params"]
    if len(params) != 7:
        raise QGCRefused(f"{where}: params key must contain 7 values")
    for k, p in enumerate(params[:4], start=1):
        if qt_type(p) not in ("Double", "Null"):
            raise QGCRefused(f"{where}: param {k} incorrect type {qt_type(p)}, must be double or null")
    if any(key in obj for key in ALTITUDE_KEYS):
        validate_keys(
            obj,
            where,
            [("AltitudeMode", "Double", True), ("Altitude", "Double", True), ("AMSLAltAboveTerrain", "Null", True)],
        )
    return QGCItem(
        command=qt_to_int(obj["command"]),
        frame=qt_to_int(obj["frame"]),
        params=[possible_nan(p) for p in params],
        auto_continue=obj["autoContinue"],
        do_jump_id=qt_to_int(obj["doJumpId"]) if "doJumpId" in obj else -1,
    )


def qgc_load_plan(doc) -> QGCPlan:
    """PlanMasterController::loadFromFile on a parsed .plan: what QGC holds, or QGCRefused."""
    if qt_type(doc) != "Object":
        raise QGCRefused("the root of the file is not an object")
    validate_keys(doc, "plan", [("groundStation", "String", True)])
    validate_keys(doc, "plan", [("fileType", "String", True), ("version", "Double", True)])
    if doc["fileType"] != "Plan":
        raise QGCRefused(f"plan: incorrect file type key expected:Plan actual:{doc['fileType']}")
    if qt_to_int(doc["version"]) != 1:
        raise QGCRefused(f"plan: file version {qt_to_int(doc['version'])} is not the supported version 1")
    validate_keys(
        doc, "plan", [("mission", "Object", True), ("geoFence", "Object", True), ("rallyPoints", "Object", True)]
    )

    mission = doc["mission"]
    validate_keys(
        mission,
        "mission",
        [
            ("plannedHomePosition", "Array", True),
            ("items", "Array", True),
            ("firmwareType", "Double", True),
            ("vehicleType", "Double", False),
            ("cruiseSpeed", "Double", False),
            ("hoverSpeed", "Double", False),
            ("globalPlanAltitudeMode", "Double", False),
        ],
    )
    home = load_geo_coordinate(mission["plannedHomePosition"], True, "mission.plannedHomePosition")
    items = []
    for i, obj in enumerate(mission["items"]):
        where = f"mission.items[{i}]"
        if qt_type(obj) != "Object":
            raise QGCRefused(f"{where}: mission item {i} is not an object")
        validate_keys(obj, where, [("type", "String", True)])
        if obj["type"] == "SimpleItem":
            items.append(qgc_load_simple_item(obj, where))
        elif obj["type"] == "ComplexItem":
            raise QGCRefused(f"{where}: complex items are not re-implemented here (mavplan writes none)")
        else:
            raise QGCRefused(f"{where}: unknown item type: {obj['type']}")
    for it in items:  # DO_JUMP's param1 is a doJumpId in the file
        if it.command == Command.DO_JUMP:
            target = int(it.params[0]) if math.isfinite(it.params[0]) else None
            if target is None or not any(other.do_jump_id == target for other in items):
                raise QGCRefused(f"mission: could not find doJumpId: {target}")

    fence = doc["geoFence"]
    circles: list[tuple[float, float, float, bool]] = []
    fence_read = "version" in fence and qt_to_int(fence["version"]) != 1
    if fence_read:
        validate_keys(
            fence,
            "geoFence",
            [
                ("version", "Double", True),
                ("circles", "Array", True),
                ("polygons", "Array", True),
                ("breachReturn", "Array", False),
            ],
        )
        if qt_to_int(fence["version"]) != 2:
            raise QGCRefused("geoFence: GeoFence supports version 2")
        for i, polygon in enumerate(fence["polygons"]):
            if qt_type(polygon) != "Object":
                raise QGCRefused("geoFence: GeoFence polygon not stored as object")
            raise QGCRefused(f"geoFence.polygons[{i}]: polygons are not re-implemented here (mavplan writes none)")
        for i, obj in enumerate(fence["circles"]):
            where = f"geoFence.circles[{i}]"
            if qt_type(obj) != "Object":
                raise QGCRefused("geoFence: GeoFence circle not stored as object")
            validate_keys(obj, where, [("circle", "Object", True)])
            circle = obj["circle"]
            validate_keys(circle, f"{where}.circle", [("center", "Array", True), ("radius", "Double", True)])
            lat, lon = load_geo_coordinate(circle["center"], False, f"{where}.circle.center")
            validate_keys(obj, where, [("inclusion", "Bool", True)])
            circles.append((lat, lon, float(circle["radius"]), obj["inclusion"]))
        if "breachReturn" in fence:
            load_geo_coordinate(fence["breachReturn"], True, "geoFence.breachReturn")

    rally = doc["rallyPoints"]
    points: list[tuple[float, ...]] = []
    if not ("version" in rally and qt_to_int(rally["version"]) == 1):
        validate_keys(rally, "rallyPoints", [("version", "Double", True), ("points", "Array", True)])
        if qt_to_int(rally["version"]) != 2:
            raise QGCRefused("rallyPoints: Rally Points supports version 2")
        points = [load_geo_coordinate(p, True, f"rallyPoints.points[{i}]") for i, p in enumerate(rally["points"])]

    def optional(key):
        return float(mission[key]) if key in mission else None

    return QGCPlan(
        firmware_type=qt_to_int(mission["firmwareType"]),
        vehicle_type=qt_to_int(mission["vehicleType"]) if "vehicleType" in mission else None,
        cruise_speed=optional("cruiseSpeed"),
        hover_speed=optional("hoverSpeed"),
        home=home,
        items=items,
        fence_read=fence_read,
        circles=circles,
        rally_points=points,
    )


# ----------------------------------------------------------------------------- Mission Planner's classes (Newtonsoft)

INT, DOUBLE, BOOL, STRING = ("int",), ("double",), ("bool",), ("string",)


def Nullable(t):  # noqa: N802 - reads like the C# type
    return ("nullable", t)


def List(t):  # noqa: N802
    return ("list", t)


def Obj(**fields):  # noqa: N802
    return ("object", fields)


def mp_schema(legacy: bool = False):
    """MissionFile.RootObject: the later revision (List<double?> params, fence circles), or the
    ArduPilot/MissionPlanner commits 699bcb9b / 403428d6 (List<double> params, a polygon fence)."""
    item = Obj(
        autoContinue=BOOL,
        command=INT,
        doJumpId=INT,
        frame=INT,
        params=List(DOUBLE if legacy else Nullable(DOUBLE)),
        type=STRING,
        angle=Nullable(INT),
        complexItemType=STRING,
        entryLocation=Nullable(INT),
        flyAlternateTransects=Nullable(BOOL),
        polygon=List(List(Nullable(DOUBLE))),
        splitConcavePolygons=Nullable(BOOL),
        version=Nullable(INT),
    )
    if legacy:
        geofence = Obj(breachReturn=List(DOUBLE), polygon=List(List(DOUBLE)), version=INT)
    else:
        circle = Obj(circle=Obj(center=List(DOUBLE), radius=DOUBLE), inclusion=BOOL, version=INT)
        polygon = Obj(inclusion=BOOL, polygon=List(List(DOUBLE)), version=INT)
        geofence = Obj(circles=List(circle), polygons=List(polygon), version=INT)
    mission = Obj(
        cruiseSpeed=INT,
        firmwareType=INT,
        hoverSpeed=INT,
        items=List(item),
        plannedHomePosition=List(DOUBLE),
        vehicleType=INT,
        version=INT,
    )
    rally = Obj(points=List(List(DOUBLE)), version=INT)
    return Obj(
        fileType=STRING, geoFence=geofence, groundStation=STRING, mission=mission, rallyPoints=rally, version=INT
    )


def newtonsoft_violations(value, cs, path: str) -> list[str]:
    """Where Newtonsoft.Json would throw binding ``value`` to the C# type ``cs``."""
    kind = cs[0]
    if kind == "nullable":
        return [] if value is None else newtonsoft_violations(value, cs[1], path)
    if kind in ("int", "double", "bool") and value is None:
        return [f"{path}: Error converting value {{null}} to type {kind} (not nullable)"]
    if kind == "int":
        if isinstance(value, float):
            return [f"{path}: Input string '{value!r}' is not a valid integer"]
        if isinstance(value, bool) or not isinstance(value, int):
            return [f"{path}: {value!r} is not a JSON integer"]
        if not -(2**31) <= value < 2**31:
            return [f"{path}: JSON integer {value} is too large or small for an Int32"]
        return []
    if kind == "double":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return [] if ok else [f"{path}: {value!r} is not a JSON number"]
    if kind == "bool":
        return [] if isinstance(value, bool) else [f"{path}: {value!r} is not true or false"]
    if value is None:  # string, List and class properties are reference types
        return []
    if kind == "string":
        return [] if isinstance(value, str) else [f"{path}: {value!r} is not a string"]
    if kind == "list":
        if not isinstance(value, list):
            return [f"{path}: {qt_type(value)} where a JSON array is expected"]
        return [v for i, element in enumerate(value) for v in newtonsoft_violations(element, cs[1], f"{path}[{i}]")]
    if kind == "object":
        if not isinstance(value, dict):
            return [f"{path}: {qt_type(value)} where a JSON object is expected"]
        prefix = f"{path}." if path else ""
        return [
            v for key, t in cs[1].items() if key in value for v in newtonsoft_violations(value[key], t, prefix + key)
        ]
    raise AssertionError(cs)


def mp_violations(doc, legacy: bool = False) -> list[str]:
    """Where MissionFile.ReadFile would throw, and what Locationwp's conversion needs (7 params, 3-value home)."""
    found = newtonsoft_violations(doc, mp_schema(legacy), "")
    mission = doc.get("mission") if isinstance(doc, dict) else None
    if isinstance(mission, dict):
        home = mission.get("plannedHomePosition")
        if not (isinstance(home, list) and len(home) >= 3):
            found.append("mission.plannedHomePosition: ConvertToLocationwps reads [lat, lon, alt]")
        for i, item in enumerate(mission.get("items") or []):
            if isinstance(item, dict) and item.get("type") == "SimpleItem":
                params = item.get("params")
                if not (isinstance(params, list) and len(params) == 7):
                    found.append(f"mission.items[{i}].params: Locationwp reads params[0..6]")
    return found


MISSION_HEADER = ("cruiseSpeed", "hoverSpeed", "firmwareType", "vehicleType", "version")


def in_mission_header(violation: str) -> bool:
    return any(violation.startswith(f"mission.{key}:") for key in MISSION_HEADER)


# ----------------------------------------------------------------------------- the missions written


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def assert_qgc_reads_back(read: QGCPlan, items, zones, cruise_speed_mps: float) -> None:
    """What QGroundControl holds after loading is the mission, fence and speed that were written."""
    home = items[0]
    assert read.home == (home.lat_deg, home.lon_deg, home.alt_m)
    assert (read.firmware_type, read.vehicle_type) == (3, 1)  # ArduPilot, fixed wing
    assert read.cruise_speed is not None and abs(read.cruise_speed - cruise_speed_mps) <= 0.5
    assert len(read.items) == len(items) - 1
    for it, got in zip(items[1:], read.items):
        assert (got.command, got.frame, got.auto_continue) == (it.command, it.frame, bool(it.autocontinue))
        want = [*it.params, it.lat_deg, it.lon_deg, it.alt_m]
        assert all(same(a, b) for a, b in zip(got.params, want)), (it, got.params)
        assert got.do_jump_id == it.seq  # home is seq 0, so QGC's sequence numbers are the MAVLink seqs
    assert read.fence_read, "QGC ignores a geoFence with no version or version 1"
    assert read.circles == [(z.lat_deg, z.lon_deg, z.radius_m, False) for z in zones]
    assert read.rally_points == []


@pytest.fixture(scope="module")
def planned(dems):
    """A mission planned on the shipped Daklak scenario (a small budget: the file is what is tested)."""
    sc = load_scenario(MISSIONS / "daklak.toml")
    plan = plan_mission(
        sc.dem_paths,
        sc.start,
        sc.goal,
        sc.zones,
        PlanSettings(swarm_size=20, iterations=20, waypoints=5).updated(**sc.settings),
    )
    return plan.items, sc.zones


NAN = math.nan
HAND_MADE = [
    MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=13.21, lon_deg=108.005, alt_m=401.96, current=1),
    MissionItem(1, Frame.GLOBAL_RELATIVE_ALT, Command.NAV_TAKEOFF, param1=15, lat_deg=13.21, lon_deg=108.005, alt_m=60),
    # unset params (NaN): a waypoint keeping the autopilot's acceptance radius and its heading
    MissionItem(2, Frame.GLOBAL_RELATIVE_ALT, Command.NAV_WAYPOINT, NAN, NAN, NAN, NAN, 13.22, 108.02, 120.5),
    MissionItem(3, Frame.GLOBAL_TERRAIN_ALT, Command.NAV_WAYPOINT, 0, 0, 0, NAN, 13.2301234, 108.0456789, 150),
    MissionItem(4, Frame.GLOBAL, Command.DO_CHANGE_SPEED, 0, 23.6, -1, 0),  # no coordinate: no Altitude keys
    MissionItem(5, Frame.GLOBAL, Command.DO_JUMP, 2, 1),  # back to item 2 once
    MissionItem(6, Frame.GLOBAL_INT, Command.NAV_LOITER_TIME, 30, 0, 0, 1, 13.24, 108.06, 700.25, autocontinue=0),
    MissionItem(7, Frame.GLOBAL_RELATIVE_ALT_INT, Command.NAV_LOITER_UNLIM, 0, 0, -150, NAN, 13.25, 108.07, 200),
]
HAND_ZONES = [DangerZone(13.222, 108.03, 2000.0, "Z1"), DangerZone(13.2461, 108.0725, 1234.5, "Z2")]
HAND_CRUISE_MPS = 23.6


@pytest.fixture(params=["daklak", "hand-made"])
def written(request):
    """(text, items, zones, cruise speed) of a .plan as mavplan writes it."""
    if request.param == "daklak":
        items, zones = request.getfixturevalue("planned")
        return plan_text(items, zones), items, zones, 22.0  # the writer's default cruise speed
    return plan_text(HAND_MADE, HAND_ZONES, HAND_CRUISE_MPS), HAND_MADE, HAND_ZONES, HAND_CRUISE_MPS


# ----------------------------------------------------------------------------- tests: the files mavplan writes


def test_the_strict_parser_refuses_what_qt_refuses():
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(NotJson):
            strict_load(json.dumps({"params": [value]}))
    assert strict_load('{"params": [null, 1, 2.5]}') == {"params": [None, 1, 2.5]}


def test_the_file_is_strict_json(written):
    text, items, zones, speed = written
    doc = strict_load(text)
    assert doc == json.loads(json.dumps(plan_document(items, zones, speed), allow_nan=False))


def test_qgroundcontrol_loads_the_file_as_written(written):
    text, items, zones, speed = written
    assert_qgc_reads_back(qgc_load_plan(strict_load(text)), items, zones, speed)


def test_params_are_null_exactly_where_unset_and_only_in_params_1_to_4(written):
    """QGC accepts null only in params 1-4 (as NaN). Params 5-7 are the position and must be numbers,
    and Mission Planner's older List<double> takes no null at all."""
    text, items, _, _ = written
    for it, entry in zip(items[1:], strict_load(text)["mission"]["items"]):
        assert [p is None for p in entry["params"]] == [math.isnan(p) for p in it.params] + [False] * 3
        assert all(qt_type(p) == "Double" for p in entry["params"][4:])


def test_mission_planner_binds_the_items_fence_and_rally_points(written):
    text, *_ = written
    assert [v for v in mp_violations(strict_load(text)) if not in_mission_header(v)] == []


def test_mission_planner_binds_the_mission_header(written):
    """cruiseSpeed, hoverSpeed, firmwareType, vehicleType and version are C# ints in Mission Planner:
    a JSON number with a fraction (22.0, 23.6) makes Newtonsoft throw and the whole file fails to load."""
    text, *_ = written
    assert [v for v in mp_violations(strict_load(text)) if in_mission_header(v)] == []


def test_an_older_mission_planner_binds_the_planned_missions_items(planned):
    """A planned mission has no unset params, so even MissionFile.cs's List<double> params bind."""
    items, zones = planned
    doc = strict_load(plan_text(items, zones))
    assert [v for v in mp_violations(doc, legacy=True) if not in_mission_header(v)] == []


# ----------------------------------------------------------------------------- tests: random valid missions

LAT = st.floats(-90, 90)
LON = st.floats(-180, 180)
ALT = st.floats(-500, 100_000)
PARAM = st.one_of(st.just(math.nan), st.floats(width=32, allow_nan=False, allow_infinity=False))
COMMANDS = st.sampled_from([c for c in Command if c != Command.DO_JUMP])  # a DO_JUMP needs a real target
FRAMES = st.sampled_from(list(Frame))
PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def missions(draw):
    items = [
        MissionItem(
            0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=draw(LAT), lon_deg=draw(LON), alt_m=draw(ALT), current=1
        )
    ]
    for seq in range(1, draw(st.integers(0, 8)) + 1):
        items.append(
            MissionItem(
                seq, int(draw(FRAMES)), int(draw(COMMANDS)), *(draw(PARAM) for _ in range(4)),
                draw(LAT), draw(LON), draw(ALT), 0, draw(st.sampled_from([0, 1])),
            )
        )  # fmt: skip
    return items


ZONES = st.lists(st.builds(DangerZone, LAT, LON, st.floats(1, 1_000_000)), max_size=4)


@PROPERTY
@given(missions(), ZONES)
def test_any_valid_mission_loads_in_qgroundcontrol_and_binds_in_mission_planner(items, zones):
    doc = strict_load(plan_text(items, zones))
    assert_qgc_reads_back(qgc_load_plan(doc), items, zones, 22.0)
    assert [v for v in mp_violations(doc) if not in_mission_header(v)] == []


@PROPERTY
@given(st.floats(1, 100))
def test_any_cruise_speed_is_written_as_mission_planners_int(speed):
    """Mission Planner's cruiseSpeed is an int: the file must hold a JSON integer within rounding
    (0.5 m/s) of the speed asked for, which QGC also reads as a number."""
    doc = strict_load(plan_text(HAND_MADE, HAND_ZONES, speed))
    assert [v for v in mp_violations(doc) if v.startswith("mission.cruiseSpeed:")] == []
    assert abs(doc["mission"]["cruiseSpeed"] - speed) <= 0.5
    assert qgc_load_plan(doc).cruise_speed == doc["mission"]["cruiseSpeed"]


# ----------------------------------------------------------------------------- tests: the checks are not vacuous


def reference_document() -> dict:
    """A .plan written by hand (not by mavplan) that both re-implemented readers accept."""
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": 3,
            "vehicleType": 1,
            "cruiseSpeed": 22,
            "hoverSpeed": 5,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [13.2, 108.0, 400.0],
            "items": [
                {
                    "type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
                    "params": [15, 0, 0, None, 13.2, 108.0, 50],
                    "Altitude": 50, "AltitudeMode": 1, "AMSLAltAboveTerrain": None,
                },
                {"type": "SimpleItem", "autoContinue": True, "command": 177, "doJumpId": 2, "frame": 2,
                 "params": [1, 3, 0, 0, 0, 0, 0]},
            ],
        },
        "geoFence": {
            "version": 2,
            "polygons": [],
            "circles": [{"version": 1, "inclusion": False, "circle": {"center": [13.21, 108.01], "radius": 500}}],
        },
        "rallyPoints": {"version": 2, "points": [[13.2, 108.0, 450.0]]},
    }  # fmt: skip


def edited(path: tuple, value=KeyError) -> dict:
    """The reference document with the value at ``path`` replaced (or, with KeyError, deleted)."""
    doc = reference_document()
    *parents, last = path
    node = doc
    for key in parents:
        node = node[key]
    if value is KeyError:
        del node[last]
    else:
        node[last] = copy.deepcopy(value)
    return doc


ITEM0 = ("mission", "items", 0)
QGC_REFUSES = {
    "no groundStation": (("groundStation",), KeyError, "groundStation"),
    "fileType not Plan": (("fileType",), "plan", "file type"),
    "plan version 2": (("version",), 2, "version"),
    "no firmwareType": (("mission", "firmwareType"), KeyError, "firmwareType"),
    "cruiseSpeed null": (("mission", "cruiseSpeed"), None, "cruiseSpeed"),
    "home of 2 values": (("mission", "plannedHomePosition"), [13.2, 108.0], "3 values"),
    "6 params": ((*ITEM0, "params"), [15, 0, 0, 0, 13.2, 108.0], "7 values"),
    "param1 a string": ((*ITEM0, "params", 0), "15", "param 1"),
    "autoContinue 1": ((*ITEM0, "autoContinue"), 1, "autoContinue"),
    "frame a string": ((*ITEM0, "frame"), "3", "frame"),
    "Altitude null": ((*ITEM0, "Altitude"), None, "Altitude"),
    "no AMSLAltAboveTerrain": ((*ITEM0, "AMSLAltAboveTerrain"), KeyError, "AMSLAltAboveTerrain"),
    "DO_JUMP to nothing": (("mission", "items", 1, "params", 0), 7, "doJumpId: 7"),
    "fence version 3": (("geoFence", "version"), 3, "version 2"),
    "circle radius null": (("geoFence", "circles", 0, "circle", "radius"), None, "radius"),
    "circle without inclusion": (("geoFence", "circles", 0, "inclusion"), KeyError, "inclusion"),
    "rally point of 2 values": (("rallyPoints", "points", 0), [13.2, 108.0], "3 values"),
}
MP_REFUSES = {
    "cruiseSpeed 22.0": (("mission", "cruiseSpeed"), 22.0, "mission.cruiseSpeed: Input string"),
    "hoverSpeed 5.5": (("mission", "hoverSpeed"), 5.5, "mission.hoverSpeed: Input string"),
    "command 22.0": ((*ITEM0, "command"), 22.0, "mission.items[0].command"),
    "doJumpId null": ((*ITEM0, "doJumpId"), None, "mission.items[0].doJumpId: Error converting value {null}"),
    "autoContinue null": ((*ITEM0, "autoContinue"), None, "mission.items[0].autoContinue"),
    "param5 a string": ((*ITEM0, "params", 4), "13.2", "mission.items[0].params[4]"),
    "6 params": ((*ITEM0, "params"), [15, 0, 0, 0, 13.2, 108.0], "params[0..6]"),
    "version beyond int32": (("version",), 2**31, "too large"),
    "radius null": (("geoFence", "circles", 0, "circle", "radius"), None, "radius"),
    "home altitude null": (("mission", "plannedHomePosition", 2), None, "plannedHomePosition[2]"),
    "rally points not an array": (("rallyPoints", "points"), {}, "rallyPoints.points"),
}


def test_the_reference_document_passes_both_readers():
    doc = reference_document()
    read = qgc_load_plan(doc)
    assert read.items[0].params[3] != read.items[0].params[3]  # null -> NaN
    assert read.fence_read and read.circles == [(13.21, 108.01, 500.0, False)]
    assert mp_violations(doc) == []
    assert mp_violations(doc, legacy=True) == [
        "mission.items[0].params[3]: Error converting value {null} to type double (not nullable)"
    ]


@pytest.mark.parametrize("name", QGC_REFUSES)
def test_qgroundcontrols_rules_refuse(name):
    path, value, fragment = QGC_REFUSES[name]
    with pytest.raises(QGCRefused) as refused:
        qgc_load_plan(edited(path, value))
    assert fragment in str(refused.value), str(refused.value)


@pytest.mark.parametrize("name", MP_REFUSES)
def test_mission_planners_types_refuse(name):
    path, value, fragment = MP_REFUSES[name]
    found = mp_violations(edited(path, value))
    assert any(fragment in v for v in found), found


def test_qgroundcontrol_ignores_a_version_1_fence():
    doc = edited(("geoFence",), {"version": 1, "circles": "anything"})
    assert qgc_load_plan(doc).fence_read is False
