"""The .plan files mavplan writes, loaded by the rules of QGroundControl's and Mission Planner's readers.

Neither ground station runs here: their readers' rules are re-implemented, from their public sources,
in ``tests/gcs_readers.py`` (which says which rule comes from where). The .plan TEXT that
:func:`mavplan.formats.qgcplan.plan_text` writes is parsed by its strict JSON parser and then checked.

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

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavplan.formats.qgcplan import plan_document, plan_text
from mavplan.mission import Command, Frame, MissionItem
from mavplan.planner import PlanSettings, plan_mission
from mavplan.scenario import load_scenario
from mavplan.zones import DangerZone

from .conftest import MISSIONS
from .gcs_readers import (
    NotJson,
    QGCPlan,
    QGCRefused,
    in_mission_header,
    mp_violations,
    qgc_load_plan,
    qt_type,
    strict_load,
)

# ----------------------------------------------------------------------------- the missions written


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def assert_qgc_reads_back(read: QGCPlan, items, zones, cruise_speed_mps: float, rally=()) -> None:
    """What QGroundControl holds after loading is the mission, fence, speed and rally points that were
    written (each rally point [lat, lon, alt above home])."""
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
    assert read.rally_points == [(r.lat_deg, r.lon_deg, r.alt_m) for r in rally]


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
#: two rally points, 113 m and 80 m above home (MAV_CMD_NAV_RALLY_POINT, frame 3)
HAND_RALLY = [
    MissionItem(0, Frame.GLOBAL_RELATIVE_ALT, 5100, lat_deg=13.2234567, lon_deg=108.0212345, alt_m=113),
    MissionItem(1, Frame.GLOBAL_RELATIVE_ALT, 5100, lat_deg=13.24, lon_deg=108.05, alt_m=80),
]


@pytest.fixture(params=["daklak", "hand-made"])
def written(request):
    """(text, items, zones, cruise speed, rally points) of a .plan as mavplan writes it."""
    if request.param == "daklak":
        items, zones = request.getfixturevalue("planned")
        return plan_text(items, zones), items, zones, 22.0, []  # the writer's default cruise speed
    text = plan_text(HAND_MADE, HAND_ZONES, HAND_CRUISE_MPS, HAND_RALLY)
    return text, HAND_MADE, HAND_ZONES, HAND_CRUISE_MPS, HAND_RALLY


# ----------------------------------------------------------------------------- tests: the files mavplan writes


def test_the_strict_parser_refuses_what_qt_refuses():
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(NotJson):
            strict_load(json.dumps({"params": [value]}))
    assert strict_load('{"params": [null, 1, 2.5]}') == {"params": [None, 1, 2.5]}


def test_the_file_is_strict_json(written):
    text, items, zones, speed, rally = written
    doc = strict_load(text)
    assert doc == json.loads(json.dumps(plan_document(items, zones, speed, rally), allow_nan=False))


def test_qgroundcontrol_loads_the_file_as_written(written):
    text, items, zones, speed, rally = written
    assert_qgc_reads_back(qgc_load_plan(strict_load(text)), items, zones, speed, rally)


def test_params_are_null_exactly_where_unset_and_only_in_params_1_to_4(written):
    """QGC accepts null only in params 1-4 (as NaN). Params 5-7 are the position and must be numbers,
    and Mission Planner's older List<double> takes no null at all."""
    text, items, *_ = written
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
#: rally points as ArduPilot keeps them: whole metres above home, int16
RALLY = st.lists(st.tuples(LAT, LON, st.integers(-32767, 32767)), max_size=5).map(
    lambda points: [MissionItem(k, Frame.GLOBAL_RELATIVE_ALT, 5100, lat_deg=lat, lon_deg=lon, alt_m=alt)
                    for k, (lat, lon, alt) in enumerate(points)]
)  # fmt: skip


@PROPERTY
@given(missions(), ZONES, RALLY)
def test_any_valid_mission_loads_in_qgroundcontrol_and_binds_in_mission_planner(items, zones, rally):
    doc = strict_load(plan_text(items, zones, rally=rally))
    assert_qgc_reads_back(qgc_load_plan(doc), items, zones, 22.0, rally)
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
