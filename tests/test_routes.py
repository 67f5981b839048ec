"""The shipped scenarios and the hard routes of ``missions/routes``: a safe mission first time
where one exists, and an honest "no path" in one line where the grid search proves there is none.

Every scenario and solvable route is planned at the defaults (seed 0) through the command line, written,
checked afresh by ``mavplan check`` and tested against the raw DEM pixels
(``tests/raw_pixels.py``). ``scripts/routes.py`` runs the same over seeds 0-9 and a second
configuration.
"""

from __future__ import annotations

import json
import re

import pytest

from mavplan.formats import read_wpl
from mavplan.scenario import load_scenario
from mavplan.zones import zones_to_geojson

from .conftest import MISSIONS, SCENARIOS, assert_mavwp_reads, invoke
from .raw_pixels import raw_pixel_margins

ROUTES = sorted((MISSIONS / "routes").glob("*.toml"))


def expected(path) -> str:
    """What the route's file says it must give: ``mission`` or ``no path``."""
    for line in path.read_text().splitlines():
        if line.startswith("# expected:"):
            return line.split(":", 1)[1].strip()
    raise AssertionError(f"{path.name} says nothing of what to expect")


SOLVABLE = [p for p in ROUTES if expected(p) == "mission"]
NO_PATH = [p for p in ROUTES if expected(p) == "no path"]


def test_the_routes_cover_what_the_issue_names():
    assert len(SOLVABLE) >= 6 and len(NO_PATH) >= 3
    assert max(len(load_scenario(p).zones) for p in SOLVABLE) >= 12


@pytest.mark.parametrize("route", SCENARIOS + SOLVABLE, ids=lambda p: p.stem)
def test_a_solvable_route_gives_a_mission_that_check_and_the_raw_pixels_pass(route, tmp_path, default_plan):
    r, out = default_plan(route)
    assert r.exit_code == 0, r.output
    assert "feasible: yes" in r.output
    items = read_wpl(out)
    assert_mavwp_reads(out, items)  # pymavlink's own reader sees the same items
    assert [it.command for it in items][:2] == [16, 22] and items[-1].command == 17
    assert all(it.command in (16, 31) for it in items[2:-1])
    assert items[0].frame == 0 and items[0].current == 1
    # home is on the ground at the start, the takeoff climbs above it
    sc = load_scenario(route)
    assert (items[0].lat_deg, items[0].lon_deg) == pytest.approx((sc.start.lat_deg, sc.start.lon_deg))
    assert items[1].alt_m > items[0].alt_m

    # mavplan check, reading the file and the DEM afresh
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(zones_to_geojson(sc.zones)))
    checked = invoke("check", out, "--dem", sc.dem_paths[0], "--zones", zones, catch_exceptions=False)
    assert checked.exit_code == 0, checked.output
    # independently of mavplan's geometry: every flown point against the DEM's own pixels
    m = raw_pixel_margins(items, sc.dem_paths[0], sc.zones)
    assert m.lowest_m >= 50.0, f"{m.lowest_m:.1f} m above the raw pixels"
    assert m.zone_margin_m > 0.0, "the path enters a zone"
    assert m.climb_out_margin_m >= 0.0, f"the climb-out is {-m.climb_out_margin_m:.1f} m under the take-off surface"


@pytest.mark.parametrize("route", SCENARIOS, ids=lambda p: p.stem)
def test_end_return_flies_a_planned_way_home_that_check_and_the_raw_pixels_pass(route, tmp_path, dems):
    """``--end return``: out to the goal, back on a circle there (NAV_LOITER_TO_ALT), a planned
    way home and a loiter over home; the whole mission passes check and the raw pixels."""
    from pyproj import Geod

    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", route, "--end", "return", "--out", out, catch_exceptions=False)
    assert r.exit_code == 0, r.output
    items = read_wpl(out)
    sc = load_scenario(route)
    turn = [k for k, it in enumerate(items) if it.command == 31 and k > 2]
    assert len(turn) == 1, [it.command for it in items]
    at_goal = items[turn[0]]
    assert (at_goal.lat_deg, at_goal.lon_deg) == pytest.approx((sc.goal.lat_deg, sc.goal.lon_deg))
    assert items[-1].command == 17 and (items[-1].lat_deg, items[-1].lon_deg) == pytest.approx(
        (sc.start.lat_deg, sc.start.lon_deg)
    )
    assert items[-1].alt_m >= items[1].alt_m  # over home at least at the takeoff's altitude
    back = items[turn[0] :]
    _, _, d = Geod(ellps="WGS84").inv(
        [it.lon_deg for it in back[:-1]], [it.lat_deg for it in back[:-1]],
        [it.lon_deg for it in back[1:]], [it.lat_deg for it in back[1:]],
    )  # fmt: skip
    _, _, direct = Geod(ellps="WGS84").inv(sc.goal.lon_deg, sc.goal.lat_deg, sc.start.lon_deg, sc.start.lat_deg)
    assert direct <= sum(d) <= 1.5 * direct  # a way home, not a wander
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(zones_to_geojson(sc.zones)))
    checked = invoke("check", out, "--dem", sc.dem_paths[0], "--zones", zones, catch_exceptions=False)
    assert checked.exit_code == 0, checked.output
    m = raw_pixel_margins(items, sc.dem_paths[0], sc.zones)
    assert m.lowest_m >= 50.0 and m.zone_margin_m > 0.0 and m.climb_out_margin_m >= 0.0, m


def test_end_rtl_says_what_the_straight_line_home_crosses_and_the_altitude_that_clears_it(tmp_path, dems):
    """RTL's line home from the Daklak goal crosses a ridge and zones: ``plan`` says where, and
    the RTL_ALTITUDE that clears the ridge, which ``check --params`` confirms (and one 5 m lower
    does not); it tells the user the zones need ``--end return``, and does not retry for 10 s."""
    route = MISSIONS / "daklak.toml"
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", route, "--end", "rtl", "--out", out, catch_exceptions=False)
    assert r.exit_code == 1 and "optimiser runs" not in r.output, r.output
    m = re.search(r"RTL_ALTITUDE (\d+) m \(now 100 m\) would clear it", r.output)
    assert m and "which no altitude clears" in r.output and "--end return" in r.output, r.output
    needed = int(m.group(1))
    assert (
        invoke("plan", "--scenario", route, "--end", "rtl", "--out", out, "--force", catch_exceptions=False).exit_code
        == 0
    )
    sc = load_scenario(route)
    for alt, clears in ((needed, True), (needed - 5, False)):
        params = tmp_path / "plane.parm"
        params.write_text(f"RTL_ALTITUDE {alt}\n")
        checked = invoke("check", out, "--dem", sc.dem_paths[0], "--params", params, catch_exceptions=False)
        rtl_low = [line for line in checked.output.splitlines() if "the RTL return" in line and "above terrain" in line]
        assert (rtl_low == []) == clears, checked.output


@pytest.mark.parametrize("route", NO_PATH, ids=lambda p: p.stem)
def test_an_unsolvable_route_exits_1_with_its_reason_and_writes_nothing(route, tmp_path, dems):
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", route, "--out", out, catch_exceptions=False)
    assert r.exit_code == 1, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("mavplan: error: no path: "), r.output
    if route.stem == "goal_ringed":  # the zones that shut the goal in are named
        assert all(f"R{i}" in lines[0] for i in range(1, 9)), lines[0]
    else:  # the climb's numbers: no course out of home clears the take-off surface, by how much
        m = re.search(r"at the (\d+) % design climb .*passes ([\d.]+) m (above|below the top of) the terrain where "
                      r"the surface needs ([\d.]+) m", lines[0])  # fmt: skip
        assert m and float(m[2]) * (1 if m[3] == "above" else -1) < float(m[4]) and 10 < int(m[1]) < 20, lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_steep_climb_has_no_flyable_mission_at_all(dems):
    """An independent proof, from the raw DEM pixels, that ``steep_climb_no_room`` is unsolvable,
    whatever the planner searches: every mission starts with the climb-out from home, straight at
    the steepest climb, and where it ends (to fly a leg or turn back to a loiter) the aircraft must
    be 50 m above the ground. On no course does a climb-out that stays above the ground (bilinear
    between pixel centres, as flown) and out of the zone ever get 45 m above it. The goal is
    1000 m above home and 2 km away."""
    import numpy as np
    import rasterio
    from pyproj import Geod

    from .raw_pixels import CLIMB

    geod = Geod(ellps="WGS84")
    sc = load_scenario(MISSIONS / "routes" / "steep_climb_no_room.toml")
    (zone,) = sc.zones
    with rasterio.open(sc.dem_paths[0]) as ds:
        h = ds.read(1).astype(float)
        inv = ~ds.transform

        def ground(lon, lat):
            col, row = inv * (np.asarray(lon), np.asarray(lat))
            c, r = col - 0.5, row - 0.5  # from pixel centres
            c0, r0 = np.floor(c).astype(int), np.floor(r).astype(int)
            fc, fr = c - c0, r - r0
            return (h[r0, c0] * (1 - fc) * (1 - fr) + h[r0, c0 + 1] * fc * (1 - fr)
                    + h[r0 + 1, c0] * (1 - fc) * fr + h[r0 + 1, c0 + 1] * fc * fr)  # fmt: skip

    lon0, lat0 = sc.start.lon_deg, sc.start.lat_deg
    home = float(ground(lon0, lat0))
    _, _, goal_m = geod.inv(lon0, lat0, sc.goal.lon_deg, sc.goal.lat_deg)
    assert sc.goal.alt_m - home >= 1000.0 and goal_m <= 2000.0
    d = np.arange(31.0, 3000.0, 2.0)  # the first cell is not judged
    best = -np.inf
    for course in np.arange(0.0, 360.0, 0.25):
        lon, lat, _ = geod.fwd(np.full(d.size, lon0), np.full(d.size, lat0), np.full(d.size, course), d)
        above = home + CLIMB * d - ground(lon, lat)
        _, _, to_zone = geod.inv(np.full(d.size, zone.lon_deg), np.full(d.size, zone.lat_deg), lon, lat)
        stop = np.flatnonzero((above < 0) | (to_zone < zone.radius_m))
        free = above[: stop[0]] if stop.size else above
        best = max(best, float(free.max(initial=-np.inf)))
    assert best < 45.0, best


def test_a_start_altitude_to_the_millimetre_is_flown_as_written(dems):
    """A start given as 453.005 m is written as 453.01 m: the cost must lay the path out as that
    mission is flown (no phantom loiter climb over home), so its per-leg judgement is check's."""
    from mavplan import flightpath as fp
    from mavplan.planner import PlanSettings, plan_problem, read_problem
    from mavplan.problem import GeoPoint
    from mavplan.solve import judge_for

    sc = load_scenario(MISSIONS / "daklak.toml")
    s = PlanSettings().updated(**sc.settings)
    ground = read_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, s).start_m[2]
    start = GeoPoint(sc.start.lat_deg, sc.start.lon_deg, float(ground) + 0.005)
    plan = plan_problem(read_problem(sc.dem_paths, start, sc.goal, sc.zones, s), s)
    assert plan.feasible
    assert 31 not in [it.command for it in plan.items]  # no loiter climb in the mission...
    table = judge_for(plan.problem, s).flight_table(plan.path_m)
    leg = plan.check.legs[0]  # ...nor in the cost's layout: the first leg is judged alike
    assert table[0, fp.TURN_ROOM] == pytest.approx(leg.turn_room_m, abs=1e-6)
    assert table[0, fp.GRADIENT] == pytest.approx(leg.gradient, abs=1e-9)
    assert table[0, fp.MIN_CLEARANCE] == pytest.approx(leg.min_clearance_m, abs=1e-6)


@pytest.mark.parametrize("side", [1, -1], ids=["north", "south"])
def test_a_start_beside_a_zone_is_not_called_missing_data(side, dems):
    """A zone 20 m from the start: its cell lies within a cell of the zone, which used to be
    reported as "the start is in a cell the DEM has no data for"."""
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.seed import NoPathError
    from mavplan.zones import DangerZone

    sc = load_scenario(MISSIONS / "daklak.toml")
    near = DangerZone(sc.start.lat_deg + side * 220.0 / 110_600.0, sc.start.lon_deg, 400.0, "Near")
    try:
        plan = plan_mission(sc.dem_paths, sc.start, sc.goal, [*sc.zones, near], PlanSettings(time_limit_s=1.0))
    except NoPathError as exc:
        assert "no data" not in str(exc) and "Near" in str(exc), str(exc)
    else:  # a plan (the CLI writes it only if feasible): a feasible one keeps out of the zone
        if plan.feasible:
            assert raw_pixel_margins(plan.items, sc.dem_paths[0], [near]).zone_margin_m > 0.0
