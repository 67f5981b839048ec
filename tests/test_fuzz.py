"""Property tests (hypothesis) for every parser, and round trips for every mission writer.

A parser, whatever it is given, either returns or raises a :class:`MavplanError` with a
one-line message; nothing else may escape (no KeyError, RecursionError, OverflowError,
MemoryError, ...). Inputs are random text, random JSON/TOML documents, and valid files with
one piece replaced by a hostile value. The writers' output must read back, with mavplan's
own reader and with pymavlink's ``mavwp``, as the same mission.

``MAVPLAN_FUZZ_EXAMPLES`` sets the examples per test (CI default 300; e.g. 20000 by hand).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavplan.errors import MavplanError
from mavplan.formats import format_rally_wpl, format_wpl, parse_plan_rally, parse_rally_wpl, parse_wpl
from mavplan.formats.qgcplan import parse_plan, plan_text
from mavplan.link import parse_connection
from mavplan.mission import MissionItem
from mavplan.problem import GeoPoint
from mavplan.scenario import parse_scenario
from mavplan.vehicle import limits_from_params, parse_params
from mavplan.zones import parse_zones_geojson

from .conftest import assert_mavwp_reads

EXAMPLES = int(os.environ.get("MAVPLAN_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: values a hostile file puts where a number belongs
NASTY_TOKENS = st.sampled_from(
    ["nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e400", "5_00", "0x10", "1e", ".", "-", "+",
     "٣", "1,5", "3.7", "-0", "00", "9" * 400, "", " ", "\x00", "1e-400", "3e38", "4e38", "65536", "-1", "True"]
)  # fmt: skip
NUMBER_TOKENS = st.one_of(
    st.integers(-(2**40), 2**40).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e6, 1e6).map(lambda v: f"{v:.6f}"),
    NASTY_TOKENS,
)
JSON_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=20),
)
JSON_VALUES = st.recursive(
    JSON_SCALARS,
    lambda children: st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=12), children, max_size=6),
    max_leaves=30,
)


def assert_one_line_or_ok(parse, *args) -> None:
    try:
        parse(*args)
    except MavplanError as exc:
        message = str(exc)
        assert message and "\n" not in message and len(message) < 600, repr(message)


# ----------------------------------------------------------------------------- QGC WPL

HOME = MissionItem(0, 0, 16, lat_deg=13.2, lon_deg=108.0, alt_m=402.0, current=1)
VALID_WPL = format_wpl(
    [
        HOME,
        MissionItem(1, 3, 22, param1=15, lat_deg=13.2, lon_deg=108.0, alt_m=50),
        MissionItem(2, 3, 16, lat_deg=13.21, lon_deg=108.01, alt_m=80),
        MissionItem(3, 3, 17, lat_deg=13.22, lon_deg=108.02, alt_m=80),
    ]
)


@FUZZ
@given(st.text(max_size=400))
def test_wpl_random_text(text):
    assert_one_line_or_ok(parse_wpl, "QGC WPL 110\n" + text)
    assert_one_line_or_ok(parse_wpl, text)


@FUZZ
@given(st.lists(st.lists(NUMBER_TOKENS, min_size=10, max_size=13), max_size=6))
def test_wpl_lines_of_hostile_numbers(rows):
    assert_one_line_or_ok(parse_wpl, "QGC WPL 110\n" + "\n".join("\t".join(r) for r in rows))


@FUZZ
@given(st.integers(1, 4), st.integers(0, 11), NUMBER_TOKENS)
def test_wpl_valid_file_with_one_token_replaced(line, column, token):
    lines = VALID_WPL.splitlines()
    cols = lines[line].split("\t")
    cols[column] = token
    lines[line] = "\t".join(cols)
    assert_one_line_or_ok(parse_wpl, "\n".join(lines))


# ----------------------------------------------------------------------------- .plan

VALID_PLAN = json.loads(plan_text(parse_wpl(VALID_WPL)))


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


PLAN_PATHS = list(_paths(VALID_PLAN))


def _replaced(doc, path, value):
    doc = json.loads(json.dumps(doc))
    if not path:
        return value
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


@FUZZ
@given(JSON_VALUES)
def test_plan_random_documents(doc):
    assert_one_line_or_ok(parse_plan, doc)


@FUZZ
@given(st.sampled_from(PLAN_PATHS), JSON_VALUES)
def test_plan_valid_file_with_one_node_replaced(path, value):
    assert_one_line_or_ok(parse_plan, _replaced(VALID_PLAN, path, value))


@FUZZ
@given(st.text(max_size=300))
def test_plan_random_text_through_the_json_loader(text):
    from mavplan.fileio import load_json

    assert_one_line_or_ok(lambda t: parse_plan(load_json(t, "p.plan"), "p.plan"), text)


# ----------------------------------------------------------------------------- rally points: .plan and QGC WPL

RALLY_ROWS = [
    MissionItem(0, 3, 5100, lat_deg=13.22, lon_deg=108.02, alt_m=113),
    MissionItem(1, 3, 5100, lat_deg=13.23, lon_deg=108.03, alt_m=80),
]
VALID_RALLY_PLAN = json.loads(plan_text(parse_wpl(VALID_WPL), rally=RALLY_ROWS))
VALID_RALLY_V3 = {
    "fileType": "Plan",
    "rallyPoints": {"version": 3, "points": [{"coordinate": [13.22, 108.02, 500.0], "frame": 0}]},
}
RALLY_PATHS = [("plan", p) for p in _paths(VALID_RALLY_PLAN)] + [("v3", p) for p in _paths(VALID_RALLY_V3)]
VALID_RALLY_WPL = format_rally_wpl(RALLY_ROWS)


@FUZZ
@given(JSON_VALUES)
def test_plan_rally_random_documents(doc):
    assert_one_line_or_ok(parse_plan_rally, doc)
    assert_one_line_or_ok(parse_plan_rally, {"fileType": "Plan", "rallyPoints": doc})
    assert_one_line_or_ok(parse_plan_rally, {"fileType": "Plan", "rallyPoints": {"version": 2, "points": doc}})
    assert_one_line_or_ok(parse_plan_rally, {"fileType": "Plan", "rallyPoints": {"version": 3, "points": [doc]}})


@FUZZ
@given(st.sampled_from(RALLY_PATHS), JSON_VALUES)
def test_plan_rally_valid_file_with_one_node_replaced(where, value):
    which, path = where
    assert_one_line_or_ok(parse_plan_rally, _replaced(VALID_RALLY_PLAN if which == "plan" else VALID_RALLY_V3, path,
                                                      value))  # fmt: skip


@FUZZ
@given(st.text(max_size=300))
def test_plan_rally_random_text_through_the_json_loader(text):
    from mavplan.fileio import load_json

    assert_one_line_or_ok(lambda t: parse_plan_rally(load_json(t, "p.plan"), "p.plan"), text)


@FUZZ
@given(st.text(max_size=400))
def test_rally_wpl_random_text(text):
    assert_one_line_or_ok(parse_rally_wpl, "QGC WPL 110\n" + text)
    assert_one_line_or_ok(parse_rally_wpl, text)


@FUZZ
@given(st.integers(1, 2), st.integers(0, 11), NUMBER_TOKENS)
def test_rally_wpl_valid_file_with_one_token_replaced(line, column, token):
    lines = VALID_RALLY_WPL.splitlines()
    cols = lines[line].split("\t")
    cols[column] = token
    lines[line] = "\t".join(cols)
    assert_one_line_or_ok(parse_rally_wpl, "\n".join(lines))


@FUZZ
@given(st.lists(st.tuples(st.integers(-90 * 10**7, 90 * 10**7), st.integers(-180 * 10**7, 180 * 10**7),
                          st.integers(-32767, 32767), st.sampled_from([0, 3])), max_size=8))  # fmt: skip
def test_rally_writers_read_back_the_same(points):
    """Rally points (1e-7 degrees, whole metres) through the sidecar's QGC WPL (any frame) and a .plan
    (above home) come back as the same items."""
    rally = [MissionItem(k, frame, 5100, lat_deg=lat / 1e7, lon_deg=lon / 1e7, alt_m=float(alt))
             for k, (lat, lon, alt, frame) in enumerate(points)]  # fmt: skip
    assert parse_rally_wpl(format_rally_wpl(rally)) == rally
    above = [dataclasses.replace(it, frame=3) for it in rally]
    assert parse_plan_rally(json.loads(plan_text(parse_wpl(VALID_WPL), rally=above))) == above


# ----------------------------------------------------------------------------- zones GeoJSON

VALID_ZONES = {
    "type": "FeatureCollection",
    "features": [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [108.05, 13.23]},
            "properties": {"radius_m": 500},
        }
    ],
}
ZONE_PATHS = list(_paths(VALID_ZONES))


@FUZZ
@given(st.sampled_from(ZONE_PATHS), JSON_VALUES)
def test_zones_valid_file_with_one_node_replaced(path, value):
    assert_one_line_or_ok(parse_zones_geojson, json.dumps(_replaced(VALID_ZONES, path, value)))


@FUZZ
@given(st.one_of(st.text(max_size=300), JSON_VALUES.map(json.dumps)))
def test_zones_random_text(text):
    assert_one_line_or_ok(parse_zones_geojson, text)


# ----------------------------------------------------------------------------- scenario TOML

VALID_SCENARIO = """name = "t"
dem = ["x.tif"]
start = [13.21, 108.005]
goal = [13.262, 108.105, 700]
[[zones]]
lat = 13.25
lon = 108.07
diameter_m = 900
[planner]
seed = 4
"""
TOML_VALUES = st.one_of(
    st.integers(-(2**63), 2**63 - 1).map(str),
    st.floats().map(lambda v: "nan" if v != v else {math.inf: "inf", -math.inf: "-inf"}.get(v, repr(v))),
    st.text(max_size=10).map(json.dumps),
    st.sampled_from(["true", "[]", "{}", "[1, 2]", "[1e400, 0]", "[true, 1]", '"13,108"', "[[1]]", "1979-05-27"]),
)


@FUZZ
@given(st.sampled_from(["dem", "start", "goal", "name", "lat", "lon", "diameter_m", "seed"]), TOML_VALUES)
def test_scenario_valid_file_with_one_value_replaced(key, value):
    lines = [f"{key} = {value}" if line.split(" = ")[0] == key else line for line in VALID_SCENARIO.splitlines()]
    with tempfile.TemporaryDirectory() as tmp:
        assert_one_line_or_ok(parse_scenario, "\n".join(lines), Path(tmp) / "s.toml")


@FUZZ
@given(st.text(max_size=300))
def test_scenario_random_text(text):
    with tempfile.TemporaryDirectory() as tmp:
        assert_one_line_or_ok(parse_scenario, text, Path(tmp) / "s.toml")


# ----------------------------------------------------------------------------- ArduPilot .parm

PARAM_NAMES = st.sampled_from(["AIRSPEED_CRUISE", "ROLL_LIMIT_DEG", "TECS_CLMB_MAX", "WP_RADIUS", "RTL_ALTITUDE", "X"])


@FUZZ
@given(st.lists(st.tuples(PARAM_NAMES, NUMBER_TOKENS, st.sampled_from([" ", ",", "\t", "  "])), max_size=6))
def test_params_hostile_values(rows):
    text = "\n".join(f"{n}{sep}{v}" for n, v, sep in rows)

    def parse_and_apply(t):
        limits_from_params(parse_params(t))

    assert_one_line_or_ok(parse_and_apply, text)


@FUZZ
@given(st.text(max_size=300))
def test_params_random_text(text):
    assert_one_line_or_ok(lambda t: limits_from_params(parse_params(t)), text)


# ----------------------------------------------------------------------------- connection strings and points


@FUZZ
@given(
    st.one_of(
        st.text(max_size=60),
        st.tuples(
            st.sampled_from(["udpin", "udpout", "udp", "tcp", "tcpin", "serial", "", "UDP"]),
            st.text(max_size=15),
            st.one_of(st.integers(-10, 10**7).map(str), NASTY_TOKENS),
        ).map(":".join),
    )
)
def test_connection_strings(text):
    assert_one_line_or_ok(parse_connection, text)


@FUZZ
@given(st.lists(NUMBER_TOKENS, max_size=4).map(",".join))
def test_points(text):
    assert_one_line_or_ok(GeoPoint.parse, text)


# ----------------------------------------------------------------------------- writers round trip

COMMANDS = st.sampled_from([16, 17, 18, 19, 20, 21, 22, 31, 178, 183, 189, 201])


@st.composite
def missions(draw, nan_params: bool = False):
    n = draw(st.integers(1, 8))
    param = st.floats(-1e6, 1e6).map(lambda v: round(v, 6))
    if nan_params:
        param = st.one_of(param, st.just(math.nan))
    items = [MissionItem(0, 0, 16, lat_deg=draw(st.integers(-90 * 10**7, 90 * 10**7)) / 1e7, lon_deg=108.0,
                         alt_m=round(draw(st.floats(-400, 9000)), 2), current=1)]  # fmt: skip
    for seq in range(1, n):
        items.append(
            MissionItem(
                seq,
                draw(st.sampled_from([0, 2, 3, 10])),
                draw(COMMANDS),
                draw(param),
                draw(param),
                draw(param),
                draw(param),
                draw(st.integers(-90 * 10**8, 90 * 10**8)) / 1e8,
                draw(st.integers(-180 * 10**8, 180 * 10**8)) / 1e8,
                round(draw(st.floats(-1000, 20000)), 6),
                0,
                draw(st.sampled_from([0, 1])),
            )
        )
    return items


def _same(a: MissionItem, b: MissionItem) -> bool:
    fa, fb = list(vars(a).values()), list(vars(b).values())
    return all((x == y) or (isinstance(x, float) and math.isnan(x) and math.isnan(y)) for x, y in zip(fa, fb))


@FUZZ
@given(missions())
def test_wpl_writer_reads_back_the_same_with_mavplan_and_mavwp(items):
    text = format_wpl(items)
    assert parse_wpl(text) == items
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.waypoints"
        path.write_text(text)
        assert_mavwp_reads(path, items)


@FUZZ
@given(missions(nan_params=True))
def test_plan_writer_reads_back_the_same(items):
    text = plan_text(items)
    assert "NaN" not in text and "Infinity" not in text
    back = parse_plan(json.loads(text))
    assert len(back) == len(items) and all(_same(a, b) for a, b in zip(items, back))


@pytest.mark.parametrize("fmt", ["geojson", "kml"])
@FUZZ
@given(items=missions(nan_params=True))
def test_map_writers_write_strict_documents(fmt, items):
    from mavplan.formats import mission_text

    items = [it if it.frame != 10 else MissionItem(it.seq, 3, it.command, alt_m=it.alt_m) for it in items]
    text = mission_text(items, fmt)
    if fmt == "geojson":
        json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in GeoJSON"))
    else:
        assert text.startswith("<?xml") and "nan" not in text.lower().replace("name", "")
