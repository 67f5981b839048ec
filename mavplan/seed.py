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

The seed is then judged as flown (:func:`mavplan.flightpath.evaluate_flight`) and lifted
where a turn or a leg still falls short (:func:`mavplan.solve.repair`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import InfeasiblePlanError
from .flightpath import takeoff_run_m
from .geodesy import ceil_cm
from .problem import Problem

#: how much the terrain's relative height weighs in the search (0.5: a step over the highest cell
#: costs 1.5 times one over the lowest); of 0.25-8, 0.5 gave the cheapest seeds on the shipped
#: scenarios and routes (larger weights detour so far that the length term outweighs the gain)
ALT_WEIGHT = 0.5
#: a straight shortcut may cost this much more than the cells it replaces
SHORTCUT_SLACK = 0.03
#: samples along the seed line, in cells
SAMPLE_CELLS = 0.25
#: the share of the climb and sink gradients the seed's profile uses
SEED_RATE = 0.99
#: how far the seed's straight legs may rise above its lowest profile: the closest fit, which
#: the optimiser can hardly better; looser fits (doubling, up to MAX_OVERSHOOT_M) where fewer
#: waypoints are asked for
OVERSHOOT_M = 10.0
MAX_OVERSHOOT_M = 1000.0
#: the least climb a loiter over home is planned for
LOITER_CLIMB_MIN_M = 1.0


class NoPathError(InfeasiblePlanError):
    """The grid search proves there is no path: a start or goal enclosed, or a climb with no room."""


class _NoWayBack(NoPathError):
    """The loiter over home cannot be reached from the climb-out on the route's course (kept
    within :func:`find_seed`, which tries other courses)."""

    def __init__(self, message: str, takeoff_z: float) -> None:
        super().__init__(message)
        self.takeoff_z = takeoff_z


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


# ----------------------------------------------------------------------------- grid search


@njit(cache=True, nogil=True)
def _astar(weight, start, goal, cell):
    """A* over an 8-connected grid; ``weight`` per cell (inf: closed). Returns the parent of each cell (-2: unseen)."""
    rows, cols = weight.shape
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -2, np.int64)
    closed = np.zeros(n, np.bool_)
    heap_k = np.empty(n + 16)
    heap_v = np.empty(n + 16, np.int64)
    size = 0
    gr, gc = goal // cols, goal % cols
    g[start] = 0.0
    parent[start] = -1
    heap_k[0], heap_v[0] = 0.0, start
    size = 1
    dr = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    dc = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    sq2 = np.sqrt(2.0)
    while size:
        v = heap_v[0]  # pop the smallest
        size -= 1
        if size:
            last_k, last_v = heap_k[size], heap_v[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and heap_k[c + 1] < heap_k[c]:
                    c += 1
                if heap_k[c] >= last_k:
                    break
                heap_k[i], heap_v[i] = heap_k[c], heap_v[c]
                i = c
            heap_k[i], heap_v[i] = last_k, last_v
        if closed[v]:
            continue
        closed[v] = True
        if v == goal:
            break
        r, c0 = v // cols, v % cols
        for q in range(8):
            rr, cc = r + dr[q], c0 + dc[q]
            if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
                continue
            u = rr * cols + cc
            if closed[u] or not np.isfinite(weight[rr, cc]):
                continue
            step = (sq2 if dr[q] != 0 and dc[q] != 0 else 1.0) * cell * 0.5 * (weight[r, c0] + weight[rr, cc])
            cand = g[v] + step
            if cand < g[u]:
                g[u] = cand
                parent[u] = v
                h = cell * max(abs(rr - gr), abs(cc - gc)) + (sq2 - 1.0) * cell * min(abs(rr - gr), abs(cc - gc))
                if size == heap_k.shape[0]:  # grow the heap (cells are pushed again when improved)
                    bigger_k = np.empty(2 * size)
                    bigger_v = np.empty(2 * size, np.int64)
                    bigger_k[:size], bigger_v[:size] = heap_k, heap_v
                    heap_k, heap_v = bigger_k, bigger_v
                i = size  # push
                size += 1
                k = cand + h
                while i > 0:
                    p = (i - 1) // 2
                    if heap_k[p] <= k:
                        break
                    heap_k[i], heap_v[i] = heap_k[p], heap_v[p]
                    i = p
                heap_k[i], heap_v[i] = k, u
    return parent, g


@njit(cache=True, nogil=True)
def _line_cost(weight, c0, r0, c1, r1, cell):
    """Weighted cost of the straight line between two cell centres (inf if it touches a closed cell)."""
    dc, dr = c1 - c0, r1 - r0
    length = np.sqrt(dc * dc + dr * dr) * cell
    n = max(int(np.ceil(max(abs(dc), abs(dr)) * 4)), 1)
    total = 0.0
    for s in range(n + 1):
        f = s / n
        c, r = c0 + dc * f, r0 + dr * f
        # a line between cell centres passes through the cells around each point: all must be open
        for cc in (int(np.floor(c)), int(np.ceil(c))):
            for rr in (int(np.floor(r)), int(np.ceil(r))):
                if not np.isfinite(weight[rr, cc]):
                    return np.inf
        total += weight[int(round(r)), int(round(c))]
    return total / (n + 1) * length


@njit(cache=True, nogil=True)
def _straighten(weight, cells, g, cell):
    """String-pulling: from each kept cell, the farthest later cell a straight line reaches if it costs no
    more than :data:`SHORTCUT_SLACK` above the cells it replaces. Returns the kept indices."""
    n = cells.shape[0]
    keep = [0]
    i = 0
    while i < n - 1:
        best = i + 1
        for j in range(n - 1, i + 1, -1):
            line = _line_cost(
                weight, float(cells[i, 1]), float(cells[i, 0]), float(cells[j, 1]), float(cells[j, 0]), cell
            )
            if line <= (g[j] - g[i]) * (1.0 + SHORTCUT_SLACK):
                best = j
                break
        keep.append(best)
        i = best
    return np.array(keep)


# ----------------------------------------------------------------------------- altitude profile


@njit(cache=True, nogil=True)
def profile(need, ds, climb, sink, z_start, z_goal):
    """The lowest altitudes ``>= need`` whose climbs and sinks between samples ``ds`` apart stay
    within the gradients, starting no lower than ``z_start`` and ending no lower than ``z_goal``."""
    n = need.shape[0]
    b = need.copy()
    b[0] = max(b[0], z_start)
    b[n - 1] = max(b[n - 1], z_goal)
    for i in range(n - 2, -1, -1):  # backward: to be at b[i+1] later, be no lower than climbing allows
        b[i] = max(b[i], b[i + 1] - climb * ds[i])
    p = b.copy()
    for i in range(1, n):  # forward: from p[i-1] the aircraft cannot sink faster
        p[i] = max(b[i], p[i - 1] - sink * ds[i - 1])
    return p


@njit(cache=True, nogil=True)
def _simplify(x, p, breaks, allowed, z0, climb, sink, tol):
    """Breakpoints of the lowest polyline over ``p`` (samples at ``x``) that overshoots it by at most ``tol``.

    From each breakpoint the line takes the least slope that keeps it at or above ``p``
    (within the gradients); it runs on while it stays within ``tol`` of ``p``, and must end
    at each index in ``breaks`` (the route's corners). A breakpoint is only put where
    ``allowed`` (not within a corner's turn). ``z0`` is the altitude at the start. Returns
    the indices and the polyline's altitudes there.
    """
    n = x.shape[0]
    is_break = np.zeros(n, np.bool_)
    for b in breaks:
        is_break[b] = True
    idx = [0]
    alt = [z0]
    a, za = 0, z0
    while a < n - 1:
        slope = -sink
        b_ok, z_ok = a + 1, max(za + slope * (x[a + 1] - x[a]), p[a + 1])
        for b in range(a + 1, n):
            dx = x[b] - x[a]
            if dx <= 0.0:  # no distance (the climb-out): the line cannot change height there
                if p[b] > za:
                    break
                continue
            need_slope = (p[b] - za) / dx
            if need_slope > slope:
                slope = need_slope
            if slope > climb + 1e-12:
                break
            # does the line with this slope overshoot the profile by more than tol anywhere since a?
            over = False
            for q in range(a + 1, b + 1):
                if za + slope * (x[q] - x[a]) - p[q] > tol:
                    over = True
                    break
            if over:
                break
            if allowed[b] or is_break[b]:
                b_ok, z_ok = b, za + slope * (x[b] - x[a])
            if is_break[b]:
                break
        idx.append(b_ok)
        alt.append(max(z_ok, p[b_ok]))
        a, za = b_ok, max(z_ok, p[b_ok])
    return np.array(idx), np.array(alt)


# ----------------------------------------------------------------------------- the seed


def closed_cells(problem: Problem, margin_m: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Cells the seed may not cross, the zone each closed cell is closed by (-1: no DEM data), and the growth.

    Zones are grown by ``margin_m`` (default: the room a turn takes, the larger of the turn
    radius and WP_RADIUS, plus a cell).
    """
    t = problem.terrain
    lim = problem.limits
    grow = max(lim.turn_radius_m, lim.wp_radius_m) + t.cell_m if margin_m is None else margin_m
    rows, cols = t.shape
    xs = t.x0_m + (np.arange(cols) + 0.5) * t.cell_m
    ys = t.y0_m - (np.arange(rows) + 0.5) * t.cell_m
    by = np.full((rows, cols), -2, np.int64)
    if t.known is not None:
        by[~t.known] = -1

    def window(x: float, y: float, reach: float) -> tuple[slice, slice]:
        """The rows and columns whose cell centres may lie within ``reach`` of (x, y)."""
        c0, c1 = np.searchsorted(xs, [x - reach, x + reach])
        r0, r1 = np.searchsorted(-ys, [-(y + reach), -(y - reach)])
        return slice(r0, r1 + 1), slice(c0, c1 + 1)

    open_near = np.zeros((rows, cols), bool)
    for x, y in (problem.start_m[:2], problem.goal_m[:2]):
        r, c = window(x, y, grow + t.cell_m)
        open_near[r, c] |= np.hypot(xs[None, c] - x, ys[r, None] - y) <= grow + t.cell_m
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        r, c = window(zx, zy, d / 2 + grow)  # only the cells near the zone: the rest stay open
        dist = np.hypot(xs[None, c] - zx, ys[r, None] - zy)
        inside = dist < d / 2 + grow
        inside &= ~open_near[r, c] | (dist < d / 2 + t.cell_m)  # near start and goal only the zone itself
        sub = by[r, c]
        sub[inside & (sub == -2)] = q
    return by != -2, by, grow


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


def _route(problem: Problem, weight, line_weight, a_m, b_m, closed, by, grow) -> np.ndarray:
    """The straightened A* line ``(K, 2)`` from ``a_m`` to ``b_m`` (exact ends), in metres."""
    t = problem.terrain
    col, row = t.fractional_index(np.array([a_m[0], b_m[0]]), np.array([a_m[1], b_m[1]]))
    rows, cols = t.shape
    ends = [(int(np.clip(round(r), 0, rows - 1)), int(np.clip(round(c), 0, cols - 1))) for c, r in zip(col, row)]
    for (r, c), name in zip(ends, ("start", "goal")):
        if by[r, c] == -1:
            raise NoPathError(f"no path: the {name} is in a cell the DEM has no data for")
        if not np.isfinite(weight[r, c]):  # beside a zone (the ends lie outside every zone): leave from it
            weight, line_weight = weight.copy(), line_weight.copy()
            weight[r, c] = line_weight[r, c] = 1.0
    start, goal = ends[0][0] * cols + ends[0][1], ends[1][0] * cols + ends[1][1]
    parent, g = _astar(weight, start, goal, t.cell_m)
    if parent[goal] == -2:
        raise NoPathError(_enclosure(problem, closed, by, grow, parent, ends))
    cells = [goal]
    while cells[-1] != start:
        cells.append(int(parent[cells[-1]]))
    cells = np.array([(v // cols, v % cols) for v in cells[::-1]])
    g_path = g[cells[:, 0] * cols + cells[:, 1]]
    corners = cells[_straighten(line_weight, cells.astype(np.int64), g_path, t.cell_m)]
    xy = np.column_stack([t.x0_m + (corners[:, 1] + 0.5) * t.cell_m, t.y0_m - (corners[:, 0] + 0.5) * t.cell_m])
    xy[0], xy[-1] = a_m, b_m
    return xy


def _departure(problem: Problem, towards, way_back: float | None = None) -> np.ndarray | None:
    """Where to leave the climb-out if the climb towards ``towards`` meets the terrain (None: it does not).

    NAV_TAKEOFF climbs from home on the first leg's course (as the check flies it); out of a
    valley that course may be blocked. Of the courses whose climb-out clears the terrain and
    whose way out enters no zone, the one closest to the route's is taken, and the route
    leaves from a point just past its end. With ``way_back`` (the altitude a loiter climb
    over home starts at) the climb-out runs to that altitude and its way back to the loiter
    must be clear too (:func:`_way_back_clear`); the route's own course is then not taken.

    Raises:
        NoPathError: no course out of home climbs clear of the terrain and the zones.
    """
    from . import flightpath as fp
    from .flown import flight_config, ground_of, of_planned

    t = problem.terrain
    hx, hy = problem.start_m[:2]
    top_z = problem.takeoff_alt_m if way_back is None else way_back
    run = fp.takeoff_run_m(top_z, problem.home_alt_m, problem.limits.climb_gradient)
    cfg, ground = flight_config(problem, takeoff_z=top_z), ground_of(t)

    reach = run + max(problem.limits.turn_radius_m, problem.limits.wp_radius_m) + 2 * t.cell_m

    def clear(course: float, zones: bool = True) -> bool:
        tx, ty = hx + math.cos(course) * (run + 1.0), hy + math.sin(course) * (run + 1.0)
        # the climb-out of a mission whose first leg is on this course, as the check flies it
        low = fp.climb_out_of(of_planned(np.array([[hx, hy, top_z], [tx, ty, top_z]]), cfg), ground)
        if way_back is not None and not _way_back_clear(problem, (tx, ty), top_z):
            return False
        # another course must not fly into a zone on its way out to the departure point (the
        # route's own course is the search's, which keeps clear of the zones already)
        ex, ey = hx + math.cos(course) * reach, hy + math.sin(course) * reach
        if zones and any(fp.zone_fraction(hx, hy, ex, ey, zx, zy, d / 2) > 0.0 for zx, zy, d in problem.zones_m):
            return False
        return fp.climb_out_ok(low) and t.known_within(tx, ty, 0.0)

    route_course = math.atan2(towards[1] - hy, towards[0] - hx)
    if way_back is None and (run <= t.cell_m or clear(route_course, zones=False)):
        return None
    # 5 degree steps either way, the nearest first; for a loiter climb no more than a right angle
    # off (its first leg leaves home on that course and turns onto the route at the departure point)
    for k in range(1, 19 if way_back is not None else 37):
        for course in (route_course + math.radians(5 * k), route_course - math.radians(5 * k)):
            if clear(course):
                return np.array([hx + math.cos(course) * reach, hy + math.sin(course) * reach])
    if way_back is not None:
        return None
    raise NoPathError(
        f"no path: no course out of home climbs clear of the terrain and the zones at the "
        f"{100 * problem.limits.climb_gradient:.0f} % climb to the takeoff altitude"
    )


def _circle_clear_of_zones(problem: Problem, centre, what: str) -> None:
    r = max(problem.limits.loiter_radius_m, problem.limits.turn_radius_m)
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        if math.hypot(centre[0] - zx, centre[1] - zy) < d / 2 + r:
            raise NoPathError(f"no path: {what} (a {r:.0f} m circle) enters danger zone {_zone_name(problem, q)}")


def _zone_name(problem: Problem, q: int) -> str:
    z = problem.zones[q] if q < len(problem.zones) else None
    return z.name if z is not None and z.name else f"#{q + 1}"


def _lay_out(problem: Problem, route: np.ndarray, grow: float, max_waypoints: int | None) -> Seed:
    """Altitudes along a 2D route, waypoints (at most ``max_waypoints`` where the route's corners
    allow), and the loiters a climb or descent needs."""
    t = problem.terrain
    lim = problem.limits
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
    # the climb-out from home: over its run the aircraft is climbing to the takeoff altitude,
    # so the route's own climbing and sinking start after it
    takeoff_z = float(problem.takeoff_alt_m)
    run = takeoff_run_m(takeoff_z, problem.home_alt_m, lim.climb_gradient)
    z_goal = float(problem.goal_loiter_alt_m)
    # a little inside the gradients, so that altitudes written to the centimetre stay within them
    climb, sink = lim.climb_gradient * SEED_RATE, lim.sink_gradient * SEED_RATE
    climb_out = need.copy()
    climb_out[s < run] = -np.inf  # the climb-out has its own rule (above the terrain), judged as flown
    ds = np.maximum(s[1:] - np.maximum(s[:-1], run), 0.0)  # distance past the climb-out's end
    p = profile(climb_out, ds, climb, sink, takeoff_z, z_goal)
    # the first leg begins where the climb-out ends, at the takeoff altitude: it needs the clearance there
    top = max(float(p[0]), _need_at(problem, route, pts, s, run) if run > 0 else -np.inf)
    if top > takeoff_z + 0.5:
        longer = _longer_climb_out(problem, route, pts, need, s, corner_idx, climb, sink, takeoff_z, z_goal)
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
        p = profile(need, ds, climb, sink, takeoff_z + LOITER_CLIMB_MIN_M, z_goal)
        top = float(p[0])
        notes.append(f"the start climbs {top - takeoff_z:.0f} m in a loiter over home before the first leg")
        _loiter_room(problem, problem.start_m[:2], takeoff_z, "start", top - takeoff_z, s, need)
        if not _way_back_clear(problem, route[1], takeoff_z):
            run_m = takeoff_run_m(takeoff_z, problem.home_alt_m, lim.climb_gradient)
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
    while True:
        keep, alts = _simplify(x, p, corners, allowed, top, climb, sink, tol)
        if max_waypoints is None or len(keep) - 2 <= max_waypoints or tol > MAX_OVERSHOOT_M:
            break
        tol *= 2.0
    path = np.column_stack([pts[keep], alts])
    path[0, 2], path[-1, 2] = top, max(arrive, alts[-1])
    return Seed(path, takeoff_z, z_goal, route, notes)


def _away_from_turns(problem: Problem, route: np.ndarray, s: np.ndarray, corner_idx: list[int]) -> np.ndarray:
    """Samples where a (straight-through) breakpoint may go: not within the room a corner's turn takes."""
    from .flightpath import turn_room

    lim = problem.limits
    allowed = np.ones(len(s), bool)
    for k in range(1, len(route) - 1):
        u, v = route[k] - route[k - 1], route[k + 1] - route[k]
        nu, nv = np.hypot(*u), np.hypot(*v)
        if nu == 0 or nv == 0:
            continue
        room = turn_room(u[0] / nu, u[1] / nu, v[0] / nv, v[1] / nv, lim.turn_radius_m, lim.wp_radius_m)
        c = s[corner_idx[k]]
        allowed[np.abs(s - c) <= room + problem.terrain.cell_m] = False
    return allowed


def _ground_near(problem: Problem, pts: np.ndarray, route: np.ndarray) -> np.ndarray:
    """The ground the seed must clear at each sample: the highest square within a cell of it, and,
    near a corner of the route, within the reach of the turn there (the fillet and the cut corner)."""
    from .terrain import max_3x3  # (scipy's maximum_filter is the same, but its import costs 0.2 s a plan)

    t = problem.terrain
    m, _ = t.dual
    near = max_3x3(m)
    col, row = t.fractional_index(pts[:, 0], pts[:, 1])
    si = np.clip(np.floor(row).astype(int) + 1, 0, m.shape[0] - 1)
    sj = np.clip(np.floor(col).astype(int) + 1, 0, m.shape[1] - 1)
    ground = near[si, sj].astype(float)
    lim = problem.limits
    reach = max(lim.turn_radius_m, lim.wp_radius_m) + t.cell_m
    span = int(math.ceil(reach / t.cell_m))
    for cx, cy in route[1:-1]:
        close = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) <= 2 * reach
        if not close.any():
            continue
        ccol, crow = t.fractional_index(cx, cy)
        i0, j0 = int(np.floor(crow)) + 1, int(np.floor(ccol)) + 1
        block = m[max(i0 - span, 0) : i0 + span + 1, max(j0 - span, 0) : j0 + span + 1]
        ground[close] = np.maximum(ground[close], float(block.max()) if block.size else 0.0)
    return ground


def _loiter_room(problem: Problem, centre, z: float, name: str, height: float, s, need) -> None:
    """A climb (or descent) in a loiter needs its circle clear of zones and terrain at its lower altitude."""
    lim = problem.limits
    r = max(lim.loiter_radius_m, lim.turn_radius_m)
    t = problem.terrain
    ang = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * r / (t.cell_m / 4)), 8), endpoint=False)
    x, y = centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)
    ground = t.highest_near(x, y)
    short = float((ground + problem.clearance_m - z).max())
    verb = "climb" if name == "start" else "descend"
    why = f"no path: at the {name} the route must {verb} {height:.0f} m more than its {s[-1] / 1000:.1f} km allow"
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        if np.hypot(x - zx, y - zy).min() < d / 2:
            raise NoPathError(
                f"{why}, and the {r:.0f} m loiter circle over the {name} to {verb} in enters zone "
                f"{_zone_name(problem, q)} (loiters elsewhere on the route are not searched)"
            )
    if short > 0:
        raise NoPathError(
            f"{why}, and the {r:.0f} m loiter circle over the {name} to {verb} in passes {short:.0f} m too "
            "close to the terrain (loiters elsewhere on the route are not searched)"
        )


def _need_at(problem: Problem, route, pts, s, d: float) -> float:
    """The altitude the seed needs ``d`` along its samples ``pts`` (distances ``s``): as :func:`_ground_near`."""
    x, y = np.interp(d, s, pts[:, 0]), np.interp(d, s, pts[:, 1])
    return float(_ground_near(problem, np.array([[x, y]]), route)[0]) + problem.clearance_m


def _longer_climb_out(problem: Problem, route, pts, need, s, corner_idx, climb, sink, takeoff_z, z_goal):
    """A higher NAV_TAKEOFF altitude that makes a loiter climb over home unneeded, if there is one.

    The climb-out then runs on along the first leg (never past its end) until the first leg's
    profile can take over; it must stay above the terrain, as ``check`` flies it. Returns
    ``(takeoff_z, run, need, profile)`` or None.
    """
    from .flightpath import climb_out_of, climb_out_ok
    from .flown import flight_config, ground_of, of_planned

    lim, t = problem.limits, problem.terrain
    hx, hy = problem.start_m[:2]
    # the climb-out ends before the first corner's turn begins (WP_RADIUS or the turn's own room)
    first_m = float(s[corner_idx[1]]) - (max(lim.wp_radius_m, lim.turn_radius_m) + t.cell_m if len(route) > 2 else 0.0)
    z = takeoff_z
    for _ in range(30):  # each round raises the altitude to what the profile then needs
        run = takeoff_run_m(z, problem.home_alt_m, lim.climb_gradient)
        if run > first_m:
            return None
        co = need.copy()
        co[s < run] = -np.inf
        ds = np.maximum(s[1:] - np.maximum(s[:-1], run), 0.0)
        p = profile(co, ds, climb, sink, z, z_goal)
        p[0] = max(p[0], _need_at(problem, route, pts, s, run))  # clear where the climb-out ends
        if p[0] <= z + 0.01:
            first = of_planned(np.array([[hx, hy, z], [route[1][0], route[1][1], z]]), flight_config(problem, z))
            return (z, run, co, p) if climb_out_ok(climb_out_of(first, ground_of(t))) else None
        z = ceil_cm(float(p[0]))
    return None


def _way_back_clear(problem: Problem, towards, z: float) -> bool:
    """Whether the climb-out to ``z`` (towards ``towards``) can turn and fly back clear to a loiter
    over home, judged by :func:`mavplan.flightpath.back_to_home_loiter`, ``check``'s own rule."""
    from . import flightpath as fp
    from .flown import flight_config, ground_of, of_planned

    leg = np.zeros(fp.N_FIELDS)
    fp.reset_leg(leg)
    # the climb-out of a mission whose first leg heads for ``towards``, and its way back to the loiter
    first = of_planned(np.array([[*problem.start_m[:2], z], [towards[0], towards[1], z]]), flight_config(problem, z))
    zones = np.ascontiguousarray(problem.zones_m, float).reshape(-1, 3)
    fp.way_back_of(
        leg, first, ground_of(problem.terrain), zones, float(problem.clearance_m), problem.limits.loiter_radius_m
    )
    return bool(fp.clearance_ok(leg[fp.SHORTFALL]) and leg[fp.ZONE] <= 0.0 and leg[fp.OFF_DEM] <= 0.0)


def _enclosure(problem: Problem, closed, by, grow, parent, ends) -> str:
    """Why A* found no way: which end is shut in, and by which zones (or missing data)."""
    # the end whose region is closed off: the start's, unless the goal's is the smaller
    from scipy.ndimage import binary_dilation, label

    free = ~closed
    labels, _ = label(free, structure=np.ones((3, 3)))
    regions = [labels[r, c] for r, c in ends]
    sizes = [int((labels == reg).sum()) for reg in regions]
    which = 0 if sizes[0] <= sizes[1] else 1
    region = labels == regions[which]
    rim = binary_dilation(region, structure=np.ones((3, 3))) & ~region
    causes = set(by[rim].tolist())
    names = [_zone_name(problem, q) for q in sorted(c for c in causes if c >= 0)]
    end = ("start", "goal")[which]
    parts = []
    if names:
        parts.append(f"danger zone{'s' if len(names) > 1 else ''} {', '.join(names)}")
    if -1 in causes:
        parts.append("missing DEM data")
    if not parts:
        parts.append("the edge of the mission area")
    return (
        f"no path: the {end} is shut in by {' and '.join(parts)} (zones kept {grow:.0f} m clear, the room a turn takes)"
    )
