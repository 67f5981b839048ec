"""Zones, scenarios, points and mission files: what is accepted and what is refused."""

from __future__ import annotations

import json

import pytest

from mavplan.errors import InputError, ScenarioError, ZoneError
from mavplan.formats import format_wpl, parse_wpl
from mavplan.mission import build_mission
from mavplan.problem import GeoPoint
from mavplan.scenario import load_scenario
from mavplan.zones import read_zones_geojson, zones_to_geojson

from .conftest import MISSIONS


def write(tmp_path, name, obj):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def fc(*features):
    return {"type": "FeatureCollection", "features": list(features)}


def point(lon, lat, **props):
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]}, "properties": props}


def test_zones_radius_or_diameter_and_round_trip(tmp_path):
    p = write(
        tmp_path, "z.geojson", fc(point(108.0, 13.2, radius_m=400), point(108.1, 13.3, diameter_m=1000, name="r"))
    )
    zones = read_zones_geojson(p)
    assert [z.diameter_m for z in zones] == [800.0, 1000.0]
    assert zones[1].name == "r" and zones[0].lat_deg == 13.2 and zones[0].lon_deg == 108.0
    again = read_zones_geojson(write(tmp_path, "again.geojson", zones_to_geojson(zones)))
    assert again == zones


@pytest.mark.parametrize(
    "doc, message",
    [
        ({"type": "Feature"}, "FeatureCollection"),
        (fc({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": []}}), "Point"),
        (fc(point(108.0, 13.2)), "radius_m or diameter_m"),
        (fc(point(108.0, 13.2, radius_m=-3)), "positive"),
        (fc(point(108.0, 13.2, radius_m="big")), "number"),
        (fc(point(108.0, 13.2, radius_m=3, diameter_m=6)), "not both"),
        (fc(point(200.0, 13.2, radius_m=3)), "out of range"),
    ],
)
def test_malformed_zones_are_refused(tmp_path, doc, message):
    with pytest.raises(ZoneError, match=message):
        read_zones_geojson(write(tmp_path, "z.geojson", doc))


def test_points_parse_and_refuse():
    assert GeoPoint.parse("13.2, 108.1") == GeoPoint(13.2, 108.1, None)
    assert GeoPoint.parse("13.2,108.1,650") == GeoPoint(13.2, 108.1, 650.0)
    for bad in ("13.2", "a,b", "13,108,1,2", "95,108", "13,nan"):
        with pytest.raises(InputError):
            GeoPoint.parse(bad)


def test_shipped_scenarios_load():
    for p in MISSIONS.glob("*.toml"):
        sc = load_scenario(p)
        assert sc.dem_paths[0].exists() and sc.zones and sc.name


def test_scenario_with_zones_file_and_settings(tmp_path):
    write(tmp_path, "z.geojson", fc(point(108.05, 13.23, radius_m=500)))
    p = write(
        tmp_path,
        "s.toml",
        """
name = "t"
dem = "x.tif"
start = "13.21,108.005"
goal = [13.262, 108.105, 700]
zones_file = "z.geojson"
[[zones]]
lat = 13.25
lon = 108.07
diameter_m = 900
[planner]
seed = 4
clearance_m = 80
""",
    )
    sc = load_scenario(p)
    assert sc.dem_paths == [tmp_path / "x.tif"]
    assert sc.goal.alt_m == 700 and len(sc.zones) == 2 and sc.settings == {"seed": 4, "clearance_m": 80}


@pytest.mark.parametrize(
    "text, message",
    [
        ("start = [1, 2]\ngoal = [1, 3]\n", "missing 'dem'"),
        ('dem = "x"\nstart = [1, 2]\ngoal = [1, 3]\nspeed = 3\n', "unknown key"),
        ('dem = "x"\nstart = [1]\ngoal = [1, 3]\n', "start"),
        ('dem = "x"\nstart = [1, 2]\ngoal = [1, 3]\n[[zones]]\nlat = 1\n', "lat, lon"),
        ("dem = 3\nstart = [1, 2]\ngoal = [1, 3]\n", "'dem' must be"),
    ],
)
def test_malformed_scenarios_are_refused(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        load_scenario(write(tmp_path, "s.toml", text))


def test_unknown_planner_setting_is_refused(tmp_path, dems):
    from mavplan.planner import PlanSettings

    with pytest.raises(InputError, match="unknown planner setting"):
        PlanSettings().updated(speed=3)
    for bad in ({"seed": -1}, {"waypoints": 0}, {"frame": "agl"}, {"end": "crash"}, {"w": "x"}):
        with pytest.raises(InputError):
            PlanSettings().updated(**bad)


def test_one_coercion_types_cells_toml_and_options_alike(tmp_path):
    """``request.coerce``: a routes file's cell is read by its setting's kind; a typed value (TOML,
    an option, a call) is kept, but an integer stands for a float setting's float; a TOML string
    stays a string, which the validation refuses for a flag or a number."""
    from mavplan.request import PlanSettings, coerce

    cells = {"clearance_m": (" 80 ", 80.0), "seed": ("7", 7), "waypoints": ("AUTO", "auto"), "flyable": ("True", True),
             "algorithm": ("PSO", "pso"), "dem_crs": ("EPSG:4326", "EPSG:4326"), "dem_band": ("2", 2)}  # fmt: skip
    for key, (text, value) in cells.items():
        got = coerce(key, text, "r.csv: line 2", cell=True)
        assert got == value and type(got) is type(value), key
    with pytest.raises(InputError, match="r.csv: line 2: seed must be an integer, got 'x'"):
        coerce("seed", "x", "r.csv: line 2", cell=True)
    with pytest.raises(InputError, match="waypoints must be a single value"):
        coerce("waypoints", [3], "feature 0", cell=True)
    assert type(coerce("clearance_m", 80)) is float and coerce("seed", 4) == 4
    assert coerce("corridor", "false") == "false"  # (a TOML string: the validation refuses it)
    with pytest.raises(InputError, match=r"--w \(w in a scenario\) must be a non-negative number"):
        coerce("w", 10**400)  # (it was a TypeError from numpy)
    sc = tmp_path / "s.toml"
    sc.write_text('dem = "x.tif"\nstart = [13.21, 108.005]\ngoal = [13.262, 108.105]\n[planner]\nclearance_m = 80\n')
    s = PlanSettings.resolve(load_scenario(sc).settings, {})
    assert s.clearance_m == 80.0 and type(s.clearance_m) is float  # as --clearance 80 gives it


@pytest.mark.parametrize("command", ["plan", "batch"])
def test_click_types_an_option_as_the_coercion_types_its_cell(command):
    """click parses the options; a routes file's cell goes through ``request.coerce``: the same
    text is the same value either way (a batch's option and its column mean the same)."""
    import click

    from mavplan.cli import main
    from mavplan.request import CHOICES, KINDS, coerce

    samples = {"float": ["50", "12.5", "1e2", "0"], "int": ["0", "3", "42"], "str": ["EPSG:4326"]}
    cmd = main.commands[command]
    ctx = click.Context(cmd)
    checked = set()
    for param in cmd.params:
        if param.name not in KINDS or getattr(param, "is_flag", False):  # (a flag has no text to type)
            continue
        texts = samples[KINDS[param.name]]
        if param.name in CHOICES:
            texts = [t for name in CHOICES[param.name] for t in (name, name.upper())]
        elif param.name == "waypoints":
            texts = ["auto", "AUTO", "7"]
        elif param.name == "dem_band":
            texts = ["1", "2"]
        for text in texts:
            want = coerce(param.name, text, "r.csv", cell=True)
            got = param.type_cast_value(ctx, text)
            assert got == want and type(got) is type(want), (param.name, text, got, want)
        checked.add(param.name)
    assert {"clearance_m", "algorithm", "waypoints", "seed", "frame", "end", "dem_band"} <= checked


def test_wpl_text_round_trip():
    items = build_mission(
        [13.2, 13.21, 13.22],
        [108.0, 108.01, 108.02],
        [500.0, 520.5, 540.25],
        home_alt_amsl_m=420.0,
        frame="relative",
        end="loiter",
    )
    text = format_wpl(items)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110" and all(len(line.split("\t")) == 12 for line in lines[1:])
    assert lines[1].split("\t")[8] == "13.20000000"  # 8 decimals
    assert parse_wpl(text) == items
    assert [it.command for it in items] == [16, 22, 16, 16, 17]
    assert [it.alt_m for it in items] == [420.0, 80.0, 100.5, 120.25, 120.25]
    with pytest.raises(InputError, match="QGC WPL 110"):
        parse_wpl("QGC WPL 100\n")
    with pytest.raises(InputError, match="12"):
        parse_wpl("QGC WPL 110\n0\t1\t0\n")


def test_scenario_error_is_an_input_error():
    assert issubclass(ScenarioError, InputError)
