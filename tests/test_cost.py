"""Each term of the cost, the paper's model and the flown path's, on paths whose answer was worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.cost import PENALTY, PathCost

from .conftest import flat_terrain, make_problem
from .isa import isa_design_climb, isa_sigma
from .reference_cost import ReferenceCost, bresenham_cells, zone_fractions


def centre(c: float, r: float) -> tuple[float, float]:
    """Local x, y of the centre of cell (col c, row r) of flat_terrain()."""
    return 10 * c + 5, -(10 * r + 5)


def terms(problem, *paths, flight=False, flyable=None):
    """The cost terms of hand-made paths: the paper's model, or with ``flight`` the flown path's
    (with the turn and climb terms unless ``flyable=False``)."""
    flyable = flight if flyable is None else flyable
    return PathCost(problem, corridor=flight, flyable=flyable).terms(np.array(paths, float))


def test_length_is_zero_on_the_straight_line_and_matches_a_detour():
    p = make_problem(flat_terrain(), (*centre(5, 25), 300), (*centre(35, 25), 300))
    (x0, y0), (x1, _) = centre(5, 25), centre(35, 25)
    straight = [(x0, y0, 300), ((x0 + x1) / 2, y0, 300), (x1, y0, 300)]
    # detour through a point 200 m off the middle: two legs of 250 m for a 300 m line
    detour = [(x0, y0, 300), ((x0 + x1) / 2, y0 + 200, 300), (x1, y0, 300)]
    t = terms(p, straight, detour)
    assert t.length[0] == pytest.approx(0.0, abs=1e-12)
    assert t.length[1] == pytest.approx(1 - 300 / 500)


def test_altitude_is_the_length_weighted_mean_in_the_band():
    p = make_problem(flat_terrain(), (5, -5, 100), (305, -5, 300), z_min_m=100, z_max_m=300)
    path = [(5, -5, 100), (105, -5, 100), (305, -5, 300)]
    leg2 = math.hypot(200, 200)
    mean = (100 * 100 + leg2 * 200) / (100 + leg2)
    t = terms(p, path)
    assert t.altitude[0] == pytest.approx((mean - 100) / 200)
    level = [(5, -5, 200), (105, -5, 200), (305, -5, 200)]
    assert terms(p, level).altitude[0] == pytest.approx(0.5)


def test_danger_through_one_zone_centre_is_its_diameter_over_the_sum():
    zones = [(155, -255, 100), (400, -50, 60)]  # the second zone is far off the path
    p = make_problem(flat_terrain(), (5, -255, 300), (305, -255, 300), zones=zones)
    t = terms(p, [(5, -255, 300), (155, -255, 300), (305, -255, 300)])
    assert t.danger[0] == pytest.approx(100 / 160)


def test_flown_danger_is_a_penalty_plus_the_same_fraction():
    # home at the start's altitude: no climb-out; the goal's 60 m loiter is clear of both zones
    zones = [(155, -255, 100), (400, -50, 60)]
    p = make_problem(flat_terrain(), (5, -255, 300), (305, -255, 300), zones=zones, home_alt_m=300)
    t = terms(p, [(5, -255, 300), (155, -255, 300), (305, -255, 300)], flight=True)
    assert t.danger[0] == pytest.approx(PENALTY + 100 / 160)
    assert not t.feasible[0]
    clear = terms(p, [(5, -255, 300), (155, -355, 300), (305, -255, 300)], flight=True)
    assert clear.danger[0] == 0.0


def test_danger_is_capped_at_one_for_a_dog_leg_through_one_zone():
    zones = [(155, -255, 100)]
    p = make_problem(flat_terrain(), (105, -255, 300), (205, -255, 300), zones=zones, n_waypoints=2)
    # there, back, and there again: 300 m inside a 100 m zone
    t = terms(p, [(105, -255, 300), (205, -255, 300), (105, -255, 300), (205, -255, 300)])
    assert t.danger[0] == 1.0


def test_danger_is_zero_without_zones_and_for_a_path_that_misses():
    p = make_problem(flat_terrain(), (5, -5, 300), (305, -5, 300), zones=[(155, -255, 100)])
    assert terms(p, [(5, -5, 300), (155, -5, 300), (305, -5, 300)]).danger[0] == 0.0


def ridge_terrain():
    t = flat_terrain()
    t.heights_m[:, 20:25] = 300.0  # a 50 m wide, 300 m high ridge across columns 20-24
    return t


def test_collision_under_a_ridge_paper_model():
    t = ridge_terrain()
    a, b = centre(5, 25), centre(40, 25)
    p = make_problem(t, (*a, 200), (*b, 200))
    path = [(*a, 200), (*centre(22, 25), 200), (*b, 200)]
    f = terms(p, path).collision[0]
    # leg 1: cols 5..22 (18 cells, 170 m), under at cols 20-22; leg 2: cols 22..40 (19 cells, 180 m), under 22-24
    under = 3 * 170 / 18 + 3 * 180 / 19
    assert f == pytest.approx(PENALTY + under / 350)
    assert PENALTY <= f <= PENALTY + 1


def test_flown_collision_sees_the_highest_of_the_four_cells_around_each_point():
    t = ridge_terrain()
    a, b = centre(5, 25), centre(40, 25)
    p = make_problem(t, (*a, 200), (*b, 200), home_alt_m=200)
    path = [(*a, 200), (*centre(22, 25), 200), (*b, 200)]
    f = terms(p, path, flight=True).collision[0]
    # between the centres of columns 19 and 20 (x 195..205) the highest of the four is the ridge
    # already, and so up to column 25's centre: the ridge reaches x 195..255, 60 m of the 350 m
    assert f == pytest.approx(PENALTY + 60 / 350)


def test_collision_is_zero_above_the_ridge_and_counts_the_clearance():
    t = ridge_terrain()
    a, b = centre(5, 25), centre(40, 25)
    above = [(*a, 360), (*centre(22, 25), 360), (*b, 360)]
    assert terms(make_problem(t, (*a, 360), (*b, 360), clearance_m=50), above).collision[0] == 0.0
    # 60 m over the ridge is not 100 m over it: every ridge cell is then "under terrain"
    p = make_problem(t, (*a, 360), (*b, 360), clearance_m=100)
    assert terms(p, above).collision[0] == pytest.approx(PENALTY + (3 * 170 / 18 + 3 * 180 / 19) / 350)


def test_whole_path_below_the_clearance_gives_p_plus_one():
    p = make_problem(flat_terrain(), (5, -255, 140), (305, -255, 140), clearance_m=50)
    f = terms(p, [(5, -255, 140), (155, -255, 140), (305, -255, 140)]).collision[0]
    assert f == pytest.approx(PENALTY + 1)


def test_flown_collision_counts_the_loiter_at_the_goal():
    p = make_problem(flat_terrain(), (5, -255, 140), (305, -255, 140), clearance_m=50, home_alt_m=140)
    f = terms(p, [(5, -255, 140), (155, -255, 140), (305, -255, 140)], flight=True).collision[0]
    # the 300 m of legs and the 60 m loiter circle at the goal, all 10 m short of the clearance
    # (the circle is walked as chords a quarter cell long: 3 cm shorter than 2 pi 60)
    assert f == pytest.approx(PENALTY + (300 + 2 * math.pi * 60) / 300, abs=0.05 / 300)


def test_total_is_the_sum_of_the_terms():
    zones = [(155, -255, 100)]
    p = make_problem(ridge_terrain(), (5, -255, 200), (405, -255, 200), zones=zones)
    t = terms(p, [(5, -255, 200), (155, -205, 250), (405, -255, 200)], flight=True)
    assert t.total[0] == pytest.approx(
        t.length[0] + t.altitude[0] + t.collision[0] + t.danger[0] + t.turn[0] + t.climb[0]
    )
    paper = PathCost(p, corridor=False, flyable=False).terms(
        np.array([[(5, -255, 200), (155, -205, 250), (405, -255, 200)]])
    )
    assert paper.turn[0] == paper.climb[0] == 0.0
    assert paper.total[0] == pytest.approx(paper.length[0] + paper.altitude[0] + paper.collision[0] + paper.danger[0])


def test_swarm_call_matches_path_by_path():
    rng = np.random.default_rng(3)
    p = make_problem(ridge_terrain(), (5, -5, 200), (405, -405, 200), zones=[(155, -255, 100)], n_waypoints=4)
    cost = PathCost(p)
    u = rng.random((32, p.dim))
    batch = cost(u)
    single = np.array([cost(u[i : i + 1])[0] for i in range(len(u))])
    assert np.array_equal(batch, single)


def classic_bresenham(c0, r0, c1, r1):
    """Textbook integer Bresenham (all octants), ties rounded away from the start."""
    cells = []
    dc, dr = abs(c1 - c0), abs(r1 - r0)
    sc, sr = (1 if c1 >= c0 else -1), (1 if r1 >= r0 else -1)
    steps = max(dc, dr)
    major_c = dc >= dr
    err = 0  # twice the accumulated minor offset times steps, minus the part already taken
    c, r = c0, r0
    for _ in range(steps + 1):
        cells.append((c, r))
        if major_c:
            c += sc
        else:
            r += sr
        err += 2 * (dr if major_c else dc)
        if err >= steps and steps:  # moved at least half a cell off: step the minor axis
            if major_c:
                r += sr
            else:
                c += sc
            err -= 2 * steps
    return cells[: steps + 1]


def test_bresenham_matches_the_textbook_algorithm():
    rng = np.random.default_rng(0)
    ends = rng.integers(-30, 30, size=(400, 4))
    cols, rows, steps, valid = bresenham_cells(*ends.T)
    for i, (c0, r0, c1, r1) in enumerate(ends):
        got = list(zip(cols[i][valid[i]].tolist(), rows[i][valid[i]].tolist()))
        assert got == classic_bresenham(c0, r0, c1, r1), (c0, r0, c1, r1)
        assert got[0] == (c0, r0) and got[-1] == (c1, r1)


def test_zone_fractions_by_hand():
    zones = np.array([[5.0, 0.0, 4.0]])
    a = np.array([[0.0, 0.0], [0.0, 2.0], [5.0, 0.5], [9.0, 9.0]])
    b = np.array([[10.0, 0.0], [10.0, 2.0], [5.0, 0.5], [9.0, 9.0]])
    f = zone_fractions(a, b, zones)[:, 0]
    assert f[0] == pytest.approx(0.4)  # 4 m of a 10 m leg through the centre
    assert f[1] == 0.0  # tangent
    assert f[2] == 1.0  # a climb on the spot inside the zone
    assert f[3] == 0.0  # a climb on the spot outside it


def random_paths(problem, rng, n, spread=1.3):
    """Paths whose waypoints may leave the grid (spread > 1), with repeated points and zone-only legs."""
    lo, hi = problem.lower_m, problem.upper_m
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * spread
    paths = centre + half * rng.uniform(-1, 1, (n, problem.n_waypoints + 2, 3))
    paths[:, 0], paths[:, -1] = problem.start_m, problem.goal_m
    paths[: n // 4, 2] = paths[: n // 4, 1]  # zero-length legs
    paths[n // 4 : n // 2, 2, 2] = paths[n // 4 : n // 2, 1, 2] + 50  # climbs on the spot
    if len(problem.zones_m):
        zx, zy, d = problem.zones_m[0]
        k = slice(n // 2, 3 * n // 4)  # a leg wholly inside the first zone
        paths[k, 1, :2] = (zx - d / 5, zy)
        paths[k, 2, :2] = (zx + d / 5, zy + d / 6)
    return paths


@pytest.mark.parametrize("scenario", ["daklak", "dakrong", "langco"])
def test_kernel_equals_the_numpy_reference(scenario, dems):
    from mavplan.problem import build_problem
    from mavplan.scenario import load_scenario

    from .conftest import MISSIONS

    sc = load_scenario(MISSIONS / f"{scenario}.toml")
    problem = build_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, n_waypoints=5)
    paths = random_paths(problem, np.random.default_rng(11), 400)
    fast = PathCost(problem, corridor=False, flyable=False).terms(paths)
    slow = ReferenceCost(problem).terms(paths)
    for name in ("length", "altitude", "collision", "danger", "turn", "climb"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-9, err_msg=name)
    assert (slow.collision > 0).any() and (slow.collision == 0).any() and (slow.danger > 0).any()


def test_kernel_equals_the_reference_on_hand_made_grids():
    rng = np.random.default_rng(5)
    t = ridge_terrain()
    t.heights_m += rng.uniform(0, 80, t.heights_m.shape)
    p = make_problem(
        t, (5, -5, 200), (495, -495, 260), zones=[(155, -255, 100), (300, -300, 200)], clearance_m=20, n_waypoints=4
    )
    paths = random_paths(p, rng, 300, spread=2.0)
    fast, slow = PathCost(p, corridor=False, flyable=False).terms(paths), ReferenceCost(p).terms(paths)
    np.testing.assert_allclose(fast.total, slow.total, rtol=0, atol=1e-9)


def test_climb_term_by_hand():
    p = make_problem(flat_terrain(), (5, -5, 100), (2005, -5, 400), z_max_m=2000)
    gradient = isa_design_climb(500.0)  # at the climb's top: 0.8 x 5 m/s x 0.953 at TAS 22.5 m/s
    assert 0.17 < gradient < 0.175
    # 400 m up in 1 km (40 %), then 100 m down (10 %, well within the sink): the excess over the
    # climbs and sinks' 500 m
    t = terms(p, [(5, -5, 100), (1005, -5, 500), (2005, -5, 400)], flight=True)
    assert t.climb[0] == pytest.approx(PENALTY + (400 - gradient * 1000) / 500)
    ok = terms(p, [(5, -5, 100), (1005, -5, 250), (2005, -5, 400)], flight=True)  # 15 % climbs
    assert isa_design_climb(400.0) > 0.15 and ok.climb[0] == 0.0


def test_turn_term_by_hand():
    from mavplan.vehicle import VehicleLimits

    lim = VehicleLimits()  # the paths fly at home's height, 100 m AMSL: no climb-out
    p = make_problem(flat_terrain(), (0, 0, 100), (1000, 1000, 100))
    square = terms(p, [(0, 0, 100), (1000, 0, 100), (1000, 1000, 100)], flight=True)
    assert square.turn[0] == 0.0  # 90 deg needs max(R, WP_RADIUS) = 90 m of each 1 km leg
    q = make_problem(flat_terrain(), (0, 0, 100), (0, 10, 100))
    hairpin = [(0, 0, 100), (1000, 0, 100), (0, 10, 100)]
    theta = math.pi - math.atan2(10, 1000)
    radius = (22.0 / math.sqrt(isa_sigma(100.0))) ** 2 / (9.80665 * math.tan(math.radians(45)))  # TAS at 100 m
    room = radius * math.tan(theta / 2)
    leg2 = math.hypot(1000, 10)
    overlap = (room - 1000) + (room - leg2)
    assert terms(q, hairpin, flight=True).turn[0] == pytest.approx(PENALTY + overlap / (2 * room))
    assert lim.turn_radius_at(0.0) == pytest.approx(22**2 / (9.80665 * math.tan(math.radians(45))))
    assert lim.turn_radius_at(100.0) == pytest.approx(radius)


def test_climb_out_takes_room_from_the_first_leg():
    # home on the ground at 100 m, start 200 m up: at the design climb to 300 m AMSL (17.7 %)
    # the climb-out needs 200 / 0.177 = 1131 m of leg 1
    t = flat_terrain()
    p = make_problem(t, (0, 0, 300), (2000, 0, 300))
    run_m = 200 / isa_design_climb(300.0)
    assert 1125 < run_m < 1135 and p.climb_out_run_m((400, 0)) == pytest.approx(run_m)
    short = terms(p, [(0, 0, 300), (400, 0, 300), (2000, 0, 300)], flight=True)
    assert short.turn[0] > PENALTY  # 1131 m of climb-out on a 400 m leg
    assert terms(p, [(0, 0, 300), (1000, 0, 300), (2000, 0, 300)], flight=True).turn[0] > PENALTY  # nor 1 km
    assert terms(p, [(0, 0, 300), (1200, 0, 300), (2000, 0, 300)], flight=True).turn[0] == 0.0


def test_kernel_equals_the_reference_on_exact_ties():
    """Integer cells, heights and altitudes: many cells sit exactly at terrain + clearance."""
    rng = np.random.default_rng(9)
    t = flat_terrain(rows=30, cols=30)
    t.heights_m[:] = rng.integers(0, 5, t.heights_m.shape) * 10.0
    p = make_problem(t, (5, -5, 50), (295, -295, 50), clearance_m=10, n_waypoints=3)
    paths = (rng.integers(0, 30, (3000, 5, 3)) * 10 + np.array([5, 0, 0])).astype(float)
    paths[..., 1] = -(paths[..., 1] + 5)
    fast, slow = PathCost(p, corridor=False, flyable=False).terms(paths), ReferenceCost(p).terms(paths)
    np.testing.assert_allclose(fast.collision, slow.collision, rtol=0, atol=1e-9)


def test_encode_is_the_inverse_of_decode():
    """``encode`` takes waypoints back to the unit cube: decode(encode(w)) is w for waypoints in
    route order inside the box, and encode(decode(u)) is u up to the order decode flies them in."""
    p = make_problem(flat_terrain(), (*centre(5, 25), 300), (*centre(45, 20), 300), n_waypoints=4)
    u = np.random.default_rng(7).random((200, p.dim))
    paths = p.decode(u)
    back = p.encode(paths[:, 1:-1])
    assert np.allclose(p.decode(back), paths, rtol=0, atol=1e-9)
    # the same four points per row, in decode's order (by progress along the route)
    for row_u, row_back in zip(u.reshape(200, 4, 3), back.reshape(200, 4, 3)):
        assert np.allclose(row_u[np.lexsort(row_u.T)], row_back[np.lexsort(row_back.T)], rtol=0, atol=1e-12)
    assert (np.argsort(p.progress_m(paths[:, 1:-1]), axis=1) == np.arange(4)).all()
    # outside the box encode clips (the swarm's cube has no outside)
    outside = paths[:, 1:-1] + np.array([0.0, 0.0, 1e6])
    assert (p.encode(outside)[:, 2::3] == 1.0).all()
