"""``mavplan simulate``, ``check --simulate``, ``plan --simulate`` and ``fly`` against ``sim-vehicle``: the flight
in JSBSim judged against the DEM's pixels, on synthetic DEMs with known answers (a flat plain; a ridge)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pyproj import Geod

from mavplan.formats import write_mission
from mavplan.mission import Command, Frame, MissionItem
from mavplan.sim.plane import fly_items
from mavplan.vehicle import VehicleLimits

from .conftest import GOOD, HOME, invoke, mission, north
from .peers import free_udp_port

GEOD = Geod(ellps="WGS84")
BASE_M, RIDGE_M = 200.0, 400.0
#: the ridge: an east-west band this far north of home
RIDGE_FROM_M, RIDGE_TO_M = 1900.0, 2050.0


@pytest.fixture(scope="module")
def ridge_dem(tmp_path_factory):
    """A 200 m plain with a 400 m ridge across it 1.9-2.05 km north of HOME (1 arc-second pixels)."""
    import rasterio
    from rasterio.transform import from_origin

    path = tmp_path_factory.mktemp("ridge") / "ridge.tif"
    n = 400
    north_edge = HOME[0] + 0.05
    lat = north_edge - (np.arange(n) + 0.5) / 3600
    h = np.full((n, n), BASE_M, np.float32)
    north_m = (lat - HOME[0]) * 110_574.0
    h[(north_m >= RIDGE_FROM_M) & (north_m <= RIDGE_TO_M), :] = RIDGE_M
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(HOME[1] - 0.05, north_edge, 1 / 3600, 1 / 3600)) as dst:  # fmt: skip
        dst.write(h, 1)
    return path


def ridge_mission(top_rel_m: float = 330.0) -> list[MissionItem]:
    """Take off to 100 m over home, fly north, climb to ``top_rel_m`` over home at the ridge (a climb of
    230 m in 450 m: 51 %, within the 54 % a 14 m/s climb would allow), on to 3.5 km and loiter."""
    pts = [(HOME[0], HOME[1], 100.0), (north(1500), HOME[1], 100.0), (north(RIDGE_FROM_M + 50), HOME[1], top_rel_m),
           (north(3500), HOME[1], top_rel_m)]  # fmt: skip
    return mission(pts)


@pytest.fixture(scope="module")
def steep_params(tmp_path_factory):
    """A parameter file that claims a climb the simulated aircraft does not have (14 m/s)."""
    path = tmp_path_factory.mktemp("params") / "steep.parm"
    path.write_text("TECS_CLMB_MAX 14\n")
    return path


def test_simulate_flies_judges_and_writes(flat_dem, tmp_path):
    items = mission(GOOD)
    path = tmp_path / "good.waypoints"
    write_mission(items, path)
    out = tmp_path / "track.geojson"
    r = invoke("simulate", path, "--dem", flat_dem, "--out", out, "--plot", tmp_path / "figs")
    assert r.exit_code == 0, r.output
    assert "PASS: 1 flight(s)" in r.output and "ended: end of mission" in r.output
    doc = json.loads(out.read_text())
    line = np.array(doc["features"][0]["geometry"]["coordinates"])
    # flat 200 m ground: the lowest height is the lowest altitude past the climb-out (once the take-off
    # surface, 10 % of the distance from home, reaches the 50 m clearance: 500 m out) minus 200
    out_m = GEOD.inv(np.full(len(line), HOME[1]), np.full(len(line), HOME[0]), line[:, 0], line[:, 1])[2]
    past = np.cumsum(out_m >= 500.0) > 0
    r = invoke("simulate", path, "--dem", flat_dem, "--json")
    s = json.loads(r.output)
    worst = s["worst"]
    assert worst["ok"] and worst["ending"] == "end of mission"
    assert worst["lowest"]["height_m"] >= 50.0
    assert worst["lowest"]["height_m"] == pytest.approx(line[past, 2].min() - BASE_M, abs=0.01)
    assert worst["samples"] >= 10 * worst["flight_time_s"]  # at least 10 Hz
    assert worst["deviation"]["lateral_m"]["p95"] < 15.0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["good_3d.png", "good_plan.png",
                                                                     "good_profile.png"]  # fmt: skip


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--wind", "10"], "needs the wind's direction"),
        (["--out", "track.txt"], "a track is written as .csv, .geojson or .kml"),
        (["--directions", "0", "--wind-sweep", "5"], "--directions must be 1-360"),
        (["--turbulence", "gale"], "Invalid value for '--turbulence'"),
        (["--aircraft", "nothing.xml"], "nothing.xml"),
    ],
)
def test_simulate_bad_input_is_one_line_and_exit_2(flat_dem, tmp_path, extra, says):
    path = tmp_path / "good.waypoints"
    write_mission(mission(GOOD), path)
    r = invoke("simulate", path, "--dem", flat_dem, *[str(tmp_path / e) if e.endswith(".txt") else e for e in extra])
    assert r.exit_code == 2, r.output
    assert says in r.output
    assert "Traceback" not in r.output


def test_a_climb_the_aircraft_cannot_fly_passes_check_but_not_the_flight(ridge_dem, steep_params, tmp_path):
    """With TECS_CLMB_MAX 14 m/s the check passes a 51 % climb over the ridge; the simulated aircraft climbs
    about 7 m/s, and crosses the ridge lower than the clearance: `check --simulate` fails naming the item
    and place, `simulate` exits 1."""
    path = tmp_path / "ridge.waypoints"
    write_mission(ridge_mission(), path)
    r = invoke("check", path, "--dem", ridge_dem, "--params", steep_params)
    assert r.exit_code == 0, r.output
    r = invoke("check", path, "--dem", ridge_dem, "--params", steep_params, "--simulate")
    assert r.exit_code == 1, r.output
    assert "the flown track passes" in r.output and "item 3" in r.output
    lat = HOME[0] + np.array([RIDGE_FROM_M, RIDGE_TO_M]) / 110_574.0
    where = [float(w.split(",")[0]) for w in r.output.split("above the terrain at ")[1:2]]
    assert lat[0] - 1e-4 <= where[0] <= lat[1] + 1e-4  # over the ridge
    r = invoke("simulate", path, "--dem", ridge_dem, "--params", steep_params, "--json")
    assert r.exit_code == 1
    low = json.loads(r.stdout)["worst"]["lowest"]
    assert low["height_m"] < 50.0 and low["item"] == 3


def test_the_climb_lag_of_the_model_is_the_flights(flat_dem):
    """The model's climb lag (VehicleLimits.climb_lag_s, TECS_HDEM_TCONST) against the simulated aircraft: a
    12 % climb flown in calm air settles gradient * lag * ground speed below its line (within 15 %)."""
    items = [MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=BASE_M,
                         current=1),
             MissionItem(1, Frame.GLOBAL, Command.NAV_TAKEOFF, param1=15, lat_deg=HOME[0], lon_deg=HOME[1],
                         alt_m=300.0)]  # fmt: skip
    grad = 0.12
    for k, (d, alt) in enumerate([(1500.0, 300.0), (4500.0, 300.0 + grad * 3000), (6000.0, 300.0 + grad * 3000)]):
        items.append(MissionItem(2 + k, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=north(d), lon_deg=HOME[1],
                                 alt_m=alt))  # fmt: skip
    items.append(MissionItem(5, Frame.GLOBAL, Command.NAV_LOITER_UNLIM, lat_deg=north(6000), lon_deg=HOME[1],
                             alt_m=300.0 + grad * 3000))  # fmt: skip
    flight = fly_items(items, terrain_amsl=lambda la, lo: BASE_M, end_circles=0, t_max_s=400)
    on = [(s, GEOD.inv(HOME[1], HOME[0], s.lon_deg, s.lat_deg)[2]) for s, q in zip(flight.states, flight.seqs)
          if q == 3]  # fmt: skip
    steady = [(s, d) for s, d in on if 2500 < d < 4400]
    deficit = np.median([300.0 + grad * (d - 1500) - s.alt_m for s, d in steady])
    gs = np.median([s.ground_speed_mps for s, _ in steady])
    assert deficit == pytest.approx(grad * VehicleLimits().climb_lag_s * gs, rel=0.15)


def descent(grad: float, top: float = 550.0, a: float = 1500.0, b: float = 3000.0) -> list[MissionItem]:
    """Take off to ``top`` AMSL over the 200 m plain, north to ``a`` m, down at ``grad`` to ``b``, on 1 km, loiter."""
    items = [MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=BASE_M,
                         current=1),
             MissionItem(1, Frame.GLOBAL, Command.NAV_TAKEOFF, param1=15, lat_deg=HOME[0], lon_deg=HOME[1],
                         alt_m=top)]  # fmt: skip
    low = top - grad * (b - a)
    for k, (d, alt) in enumerate([(a, top), (b, low), (b + 1000.0, low)]):
        items.append(MissionItem(2 + k, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=north(d), lon_deg=HOME[1],
                                 alt_m=alt))  # fmt: skip
    items.append(MissionItem(5, Frame.GLOBAL, Command.NAV_LOITER_UNLIM, lat_deg=north(b + 1000.0), lon_deg=HOME[1],
                             alt_m=low))  # fmt: skip
    return items


def above_the_descent(flight, grad: float, top: float = 550.0, a: float = 1500.0):
    """On the descending leg (item 3): distance from home, height above the written line, ground speed."""
    rows = [(GEOD.inv(HOME[1], HOME[0], s.lon_deg, s.lat_deg)[2], s.alt_m, s.ground_speed_mps)
            for s, q in zip(flight.states, flight.seqs) if q == 3]  # fmt: skip
    d, h, gs = np.array(rows).T
    return d, h - (top - grad * (d - a)), gs


def test_a_descent_follows_its_line_within_the_lag_only_as_steep_as_the_speed_it_gathers_allows():
    """TECS_SINK_MAX 5 m/s is a descent of 22.5 % at 22 m/s, but at THR_MIN the aircraft gathers speed
    (the model allows for up to 30 m/s: TECS_SINK_MIN 2 m/s at cruise, drag power as the cube of the speed;
    this aircraft reaches 24 m/s): on a line at the
    planner's limit for it (16.4 %, VehicleLimits.line_sink_gradient_at) the simulated aircraft flies its
    line's height demand TECS_HDEM_TCONST behind (above it, as a climb flies below), and is level with
    the line after it; on the steepest descent at 22 m/s (22.5 %) it falls further and further behind."""
    lim = VehicleLimits()
    follows, steep = 0.99 * lim.line_sink_gradient_at(550.0), 0.99 * lim.sink_gradient_at(550.0)
    flight = fly_items(descent(follows), terrain_amsl=lambda la, lo: BASE_M, end_circles=0, t_max_s=400)
    d, above, gs = above_the_descent(flight, follows)
    lag = follows * lim.climb_lag_s * np.median(gs)
    settled = d > 1500.0 + 4 * lag / follows  # past four lags of the leg
    assert above.min() > -1.0  # never below its line
    assert lag < np.median(above[settled]) < 1.6 * lag  # the height demand's lag and TECS's own, above it
    after = [s.alt_m - (550.0 - follows * 1500.0) for s, q in zip(flight.states, flight.seqs) if q == 4]
    assert min(after) > -3.0 and after[-1] == pytest.approx(0.0, abs=1.0)
    flight = fly_items(descent(steep), terrain_amsl=lambda la, lo: BASE_M, end_circles=0, t_max_s=400)
    d, above, gs = above_the_descent(flight, steep)
    assert above[-1] > 2.5 * steep * lim.climb_lag_s * np.median(gs)  # it cannot follow: more and more behind


def test_the_models_band_holds_a_descent_and_a_climb_made_at_once(tmp_path_factory):
    """The model's band over its line (flown.above_line): on a plateau at 600 m with the plain at 200 m
    beyond, the mission descends to 400 m (a descent's lag above its line) and climbs to 460 m from 200 m
    below home (ArduPlane climbs at once there: TECS_CLMB_MAX, reaching the altitude early). The track
    keeps within a few metres of the band; judged against the line alone it is tens of metres above."""
    import rasterio
    from rasterio.transform import from_origin

    from mavplan.check_dem import check_against_dem
    from mavplan.dem import mosaic_of
    from mavplan.flown import trace
    from mavplan.sim.judge import ModelMatch
    from mavplan.sim.simulate import Conditions, simulate_mission

    path = tmp_path_factory.mktemp("step") / "step.tif"
    n = 500
    north_edge = HOME[0] + 0.07
    lat = north_edge - (np.arange(n) + 0.5) / 3600
    h = np.where(((lat - HOME[0]) * 110_574.0 < 2000.0)[:, None], 600.0, 200.0) * np.ones((1, n))
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(HOME[1] - 0.07, north_edge, 1 / 3600, 1 / 3600)) as dst:  # fmt: skip
        dst.write(h.astype(np.float32), 1)
    lim = VehicleLimits()
    grad = 0.99 * lim.line_sink_gradient_at(700.0)
    b = 2100.0 + 300.0 / grad
    pts = [(0.0, 600.0), (2100.0, 700.0), (b, 400.0), (b + 500.0, 400.0), (b + 1100.0, 460.0)]
    items = [MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=600.0,
                         current=1),
             MissionItem(1, Frame.GLOBAL, Command.NAV_TAKEOFF, param1=15, lat_deg=HOME[0], lon_deg=HOME[1],
                         alt_m=700.0)]  # fmt: skip
    for k, (d, alt) in enumerate(pts[1:]):
        items.append(MissionItem(2 + k, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=north(d), lon_deg=HOME[1],
                                 alt_m=alt))  # fmt: skip
    items.append(MissionItem(6, Frame.GLOBAL, Command.NAV_LOITER_UNLIM, lat_deg=north(b + 1100.0), lon_deg=HOME[1],
                             alt_m=460.0))  # fmt: skip
    report = simulate_mission(items, [path], flights=[Conditions()], workers=1)
    f = report.flights[0]
    assert f.track.ending == "end of mission", f.verdict.problems
    seq, vertical = f.track.seq, f.verdict.vertical_m
    down, up = seq == 3, seq == 5
    assert np.nanmax(np.abs(vertical[down])) < 6.0 and np.nanmax(np.abs(vertical[up])) < 3.0
    # the line alone (the check's lower edge, no band above it): the same samples far above it
    with mosaic_of([path]) as mosaic:
        check, terrain = check_against_dem(items, mosaic, limits=lim)
    match = ModelMatch(check, terrain)
    line = trace(check.flight, match.step_m)
    match.trace = line._replace(z_hi=line.z_lo)
    x, y = terrain.frame.to_local(f.track.lat_deg, f.track.lon_deg)
    _, on_line = match.deviation(np.asarray(x, float), np.asarray(y, float), f.track.alt_m, seq)
    assert np.nanmax(on_line[down]) > 10.0 and np.nanmax(on_line[up]) > 20.0


def test_a_wind_sweep_flies_each_direction(flat_dem, tmp_path):
    path = tmp_path / "good.waypoints"
    write_mission(mission(GOOD), path)
    r = invoke("simulate", path, "--dem", flat_dem, "--wind-sweep", "6", "--directions", "4", "--turbulence",
               "light", "--json", "--workers", "2")  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert [f["conditions"] for f in s["each"]] == [
        f"wind 6 m/s from {d:03d}, light turbulence (seed 0)" for d in (0, 90, 180, 270)
    ]
    margins = [f["lowest_margin_m"] for f in s["each"]]
    # the worst is the flight with the least margin of any kind: over the terrain or the take-off surface
    worst = min(s["worst"]["lowest"]["margin_m"], s["worst"]["climb_out"]["margin_m"])
    assert worst <= min(margins) + 1e-9 and s["worst"]["lowest"]["margin_m"] in margins
    assert len({round(m, 2) for m in margins}) > 1  # the wind changed the flights


def test_ctrl_c_mid_flight_writes_the_track_so_far_and_exits_130(flat_dem, tmp_path, monkeypatch):
    import os
    import signal

    from mavplan.sim.plane import SimPlane

    path = tmp_path / "good.waypoints"
    write_mission(mission(GOOD), path)
    out = tmp_path / "so_far.geojson"
    advance = SimPlane.advance

    def advance_then_interrupt(self, seconds):  # Ctrl-C 40 s of flight in, as a pilot's would arrive
        states = advance(self, seconds)
        if self.t_s >= 40.0:
            os.kill(os.getpid(), signal.SIGINT)
        return states

    monkeypatch.setattr(SimPlane, "advance", advance_then_interrupt)
    r = invoke("simulate", path, "--dem", flat_dem, "--out", out)
    assert r.exit_code == 130, r.output
    assert "the track so far" in r.output and r.output.splitlines()[-1] == "mavplan: interrupted"
    line = json.loads(out.read_text())["features"][0]
    assert line["properties"]["ending"] == "interrupted"
    # the samples to the interrupt (the second it cut short is lost), at 10 Hz with none missing
    duration = line["properties"]["duration_s"]
    assert 38.0 <= duration <= 41.0
    assert len(line["geometry"]["coordinates"]) >= 10 * duration


def test_fly_against_sim_vehicle_warns_live_over_the_ridge_and_exits_1(ridge_dem, steep_params, tmp_path):
    """The mission the check passes but the aircraft cannot climb, flown by ``fly`` on ``sim-vehicle`` over UDP:
    the live warning comes over the ridge, the track is written, exit 1."""
    import subprocess
    import sys

    path = tmp_path / "ridge.waypoints"
    write_mission(ridge_mission(), path)
    port = free_udp_port()
    code = "import sys; from mavplan.cli import main; main(sys.argv[1:])"
    args = ["sim-vehicle", "--listen", f"udpin:127.0.0.1:{port}", "--dem", str(ridge_dem), "--params",
            str(steep_params), "--speedup", "50", "--duration", "60"]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("sim-vehicle:")
        out = tmp_path / "flown.csv"
        r = invoke("fly", path, "--connect", f"udpout:127.0.0.1:{port}", "--dem", ridge_dem, "--params",
                   steep_params, "--arm", "--linger", "10", "--timeout", "40", "--out", out)  # fmt: skip
    finally:
        proc.kill()
        proc.wait()
    assert r.exit_code == 1, r.output
    warned = [line for line in r.output.splitlines() if line.startswith("warning:") and "above the terrain" in line]
    assert warned and "item 3" in warned[0], r.output
    assert out.exists() and len(out.read_text().splitlines()) > 100


def test_plan_simulate_flies_before_writing_and_flight_options_need_it(flat_dem, tmp_path):
    out = tmp_path / "m.waypoints"
    args = ["plan", "--dem", flat_dem, "--start", f"{HOME[0]},{HOME[1]}", "--goal", f"{north(3000)},{HOME[1]}",
            "--swarm-size", "10", "--iterations", "5", "--quiet", "--out", out]  # fmt: skip
    r = invoke(*args, "--turbulence", "light")
    assert r.exit_code == 2 and "--turbulence only with --simulate" in r.output and not out.exists()
    # over flat ground the plan sits exactly at the clearance, and the loiter at the goal, entered in a bank,
    # sags a metre under it: the flight finds what the model does not hold, and nothing is written
    r = invoke(*args, "--simulate")
    assert r.exit_code == 1, r.output
    assert "the simulated flight (calm) fails: the flown track passes" in r.output and "item 4" in r.output
    assert not out.exists()
    r = invoke(*args)  # without --simulate the same plan is written
    assert r.exit_code == 0, r.output
    assert out.exists()
