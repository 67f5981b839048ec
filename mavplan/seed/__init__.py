"""The global seed: a deterministic search over the terrain grid for a path the aircraft can fly.

:func:`find_seed` finds, or proves there is none at the grid's resolution:

1. **Where it may go.** Cells outside the DEM's data, and cells within a danger zone grown
   by the room a turn takes (the larger of the turn radius and WP_RADIUS, plus a cell) are
   closed; start and goal keep their own neighbourhood open.
2. **Which way.** A* over the cells (8 neighbours), each step costing its length times
   ``1 + ALT_WEIGHT * (relative height of the terrain)``, so that valleys are preferred the
   way the paper's altitude term prefers them; then the path is straightened wherever a
   straight line is clear and costs no more than :data:`SHORTCUT_SLACK` above the cells it replaces.
   NAV_TAKEOFF climbs out on the first leg's course; where that climb-out would meet the
   terrain (a start in a valley), the takeoff leaves on the nearest course that clears it
   (5 degree steps either way) and the route is searched again from just past its end.
3. **How high.** Along that line the lowest altitude profile that keeps the clearance above
   the ground (the highest of the four cells around each point) and the climb and sink
   gradients: two passes of a cone dilation (backward for climbs, forward for descents),
   the climb-out run from home counted as no distance. Where the start must be higher than
   the distance allows, the aircraft climbs first in a loiter over home (NAV_LOITER_TO_ALT);
   where it arrives too high, it descends in the loiter at the goal.
4. **Waypoints.** The corners of the line, and the fewest points along it between which
   straight legs stay above the profile and within :data:`OVERSHOOT_M` of it.

The package: :mod:`~mavplan.seed.grid` (1 and 2), :mod:`~mavplan.seed.profile` (3 and 4),
:mod:`~mavplan.seed.takeoff` (the climb-out's course and the loiters' room); this module
lays the seed out (:func:`_lay_out`).

The seed is then judged as flown (:func:`mavplan.flightpath.evaluate_flight`) and lifted
where a turn or a leg still falls short (:func:`mavplan.solve.repair`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..problem import Problem
from .errors import NoPathError, _NoWayBack
from .grid import SHORTCUT_SLACK, _route, closed_cells
from .profile import _away_from_turns, _ground_near, _need_at, _simplify, climb_lags, lagged_profile, profile
from .takeoff import _circle_clear_of_zones, _departure, _loiter_room, _longer_climb_out, _way_back_clear

__all__ = [
    "ALT_WEIGHT", "LOITER_CLIMB_MIN_M", "MAX_OVERSHOOT_M", "OVERSHOOT_M", "SAMPLE_CELLS", "SEED_RATE", "SHORTCUT_SLACK",
    "NoPathError", "Seed", "closed_cells", "find_seed", "profile",
]  # fmt: skip

#: how much the terrain's relative height weighs in the search (0.5: a step over the highest cell
#: costs 1.5 times one over the lowest); of 0.25-8, 0.5 gave the cheapest seeds on the shipped
#: scenarios and routes (larger weights detour so far that the length term outweighs the gain)
ALT_WEIGHT = 0.5
#: samples along the seed line, in cells
SAMPLE_CELLS = 0.25
#: rounds of lifting the profile under its own climbing legs' lag (:func:`~mavplan.seed.profile.climb_lags`)
LAG_ROUNDS = 6
#: rounds of starting the first leg higher where its climb's lag leaves it short
FIRST_LEG_ROUNDS = 3
#: the share of the climb and sink gradients the seed's profile uses
SEED_RATE = 0.99
#: how far the seed's straight legs may rise above its lowest profile: the closest fit, which
#: the optimiser can hardly better; looser fits (doubling, up to MAX_OVERSHOOT_M) where fewer
#: waypoints are asked for
OVERSHOOT_M = 10.0
MAX_OVERSHOOT_M = 1000.0
#: the least climb a loiter over home is planned for
LOITER_CLIMB_MIN_M = 1.0


@dataclass
class Seed:
    """A path the aircraft can fly: start, waypoints and goal ``(K + 2, 3)``, and how it begins and ends."""

    path_m: np.ndarray
    #: NAV_TAKEOFF's altitude (below ``path_m[0, 2]``: a loiter climb over home follows)
    takeoff_alt_m: float
    #: the loiter at the goal (below ``path_m[-1, 2]``: a descent in it)
    goal_loiter_alt_m: float
    #: the straightened 2D line the waypoints lie on (for ordering the swarm's waypoints)
    route_m: np.ndarray
    notes: list[str]

    @property
    def waypoints(self) -> int:
        return len(self.path_m) - 2


def find_seed(problem: Problem, max_waypoints: int | None = None) -> Seed:
    """The seed path of ``problem`` (see the module docstring), with at most ``max_waypoints``
    waypoints if the route's corners allow (None: as many as the closest fit takes).

    Raises:
        NoPathError: the grid search finds no way, or a climb or descent has no room.
    """
    t = problem.terrain
    closed, by, grow = closed_cells(problem)
    h_min, h_max = t.known_range_m()
    rel = np.clip((t.heights_m - h_min) / max(h_max - h_min, 1.0), 0.0, 1.0)
    weight = np.where(closed, np.inf, 1.0 + ALT_WEIGHT * rel)
    # straight lines may pass a cell closer to a zone than the search did (the search hugs the
    # grown zones in one-cell steps); they keep the turn's room from the zone all the same
    inner, _, _ = closed_cells(problem, grow - t.cell_m)
    line_weight = np.where(inner, np.inf, 1.0 + ALT_WEIGHT * rel)
    start, goal = problem.start_m[:2], problem.goal_m[:2]
    xy = _route(problem, weight, line_weight, start, goal, closed, by, grow)
    departure = _departure(problem, xy[1])
    if departure is not None:  # the climb-out towards the route meets terrain: take off another way
        xy = np.vstack([start, _route(problem, weight, line_weight, departure, goal, closed, by, grow)])
    if problem.end == "loiter":
        _circle_clear_of_zones(problem, goal, "the loiter at the goal")
    try:
        return _lay_out(problem, xy, grow, max_waypoints)
    except _NoWayBack as blocked:
        # a loiter climb over home: take off on a course from whose end the way back is clear
        departure = _departure(problem, xy[1], way_back=blocked.takeoff_z)
        if departure is not None:
            xy = np.vstack([start, _route(problem, weight, line_weight, departure, goal, closed, by, grow)])
            try:
                return _lay_out(problem, xy, grow, max_waypoints)
            except _NoWayBack:
                pass
        raise NoPathError(str(blocked)) from None


def _lay_out(problem: Problem, route: np.ndarray, grow: float, max_waypoints: int | None,
             lift: np.ndarray | None = None, rounds: int = FIRST_LEG_ROUNDS) -> Seed:  # fmt: skip
    """Altitudes along a 2D route, waypoints (at most ``max_waypoints`` where the route's corners
    allow), and the loiters a climb or descent needs. ``lift``: more height needed at each sample
    (the first leg's climb lag, ``rounds`` more times at most)."""
    t = problem.terrain
    notes: list[str] = []
    # samples along the route, and which of them are its corners
    pts, corner_idx = [route[0]], [0]
    for a, b in zip(route[:-1], route[1:]):
        n = max(int(math.ceil(np.hypot(*(b - a)) / (SAMPLE_CELLS * t.cell_m))), 1)
        f = np.linspace(0, 1, n + 1)[1:, None]
        pts.extend(a + f * (b - a))
        corner_idx.append(len(pts) - 1)
    pts = np.array(pts)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    need = _ground_near(problem, pts, route) + problem.clearance_m
    if lift is not None:
        need = need + lift
    # the climb-out from home: over its run the aircraft is climbing to the takeoff altitude,
    # so the route's own climbing and sinking start after it
    takeoff_z = float(problem.takeoff_alt_m)
    run = problem.climb_out_run_m(route[1], takeoff_z)
    z_goal = float(problem.goal_loiter_alt_m)
    # a little inside the gradients, so that altitudes written to the centimetre stay within them;
    # the flattest anywhere the profile flies (the highest it needs: thinner air, the worst course)
    top_h = max(float(need.max()), takeoff_z, z_goal)
    lim = problem.limits
    climb, sink = lim.climb_gradient_at(top_h) * SEED_RATE, lim.line_sink_gradient_at(top_h) * SEED_RATE
    climb_out = need.copy()
    climb_out[s < run] = -np.inf  # the climb-out has its own rule (above the terrain), judged as flown
    ds = np.maximum(s[1:] - np.maximum(s[:-1], run), 0.0)  # distance past the climb-out's end
    lag_m = lim.climb_lag_m_at(top_h)  # the longest lag the profile flies (the fastest TAS)
    p = lagged_profile(climb_out, s, ds, climb, sink, takeoff_z, z_goal, lag_m)
    # the first leg begins where the climb-out ends, at the takeoff altitude: it needs the clearance there
    top = max(float(p[0]), _need_at(problem, route, pts, s, run) if run > 0 else -np.inf)
    if top > takeoff_z + 0.5:
        longer = _longer_climb_out(problem, route, pts, need, s, corner_idx, climb, sink, takeoff_z, z_goal, lag_m)
        if longer is not None:
            takeoff_z, run, climb_out, p = longer
            top = float(p[0])
            ds = np.maximum(s[1:] - np.maximum(s[:-1], run), 0.0)
            notes.append(f"the takeoff climbs on to {takeoff_z:.0f} m along the first leg before levelling off")
    if top > takeoff_z + 0.5:
        # a loiter over home climbs on to the first leg's altitude; that leg is then flown whole
        run = 0.0
        ds = np.diff(s)
        # (at least a metre: the mission then has its NAV_LOITER_TO_ALT, and is flown as planned)
        p = lagged_profile(need, s, ds, climb, sink, takeoff_z + LOITER_CLIMB_MIN_M, z_goal, lag_m)
        top = float(p[0])
        notes.append(f"the start climbs {top - takeoff_z:.0f} m in a loiter over home before the first leg")
        _loiter_room(problem, problem.start_m[:2], takeoff_z, "start", top - takeoff_z, s, need)
        if not _way_back_clear(problem, route[1], takeoff_z):
            run_m = problem.climb_out_run_m(route[1], takeoff_z)
            raise _NoWayBack(
                f"no path: at the start the route must climb {top - takeoff_z:.0f} m more than its "
                f"{s[-1] / 1000:.1f} km allow, and no course out of home reaches a loiter over home: the "
                f"climb-out to {takeoff_z:.0f} m runs {run_m:.0f} m out, and the turn back from there meets the "
                "terrain or a zone (loiters elsewhere on the route are not searched)",
                takeoff_z,
            )
    else:
        need = climb_out
    arrive = float(p[-1])
    if problem.end != "loiter":  # no loiter at the goal: the path ends at the goal's altitude
        z_goal = max(arrive, z_goal)
    elif arrive > z_goal + 0.5:
        notes.append(f"the goal is reached {arrive - z_goal:.0f} m high and the loiter there descends")
        _loiter_room(problem, problem.goal_m[:2], z_goal, "goal", arrive - z_goal, s, need)
    # the first leg climbs only after the climb-out: measure its slopes from where that ends
    x = np.where(s <= run, 0.0, s - run) if run > 0 else s
    x = np.where(np.arange(len(s)) <= corner_idx[1], x, s - min(run, s[corner_idx[1]]))
    allowed = _away_from_turns(problem, route, s, corner_idx)
    corners = np.array(corner_idx[1:-1], np.int64)
    # the closest fit first; while it has more waypoints than asked for, a looser one
    tol = OVERSHOOT_M
    bump = np.zeros(len(s))
    for _ in range(LAG_ROUNDS):
        while True:
            keep, alts = _simplify(x, p, corners, allowed, top, climb, sink, tol)
            if max_waypoints is None or len(keep) - 2 <= max_waypoints or tol > MAX_OVERSHOOT_M:
                break
            tol *= 2.0
        # each climbing leg is flown behind its line (flightpath.climb_deficits): lift the profile there
        more = climb_lags(x, s, keep, alts, lag_m)
        if np.all(more <= bump + 0.01):
            break
        bump = np.maximum(bump, more)
        # (never above what the climb from the first leg's start reaches: the start is settled; the
        # climb-out keeps its own profile, within it the line cannot change height)
        lifted = np.minimum(profile(need + bump, ds, climb, sink, top, z_goal), top + climb * x)
        p = np.where(s <= run, p, np.maximum(p, lifted))
    if rounds > 0 and len(keep) > 1:
        # the first leg's climb starts from the takeoff (or the loiter over home): the lag that leaves it short
        # cannot be lifted out along the leg (a steeper climb lags more), only by starting it higher
        on = (np.arange(len(s)) > keep[0]) & (np.arange(len(s)) <= keep[1]) & (s > run)
        base = need if lift is None else need - lift  # the clearance itself: the lift given is not needed twice
        short = np.where(on, base + more - np.interp(x, x[keep], alts), 0.0)
        if short.max() > 0.01:
            more_lift = np.where(on, np.maximum(short, 0.0) + 0.5, 0.0)
            try:
                return _lay_out(problem, route, grow, max_waypoints,
                                more_lift if lift is None else lift + more_lift, rounds - 1)  # fmt: skip
            except (NoPathError, _NoWayBack):
                pass  # no room to start it higher: this seed, which the optimiser and the repair may still mend
    path = np.column_stack([pts[keep], alts])
    path[0, 2], path[-1, 2] = top, max(arrive, alts[-1])
    return Seed(path, takeoff_z, z_goal, route, notes)
