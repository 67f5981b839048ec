"""`mavplan check` on hand-made missions that each break one rule, and on every planned mission."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mavplan.check import check_mission
from mavplan.cost import PathCost
from mavplan.formats import format_wpl
from mavplan.geodesy import LocalFrame
from mavplan.mission import Command, Frame, MissionItem
from mavplan.terrain import TerrainGrid
from mavplan.vehicle import VehicleLimits, limits_from_params, read_params

from .conftest import GOOD, HOME, M_PER_DEG, MISSIONS, SCENARIOS, east, invoke, make_problem, mission, north, run_check
from .isa import isa_design_climb, isa_sigma


def test_a_good_mission_passes(tmp_path, flat_dem):
    r = run_check(tmp_path, mission(GOOD), flat_dem)
    assert r.exit_code == 0, r.output
    assert "PASS" in r.output and "leg" in r.output.splitlines()[0]
    assert len([line for line in r.output.splitlines() if line[:3].strip().isdigit()]) == 3


def test_relative_altitudes_are_resolved_against_home(tmp_path, flat_dem):
    # 100 m above home is 300 m AMSL, 100 m above this terrain; read as AMSL it would be underground
    assert run_check(tmp_path, mission(GOOD), flat_dem).exit_code == 0
    r = run_check(tmp_path, mission(GOOD, frame=Frame.GLOBAL), flat_dem)
    assert r.exit_code == 1 and "passes -100.0 m above terrain" in r.output
    terrain = [(la, lo, 100) for la, lo, _ in GOOD]  # frame 10: above the DEM's terrain, here the same
    assert run_check(tmp_path, mission(terrain, frame=Frame.GLOBAL_TERRAIN_ALT), flat_dem).exit_code == 0


def test_a_hairpin_turn_fails_only_the_turn(tmp_path, flat_dem):
    hairpin = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100), (north(200), east(30), 100)]
    r = run_check(tmp_path, mission(hairpin), flat_dem)
    assert r.exit_code == 1
    problems = [line for line in r.output.splitlines() if line.startswith("  - ")]
    # the hairpin needs far more than either leg holds: both legs at it are too short, nothing else fails
    assert len(problems) == 2 and all("too short for the turns" in p for p in problems), r.output
    assert "leg 1 is too short" in problems[0] and "leg 2 is too short" in problems[1]


def test_a_40_percent_climb_fails_only_the_gradient(tmp_path, flat_dem):
    # 400 m up in 1 km, from 300 to 700 m AMSL: the design climb at its top (TAS 22.8 m/s,
    # 0.8 x 5 m/s x sigma) is 16.7 %
    climb = [
        (HOME[0], HOME[1], 100),
        (north(1500), HOME[1], 100),
        (north(2500), HOME[1], 500),
        (north(5000), HOME[1], 500),
    ]
    r = run_check(tmp_path, mission(climb), flat_dem)
    assert r.exit_code == 1
    problems = [line for line in r.output.splitlines() if line.startswith("  - ")]
    assert round(100 * isa_design_climb(700.0)) == 17
    assert problems == ["  - leg 2 climbs at 40 % (limit 17 %)"], r.output
    # a slower climb rate in a parameter file makes a 15 % climb (300 to 450 m AMSL, under the
    # default 17.2 % there) fail too: 0.8 x 3 m/s x sigma gives 10.3 %
    params = tmp_path / "plane.parm"
    params.write_text("# saved by MAVProxy\nAIRSPEED_CRUISE 22\nTECS_CLMB_MAX,3.0\n")
    gentle = [
        (HOME[0], HOME[1], 100),
        (north(1500), HOME[1], 100),
        (north(2500), HOME[1], 250),
        (north(5000), HOME[1], 250),
    ]
    assert isa_design_climb(450.0, climb_mps=3.0) < 0.15 < isa_design_climb(450.0)
    assert run_check(tmp_path, mission(gentle), flat_dem).exit_code == 0
    r = run_check(tmp_path, mission(gentle), flat_dem, "--params", params)
    limit = round(100 * isa_design_climb(450.0, climb_mps=3.0))
    assert r.exit_code == 1 and f"climbs at 15 % (limit {limit} %)" in r.output, r.output


def test_a_descent_steeper_than_the_aircraft_follows_fails_and_a_continue_descent_passes(tmp_path, flat_dem):
    """TECS_SINK_MAX 5 m/s at the 29.9 m/s a descent at THR_MIN gathers (TECS_SINK_MIN 2 m/s, drag power as the
    cube of the airspeed) is a line of 16.5 % at 500 m: a 20 % leg fails the gradient, though 5 m/s at 22 m/s
    would be 22.6 %. NAV_CONTINUE_AND_CHANGE_ALT has no line to follow: it sinks at once, and is placed and
    judged at the steepest the aircraft comes down (5 m/s at the cruise airspeed)."""
    v = 22.0 / np.sqrt(isa_sigma(500.0)) * 2.5 ** (1.0 / 3.0)  # TAS at the leg's top, 300 m above home's 200 m
    assert round(100 * 5.0 / np.sqrt(v * v - 25.0)) == 17
    steep = [(HOME[0], HOME[1], 300), (north(2500), HOME[1], 300), (north(3500), HOME[1], 100),
             (north(5000), HOME[1], 100)]  # fmt: skip
    r = run_check(tmp_path, mission(steep), flat_dem)
    problems = [line for line in r.output.splitlines() if line.startswith("  - ")]
    assert r.exit_code == 1 and problems == ["  - leg 2 sinks at 20 % (limit 17 %)"], r.output
    items = mission([(HOME[0], HOME[1], 300), (north(2500), HOME[1], 300)])[:-1]
    items.append(MissionItem(len(items), Frame.GLOBAL_RELATIVE_ALT, Command.NAV_CONTINUE_AND_CHANGE_ALT, param1=2,
                             alt_m=100.0))  # fmt: skip
    items.append(MissionItem(len(items), Frame.GLOBAL_RELATIVE_ALT, Command.NAV_LOITER_UNLIM, lat_deg=north(5000),
                             lon_deg=HOME[1], alt_m=100.0))  # fmt: skip
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 0, r.output


def test_a_leg_through_a_zone_fails_only_the_zone(tmp_path, flat_dem):
    zones = tmp_path / "z.geojson"
    zones.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": {"type": "Point", "coordinates": [HOME[1], north(1500)]},
                        "properties": {"diameter_m": 600},
                    }
                ],
            }
        )
    )
    r = run_check(tmp_path, mission(GOOD), flat_dem, "--zones", zones)
    assert r.exit_code == 1
    problems = [line for line in r.output.splitlines() if line.startswith("  - ")]
    assert len(problems) == 1 and "leg 1 flies 600 m inside danger zones" in problems[0], r.output


def test_a_leg_grazing_a_ridge_between_bresenham_cells():
    """A high cell the line crosses but Bresenham does not visit: the paper's walk misses it, the check does not."""
    frame = LocalFrame(*HOME)
    h = np.full((40, 60), 200.0)
    # a leg from cell (row 10, col 30) to (row 13, col 40): Bresenham visits (12, 35), the line also crosses (11, 35)
    h[11, 35] = 290.0
    t = TerrainGrid(h, 0.0, 0.0, 30.0, frame, np.ones_like(h, bool))

    def centre(r, c):
        return 30 * c + 15, -(30 * r + 15)

    a, b = centre(10, 30), centre(13, 40)
    paper = make_problem(t, (*a, 330), (*b, 330), clearance_m=50)
    line = np.array([[(*a, 330), ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, 330), (*b, 330)]])
    assert PathCost(paper, corridor=False, flyable=False).terms(line).collision[0] == 0.0  # missed
    assert PathCost(paper, corridor=True, flyable=False).terms(line).collision[0] > 3.0  # the corridor sees it
    home = centre(10, 2)  # 840 m west of a: room for the climb-out to 330 m
    lat, lon = frame.to_geo(np.array([home[0], a[0], b[0]]), np.array([home[1], a[1], b[1]]))
    items = [
        MissionItem(0, 0, 16, lat_deg=float(lat[0]), lon_deg=float(lon[0]), alt_m=200.0, current=1),
        MissionItem(1, 0, 16, lat_deg=float(lat[1]), lon_deg=float(lon[1]), alt_m=330.0),
        MissionItem(2, 0, 16, lat_deg=float(lat[2]), lon_deg=float(lon[2]), alt_m=330.0),
        MissionItem(3, 0, 17, lat_deg=float(lat[2]), lon_deg=float(lon[2]), alt_m=330.0),  # no return home
    ]
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    assert [p for p in result.problems] == ["leg 2 passes 40.0 m above terrain (needs 50 m)"]


def test_climb_out_into_rising_terrain(tmp_path):
    frame = LocalFrame(*HOME)
    h = np.full((40, 40), 200.0)
    h[:, 25:] = 330.0  # a 130 m cliff from 150 m east of home (its first cell centre at 165 m)
    t = TerrainGrid(h, -20 * 30.0, 20 * 30.0, 30.0, frame, np.ones_like(h, bool))
    far = frame.to_geo(3000.0, 0.0)
    items = [
        MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0),
        MissionItem(2, 3, 16, lat_deg=float(far[0]), lon_deg=float(far[1]), alt_m=200.0),
    ]
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    # the dual surface (the highest of the four cells around each square) is the cliff's from
    # 135 m out, where the design climb to 400 m AMSL is 200 + 135 g m up; the take-off surface
    # needs 10 % of 135 m there
    g = isa_design_climb(400.0)
    expected = (
        f"the climb-out from home at its {100 * g:.1f} % design climb passes {200 + 135 * g - 330:.1f} m above the "
        "terrain (needs 13.5 m there: the take-off surface, 10 % of the distance from home up to 50 m)"
    )
    assert expected in result.problems, result.problems
    assert result.climb_out is not None and result.climb_out.lowest_from_home_m == pytest.approx(135.0)


@pytest.mark.parametrize("hill_m", [0.0, 120.0])
def test_the_way_back_to_a_loiter_over_home_is_flown_at_the_takeoff_altitude(hill_m):
    """NAV_TAKEOFF to 150 m above home runs 855 m east at the 17.5 % design climb before the
    aircraft turns back to its NAV_LOITER_TO_ALT over home: a 120 m rise 560-760 m east, which
    the loiter circle is far from, leaves the way back over it at the takeoff altitude 30 m above
    it, 20 m short of the clearance. It used to pass: the way back was not judged. (The climb-out
    meets the rise too, under the take-off surface: any rise it clears by the surface, the
    way back, higher and needing no more, clears.)"""
    frame = LocalFrame(*HOME)
    h = np.full((80, 80), 200.0)
    xs = -40 * 30.0 + (np.arange(80) + 0.5) * 30.0
    h[:, (xs > 560) & (xs < 760)] += hill_m
    t = TerrainGrid(h, -40 * 30.0, 40 * 30.0, 30.0, frame, np.ones_like(h, bool))
    wp = frame.to_geo(1000.0, 0.0)
    items = [
        MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=150.0),
        MissionItem(2, 3, 31, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=300.0),
        MissionItem(3, 3, 16, lat_deg=float(wp[0]), lon_deg=float(wp[1]), alt_m=300.0),
        MissionItem(4, 3, 17, lat_deg=float(wp[0]), lon_deg=float(wp[1]), alt_m=300.0),
    ]
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    g = isa_design_climb(350.0)  # up to 150 m above the 200 m home
    run_m = 150.0 / g
    assert 850 < run_m < 860 and result.climb_out.run_m == pytest.approx(run_m)  # beyond the rise
    if hill_m == 0.0:
        assert result.ok, result.problems
    else:
        # the rise's dual surface begins at the cell centre before its first (585 m): 555 m out
        climb_out = (
            f"the climb-out from home at its {100 * g:.1f} % design climb passes {200 + 555 * g - 320:.1f} m above "
            "the terrain (needs 50.0 m there: the take-off surface, 10 % of the distance from home up to 50 m)"
        )
        assert result.problems == [climb_out, "leg 1 passes 30.0 m above terrain (needs 50 m)"], result.problems


def _home_loiter_mission(frame, first_east_m: float) -> list:
    wp = frame.to_geo(first_east_m, 0.0)
    return [
        MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=150.0),
        MissionItem(2, 3, 31, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=300.0),
        MissionItem(3, 3, 16, lat_deg=float(wp[0]), lon_deg=float(wp[1]), alt_m=300.0),
        MissionItem(4, 3, 17, lat_deg=float(wp[0]), lon_deg=float(wp[1]), alt_m=300.0),
    ]


def test_the_way_back_after_either_half_turn_is_judged():
    """After turning back at the climb-out's end, 855 m east, the aircraft is two turn radii
    (104 m: the 52 m of TAS 22.5 m/s at the loiter's 500 m AMSL) to one side: a 130 m ridge
    75-110 m south of the course and 640-770 m east, clear of the climb-out and of both turn
    circles, is 20 m under the way back from the right-hand turn, which heads for home from
    (855, -104) (it passed, found by a review)."""
    frame = LocalFrame(*HOME)
    h = np.full((80, 80), 200.0)
    c = -40 * 30.0 + (np.arange(80) + 0.5) * 30.0
    h[np.ix_((-c > 75) & (-c < 110), (c > 640) & (c < 770))] += 130.0  # rows run north to south
    end, r = 150.0 / isa_design_climb(350.0), (22.0 / np.sqrt(isa_sigma(500.0))) ** 2 / 9.80665
    # the way back over the ridge's dual band (75-135 m south, 615-795 m east), not its turn circle
    assert -135 < -2 * r * 700 / end < -75 and end - np.sqrt(r**2 - (75 - r) ** 2) > 795
    t = TerrainGrid(h, -40 * 30.0, 40 * 30.0, 30.0, frame, np.ones_like(h, bool))
    result = check_mission(_home_loiter_mission(frame, 1000.0), t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    assert result.problems == ["leg 1 passes 20.0 m above terrain (needs 50 m)"], result.problems


@pytest.mark.parametrize("first_east_m", [100.0, 1500.0])
def test_before_a_loiter_over_home_the_climb_out_runs_past_a_near_first_waypoint(first_east_m):
    """NAV_TAKEOFF climbs on its course until its altitude (855 m out), wherever the first
    waypoint is: a ridge 300 m out that the climb meets is found with the first waypoint 100 m
    out too (that climb-out used to be cut at the waypoint and passed)."""
    frame = LocalFrame(*HOME)
    h = np.full((80, 80), 200.0)
    c = -40 * 30.0 + (np.arange(80) + 0.5) * 30.0
    h[:, (c > 280) & (c < 320)] += 90.0  # the climb is 53 m above home there
    t = TerrainGrid(h, -40 * 30.0, 40 * 30.0, 30.0, frame, np.ones_like(h, bool))
    result = check_mission(_home_loiter_mission(frame, first_east_m), t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    g = isa_design_climb(350.0)  # the ridge's dual surface from 255 m out (its first cell centre 285 m)
    expected = (
        f"the climb-out from home at its {100 * g:.1f} % design climb passes {200 + 255 * g - 290:.1f} m above the "
        "terrain (needs 25.5 m there: the take-off surface, 10 % of the distance from home up to 50 m)"
    )
    assert expected in result.problems, result.problems


@pytest.mark.parametrize("hill_m", [0.0, 100.0])
def test_a_terrain_frame_mission_is_also_judged_as_flown_above_home(hill_m):
    """Without terrain data ArduPlane flies frame-10 altitudes above home: 60 m above a 100 m
    hill is then 40 m below its top. The check says so (the mission itself passes either way)."""
    from mavplan.check import fallback_line

    frame = LocalFrame(*HOME)
    h = np.full((120, 120), 200.0)
    xs = -60 * 30.0 + (np.arange(120) + 0.5) * 30.0
    h[:, (xs > 900) & (xs < 1100)] += hill_m
    t = TerrainGrid(h, -60 * 30.0, 60 * 30.0, 30.0, frame, np.ones_like(h, bool))
    wp = [frame.to_geo(x, 0.0) for x in (1000.0, 1500.0)]
    items = [
        MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=60.0),
        MissionItem(2, 10, 16, lat_deg=float(wp[0][0]), lon_deg=float(wp[0][1]), alt_m=60.0),
        MissionItem(3, 10, 17, lat_deg=float(wp[1][0]), lon_deg=float(wp[1][1]), alt_m=60.0),
    ]
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    assert result.fallback is not None
    if hill_m == 0.0:
        assert result.ok and result.fallback.ok and "still passes" in fallback_line(result)
    else:
        assert result.fallback.problems and not result.fallback.ok
        assert "FAILS: leg 1 passes -40.0 m above terrain" in fallback_line(result), fallback_line(result)
    amsl = [dataclasses.replace(it, frame=0, alt_m=it.alt_m + 200.0) if it.seq > 1 else it for it in items]
    assert check_mission(amsl, t, np.zeros((0, 3)), VehicleLimits(), 50.0).fallback is None


def test_vehicle_limits_from_a_parameter_file(tmp_path):
    f = tmp_path / "p.param"
    f.write_text("AIRSPEED_CRUISE,25\nROLL_LIMIT_DEG 30\nLIM_ROLL_CD 4500\nTECS_SINK_MAX 4\nWP_RADIUS 60\nOTHER 1\n")
    lim = limits_from_params(read_params(f), wind_mps=5.0)
    assert lim.airspeed_mps == 25 and lim.roll_limit_deg == 45  # the later line wins, in its centidegrees
    # at sea level TAS is the 25 m/s; a 5 m/s wind from any direction adds to it over the ground
    assert lim.turn_radius_at(0.0) == pytest.approx(30**2 / (9.80665 * 1.0))
    assert lim.sink_gradient_at(0.0) == pytest.approx(4 / (np.sqrt(25**2 - 16) + 5)) and lim.wp_radius_m == 60
    # at 3000 m the ISA tables' density ratio is 0.7423 (0.9093 / 1.225 kg/m3): TAS 29.0 m/s
    assert isa_sigma(3000.0) == pytest.approx(0.9093 / 1.225, abs=2e-4)
    assert lim.turn_radius_at(3000.0) == pytest.approx((25 / np.sqrt(0.9093 / 1.225) + 5) ** 2 / 9.80665, rel=2e-4)
    assert VehicleLimits().turn_radius_at(0.0) == pytest.approx(49.35, abs=0.01)
    # the planner's own climb margin, in the same file: 0.5 x TECS_CLMB_MAX 5 m/s at sea level
    f.write_text("TECS_CLMB_MAX 5\nMAVPLAN_CLMB_MARGIN 0.5\n")
    half = limits_from_params(read_params(f))
    assert half.climb_margin == 0.5 and half.climb_rate_at(0.0) == pytest.approx(2.5)
    assert half.climb_gradient_at(0.0) == pytest.approx(2.5 / np.sqrt(22**2 - 2.5**2))


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda p: p.stem)
def test_every_planned_mission_passes_check(scenario, tmp_path, default_plan):
    from mavplan.scenario import load_scenario
    from mavplan.zones import zones_to_geojson

    planned, out = default_plan(scenario)
    assert planned.exit_code == 0
    sc = load_scenario(scenario)
    zones = tmp_path / "z.geojson"
    zones.write_text(json.dumps(zones_to_geojson(sc.zones)))
    r = invoke("check", out, "--dem", sc.dem_paths[0], "--zones", zones)
    assert r.exit_code == 0, r.output
    assert "PASS" in r.output


def test_paper_model_plans_are_unflyable_and_refused(tmp_path, dems):
    # the paper's model (no clearance, Bresenham cells only, no turn or climb limits) finds a
    # "feasible" path (cost < 3.5) that dips under the terrain between cells
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", MISSIONS / "dakrong.toml", "--out", out, "--paper")
    assert "(paper's model)" in r.output and "collision 0.0000" in r.output
    assert r.exit_code == 1 and "no safe path found" in r.output and not out.exists()
    assert "above terrain (needs 0 m)" in r.output


def test_check_bad_input(tmp_path, flat_dem):
    r = invoke("check", tmp_path / "none.waypoints", "--dem", flat_dem)
    assert r.exit_code == 2 and "mission file not found" in r.output
    far = mission([(HOME[0], HOME[1], 100), (HOME[0] + 1.0, HOME[1], 100)])
    r = run_check(tmp_path, far, flat_dem)
    assert r.exit_code == 2 and "is outside the DEM" in r.output


def test_a_loiter_climb_at_the_last_waypoint_keeps_the_arriving_altitude(tmp_path, flat_dem):
    items = mission(GOOD[:3])
    la, lo, alt = GOOD[2]
    items.insert(-1, MissionItem(len(items) - 1, Frame.GLOBAL_RELATIVE_ALT, 31, lat_deg=la, lon_deg=lo, alt_m=700))
    items = [
        MissionItem(
            i,
            *(
                getattr(it, f)
                for f in (
                    "frame",
                    "command",
                    "param1",
                    "param2",
                    "param3",
                    "param4",
                    "lat_deg",
                    "lon_deg",
                    "alt_m",
                    "current",
                    "autocontinue",
                )
            ),
        )
        for i, it in enumerate(items)
    ]
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 0, r.output  # climbing 580 m in the loiter is no 20 % climb on leg 2


def test_jumps_unknown_frames_and_bad_numbers(tmp_path, flat_dem):
    jump = mission(GOOD) + [MissionItem(6, 0, 177, param1=2, param2=1)]
    r = run_check(tmp_path, jump, flat_dem)
    assert r.exit_code == 1 and "DO_JUMP" in r.output
    local = mission(GOOD, frame=4)
    r = run_check(tmp_path, local, flat_dem)
    assert r.exit_code == 2 and "frame 4" in r.output
    nan = tmp_path / "nan.waypoints"  # written by hand: mavplan's own writers refuse it
    nan.write_text(format_wpl(mission(GOOD)).replace("\t120.000000\t1\n", "\tnan\t1\n", 1))
    r = invoke("check", nan, "--dem", flat_dem)
    assert r.exit_code == 2 and "'nan' is not a finite number" in r.output
    r = run_check(tmp_path, mission(GOOD), flat_dem, "--clearance", "nan")
    assert r.exit_code == 2
    roi = mission(GOOD) + [MissionItem(6, 0, 201, lat_deg=HOME[0] + 3, lon_deg=HOME[1])]  # never flown to
    assert run_check(tmp_path, roi, flat_dem).exit_code == 0


def test_a_loiter_tighter_than_the_turn_radius_is_checked_at_the_radius(tmp_path, flat_dem):
    la, lo, _ = GOOD[-1]
    zone = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"diameter_m": 20},
                "geometry": {"type": "Point", "coordinates": [lo, la + 46 / M_PER_DEG]},
            }
        ],
    }
    zones = tmp_path / "z.geojson"
    zones.write_text(json.dumps(zone))
    items = mission(GOOD)
    last = items[-1]
    items[-1] = MissionItem(
        last.seq, last.frame, last.command, param3=30, lat_deg=last.lat_deg, lon_deg=last.lon_deg, alt_m=last.alt_m
    )
    r = run_check(tmp_path, items, flat_dem, "--zones", zones)
    assert r.exit_code == 1 and "inside danger zones" in r.output  # flown at R = 49 m, not 30 m


def test_rtl_at_the_current_altitude(tmp_path, flat_dem):
    params = tmp_path / "p.parm"
    params.write_text("RTL_ALTITUDE -1\n")
    items = mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH)
    assert run_check(tmp_path, items, flat_dem, "--params", params).exit_code == 0
    low = tmp_path / "low.parm"
    low.write_text("RTL_ALTITUDE 20\n")  # 20 m above home: under the 50 m clearance on the way back
    r = run_check(tmp_path, items, flat_dem, "--params", low)
    assert r.exit_code == 1 and "the RTL return" in r.output


@pytest.mark.parametrize("mast_m", [40.0, 110.0])
def test_a_mast_ahead_of_the_launch_must_be_cleared_by_the_take_off_surface_not_just_the_ground(mast_m):
    """A surface model with a mast (one cell, as a tower is in a DSM) 690 m out on the climb-out:
    the climb-out is then far enough out to need the full clearance above it. 110 m high, the
    aircraft passes a few metres over its top: refused, where a climb-out judged only against the
    ground would pass; 40 m high it clears it by more than the clearance."""
    frame = LocalFrame(*HOME)
    h = np.full((80, 80), 200.0)
    h[40, 63] = 200.0 + mast_m  # (690 m east of home, which sits at the grid's centre cell)
    t = TerrainGrid(h, -40 * 30.0 - 15.0, 40 * 30.0 + 15.0, 30.0, frame, np.ones_like(h, bool))
    far = frame.to_geo(1150.0, 0.0)
    items = [
        MissionItem(0, 0, 16, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1),
        MissionItem(1, 3, 22, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=150.0),
        MissionItem(2, 3, 17, lat_deg=float(far[0]), lon_deg=float(far[1]), alt_m=150.0),
    ]
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    g = isa_design_climb(350.0)
    run = 150.0 / g  # the climb-out to 350 m runs past the mast
    assert 690 < run < 1150 and result.climb_out.run_m == pytest.approx(run, rel=1e-6)
    # the dual surface is the mast's on the squares next to its cell centre: from 660 m out
    above = 660.0 * g - mast_m
    climb_out_problems = [p for p in result.problems if p.startswith("the climb-out")]
    if mast_m > 60:
        assert 0 < above < 50 and climb_out_problems, result.problems  # above the mast, but not by the clearance
        assert f"passes {above:.1f} m above the terrain (needs 50.0 m there" in climb_out_problems[0]
        assert result.climb_out.surface_margin_m == pytest.approx(above - 50.0, abs=0.01)
    else:
        assert above > 50 and not climb_out_problems, result.problems
        assert result.climb_out.surface_margin_m > 0
