"""QGroundControl's and Mission Planner's .plan readers, re-implemented as test oracles.

Neither ground station runs in the tests, so their readers' rules are re-implemented here from their
public sources (written anew from what the code does, not copied). ``tests/test_gcs_files.py`` loads
the .plan text mavplan writes with them, and checks that they refuse what the real readers refuse.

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
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from mavplan.mission import Command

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
