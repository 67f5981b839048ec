"""The one model of the flown path: its exact walk against dense sampling, and the planner's
cost against ``check`` on random swarms over the real DEMs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavplan import flightpath as fp
from mavplan.check import check_mission
from mavplan.cost import PathCost
from mavplan.planner import PlanSettings, mission_for, read_problem
from mavplan.scenario import load_scenario
from mavplan.solve import prepare
from mavplan.terrain import dual_surface

from .conftest import MISSIONS


def highest_of_four(heights, cell_m, x, y):
    """The reference ground: the highest of the four cells whose centres surround each point
    (cell (r, c) has its centre at x = cell (c + 0.5), y = -cell (r + 0.5)), clamped at the edges."""
    col, row = x / cell_m - 0.5, -y / cell_m - 0.5
    rows, cols = heights.shape
    c0, r0 = np.floor(col).astype(int), np.floor(row).astype(int)
    out = np.full(x.shape, -np.inf)
    for dr in (0, 1):
        for dc in (0, 1):
            out = np.maximum(out, heights[np.clip(r0 + dr, 0, rows - 1), np.clip(c0 + dc, 0, cols - 1)])
    return out


def walk(heights, cell_m, a, b, clearance):
    m, k = dual_surface(heights, None)
    leg = np.zeros(fp.N_FIELDS)
    leg[fp.MIN_CLEARANCE] = np.inf
    leg[fp.SHORTFALL] = -np.inf
    under = fp.walk_segment(leg, m, k, np.array([0.0, 0.0, cell_m]), *a, *b, clearance, -1e301, 0.0)
    return leg, under


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    level=st.booleans(),
)
def test_walk_finds_the_lowest_clearance_dense_sampling_finds(seed, level):
    rng = np.random.default_rng(seed)
    cell = 10.0
    heights = rng.integers(0, 20, (12, 12)).astype(float) * 5.0
    a = np.array([*rng.uniform(5, 115, 2) * [1, -1], rng.uniform(60, 140)])
    b = np.array([*rng.uniform(5, 115, 2) * [1, -1], a[2] if level else rng.uniform(60, 140)])
    leg, under = walk(heights, cell, a, b, clearance=20.0)
    t = np.linspace(0.0, 1.0, 200_001)
    pts = a + t[:, None] * (b - a)
    clearance = pts[:, 2] - highest_of_four(heights, cell, pts[:, 0], pts[:, 1])
    # the walk judges each square at the segment's lowest altitude in it: never above the samples,
    # and below them by no more than the altitude the segment changes between two samples
    step_z = abs(b[2] - a[2]) / (len(t) - 1)
    assert leg[fp.MIN_CLEARANCE] <= clearance.min() + 1e-9
    assert leg[fp.MIN_CLEARANCE] >= clearance.min() - step_z - 1e-9 or _touches_a_corner(a, b, cell)
    if level:  # then "under" is exactly the length of the samples below 20 m, to a sample per square
        length = float(np.linalg.norm(b - a))
        squares = abs(b[0] - a[0]) / cell + abs(b[1] - a[1]) / cell + 2
        assert under == pytest.approx((clearance < 20.0 - 1e-6).mean() * length, abs=squares * length / len(t) + 1e-6)


def _touches_a_corner(a, b, cell):
    """A segment through (or within a hair of) a corner of the dual squares touches a square
    that dense sampling can miss; the walk judges it, as it should."""
    d = b[:2] - a[:2]
    n = np.hypot(*d)
    if n == 0:
        return False
    xs = (np.arange(-1, 14) * cell)[:, None]
    ys = (-np.arange(-1, 14) * cell)[None, :]
    gx, gy = np.broadcast_arrays(xs, ys)
    dist = np.abs((gx - a[0]) * d[1] - (gy - a[1]) * d[0]) / n
    return bool((dist < 1e-3 * cell).any())


def test_walk_by_hand_on_a_step():
    # a wall of 100 m on columns 5.. of a flat 0 m grid: the four-cell ground reaches 100 m from
    # column 4's centre (x = 45) on, so a level leg at 110 m from x 5 to x 95 with 20 m clearance
    # is short from x = 45 on: 50 m of its 90 m, its lowest clearance 10 m
    heights = np.zeros((10, 10))
    heights[:, 5:] = 100.0
    leg, under = walk(heights, 10.0, (5.0, -45.0, 110.0), (95.0, -45.0, 110.0), clearance=20.0)
    assert under == pytest.approx(50.0)
    assert leg[fp.MIN_CLEARANCE] == pytest.approx(10.0)
    assert leg[fp.SHORTFALL] == pytest.approx(10.0)


# ----------------------------------------------------------------------------- cost <=> check

PROBLEMS: dict[str, tuple] = {}


def problem_and_seed(name):
    """The shipped scenario's problem around its seed, and the seed's waypoints (unit cube)."""
    if name not in PROBLEMS:
        sc = load_scenario(MISSIONS / f"{name}.toml")
        s = PlanSettings().updated(**sc.settings)
        setup = prepare(read_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, s), s)
        problem, path = setup.problem, setup.fallback
        PROBLEMS[name] = (problem, problem.encode(path[None, 1:-1])[0], PathCost(problem))
    return PROBLEMS[name]


def swarm(problem, x0, seed: int, spread: float) -> np.ndarray:
    """12 paths around the seed ``x0`` as their missions carry them: 4 moved at random (by
    ``spread`` of the search box: mostly infeasible, the seed is tight), 4 lifted as a whole by
    up to 2 m (within the seed's 1 % of gradient: mostly feasible) and 4 lifted further,
    waypoint by waypoint, by a few metres (either: a leg may now climb too steeply)."""
    rng = np.random.default_rng(seed)
    height_m = problem.upper_m[2] - problem.lower_m[2]  # the search box's altitude range
    d = np.zeros((12, x0.size))
    d[:4] = rng.normal(0.0, spread, (4, x0.size))
    lift_m = rng.uniform(0.0, 2.0, (8, 1))
    d[4:, 2::3] = lift_m / height_m
    # never below the seed (whose clearance is tight), but each waypoint its own way: steeper legs
    d[8:, 2::3] += np.maximum(rng.normal(0.0, 2.0, (4, x0.size // 3)), -lift_m[4:]) / height_m
    u = np.clip(x0 + d, 0.0, 1.0)
    return np.array([problem.quantised(p) for p in problem.decode(u)])


def agree(problem, cost, paths, frame) -> np.ndarray:
    """Whether each path is feasible, asserting that ``check`` gives the same verdict on its mission."""
    feasible = cost.terms(paths).feasible
    for path, ok in zip(paths, feasible):
        verdict = check_mission(
            mission_for(problem, path, frame), problem.terrain, problem.zones_m, problem.limits, problem.clearance_m
        )
        assert verdict.ok == bool(ok), verdict.problems
    return feasible


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(["daklak", "dakrong", "langco"]),
    seed=st.integers(0, 2**32 - 1),
    spread=st.sampled_from([0.0005, 0.002, 0.01, 0.05]),
    frame=st.sampled_from(["amsl", "relative"]),
)
def test_zero_penalty_passes_check_and_a_refused_mission_has_a_penalty(name, seed, spread, frame, dems):
    """Random swarms around the seed path (some feasible, some not): the cost's feasibility and
    ``check``'s verdict on the mission written from the same path agree, with no tolerance.
    Paths are taken as their mission carries them (1e-7 degree, centimetres up).

    Both sides judge with the one ``evaluate_flight``; what this guards is the two builders of
    its input: ``flown.of_planned`` (the cost's layout of a planned path) against
    ``build_mission`` + ``resolve_mission`` + ``flown.of_mission`` (the check's reading of the
    written mission), and the one set of thresholds they are judged by."""
    problem, x0, cost = problem_and_seed(name)
    agree(problem, cost, swarm(problem, x0, seed, spread), frame)


@pytest.mark.parametrize("name", ["daklak", "dakrong", "langco"])
def test_the_swarms_hold_both_verdicts(name, dems):
    """The property above is not vacuous: its swarms hold feasible paths and refused ones on
    every DEM (and the verdicts agree here too)."""
    problem, x0, cost = problem_and_seed(name)
    feasible = np.concatenate([agree(problem, cost, swarm(problem, x0, seed, 0.002), "amsl") for seed in range(3)])
    assert 6 <= feasible.sum() <= len(feasible) - 6, feasible


@pytest.mark.parametrize("speed_mps", [0.0, 30.0])
def test_the_figures_draw_the_climb_out_the_check_judged(speed_mps):
    """The figures' climb-out is the check's: from home on the ground along the first leg, as
    far as NAV_TAKEOFF climbs at the gradient in force. A DO_CHANGE_SPEED to 30 m/s before the
    takeoff flattens the design climb at the takeoff altitude, 350 m AMSL, from 17.5 % to 12.8 %
    (TAS 30.5 m/s): 150 m of climb then runs 1174 m, not the 855 m at cruise (the figures used
    to draw the cruise gradient whatever was flown). The first leg, 1500 m, holds the longer
    climb-out and the turn into the loiter, whose 60 m the aircraft cannot hold at 30 m/s."""
    from mavplan.geodesy import LocalFrame
    from mavplan.mission import Command, Frame, MissionItem
    from mavplan.plots import Drawing
    from mavplan.terrain import TerrainGrid
    from mavplan.vehicle import VehicleLimits

    from .conftest import HOME

    frame = LocalFrame(*HOME)
    h = np.full((120, 120), 200.0)
    t = TerrainGrid(h, -60 * 30.0, 60 * 30.0, 30.0, frame, np.ones_like(h, bool))
    wp = frame.to_geo(1500.0, 0.0)
    items = [MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0)]
    if speed_mps:
        items.append(MissionItem(1, Frame.GLOBAL_RELATIVE_ALT, Command.DO_CHANGE_SPEED, param1=0, param2=speed_mps))
    for cmd in (Command.NAV_TAKEOFF, Command.NAV_WAYPOINT, Command.NAV_LOITER_UNLIM):
        la, lo = HOME if cmd == Command.NAV_TAKEOFF else (float(wp[0]), float(wp[1]))
        items.append(MissionItem(len(items), Frame.GLOBAL_RELATIVE_ALT, cmd, lat_deg=la, lon_deg=lo, alt_m=150.0))
    result = check_mission(items, t, np.zeros((0, 3)), VehicleLimits(), 50.0)
    assert result.ok, result.problems
    v = speed_mps or 22.0
    # the design climb at 350 m AMSL, by the ISA textbook: 0.8 x TECS_CLMB_MAX 5 m/s x sigma
    # over the horizontal part of TAS = v / sqrt(sigma)
    sigma = (1.0 - 0.0065 * 350.0 / 288.15) ** 4.25588
    tas, vz = v / np.sqrt(sigma), 0.8 * 5.0 * sigma
    run_m = 150.0 / (vz / np.sqrt(tas**2 - vz**2))
    assert (850 < run_m < 860) if v == 22.0 else (1170 < run_m < 1180)
    if speed_mps:
        assert any("cannot be held" in n for n in result.notes), result.notes
    c = Drawing.of(result, np.zeros((0, 3))).climb_out  # (km, km, m)
    assert c[0].tolist() == pytest.approx([0.0, 0.0, 200.0], abs=1e-6)  # home, on the ground
    assert c[1].tolist() == pytest.approx([run_m / 1000, 0.0, 350.0], abs=1e-3)


def test_a_seed_whose_first_leg_climbs_starts_it_high_enough_for_its_lag(dems):
    """A batch route whose first leg climbed from the takeoff at the design gradient: flown behind its line
    (TECS_HDEM_TCONST), it passed 4.5 m short of the clearance, which lifting the leg's end cannot mend (a
    steeper climb lags more, and ``repair`` climbed it to 172 %). The seed starts that leg higher: its own
    path is feasible, with no repair, and the first leg has the clearance as flown."""
    from mavplan.problem import GeoPoint
    from mavplan.seed import find_seed
    from mavplan.solve import objective_for, seeded_problem

    s = PlanSettings()
    problem = read_problem([dems / "daklak.tif"], GeoPoint(13.24821, 108.09631), GeoPoint(13.21054, 108.0511), (), s)
    seeded, waypoints = seeded_problem(problem, find_seed(problem, None), None)
    path = seeded.quantised(np.vstack([seeded.start_m, waypoints, seeded.goal_m]))
    cost = objective_for(seeded, s)
    table = cost.flight_table(path)
    assert fp.clearance_ok(table[0, fp.SHORTFALL])
    assert all(fp.gradient_ok(row[fp.GRADIENT], row[fp.GRADIENT_LIMIT]) for row in table[: len(path) - 1])
    assert cost.terms(path[None]).feasible[0]
