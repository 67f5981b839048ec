"""QGroundControl .plan, GeoJSON and KML: written, read back, and held to their specifications."""

from __future__ import annotations

import json
import re
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mavplan.errors import InputError
from mavplan.formats import read_mission, read_wpl
from mavplan.formats.qgcplan import parse_plan
from mavplan.scenario import load_scenario
from mavplan.zones import zones_to_geojson

from .conftest import MISSIONS, invoke


@pytest.fixture(scope="module")
def planned(tmp_path_factory, default_plan):
    """The Daklak mission as .waypoints and .plan (with its zones), from `mavplan plan`."""
    d = tmp_path_factory.mktemp("f")
    r, wpl = default_plan(MISSIONS / "daklak.toml")
    assert r.exit_code == 0, r.output
    shutil.copyfile(wpl, d / "m.waypoints")
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", "--out", d / "m.plan")
    assert r.exit_code == 0, r.output
    zones = d / "zones.geojson"
    zones.write_text(json.dumps(zones_to_geojson(load_scenario(MISSIONS / "daklak.toml").zones)))
    return d


def test_plan_round_trip_equals_the_wpl_mission(planned):
    assert read_mission(planned / "m.plan") == read_wpl(planned / "m.waypoints")


def test_plan_has_the_fields_qgroundcontrol_documents(planned):
    doc = json.loads((planned / "m.plan").read_text())
    assert (doc["fileType"], doc["version"], type(doc["groundStation"])) == ("Plan", 1, str)
    m = doc["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 1)
    assert isinstance(m["cruiseSpeed"], int) and isinstance(m["hoverSpeed"], int)  # Mission Planner's int fields
    home = m["plannedHomePosition"]
    assert len(home) == 3 and all(isinstance(v, float) for v in home)
    wpl = read_wpl(planned / "m.waypoints")
    assert home == [wpl[0].lat_deg, wpl[0].lon_deg, wpl[0].alt_m]
    assert [it["doJumpId"] for it in m["items"]] == list(range(1, len(wpl)))
    for item, ref in zip(m["items"], wpl[1:]):
        assert item["type"] == "SimpleItem" and item["autoContinue"] is True
        assert isinstance(item["command"], int) and isinstance(item["frame"], int)
        assert item["params"] == [ref.param1, ref.param2, ref.param3, ref.param4, ref.lat_deg, ref.lon_deg, ref.alt_m]
        assert item["AltitudeMode"] == 2 and item["Altitude"] == ref.alt_m and item["AMSLAltAboveTerrain"] is None
    fence = doc["geoFence"]
    assert fence["version"] == 2 and fence["polygons"] == []
    assert doc["rallyPoints"] == {"version": 2, "points": []}


def test_plan_fence_holds_the_zones(planned, tmp_path):
    out = tmp_path / "z.plan"
    r = invoke("convert", planned / "m.waypoints", out, "--zones", planned / "zones.geojson")
    assert r.exit_code == 0, r.output
    circles = json.loads(out.read_text())["geoFence"]["circles"]
    zones = load_scenario(MISSIONS / "daklak.toml").zones
    assert [(c["circle"]["center"], c["circle"]["radius"], c["inclusion"], c["version"]) for c in circles] == [
        ([z.lat_deg, z.lon_deg], z.radius_m, False, 1) for z in zones
    ]


def test_relative_frames_map_to_qgc_altitude_modes(tmp_path, dems):
    out = tmp_path / "rel.plan"
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", "--out", out, "--frame", "relative")
    assert r.exit_code == 0, r.output
    items = json.loads(out.read_text())["mission"]["items"]
    assert {(i["frame"], i["AltitudeMode"]) for i in items} == {(3, 1)}


def test_bad_plans_are_refused():
    with pytest.raises(InputError, match="not a QGroundControl plan"):
        parse_plan({"fileType": "Other"})
    good_home = {"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": [{"type": "ComplexItem"}]}}
    with pytest.raises(InputError, match="complex items"):
        parse_plan(good_home)


def test_geojson_is_rfc7946(planned, tmp_path):
    out = tmp_path / "m.geojson"
    r = invoke("convert", planned / "m.waypoints", out, "--zones", planned / "zones.geojson")
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["type"] == "FeatureCollection"
    wpl = read_wpl(planned / "m.waypoints")
    line = doc["features"][0]["geometry"]
    assert line["type"] == "LineString"
    lon, lat, alt = line["coordinates"][0]
    assert (lon, lat, alt) == (wpl[0].lon_deg, wpl[0].lat_deg, wpl[0].alt_m)  # [lon, lat, alt]
    for f in doc["features"]:
        assert f["type"] == "Feature" and isinstance(f["properties"], dict)
        g = f["geometry"]
        rings = (
            g["coordinates"]
            if g["type"] == "Polygon"
            else [g["coordinates"]]
            if g["type"] == "LineString"
            else [[g["coordinates"]]]
        )
        for ring in rings:
            for pos in ring:
                assert -180 <= pos[0] <= 180 and -90 <= pos[1] <= 90 and len(pos) in (2, 3)
        if g["type"] == "Polygon":
            ring = g["coordinates"][0]
            area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring[:-1], ring[1:]))
            assert ring[0] == ring[-1] and len(ring) >= 4 and area2 > 0  # closed, counter-clockwise
    assert sum(f["geometry"]["type"] == "Polygon" for f in doc["features"]) == 5


def test_kml_parses_and_has_absolute_altitudes(planned, tmp_path):
    out = tmp_path / "m.kml"
    assert invoke("convert", planned / "m.plan", out).exit_code == 0
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(out).getroot()
    line = root.find(".//k:LineString", ns)
    assert line.find("k:altitudeMode", ns).text == "absolute" and line.find("k:extrude", ns).text == "1"
    coords = [tuple(map(float, c.split(","))) for c in line.find("k:coordinates", ns).text.split()]
    wpl = read_wpl(planned / "m.waypoints")
    assert coords[0] == pytest.approx((wpl[0].lon_deg, wpl[0].lat_deg, wpl[0].alt_m), abs=1e-6)
    # the takeoff climbs above home's ground; the legs are the mission's, altitude for altitude
    assert coords[1][2] > wpl[0].alt_m
    assert {round(c[2], 2) for c in coords[1:]} <= {round(it.alt_m, 2) for it in wpl[1:]}


def test_check_reads_plan_files(planned, dems):
    r = invoke("check", planned / "m.plan", "--dem", dems / "daklak.tif", "--zones", planned / "zones.geojson")
    assert r.exit_code == 0 and "PASS" in r.output, r.output


def test_plot_command_and_plan_plot_write_every_figure(planned, tmp_path, dems):
    import matplotlib.image

    out = tmp_path / "figs"
    r = invoke(
        "plot",
        planned / "m.plan",
        "--dem",
        dems / "daklak.tif",
        "--zones",
        planned / "zones.geojson",
        "--out-dir",
        out,
        "--svg",
    )
    assert r.exit_code == 0, r.output
    for kind in ("plan", "profile", "3d"):
        png, svg = out / f"m_{kind}.png", out / f"m_{kind}.svg"
        assert svg.stat().st_size > 10_000 and svg.read_text().lstrip().startswith("<?xml")
        h, w = matplotlib.image.imread(png).shape[:2]
        assert w >= 700 and h >= 400 and png.stat().st_size > 20_000
    r = invoke(
        "plan",
        "--scenario",
        MISSIONS / "daklak.toml",
        "--out",
        tmp_path / "p.waypoints",
        "--plot",
        tmp_path / "p",
        "--quiet",
    )
    assert r.exit_code == 0, r.output
    assert {p.name for p in (tmp_path / "p").glob("*.png")} == {
        "p_plan.png",
        "p_profile.png",
        "p_3d.png",
        "p_convergence.png",
    }


def _red_pixels(png) -> int:
    import matplotlib.image

    rgb = matplotlib.image.imread(png)[..., :3]
    return int(((rgb[..., 0] > 0.85) & (rgb[..., 1] < 0.2) & (rgb[..., 2] < 0.2)).sum())


def test_plot_marks_what_fails_in_red_and_exits_1(planned, tmp_path, dems):
    """The same mission with one waypoint put 141 m into the ground: the plot is drawn, every
    figure shows red (the failing legs, the worst point) where the good mission's show none,
    the worst point is the one check names, and the exit is 1."""
    import dataclasses

    from mavplan.check_dem import check_against_dem
    from mavplan.formats import write_mission
    from mavplan.plots import Drawing

    items = read_mission(planned / "m.plan")
    k = next(k for k, it in enumerate(items) if k > 3 and it.command == 16)
    low = [*items[:k], dataclasses.replace(items[k], alt_m=items[k].alt_m - 141.0), *items[k + 1 :]]
    bad = tmp_path / "low.waypoints"
    write_mission(low, bad)
    for mission, code in ((planned / "m.plan", 0), (bad, 1)):
        out = tmp_path / mission.stem
        r = invoke("plot", mission, "--dem", dems / "daklak.tif", "--out-dir", out)
        assert r.exit_code == code, r.output
        red = [_red_pixels(out / f"{mission.stem}_{kind}.png") for kind in ("plan", "profile", "3d")]
        assert all(n > 200 for n in red) if code else all(n < 20 for n in red), red
    assert "fails the check" in r.output and "drawn in red" in r.output
    result, _ = check_against_dem(low, [dems / "daklak.tif"])
    d = Drawing.of(result, np.zeros((0, 3)))
    assert d.bad_leg == [bool(leg.flags) for leg in result.legs] and any(d.bad_leg)
    worst = min((leg for leg in result.legs if not leg.clearance_ok), key=lambda leg: leg.short_clearance_m)
    assert f"leg {worst.index}: {worst.short_clearance_m:.0f} m" in [text for *_, text in d.lows]


def test_json_summary(tmp_path, dems):
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", "--out", out, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["feasible"] is True and doc["written"] is True and doc["outputs"] == [str(out)]
    assert set(doc["cost"]) == {"length", "altitude", "collision", "danger", "turn", "climb", "total"}
    assert doc["check"]["ok"] and doc["check"]["min_clearance_m"] >= 50 and 0 < doc["evaluations"] <= 9060
    assert doc["seeded"] is True and doc["runs"] == 1 and doc["waypoints"] == len(read_wpl(out)) - 4
    assert doc["timings_s"]["total"] > 0


def test_progress_bar_only_on_a_terminal(monkeypatch, capsys):
    import sys

    from mavplan.cli import plan as cli

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli.optimise_progress() is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = cli.optimise_progress()
    bar(9060, 9060, 0.41, True)
    err = capsys.readouterr().err
    assert "9060/9060 evaluations, best 0.4100, feasible yes" in err and "#" * 30 in err
    bar(9060, 9060, 0.41, False)  # feasibility is the cost's own verdict, not a threshold on the cost
    assert "feasible not yet" in capsys.readouterr().err


def test_a_plans_own_geofence_is_what_check_and_plot_judge_it_against(planned, tmp_path, dems):
    """A .plan's exclusion circles are its danger zones when no --zones is given (they used to
    be dropped): check finds the same incursion as with the zones given as GeoJSON; a fence
    mavplan cannot model (polygons, inclusion) is refused in one line."""
    rtl = tmp_path / "rtl.waypoints"
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", "--end", "rtl", "--force", "--out", rtl, "--quiet")
    assert r.exit_code == 0, r.output
    plan = tmp_path / "rtl.plan"
    zones = planned / "zones.geojson"
    assert invoke("convert", rtl, plan, "--zones", zones).exit_code == 0
    dem = str(dems / "daklak.tif")
    own = invoke("check", plan, "--dem", dem)
    given = invoke("check", rtl, "--dem", dem, "--zones", zones)
    assert own.exit_code == given.exit_code == 1
    inside = [line for line in own.stdout.splitlines() if "inside danger zones" in line and line.startswith("  - ")]
    assert inside and inside == [line for line in given.stdout.splitlines() if "inside danger zones" in line
                                 and line.startswith("  - ")]  # fmt: skip
    assert "zones of the geofence of rtl.plan" in own.stderr
    doc = json.loads(plan.read_text())
    doc["geoFence"]["polygons"] = [{"version": 1, "inclusion": False, "polygon": [[13.2, 108.0], [13.3, 108.0]]}]
    plan.write_text(json.dumps(doc))
    r = invoke("check", plan, "--dem", dem)
    assert r.exit_code == 2 and r.stderr.strip().endswith(
        "polygons, which mavplan does not model; give --zones instead"
    )


def test_a_plans_own_fence_is_judged_even_when_zones_are_given(planned, tmp_path, dems):
    """A .plan's fence circle on the route is judged together with --zones (it used to be dropped
    when --zones was given, and the check passed): the vehicle holds that fence whatever we were told."""
    doc = json.loads((planned / "m.plan").read_text())
    lat, lon = doc["mission"]["items"][len(doc["mission"]["items"]) // 2]["params"][4:6]  # a waypoint on the route
    doc["geoFence"]["circles"].append({"version": 1, "inclusion": False, "circle": {"center": [lat, lon],
                                                                                      "radius": 300.0}})  # fmt: skip
    fenced = tmp_path / "fenced.plan"
    fenced.write_text(json.dumps(doc))
    dem = str(dems / "daklak.tif")
    clean = invoke("check", planned / "m.plan", "--dem", dem, "--zones", planned / "zones.geojson")
    assert clean.exit_code == 0, clean.output
    r = invoke("check", fenced, "--dem", dem, "--zones", planned / "zones.geojson")
    assert r.exit_code == 1, r.output
    assert any("inside danger zones" in line for line in r.stdout.splitlines()), r.stdout
    assert "and the geofence of fenced.plan" in r.stderr


def test_a_plans_rally_points_are_where_check_sends_the_failsafe_rtl(planned, tmp_path, dems):
    """ArduPlane's RTL flies to the nearest rally point (within RALLY_LIMIT_KM) at its altitude: a
    .plan's rally point 5 m above home, 4.6 km out, is where ``check`` judges the failsafe going,
    and it hits the terrain there; ``--strict-failsafe`` refuses the mission for it. ``convert``,
    which would drop the rally points, still refuses them in one line."""
    doc = json.loads((planned / "m.plan").read_text())
    home = doc["mission"]["plannedHomePosition"]
    doc["rallyPoints"]["points"] = [[home[0] + 0.03, home[1] + 0.03, 5.0]]  # 4.6 km out, 5 m above home
    rally = tmp_path / "rally.plan"
    rally.write_text(json.dumps(doc))
    r = invoke("check", str(rally), "--dem", str(dems / "daklak.tif"))
    assert "the failsafe RTL may go to 1 rally point(s) (the rallyPoints of rally.plan)" in r.output, r.output
    warning = [line for line in r.output.splitlines() if line.startswith("warning: a failsafe RTL (to home or 1")]
    assert warning and "hits the terrain" in warning[0], r.output
    strict = invoke("check", str(rally), "--dem", str(dems / "daklak.tif"), "--strict-failsafe")
    assert strict.exit_code == 1 and "--strict-failsafe: a failsafe RTL (to home or 1" in strict.output
    r = invoke("convert", str(rally), str(tmp_path / "r.waypoints"))
    assert r.exit_code == 2, r.output
    assert "1 rally point;" in r.stderr and "Traceback" not in r.output
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.waypoints").exists()
    doc["rallyPoints"] = {"version": 2, "points": "x"}
    rally.write_text(json.dumps(doc))
    assert invoke("check", rally, "--dem", dems / "daklak.tif").exit_code == 2


def test_a_zone_off_the_dem_is_said_out_loud(tmp_path, dems):
    far = tmp_path / "far.geojson"
    point = {"type": "Point", "coordinates": [100.0, 10.0]}
    zone = {"type": "Feature", "geometry": point, "properties": {"radius_m": 500, "name": "Far"}}
    far.write_text(json.dumps({"type": "FeatureCollection", "features": [zone]}))
    r = invoke(
        "plan",
        "--dem",
        dems / "daklak.tif",
        "--start",
        "13.21,108.005",
        "--goal",
        "13.262,108.105",
        "--zones",
        far,
        "--out",
        tmp_path / "m.waypoints",
        "--quiet",
    )
    assert r.exit_code == 0 and "danger zone Far at 10.000000,100.000000 lies off the DEM" in r.stderr, r.stderr
    assert "lat and lon swapped" in r.stderr


def _pixels_near(png, rgb_wanted, tolerance=0.05) -> int:
    import matplotlib.image

    rgb = matplotlib.image.imread(png)[..., :3]
    return int((np.abs(rgb - np.array(rgb_wanted)) < tolerance).all(axis=-1).sum())


def _grey_pixels(png) -> int:  # the convergence plot's infeasible stretch (INFEASIBLE_COLOUR)
    return _pixels_near(png, (0.498, 0.561, 0.651))


def _feasible_pixels(png) -> int:  # its feasible stretch (matplotlib's tab:red)
    return _pixels_near(png, (0.839, 0.153, 0.157))


def test_the_convergence_trace_judges_feasibility_by_the_one_rule(dems, tmp_path):
    """Each batch's flag says whether its best path so far passes ``check`` once written as a
    mission (the one rule, judged here by check itself, not by the cost); an unseeded run starts
    infeasible and becomes feasible, so both verdicts are asserted; its figure shows both, a
    seeded plan's none of the grey."""
    from mavplan.check import check_mission
    from mavplan.planner import PlanSettings, mission_for, read_problem
    from mavplan.plots import run_convergence
    from mavplan.solve import judge_for, objective_for, optimiser_for, traced

    sc = load_scenario(MISSIONS / "daklak.toml")
    settings = PlanSettings(swarm_size=30, iterations=25, waypoints=4, seeded=False)
    problem = read_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
    cost, judge = objective_for(problem, settings), judge_for(problem, settings)
    inner, trace = traced(problem, cost, judge)
    bests = []

    def objective(u):  # keep each batch's best path so far, to check it independently
        total = inner(u)
        i = int(np.argmin(total))
        if not bests or total[i] < bests[-1][0]:
            bests.append((float(total[i]), problem.decode(u[i : i + 1])[0]))
        else:
            bests.append(bests[-1])
        return total

    optimiser_for(settings, problem.dim).minimise(objective, problem.dim, 0)
    assert [c for c, _ in bests] == trace.cost and len(trace.feasible) == 26
    verdicts = {}
    for (_, path), flag in zip(bests, trace.feasible):
        key = path.tobytes()
        if key not in verdicts:
            items = mission_for(problem, path, settings.frame)
            verdicts[key] = check_mission(items, problem.terrain, problem.zones_m, problem.limits, 50.0).ok
        assert flag == verdicts[key]
    assert not trace.feasible[0] and trace.feasible[-1]  # both verdicts occur
    png = run_convergence(trace, tmp_path / "unseeded", title="unseeded")[0]
    assert _grey_pixels(png) > 100 and _feasible_pixels(png) > 100

    r = invoke(
        "plan",
        "--scenario",
        MISSIONS / "daklak.toml",
        "--out",
        tmp_path / "s.waypoints",
        "--plot",
        tmp_path / "figs",
        "--quiet",
    )
    assert r.exit_code == 0, r.output
    seeded = tmp_path / "figs" / "s_convergence.png"
    assert _grey_pixels(seeded) < 20 and _feasible_pixels(seeded) > 100  # feasible from the first batch


def test_the_text_summary_and_json_are_one_summary(tmp_path):
    """What ``plan`` prints is :meth:`Plan.summary` as text; ``--json`` prints the same summary
    (strict JSON: no NaN or Infinity anywhere)."""
    from mavplan.cli.plan import summary_lines

    sc = MISSIONS / "dakrong.toml"
    text = invoke("plan", "--scenario", sc, "--out", tmp_path / "a.waypoints", "--quiet")
    js = invoke("plan", "--scenario", sc, "--out", tmp_path / "b.waypoints", "--json")
    assert text.exit_code == 0 and js.exit_code == 0
    doc = json.loads(js.stdout, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))

    def timeless(lines):
        return [re.sub(r"plan time [0-9.]+ s", "plan time T s", line) for line in lines]

    printed = text.stdout.splitlines()
    assert timeless(printed[: len(summary_lines(doc))]) == timeless(summary_lines(doc))
    assert doc["path_km"] == pytest.approx(float(re.search(r"path ([0-9.]+) km", text.stdout).group(1)), abs=0.006)
    # the one warning: the failsafe RTL home from the route (Dakrong's crosses ridges and zones)
    assert doc["check"]["warnings"] == [doc["check"]["failsafe"]["line"]] and not doc["check"]["failsafe"]["ok"]
    assert any(line == f"warning: {doc['check']['failsafe']['line']}" for line in printed)
    assert doc["stopped"] in ("stalled", "iterations", "converged")


def test_a_check_with_nothing_flown_summarises_without_infinities():
    from mavplan.check import MissionCheck
    from mavplan.vehicle import VehicleLimits

    s = MissionCheck([], 50.0, VehicleLimits()).summary()
    assert s["min_clearance_m"] is None and s["steepest"] is None
    json.dumps(s, allow_nan=False)


# ----------------------------------------------------------------------------- rally points

RALLY_HOME = (13.21, 108.005, 401.96)  # home (lat, lon, AMSL) of the hand-made missions below


def _rally_mission():
    """A short mission (home at RALLY_HOME) and two rally points, 113 m and 80 m above home."""
    from mavplan.mission import MissionItem

    lat, lon, alt = RALLY_HOME
    items = [
        MissionItem(0, 0, 16, lat_deg=lat, lon_deg=lon, alt_m=alt, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=lat, lon_deg=lon, alt_m=60),
        MissionItem(2, 3, 16, lat_deg=13.23, lon_deg=108.03, alt_m=120),
    ]
    rally = [
        MissionItem(0, 3, 5100, lat_deg=13.2234567, lon_deg=108.0212345, alt_m=113),
        MissionItem(1, 3, 5100, lat_deg=13.24, lon_deg=108.05, alt_m=80),
    ]
    return items, rally


def test_a_plan_carries_rally_points_as_qgroundcontrols_version_2_and_reads_them_back(tmp_path):
    """QGC's plan.md: ``rallyPoints`` {"version": 2, "points": [[lat, lon, alt], ...]}, the altitude
    above home; the mission reads back unchanged, and the rally points as frame 3 items."""
    from mavplan.formats import read_rally, write_mission
    from mavplan.rally import rally_items

    items, _ = _rally_mission()
    # AMSL 514.5 and 481.96 over a home at 401.96: 112.54 m -> 113 (rounded up), exactly 80 m
    rally = rally_items([(13.2234567, 108.0212345, 514.5), (13.24, 108.05, 481.96)], RALLY_HOME[2])
    out = tmp_path / "r.plan"
    assert write_mission(items, out, rally=rally) == "plan"
    doc = json.loads(out.read_text())
    assert doc["rallyPoints"] == {"version": 2, "points": [[13.2234567, 108.0212345, 113], [13.24, 108.05, 80]]}
    back = read_rally(out)
    assert [(it.seq, it.frame, it.command, it.lat_deg, it.lon_deg, it.alt_m) for it in back] == [
        (0, 3, 5100, 13.2234567, 108.0212345, 113.0),
        (1, 3, 5100, 13.24, 108.05, 80.0),
    ]
    assert read_mission(out, rally_ok=True) == items
    with pytest.raises(InputError, match="2 rally points;"):  # the check's reader still refuses them
        read_mission(out)
    assert not list(tmp_path.glob("*.rally.waypoints"))  # a .plan needs no sidecar


def test_plan_rally_points_of_version_3_and_the_refused_ones():
    from mavplan.formats import parse_plan_rally

    def doc(rally):
        return {"fileType": "Plan", "mission": {}, "rallyPoints": rally}

    v3 = {"version": 3, "points": [{"coordinate": [13.2, 108.0, 450.0], "frame": 0},
                                   {"coordinate": [13.3, 108.1, 70], "frame": 3}]}  # fmt: skip
    got = parse_plan_rally(doc(v3), "p.plan")
    assert [(it.frame, it.lat_deg, it.lon_deg, it.alt_m) for it in got] == [(0, 13.2, 108.0, 450.0),
                                                                            (3, 13.3, 108.1, 70.0)]  # fmt: skip
    assert parse_plan_rally({"fileType": "Plan"}) == []
    assert parse_plan_rally(doc({"version": 2, "points": []})) == []
    bad = {
        "version 1": ({"version": 1, "points": [[13.2, 108.0, 5.0]]}, "version 1 is not read"),
        "no version": ({"points": []}, "with a version and points"),
        "points not a list": ({"version": 2, "points": "x"}, "points must be a list"),
        "two values": ({"version": 2, "points": [[13.2, 108.0]]}, "rally point 0 must be [lat, lon, alt]"),
        "null altitude": ({"version": 2, "points": [[13.2, 108.0, None]]}, "altitude must be a number"),
        "latitude 91": ({"version": 2, "points": [[91.0, 108.0, 5.0]]}, "latitude 91 is outside"),
        "v3 without frame": ({"version": 3, "points": [{"coordinate": [13.2, 108.0, 5.0]}]}, "and frame"),
        "v3 terrain frame": ({"version": 3, "points": [{"coordinate": [13.2, 108.0, 5.0], "frame": 10}]},
                             "frame 10"),
    }  # fmt: skip
    for name, (rally, fragment) in bad.items():
        with pytest.raises(InputError) as refused:
            parse_plan_rally(doc(rally), "p.plan")
        message = str(refused.value)
        assert fragment in message and message.startswith("p.plan: ") and "\n" not in message, (name, message)


@pytest.mark.parametrize("ext", [".waypoints", ".txt"])
def test_formats_without_rally_points_get_a_sidecar_mavproxy_and_pymavlink_read(ext, tmp_path):
    """Beside a QGC WPL file (which cannot carry rally points), STEM.rally.waypoints: QGC WPL 110 of
    the 5100 items, read by pymavlink's MissionItemProtocol_Rally (MAVProxy's rally loader, in its own
    process: it needs MAVLink 2 from the start) as the same points; the mission file is unchanged."""
    import os
    import subprocess
    import sys

    from mavplan.formats import rally_sidecar, read_rally, write_mission

    items, rally = _rally_mission()
    out = tmp_path / f"m{ext}"
    plain = tmp_path / f"plain{ext}"
    fmt = write_mission(items, out, rally=rally)
    assert fmt == write_mission(items, plain)  # the return value is the format, as before
    sidecar = tmp_path / "m.rally.waypoints"
    assert rally_sidecar(out) == sidecar and sidecar.is_file()
    assert out.read_text() == plain.read_text().replace("plain", "m")
    assert not (tmp_path / "plain.rally.waypoints").exists()
    lines = sidecar.read_text().splitlines()
    assert lines[0] == "QGC WPL 110" and [line.split("\t")[2:4] for line in lines[1:]] == [["3", "5100"]] * 2
    assert read_rally(sidecar) == rally
    script = (
        "import json, sys\nfrom pymavlink import mavwp\nloader = mavwp.MissionItemProtocol_Rally()\n"
        "loader.load(sys.argv[1])\nw = [loader.item(i) for i in range(loader.count())]\n"
        "print(json.dumps([[x.mission_type, x.seq, x.frame, x.command, x.x, x.y, x.z] for x in w]))\n"
    )
    p = subprocess.run([sys.executable, "-c", script, str(sidecar)], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "MAVLINK20": "1"})  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout) == [
        [2, 0, 3, 5100, 13.2234567, 108.0212345, 113.0],  # mission_type RALLY, seq, frame, command, x, y, z
        [2, 1, 3, 5100, 13.24, 108.05, 80.0],
    ]


@pytest.mark.parametrize("ext", [".geojson", ".kml"])
def test_files_for_viewing_get_no_rally_sidecar(ext, tmp_path):
    """GeoJSON and KML are written for viewing, never uploaded: no sidecar beside them, and one
    already there (it would be no ground station's) is left alone."""
    from mavplan.formats import write_mission

    items, rally = _rally_mission()
    write_mission(items, tmp_path / f"m{ext}", rally=rally)
    assert sorted(f.name for f in tmp_path.iterdir()) == [f"m{ext}"]
    (tmp_path / "m.rally.waypoints").write_text("left")
    write_mission(items, tmp_path / f"m{ext}")
    assert (tmp_path / "m.rally.waypoints").read_text() == "left"


def test_a_mission_written_without_rally_points_removes_the_old_sidecar(tmp_path, monkeypatch):
    """An old STEM.rally.waypoints never goes up with a new mission: writing a QGC WPL mission
    without rally points removes it, with the write. A write that fails (bad items, or the commit
    itself) leaves both files as they were."""
    import dataclasses

    from mavplan.fileio import OutputSet
    from mavplan.formats import mission_rally, rally_sidecar, stale_rally_sidecar, write_mission

    items, rally = _rally_mission()
    out = tmp_path / "m.waypoints"
    write_mission(items, out, rally=rally)
    side = rally_sidecar(out)
    before = (out.read_text(), side.read_text())
    assert mission_rally(out)[0] == rally and stale_rally_sidecar(out) == side
    assert stale_rally_sidecar(out, rally=rally) is None and stale_rally_sidecar(tmp_path / "m.kml") is None

    with pytest.raises(InputError):
        write_mission([items[0], dataclasses.replace(items[1], lat_deg=300.0)], out)
    real = OutputSet.commit

    def failing(self):
        assert not side.exists()  # set aside while the new files go in place
        raise InputError("the disk is full")

    monkeypatch.setattr(OutputSet, "commit", failing)
    with pytest.raises(InputError, match="the disk is full"):
        write_mission(items[:2], out)
    monkeypatch.setattr(OutputSet, "commit", real)
    assert (out.read_text(), side.read_text()) == before and sorted(f.name for f in tmp_path.iterdir()) == [
        "m.rally.waypoints",
        "m.waypoints",
    ]  # (nothing set aside is left behind)

    write_mission(items[:2], out)
    assert not side.exists() and mission_rally(out) == ([], "")
    assert len(out.read_text().splitlines()) == 3  # the new, two-item mission
    assert sorted(f.name for f in tmp_path.iterdir()) == ["m.waypoints"]
    side.mkdir()  # a folder of that name is no sidecar: nothing reads it, nothing removes it
    write_mission(items, out)
    assert side.is_dir()


def test_a_rally_file_written_by_mavproxy_is_read_and_a_mission_is_not_a_rally_file(tmp_path):
    """MAVProxy's ``rally save`` writes QGC WPL 110 with %f columns (this text is what MAVProxy 1.8.75
    saved from the MAVSDK vehicle holding two points; tests/test_link.py runs it live); a mission file
    given as a rally file is refused in one line."""
    from mavplan.formats import read_rally, write_mission

    saved = tmp_path / "saved.txt"
    saved.write_text(
        "QGC WPL 110\n"
        "0\t0\t3\t5100\t0.000000\t0.000000\t0.000000\t0.000000\t13.220000\t108.020000\t113.000000\t1\n"
        "1\t0\t3\t5100\t0.000000\t0.000000\t0.000000\t0.000000\t13.230000\t108.030000\t80.000000\t1\n"
    )
    assert [(it.frame, it.command, it.lat_deg, it.lon_deg, it.alt_m) for it in read_rally(saved)] == [
        (3, 5100, 13.22, 108.02, 113.0),
        (3, 5100, 13.23, 108.03, 80.0),
    ]
    items, _ = _rally_mission()
    mission = tmp_path / "m.waypoints"
    write_mission(items, mission)
    with pytest.raises(InputError) as refused:
        read_rally(mission)
    assert str(refused.value) == (
        "m.waypoints: item 0: command 16 is not a rally point (MAV_CMD_NAV_RALLY_POINT, 5100)"
    )
    with pytest.raises(InputError, match="hold no rally points"):
        read_rally(tmp_path / "m.kml")


def test_a_bad_rally_list_writes_neither_file(tmp_path):
    import dataclasses

    from mavplan.formats import write_mission

    items, rally = _rally_mission()
    for bad, fragment in (
        ([rally[0], dataclasses.replace(rally[1], command=16)], "command 16 is not a rally point"),
        ([dataclasses.replace(rally[0], seq=1)], "has seq 1"),
    ):
        for name in ("m.waypoints", "m.plan"):
            with pytest.raises(InputError, match=fragment):
                write_mission(items, tmp_path / name, rally=bad)
    amsl = [dataclasses.replace(rally[0], frame=0, alt_m=514.0)]
    with pytest.raises(InputError, match="a .plan holds rally points above home"):
        write_mission(items, tmp_path / "m.plan", rally=amsl)
    assert list(tmp_path.iterdir()) == []
    write_mission(items, tmp_path / "m.waypoints", rally=amsl)  # QGC WPL carries the AMSL frame as it is
    assert (tmp_path / "m.rally.waypoints").read_text().splitlines()[1].split("\t")[2] == "0"
