"""Commands that change altitude, home, speed or path: modelled as ArduPlane flies them, or refused.

The missions fly over the flat 200 m DEM of test_check (home at 200 m AMSL); expected
positions come from pyproj's geodesic, not from mavplan's own geometry.
"""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
from pyproj import Geod

from mavplan.flight import resolve_mission
from mavplan.mission import Command, Frame, MissionItem
from mavplan.vehicle import VehicleLimits

from .conftest import GOOD, HOME, east, mission, north, run_check
from .isa import isa_design_climb

GEOD = Geod(ellps="WGS84")


def renumbered(items):
    return [
        MissionItem(i, it.frame, it.command, *it.params, it.lat_deg, it.lon_deg, it.alt_m, it.current, it.autocontinue)
        for i, it in enumerate(items)
    ]


def insert(items, at: int, *new: MissionItem):
    return renumbered([*items[:at], *new, *items[at:]])


def item(command, frame=Frame.GLOBAL_RELATIVE_ALT, **fields):
    return MissionItem(0, frame, command, **fields)


def problems(result):
    return [line[4:] for line in result.output.splitlines() if line.startswith("  - ")]


def test_continue_and_change_alt_below_the_terrain_fails(tmp_path, flat_dem):
    # after the first waypoint (3 km north, 100 m above home) go on north, down to 150 m AMSL:
    # 50 m below the 200 m ground
    items = insert(mission(GOOD), 3, item(30, Frame.GLOBAL, alt_m=150.0))
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 1
    assert any("passes -50.0 m above terrain" in p for p in problems(r)), r.output


def test_continue_and_change_alt_flies_on_along_the_course_at_the_gradient():
    items = insert(mission(GOOD), 3, item(30, alt_m=150.0))  # +50 m, after the leg due north
    flown = resolve_mission(items, lambda la, lo: 200.0, VehicleLimits()).points
    before, after = flown[2], flown[3]
    assert after.kind == "continue" and after.alt_m == pytest.approx(350.0)
    course, _, run = GEOD.inv(before.lon_deg, before.lat_deg, after.lon_deg, after.lat_deg)
    assert course == pytest.approx(0.0, abs=0.01)  # still due north
    # at the design climb of its higher end, 350 m AMSL: 17.5 %, 285 m of run
    assert run == pytest.approx(50.0 / isa_design_climb(350.0), rel=1e-6)
    assert 280 < run < 290
    # param 1 = 2 (descend only) while the target is above: it completes at once, no point is added
    skip = insert(mission(GOOD), 3, item(30, param1=2, alt_m=150.0))
    assert [p.kind for p in resolve_mission(skip, lambda la, lo: 200.0, VehicleLimits()).points] == [
        p.kind for p in resolve_mission(mission(GOOD), lambda la, lo: 200.0, VehicleLimits()).points
    ]


def test_set_home_moves_later_relative_altitudes(tmp_path, flat_dem):
    # home moved to 100 m AMSL before the frame-3 legs: "100 m above home" is then on the 200 m ground
    moved = insert(mission(GOOD), 2, item(179, Frame.GLOBAL, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=100.0))
    r = run_check(tmp_path, moved, flat_dem)
    assert r.exit_code == 1 and "leg 1 passes 0.0 m above terrain (needs 50 m)" in problems(r), r.output
    # param 1 = 1: home where the aircraft is (300 m after the takeoff): the legs fly 100 m higher
    here = insert(mission(GOOD), 2, item(179, param1=1))
    points = resolve_mission(here, lambda la, lo: 200.0, VehicleLimits()).points
    assert [round(p.alt_m) for p in points[2:]] == [400, 420, 420, 420]
    assert run_check(tmp_path, here, flat_dem).exit_code == 0
    # the RTL returns to the new home at RTL_ALTITUDE above it
    rtl = insert(mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH), 2, item(179, Frame.GLOBAL, **_at(north(1000), 250)))
    last = resolve_mission(rtl, lambda la, lo: 200.0, VehicleLimits()).points[-1]
    assert last.kind == "rtl" and (last.lat_deg, last.alt_m) == (pytest.approx(north(1000)), pytest.approx(350.0))


def _at(lat, alt):
    return {"lat_deg": lat, "lon_deg": HOME[1], "alt_m": alt}


def test_a_faster_speed_widens_the_turns(tmp_path, flat_dem):
    # two 90 deg turns 300 m apart: room for 2 x 49 m at 22 m/s, not for 2 x 163 m at 40 m/s
    square = [
        (HOME[0], HOME[1], 100),
        (north(3000), HOME[1], 100),
        (north(3000), east(300), 100),
        (north(1000), east(300), 100),
    ]
    assert run_check(tmp_path, mission(square), flat_dem, "--wp-radius", 0).exit_code == 0
    fast = insert(mission(square), 3, item(178, param1=0, param2=40.0))
    r = run_check(tmp_path, fast, flat_dem, "--wp-radius", 0)
    assert r.exit_code == 1 and any("too short for the turns" in p for p in problems(r)), r.output
    points = resolve_mission(fast, lambda la, lo: 200.0, VehicleLimits()).points
    assert [round(p.limits.airspeed_mps) for p in points] == [22, 22, 22, 40, 40, 40]
    # a slower speed is not credited: the turns stay as wide as at cruise
    slow = insert(mission(square), 3, item(178, param1=0, param2=12.0))
    assert {p.limits.airspeed_mps for p in resolve_mission(slow, lambda la, lo: 0.0, VehicleLimits()).points} == {22}


def with_params(it: MissionItem, **params) -> MissionItem:
    return replace(it, **params)


def test_an_acceptance_radius_counts_in_full_in_the_turn(tmp_path, flat_dem):
    # a 90 deg turn, then 150 m to a loiter: WP_RADIUS 90 m fits, an acceptance radius of 200 m does not
    square = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100), (north(3000), east(150), 100)]
    items = mission(square)
    assert run_check(tmp_path, items, flat_dem).exit_code == 0
    wide = [*items[:2], with_params(items[2], param2=200.0), *items[3:]]
    r = run_check(tmp_path, wide, flat_dem)
    assert r.exit_code == 1 and any("they need 200 m of its 151 m" in p for p in problems(r)), r.output
    # a shallow turn: WP_RADIUS is scaled by the angle, an item's own radius is not
    shallow = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100), (north(3150), east(30), 100)]
    assert run_check(tmp_path, mission(shallow), flat_dem).exit_code == 0
    items = mission(shallow)
    r = run_check(tmp_path, [*items[:2], with_params(items[2], param2=200.0), *items[3:]], flat_dem)
    assert r.exit_code == 1 and any("too short for the turns" in p for p in problems(r)), r.output
    # ArduPilot keeps it in one byte: 256 m and more are not what it would fly
    r = run_check(tmp_path, [*items[:2], with_params(items[2], param2=300.0), *items[3:]], flat_dem)
    assert r.exit_code == 1 and "300 m acceptance radius (ArduPilot keeps it in one byte)" in r.output


def test_land_start_is_a_marker_unless_rtl_autoland_diverts_the_rtl(tmp_path, flat_dem):
    items = insert(mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH), 3, item(189, Frame.GLOBAL, **_at(north(500), 0)))
    assert run_check(tmp_path, items, flat_dem).exit_code == 0
    params = tmp_path / "autoland.parm"
    params.write_text("RTL_AUTOLAND 2\n")
    r = run_check(tmp_path, items, flat_dem, "--params", params)
    assert r.exit_code == 1
    diverts = "with RTL_AUTOLAND 2 its RTL diverts to the DO_LAND_START sequence"
    assert problems(r) == [f"item 6: NAV_RETURN_TO_LAUNCH is not modelled: {diverts}"]
    # the usual layout puts the landing sequence after the RTL: the same holds
    after = renumbered(
        [*mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH), item(189, Frame.GLOBAL, **_at(north(500), 0))]
    )
    r = run_check(tmp_path, after, flat_dem, "--params", params)
    assert r.exit_code == 1 and "item 5: NAV_RETURN_TO_LAUNCH is not modelled" in r.output


@pytest.mark.parametrize(
    "command, name",
    [
        (82, "NAV_SPLINE_WAYPOINT"),
        (176, "DO_SET_MODE"),
        (186, "DO_CHANGE_ALTITUDE"),
        (177, "DO_JUMP"),
        (93, "NAV_DELAY"),
        (223, "DO_ENGINE_CONTROL"),
        (4242, "command 4242"),
    ],
)
def test_commands_the_check_cannot_follow_fail_it(tmp_path, flat_dem, command, name):
    items = insert(mission(GOOD), 3, item(command, lat_deg=north(1500), lon_deg=HOME[1], alt_m=100.0))
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 1
    assert any(p.startswith(f"item 3: {name} is not modelled") for p in problems(r)), r.output


@pytest.mark.parametrize("command", [183, 203, 206, 201, 112, 2000])
def test_payload_commands_do_not_change_the_verdict(tmp_path, flat_dem, command):
    items = insert(mission(GOOD), 3, item(command, param1=1.0))
    assert run_check(tmp_path, items, flat_dem).exit_code == 0


def test_a_pass_by_distance_or_a_huge_loiter_radius_is_refused_quickly(tmp_path, flat_dem):
    items = mission(GOOD)
    w = items[2]
    passby = list(items)
    passby[2] = MissionItem(w.seq, w.frame, w.command, param3=80.0, lat_deg=w.lat_deg, lon_deg=w.lon_deg, alt_m=w.alt_m)
    r = run_check(tmp_path, passby, flat_dem)
    assert r.exit_code == 1 and "pass-by distance" in r.output
    last = items[-1]
    huge = [*items[:-1], MissionItem(last.seq, last.frame, 17, param3=1e8, lat_deg=last.lat_deg, lon_deg=last.lon_deg)]
    t0 = time.monotonic()
    r = run_check(tmp_path, huge, flat_dem)
    assert r.exit_code == 1 and "1e+08 m radius" in r.output and time.monotonic() - t0 < 10


def test_a_loiter_that_leaves_the_dem_fails_without_sampling_it(tmp_path, flat_dem):
    last = mission(GOOD)[-1]
    items = [*mission(GOOD)[:-1], MissionItem(last.seq, last.frame, 17, param3=30_000.0, **_at(last.lat_deg, 100))]
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 1 and "leaves the area the DEM covers" in r.output


def test_items_after_the_rtl_are_noted_not_flown(tmp_path, flat_dem):
    items = mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH)
    items = renumbered([*items, item(16, **_at(north(100), 10))])  # 10 m above home: would fail if flown
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 0 and "items 6-6 come after the RETURN_TO_LAUNCH" in r.output.replace(
        "NAV_RETURN_TO_LAUNCH", "RETURN_TO_LAUNCH"
    )


def test_a_mission_that_ends_on_a_waypoint_returns_home_and_that_return_is_checked(tmp_path, flat_dem):
    ends = mission(GOOD)[:-1]  # no loiter at the end: ArduPlane switches to RTL
    points = resolve_mission(ends, lambda la, lo: 200.0, VehicleLimits()).points
    assert points[-1].kind == "rtl" and (points[-1].lat_deg, points[-1].alt_m) == (HOME[0], pytest.approx(300.0))
    assert run_check(tmp_path, ends, flat_dem).exit_code == 0
    params = tmp_path / "low.parm"
    params.write_text("RTL_ALTITUDE 20\n")  # the return at 20 m above home is under the clearance
    r = run_check(tmp_path, ends, flat_dem, "--params", params)
    assert r.exit_code == 1 and "the RTL return" in r.output and "ArduPlane then returns home (RTL)" in r.output


def test_a_landing_approach_is_judged(tmp_path, flat_dem):
    # from 100 m above home down to the ground 2 km on: a 5 % glide over flat ground passes
    land = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100)]
    items = renumbered([*mission(land, end=Command.NAV_LAND)[:-1], item(21, **_at(north(5000), 0))])
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 0 and "are not judged at the DEM's resolution" in r.output, r.output
    # landing 50 m below the home ground (a hole in the DEM's eyes): the approach meets the terrain
    low = renumbered([*items[:-1], item(21, **_at(north(5000), -50))])
    r = run_check(tmp_path, low, flat_dem)
    assert r.exit_code == 1 and any(p.startswith("the landing approach (leg 2) passes") for p in problems(r))
    # a zone on the approach counts, as anywhere else
    zones = tmp_path / "z.geojson"
    zones.write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"radius_m": 300},'
        f' "geometry": {{"type": "Point", "coordinates": [{HOME[1]}, {north(4000)}]}}}}]}}'
    )
    r = run_check(tmp_path, items, flat_dem, "--zones", zones)
    assert r.exit_code == 1 and any("the landing approach (leg 2) flies" in p for p in problems(r)), r.output


def test_loiter_radii_are_the_ones_arduplane_flies():
    limits = VehicleLimits(loiter_radius_m=400.0)
    home = mission(GOOD)[0]

    def radius(command, **params):
        items = [home, MissionItem(1, 3, command, lat_deg=north(500), lon_deg=HOME[1], alt_m=100.0, **params)]
        return resolve_mission(items, lambda la, lo: 200.0, limits).points[1].radius_m

    assert radius(19, param3=80.0) == 400.0  # LOITER_TIME: param 3 is only the direction
    assert radius(18, param3=-80.7) == 80.0  # LOITER_TURNS: whole metres up to 255 ...
    assert radius(18, param3=1234.0) == 1230.0  # ... then tens of metres
    assert radius(18, param3=9999.0) == 2550.0  # ... at most 2550
    assert radius(17, param3=-700.0) == 700.0  # LOITER_UNLIM: param 3, either direction
    assert radius(31, param2=150.0) == 150.0  # LOITER_TO_ALT: param 2
    assert radius(17) == 400.0  # 0: WP_LOITER_RAD


def test_relative_altitudes_are_taken_above_the_lower_of_item_0_and_the_ground(tmp_path, flat_dem):
    # item 0 says home is at 800 m AMSL; the aircraft arms on the 200 m ground: legs "100 m above
    # home" fly at 300 m, not 900 m
    items = mission(GOOD)
    high = [replace(items[0], alt_m=800.0), *items[1:]]
    points = resolve_mission(high, lambda la, lo: 200.0, VehicleLimits()).points
    assert [round(p.alt_m) for p in points[1:3]] == [300, 300]
    r = run_check(tmp_path, high, flat_dem)
    assert r.exit_code == 0 and "item 0 puts home at 800.0 m AMSL, the DEM's ground there is 200.0 m" in r.output


def test_an_out_and_back_through_a_loiter_turns_on_the_circle(tmp_path, flat_dem):
    items = mission([(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100)])
    back = renumbered([*items[:-1], item(19, param1=30, **_at(north(3000), 100)), item(16, **_at(north(500), 100))])
    r = run_check(tmp_path, back, flat_dem)
    assert r.exit_code == 0, r.output  # a hairpin between plain waypoints would fail
    hairpin = renumbered([*items[:-1], item(16, **_at(north(500), 100)), item(17, **_at(north(500), 100))])
    r = run_check(tmp_path, hairpin, flat_dem)
    assert r.exit_code == 1 and "ends in a reversal (a hairpin)" in r.output


def test_a_counter_clockwise_loiter_radius_parameter_is_a_radius():
    from mavplan.vehicle import limits_from_params, parse_params

    assert limits_from_params(parse_params("WP_LOITER_RAD -80\n")).loiter_radius_m == 80.0


def test_an_early_turn_cuts_the_corner_and_the_corner_is_checked(tmp_path, flat_dem):
    # a 90 deg turn with WP_RADIUS 2000 m: ArduPlane turns 2 km early; a zone 1.2 km inside the
    # corner (clear of both legs) is crossed by the cut
    square = [(HOME[0], HOME[1], 100), (north(4000), HOME[1], 100), (north(4000), east(3000), 100)]
    zones = tmp_path / "z.geojson"
    zones.write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"radius_m": 200},'
        f' "geometry": {{"type": "Point", "coordinates": [{east(500)}, {north(3500)}]}}}}]}}'
    )
    assert run_check(tmp_path, mission(square), flat_dem, "--zones", zones).exit_code == 0  # at WP_RADIUS 90 m
    r = run_check(tmp_path, mission(square), flat_dem, "--zones", zones, "--wp-radius", 2000)
    assert r.exit_code == 1 and any("leg 1 flies" in p and "inside danger zones" in p for p in problems(r)), r.output
    # the same with an item's own acceptance radius of 250 m and the zone closer to the corner
    zones.write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"radius_m": 30},'
        f' "geometry": {{"type": "Point", "coordinates": [{east(70)}, {north(3930)}]}}}}]}}'
    )
    items = mission(square)
    assert run_check(tmp_path, items, flat_dem, "--zones", zones).exit_code == 0
    wide = [*items[:2], with_params(items[2], param2=250.0), *items[3:]]
    assert run_check(tmp_path, wide, flat_dem, "--zones", zones).exit_code == 1


def test_a_waypoint_over_the_last_one_is_reached_at_once_and_climbs_nothing(tmp_path, flat_dem):
    # 600 m straight up over the first waypoint: ArduPlane reaches it at once and flies on from
    # 100 m; a 20 % climb on to the next waypoint at 700 m is what it really flies, and too steep
    straight_up = insert(mission(GOOD), 3, item(16, **_at(north(3000), 700)))
    r = run_check(tmp_path, straight_up, flat_dem)
    assert r.exit_code == 0, r.output  # the next waypoint is at 120 m: the 700 m is simply skipped
    on_to_700 = insert(mission(GOOD), 3, item(16, **_at(north(3000), 700)), item(16, **_at(north(3000) + 0.018, 700)))
    r = run_check(tmp_path, on_to_700, flat_dem)
    assert r.exit_code == 1 and any("climbs at" in p for p in problems(r)), r.output


def test_a_takeoff_in_the_middle_of_a_mission_is_not_modelled(tmp_path, flat_dem):
    items = insert(mission(GOOD), 3, item(22, param1=15, **_at(north(3000), 300)))
    r = run_check(tmp_path, items, flat_dem)
    assert r.exit_code == 1 and "item 3: NAV_TAKEOFF is not modelled after the mission has begun" in r.output


def test_rtl_loiters_on_rtl_radius(tmp_path, flat_dem):
    items = mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH)
    zones = tmp_path / "z.geojson"  # 1 km west of home: clear of the default 60 m loiter, not of a 1 km one
    zones.write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"radius_m": 100},'
        f' "geometry": {{"type": "Point", "coordinates": [{east(-1000)}, {HOME[0]}]}}}}]}}'
    )
    assert run_check(tmp_path, items, flat_dem, "--zones", zones).exit_code == 0
    params = tmp_path / "rtl.parm"
    params.write_text("RTL_RADIUS -1000\n")  # negative: counter-clockwise
    r = run_check(tmp_path, items, flat_dem, "--zones", zones, "--params", params)
    assert r.exit_code == 1 and "the RTL return" in r.output and "inside danger zones" in r.output


def test_a_radius_of_one_metre_or_less_is_the_default():
    home = mission(GOOD)[0]
    for command, params in ((17, {"param3": 1.0}), (18, {"param3": 1.5}), (31, {"param2": -0.5})):
        items = [home, MissionItem(1, 3, command, lat_deg=north(500), lon_deg=HOME[1], alt_m=100.0, **params)]
        assert resolve_mission(items, lambda la, lo: 200.0, VehicleLimits()).points[1].radius_m == 60.0


def test_the_climb_out_starts_on_the_ground_whatever_item_0_says(tmp_path):
    """Item 0 at 2000 m AMSL over 100 m ground, or no NAV_TAKEOFF: the climb from the ground is checked."""
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    dem = tmp_path / "hill.tif"
    n = 400
    h = np.full((n, n), 100, np.int16)
    home_row = 180  # the DEM's top edge is 0.05 deg (180 arc-seconds) north of home
    rows = slice(home_row - 12, home_row - 5)  # a 300 m hill 150-370 m north of home
    h[rows, :] = 300
    with rasterio.open(
        dem, "w", driver="GTiff", width=n, height=n, count=1, dtype="int16", crs="EPSG:4326",
        transform=from_origin(HOME[1] - 0.05, HOME[0] + 0.05, 1 / 3600, 1 / 3600),
    ) as dst:  # fmt: skip
        dst.write(h, 1)
    route = [(HOME[0], HOME[1], 400), (north(3000), HOME[1], 400)]
    items = mission(route, frame=Frame.GLOBAL)  # AMSL: home's altitude only places the climb-out
    high_home = [replace(items[0], alt_m=2000.0), *items[1:]]
    # from the 100 m ground at the design climb to 400 m (17.4 %): at most 164 m AMSL over the
    # hill's far side, 370 m out, so at least 136 m under its top; and never below home
    climb = f"the climb-out from home at its {100 * isa_design_climb(400.0):.1f} % design climb passes -"
    for case in (high_home, renumbered([items[0], *items[2:]])):  # and with no NAV_TAKEOFF
        r = run_check(tmp_path, case, dem)
        line = next((p for p in problems(r) if p.startswith(climb)), None)
        assert r.exit_code == 1 and line is not None, r.output
        assert -200.0 <= float(line[len(climb) - 1 :].split()[0]) <= -(300 - 100 - 370 * isa_design_climb(400.0))
    assert "no NAV_TAKEOFF" in r.output


def test_a_landing_in_the_air_is_refused(tmp_path, flat_dem):
    land = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100)]
    high = renumbered([*mission(land, end=Command.NAV_LAND)[:-1], item(21, **_at(north(5000), 60))])
    r = run_check(tmp_path, high, flat_dem)
    assert r.exit_code == 1 and "item 3: NAV_LAND is not modelled 60 m above the ground" in r.output
    # drawn without a DEM (no ground to compare with), it is only drawn
    import json

    from mavplan.formats import mission_text

    assert [f["properties"].get("command") for f in json.loads(mission_text(high, "geojson"))["features"]][-1] == 21


@pytest.mark.parametrize("condition", [112, 114])
def test_a_home_or_speed_change_held_back_by_a_condition_is_not_modelled(tmp_path, flat_dem, condition):
    # ArduPilot runs DO commands after a CONDITION only once it is met, and drops them at the next waypoint
    held = insert(mission(GOOD), 3, item(condition, param1=120.0), item(179, param1=1))
    r = run_check(tmp_path, held, flat_dem)
    assert r.exit_code == 1 and "item 4: DO_SET_HOME is not modelled after" in r.output and "(item 3)" in r.output
    # a condition before the next waypoint no longer holds the DO commands that follow that waypoint
    later = insert(
        mission(GOOD), 3, item(condition, param1=120.0), item(16, **_at(north(3000), 100)), item(179, param1=1)
    )
    assert run_check(tmp_path, later, flat_dem).exit_code == 0
