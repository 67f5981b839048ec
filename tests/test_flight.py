"""Commands that change altitude, home, speed or path: modelled as ArduPlane flies them, or refused.

The missions fly over the flat 200 m DEM of test_check (home at 200 m AMSL); expected
positions come from pyproj's geodesic, not from mavplan's own geometry.
"""

from __future__ import annotations

import time

import pytest
from pyproj import Geod

from mavplan.flight import resolve_mission
from mavplan.mission import Command, Frame, MissionItem
from mavplan.vehicle import VehicleLimits

from .conftest import GOOD, HOME, east, mission, north, run_check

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
    assert run == pytest.approx(50.0 / VehicleLimits().climb_gradient, rel=1e-6)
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


def test_an_acceptance_radius_counts_in_the_turn(tmp_path, flat_dem):
    square = [(HOME[0], HOME[1], 100), (north(3000), HOME[1], 100), (north(3000), east(400), 100)]
    items = mission(square)
    assert run_check(tmp_path, items, flat_dem).exit_code == 0
    wide = list(items)
    w = wide[2]
    wide[2] = MissionItem(w.seq, w.frame, w.command, param2=450.0, lat_deg=w.lat_deg, lon_deg=w.lon_deg, alt_m=w.alt_m)
    r = run_check(tmp_path, wide, flat_dem)
    assert r.exit_code == 1 and any("too short for the turns" in p for p in problems(r)), r.output


def test_land_start_is_a_marker_unless_rtl_autoland_diverts_the_rtl(tmp_path, flat_dem):
    items = insert(mission(GOOD, end=Command.NAV_RETURN_TO_LAUNCH), 3, item(189, Frame.GLOBAL, **_at(north(500), 0)))
    assert run_check(tmp_path, items, flat_dem).exit_code == 0
    params = tmp_path / "autoland.parm"
    params.write_text("RTL_AUTOLAND 2\n")
    r = run_check(tmp_path, items, flat_dem, "--params", params)
    assert r.exit_code == 1
    assert problems(r) == ["item 3: DO_LAND_START is not modelled: with RTL_AUTOLAND 2 the RTL would divert to it"]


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
