"""Is a mission safe to fly over this terrain? The check behind ``mavplan check`` and the planner.

:func:`check_mission` takes any mission (QGC WPL items from any tool), resolves it with
:func:`mavplan.flight.resolve_mission` (frames 0/5 AMSL, 3/6 above home, 10/11 above terrain
from the DEM; the commands that change altitude, home, speed or path; any command it cannot
model makes the mission fail) and follows what a fixed-wing aircraft flies:

* the climb-out from home along the first leg at the TECS climb gradient, which must not
  meet rising terrain;
* each leg, and the fillet arc of the minimum turn radius at each waypoint: sampled every
  quarter cell against the *highest* of the four cells around each sample (conservative
  between cells), with the required clearance;
* each turn: the room it needs (``max(R tan(theta/2), WP_RADIUS min(theta/90, 1))``) must
  fit in both adjacent legs together with the neighbouring turns and the climb-out;
* each leg's climb or sink gradient against the TECS limits;
* loiter circles (the radius ArduPlane flies, never tighter than R), and RTL's return to
  home at RTL_ALTITUDE (also where the mission ends on an item that completes);
* a landing approach keeps as much clearance as its height above the touchdown point (at
  most the full clearance), down to :data:`LANDING_FINAL_M` above it (below that a DEM
  cannot judge a landing), and may not sink faster than the sink gradient;
* the length of each leg inside danger zones, which must be zero.

The planner's collision term walks Bresenham cells; this check shares none of that code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .fileio import shown
from .flight import FlownPoint, resolve_mission
from .kernel import turn_room
from .mission import MissionItem
from .terrain import TerrainGrid
from .vehicle import VehicleLimits
from .zones import zone_fractions

#: A turn needing this much room is a reversal (``kernel.turn_room`` gives 1e7 R for one).
REVERSAL_M = 1e6
#: The last metres of height of a landing approach, not judged against the DEM (SRTM-class
#: heights are good to about this much; the flare and the runway are the pilot's).
LANDING_FINAL_M = 15.0


@dataclass
class Leg:
    """One flown leg, from mission item ``start_seq`` to ``end_seq`` (points in the local frame)."""

    index: int
    kind: str  # "leg", "rtl" or "landing"
    start_seq: int
    end_seq: int
    a_m: np.ndarray
    b_m: np.ndarray
    run_m: float = 0.0
    gradient: float = 0.0
    gradient_limit: float = 0.0
    min_clearance_m: float = math.inf
    lowest_at_m: tuple[float, float] = (0.0, 0.0)
    #: the most the leg falls short of the clearance it needs there (<= 0: never), and that
    #: point's clearance and need (a landing approach needs less and less towards touchdown)
    shortfall_m: float = -math.inf
    short_clearance_m: float = math.inf
    short_needed_m: float = 0.0
    zone_m: float = 0.0
    #: turn at the leg's end: the room it needs and the room this leg leaves it
    turn_needed_m: float = 0.0
    turn_room_m: float = math.inf
    #: some of what the aircraft flies on this leg lies where the DEM has no data
    off_dem: bool = False

    @property
    def turn_ok(self) -> bool:
        return self.turn_needed_m <= self.turn_room_m + 1e-6

    @property
    def gradient_ok(self) -> bool:
        return abs(self.gradient) <= self.gradient_limit + 1e-9

    @property
    def clearance_ok(self) -> bool:
        return self.shortfall_m <= 1e-6

    @property
    def flags(self) -> list[str]:
        """What fails on this leg: CLEARANCE, ZONE, OFF-DEM, GRADIENT, TURN (empty when it passes)."""
        checks = (
            ("CLEARANCE", self.clearance_ok),
            ("ZONE", self.zone_m <= 0),
            ("OFF-DEM", not self.off_dem),
            ("GRADIENT", self.gradient_ok),
            ("TURN", self.turn_ok),
        )
        return [name for name, ok in checks if not ok]


@dataclass
class MissionCheck:
    """Everything found, leg by leg; ``problems`` lists what fails."""

    legs: list[Leg]
    clearance_m: float
    limits: VehicleLimits
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    climb_out_clearance_m: float = math.inf

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def min_clearance_m(self) -> float:
        return min((leg.min_clearance_m for leg in self.legs if leg.kind != "landing"), default=math.inf)

    @property
    def zone_m(self) -> float:
        return sum(leg.zone_m for leg in self.legs)

    @property
    def steepest(self) -> Leg | None:
        flown = [leg for leg in self.legs if leg.kind != "landing"]
        return max(flown, key=lambda leg: abs(leg.gradient) / max(leg.gradient_limit, 1e-9), default=None)

    @property
    def tightest_turn(self) -> Leg | None:
        turns = [leg for leg in self.legs if leg.turn_needed_m > 0]
        return max(turns, key=lambda leg: leg.turn_needed_m / max(leg.turn_room_m, 1e-9), default=None)


def check_mission(
    items: Sequence[MissionItem],
    terrain: TerrainGrid,
    zones_m: np.ndarray,
    limits: VehicleLimits,
    clearance_m: float,
) -> MissionCheck:
    """Check a mission against terrain, zones and the aircraft's limits (see the module docstring).

    Raises:
        InputError: items MAVLink cannot carry, a frame no autopilot flies to, a bad clearance.
    """
    from .errors import InputError

    if isinstance(clearance_m, bool) or not isinstance(clearance_m, (int, float)) or not 0 <= clearance_m <= 10_000:
        raise InputError(f"the clearance must be a number from 0 to 10000 m, got {shown(clearance_m)}")
    frame = terrain.frame
    resolved = resolve_mission(items, terrain.amsl_at, limits)
    points = resolved.points
    result = MissionCheck([], float(clearance_m), limits, list(resolved.problems), list(resolved.notes))
    xy = [frame.to_local(p.lat_deg, p.lon_deg) for p in points]
    home_m = np.array([float(xy[0][0]), float(xy[0][1]), points[0].alt_m])

    # The flown polyline from the takeoff point at home. A point that repeats the previous
    # position is merged into it: a loiter there (or the RTL's circle at home) changes the
    # altitude on its circle, so the aircraft arrives at the first altitude (z_in) and leaves
    # at the last (z_out); a plain waypoint there is reached at once and changes nothing.
    flown: list[np.ndarray] = []  # [x, y, z_in, z_out]
    at: list[FlownPoint] = []  # the point each flown entry stands for (the last one merged)
    kinds, radii = [], []
    for (x, y), p in zip(xy[1:], points[1:]):
        x, y = float(x), float(y)
        if not flown and p.kind != "takeoff":  # no NAV_TAKEOFF: the first leg is climbed as a climb-out
            flown.append(np.array([home_m[0], home_m[1], p.alt_m, p.alt_m]))
            at.append(points[0])
            kinds.append("start")
            radii.append(0.0)
            result.notes.append("no NAV_TAKEOFF: the climb from home to the first altitude is checked as a climb-out")
        if flown and np.allclose(flown[-1][:2], (x, y), atol=0.01) and p.kind != "landing":
            if p.radius_m > 0:
                flown[-1][3] = p.alt_m
            at[-1] = p
            if kinds[-1] not in ("takeoff", "start") and p.kind != "wp":
                kinds[-1] = p.kind
            radii[-1] = max(radii[-1], p.radius_m)
            continue
        flown.append(np.array([x, y, p.alt_m, p.alt_m]))
        at.append(p)
        kinds.append(p.kind)
        radii.append(p.radius_m)
    if len(flown) < 2:
        result.problems.append("the mission has no leg to fly")
        return result
    seqs = [p.seq for p in at]
    lims = [p.limits for p in at]
    # a turn is flown partly before a speed change listed at the next waypoint takes hold
    turn_radius = [max(lims[j].turn_radius_m, lims[min(j + 1, len(lims) - 1)].turn_radius_m) for j in range(len(lims))]

    takeoff_run = 0.0
    if kinds[0] in ("takeoff", "start"):
        first = np.array([flown[0][0], flown[0][1], flown[0][2]])
        takeoff_run = max(first[2] - home_m[2], 0.0) / lims[0].climb_gradient
        result.climb_out_clearance_m = _climb_out(terrain, home_m, first, flown[1][:3], takeoff_run)
        if result.climb_out_clearance_m < 0:
            result.problems.append(
                f"the climb-out from home meets terrain {-result.climb_out_clearance_m:.0f} m above the "
                f"{100 * lims[0].climb_gradient:.0f} % climb"
            )

    # turn room at each interior point
    rooms = [takeoff_run] + [0.0] * (len(flown) - 1)
    for j in range(1, len(flown) - 1):
        u, v = flown[j][:2] - flown[j - 1][:2], flown[j + 1][:2] - flown[j][:2]
        nu, nv = np.hypot(*u), np.hypot(*v)
        if nu == 0 or nv == 0 or kinds[j] == "landing" or radii[j] > 0:
            continue  # a loiter turns on its circle (checked below), whatever the legs' directions
        if kinds[j + 1] == "rtl":  # RTL mode turns for home on a circle: checked as one, below
            radii[j] = lims[j].turn_radius_m
            continue
        ux, uy, vx, vy = u[0] / nu, u[1] / nu, v[0] / nv, v[1] / nv
        if at[j].accept_given:  # an item's own acceptance radius is used in full, whatever the angle
            rooms[j] = max(turn_room(ux, uy, vx, vy, turn_radius[j], 0.0), at[j].accept_m)
        else:
            rooms[j] = turn_room(ux, uy, vx, vy, turn_radius[j], at[j].accept_m)

    step_m = terrain.cell_m / 4
    for j in range(len(flown) - 1):
        a = np.array([flown[j][0], flown[j][1], flown[j][3]])  # leaves at z_out
        b = np.array([flown[j + 1][0], flown[j + 1][1], flown[j + 1][2]])  # arrives at z_in
        kind = {"rtl": "rtl", "landing": "landing"}.get(kinds[j + 1], "leg")
        leg = Leg(j + 1, kind, seqs[j], seqs[j + 1], a, b)
        leg.run_m = float(np.hypot(*(b[:2] - a[:2])))
        flown_run = max(leg.run_m - (takeoff_run if j == 0 else 0.0), 0.0)
        dz = float(b[2] - a[2])
        leg.gradient = dz / flown_run if flown_run > 0 else (math.inf if dz else 0.0) * np.sign(dz)
        leg.gradient_limit = lims[j + 1].climb_gradient if dz > 0 else lims[j + 1].sink_gradient
        leg.turn_needed_m = rooms[j + 1]
        leg.turn_room_m = leg.run_m - rooms[j]
        if len(zones_m):
            leg.zone_m = float(zone_fractions(a[None, :2], b[None, :2], zones_m).sum() * np.linalg.norm(b - a))
        start = a if j else _point_along(a, b, takeoff_run, a[2])
        pts = _samples(start, b, step_m)
        if kind == "landing":
            # as much clearance as the approach's height above touchdown (at most the full
            # clearance); its last LANDING_FINAL_M are below what a DEM can judge
            height = pts[:, 2] - b[2]
            judged = height >= LANDING_FINAL_M
            if judged.any():
                _clearance(terrain, leg, pts[judged], np.minimum(clearance_m, height[judged]))
            result.notes.append(
                f"the last {LANDING_FINAL_M:g} m of height of the landing approach (leg {leg.index}) are not judged "
                "at the DEM's resolution"
            )
        else:
            _clearance(terrain, leg, pts, clearance_m)
        result.legs.append(leg)

    # each turn, at the lowest of the altitudes it joins: the fillet arc of R where that is
    # where the turn starts, else the corner ArduPlane cuts from its early turn (WP_RADIUS or
    # the item's acceptance radius): the triangle between the switch point, the waypoint and
    # the point as far down the next leg. The loiter circles, never tighter than R. All also
    # for zones.
    for j in range(1, len(flown) - 1):
        a3 = np.array([flown[j - 1][0], flown[j - 1][1], flown[j - 1][3]])
        w3 = np.array([flown[j][0], flown[j][1], min(flown[j][2], flown[j][3])])
        b3 = np.array([flown[j + 1][0], flown[j + 1][1], flown[j + 1][2]])
        leg = result.legs[j - 1]
        region = _cut_corner(a3, w3, b3, rooms[j], turn_radius[j], step_m)
        if region is not None:
            corner, triangle = region
            _clearance(terrain, leg, corner, clearance_m)
            leg.zone_m += _corner_zone_m(triangle, zones_m)
            continue
        arc = _fillet(a3, w3, b3, turn_radius[j], step_m)
        if arc is not None:
            _clearance(terrain, leg, arc, clearance_m)
            leg.zone_m += _zone_length(arc, zones_m, step_m)
    for j, radius in enumerate(radii):
        if radius > 0:
            centre = np.array([flown[j][0], flown[j][1], min(flown[j][2], flown[j][3])])
            r = max(radius, lims[j].turn_radius_m)
            target = result.legs[j - 1] if j else result.legs[0]
            if not terrain.centre_bounds.expand(terrain.cell_m / 2).contains_disc(centre[0], centre[1], r):
                target.off_dem = True  # no need to sample a circle that leaves the grid
                continue
            circle = _circle(centre, r, step_m)
            _clearance(terrain, target, circle, clearance_m)
            target.zone_m += _zone_length(circle, zones_m, step_m)

    for leg in result.legs:
        name = f"leg {leg.index}"
        if leg.kind == "rtl":
            at = "its altitude" if limits.rtl_at_current_altitude else f"{limits.rtl_altitude_m:g} m above home"
            name = f"the RTL return (leg {leg.index}, at {at})"
        elif leg.kind == "landing":
            name = f"the landing approach (leg {leg.index})"
        if leg.off_dem:
            result.problems.append(f"{name} (or its turn or loiter) leaves the area the DEM covers")
        if not leg.clearance_ok:
            needs = f"{clearance_m:g} m"
            if leg.kind == "landing":
                needs = f"{leg.short_needed_m:.1f} m there: its height above touchdown, at most {clearance_m:g} m"
            result.problems.append(f"{name} passes {leg.short_clearance_m:.1f} m above terrain (needs {needs})")
        if leg.zone_m > 0:
            result.problems.append(f"{name} flies {leg.zone_m:.0f} m inside danger zones")
        if not leg.gradient_ok:
            what = "climbs" if leg.gradient > 0 else "sinks"
            result.problems.append(
                f"{name} {what} at {100 * abs(leg.gradient):.0f} % (limit {100 * leg.gradient_limit:.0f} %)"
            )
        if not leg.turn_ok and leg.turn_needed_m >= REVERSAL_M:
            result.problems.append(f"{name} ends in a reversal (a hairpin) that no leg has room to turn in")
        elif not leg.turn_ok:
            need = leg.run_m - leg.turn_room_m + leg.turn_needed_m
            result.problems.append(
                f"{name} is too short for the turns (and climb-out) at its ends: they need {need:.0f} m of its "
                f"{leg.run_m:.0f} m"
            )
    return result


def _zone_length(pts: np.ndarray, zones_m: np.ndarray, step_m: float) -> float:
    """About how much of a sampled curve lies inside the zones (samples inside times the step)."""
    if not len(zones_m):
        return 0.0
    d = np.hypot(pts[:, None, 0] - zones_m[None, :, 0], pts[:, None, 1] - zones_m[None, :, 1])
    return float((d < zones_m[None, :, 2] / 2).any(axis=1).sum() * step_m)


def _point_along(a: np.ndarray, b: np.ndarray, run_m: float, z: float) -> np.ndarray:
    d = b[:2] - a[:2]
    n = np.hypot(*d)
    f = min(run_m / n, 1.0) if n > 0 else 0.0
    return np.array([a[0] + d[0] * f, a[1] + d[1] * f, z])


def _samples(a: np.ndarray, b: np.ndarray, step_m: float) -> np.ndarray:
    n = max(int(np.ceil(np.hypot(*(b[:2] - a[:2])) / step_m)), 1)
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    return a + t * (b - a)


def _clearance(terrain: TerrainGrid, leg: Leg, pts: np.ndarray, needed_m) -> None:
    """Fold the clearance of ``pts`` over the highest nearby cell into ``leg``.

    ``needed_m`` (a number, or one per point) is the clearance each point must keep: the
    leg records its lowest clearance and where it falls shortest of the need.
    """
    col, row = terrain.fractional_index(pts[:, 0], pts[:, 1])
    rows, cols = terrain.shape
    on_grid = (col >= -0.5) & (col <= cols - 0.5) & (row >= -0.5) & (row <= rows - 0.5)
    if not on_grid.all() or (
        terrain.known is not None
        and not terrain.known[
            np.clip(np.round(row).astype(int), 0, rows - 1), np.clip(np.round(col).astype(int), 0, cols - 1)
        ].all()
    ):
        leg.off_dem = True
    ground = terrain.highest_near(pts[:, 0], pts[:, 1])
    clearance = pts[:, 2] - ground
    k = int(np.argmin(clearance))
    if clearance[k] < leg.min_clearance_m:
        leg.min_clearance_m = float(clearance[k])
        leg.lowest_at_m = (float(pts[k, 0]), float(pts[k, 1]))
    needed = np.broadcast_to(np.asarray(needed_m, float), clearance.shape)
    short = needed - clearance
    k = int(np.argmax(short))
    if short[k] > leg.shortfall_m:
        leg.shortfall_m = float(short[k])
        leg.short_clearance_m, leg.short_needed_m = float(clearance[k]), float(needed[k])


def _climb_out(terrain: TerrainGrid, home: np.ndarray, start: np.ndarray, towards: np.ndarray, run_m: float) -> float:
    """Lowest height of the climb-out line above the terrain (bilinear), past the first cell."""
    if run_m <= terrain.cell_m:
        return math.inf
    end = _point_along(start, towards, run_m, start[2])
    pts = _samples(np.array([home[0], home[1], home[2]]), end, terrain.cell_m / 4)
    far = np.hypot(pts[:, 0] - home[0], pts[:, 1] - home[1]) > terrain.cell_m
    if not far.any():
        return math.inf
    pts = pts[far]
    return float((pts[:, 2] - terrain.height_at(pts[:, 0], pts[:, 1])).min())


def _fillet(a: np.ndarray, w: np.ndarray, b: np.ndarray, radius: float, step_m: float) -> np.ndarray | None:
    """Points of the arc of ``radius`` tangent to legs a-w and w-b (None for a straight or degenerate turn)."""
    u, v = w[:2] - a[:2], b[:2] - w[:2]
    nu, nv = np.hypot(*u), np.hypot(*v)
    if nu == 0 or nv == 0:
        return None
    u, v = u / nu, v / nv
    cross, dot = u[0] * v[1] - u[1] * v[0], float(u @ v)
    theta = math.atan2(abs(cross), dot)
    if theta < 1e-3 or theta > math.pi - 1e-3:
        return None
    d = radius * math.tan(theta / 2)
    if d > min(nu, nv):
        d = min(nu, nv)  # the turn does not fit (reported apart); still check the ground under it
    p_in = w[:2] - u * d
    side = 1.0 if cross > 0 else -1.0
    normal = np.array([-u[1], u[0]]) * side
    centre = p_in + normal * (d / math.tan(theta / 2))
    r = np.hypot(*(p_in - centre))
    n = max(int(np.ceil(r * theta / step_m)), 2)
    ang0 = math.atan2(p_in[1] - centre[1], p_in[0] - centre[0])
    ang = ang0 + side * theta * np.linspace(0.0, 1.0, n + 1)
    z_in = w[2] + (a[2] - w[2]) * (d / nu)
    z_out = w[2] + (b[2] - w[2]) * (d / nv)
    z = z_in + (z_out - z_in) * np.linspace(0.0, 1.0, n + 1)
    return np.column_stack([centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang), z])


def _cut_corner(a, w, b, room_m: float, radius: float, step_m: float):
    """The corner an early turn cuts: points filling it and its triangle; None where the fillet rules.

    ArduPlane switches to the next leg ``room_m`` before the waypoint and converges on it:
    its path stays in the triangle (switch point, waypoint, the point ``room_m`` down the
    next leg). Where the fillet of ``radius`` starts at least as early, the fillet is flown.
    The points are at the lowest altitude of the triangle's corners.
    """
    u, v = w[:2] - a[:2], b[:2] - w[:2]
    nu, nv = np.hypot(*u), np.hypot(*v)
    if nu == 0 or nv == 0 or room_m <= 0:
        return None
    u, v = u / nu, v / nv
    theta = math.atan2(abs(u[0] * v[1] - u[1] * v[0]), float(u @ v))
    if theta < 1e-3 or theta > math.pi - 1e-3 or room_m <= radius * math.tan(theta / 2) + 1e-6:
        return None
    d_in, d_out = min(room_m, nu), min(room_m, nv)
    p_in, p_out = w[:2] - u * d_in, w[:2] + v * d_out
    n = max(int(np.ceil(max(d_in, d_out) / step_m)), 2)
    s, t = (g.ravel() for g in np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1)))
    keep = s + t <= 1 + 1e-12
    xy = p_in + s[keep, None] * (w[:2] - p_in) + t[keep, None] * (p_out - p_in)
    z_in = w[2] + (a[2] - w[2]) * d_in / nu
    z_out = w[2] + (b[2] - w[2]) * d_out / nv
    z = min(float(w[2]), float(z_in), float(z_out))
    return np.column_stack([xy, np.full(len(xy), z)]), np.array([p_in, w[:2], p_out])


def _corner_zone_m(triangle: np.ndarray, zones_m: np.ndarray) -> float:
    """How far a cut corner reaches into zones: its chord's length inside them, plus any zone wholly in it.

    The other two sides lie on the legs, which are judged with the legs.
    """
    if not len(zones_m):
        return 0.0
    p_in, w, p_out = triangle
    chord = float(zone_fractions(p_in[None], p_out[None], zones_m).sum() * np.hypot(*(p_out - p_in)))
    # a zone whose centre is in the triangle is entered by any path through it
    centres = zones_m[:, :2]

    def side(p, q):
        return (q[0] - p[0]) * (centres[:, 1] - p[1]) - (q[1] - p[1]) * (centres[:, 0] - p[0])

    d1, d2, d3 = side(p_in, w), side(w, p_out), side(p_out, p_in)
    within = ((d1 >= 0) & (d2 >= 0) & (d3 >= 0)) | ((d1 <= 0) & (d2 <= 0) & (d3 <= 0))
    return chord + float(zones_m[within, 2].sum())


def _circle(centre: np.ndarray, radius: float, step_m: float) -> np.ndarray:
    n = max(int(np.ceil(2 * math.pi * radius / step_m)), 8)
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang), np.full(n, centre[2])])


def terrain_around(
    points: Sequence[FlownPoint], dem_paths: Sequence, reach_m: float, dem_crs: str | None = None
) -> TerrainGrid:
    """The DEM on a local grid around the given flown points, ``reach_m`` beyond them.

    Raises:
        DEMError: the DEM cannot be read or does not cover one of the points.
    """
    from .errors import DEMError
    from .geodesy import LocalFrame
    from .terrain import Bounds, dem_bounds_local, load_terrain

    lat = np.array([p.lat_deg for p in points])
    lon = np.array([p.lon_deg for p in points])
    frame = LocalFrame(float((lat.min() + lat.max()) / 2), float((lon.min() + lon.max()) / 2))
    x, y = frame.to_local(lat, lon)
    coverage = dem_bounds_local(dem_paths, frame, dem_crs)
    for p, xi, yi in zip(points, x, y):
        if not coverage.contains(float(xi), float(yi)):
            raise DEMError(f"item {p.seq} at {p.lat_deg:.6f},{p.lon_deg:.6f} is outside the DEM")
    area = Bounds(float(x.min()), float(y.min()), float(x.max()), float(y.max())).expand(reach_m).intersect(coverage)
    return load_terrain(dem_paths, frame, area, dem_crs=dem_crs)


def _positions(items: Sequence[MissionItem], limits: VehicleLimits) -> list[FlownPoint]:
    """Where the aircraft flies, before any terrain is read (frame-10 heights taken as 0 here).

    Raises:
        InputError: bad numbers or frames, or nothing to fly.
    """
    from .errors import InputError

    points = resolve_mission(items, lambda lat, lon: 0.0, limits).points
    if len(points) < 2:
        raise InputError("the mission has no leg to fly (it needs home and a position to fly to)")
    return points


def check_against_dem(
    items: Sequence[MissionItem],
    dem_paths: Sequence,
    *,
    zones: Sequence = (),
    limits: VehicleLimits | None = None,
    clearance_m: float = 50.0,
    margin_m: float = 1000.0,
    dem_crs: str | None = None,
) -> tuple[MissionCheck, TerrainGrid]:
    """Read the DEM around a mission (any tool's) and :func:`check_mission` it.

    Raises:
        DEMError: the DEM cannot be read or does not cover a point the aircraft flies to.
        InputError: the mission has nothing to fly, or bad numbers or frames.
    """
    from .zones import zones_to_local

    limits = limits or VehicleLimits()
    points = _positions(items, limits)  # refuses bad numbers and frames before any reading
    reach = margin_m + max(p.limits.turn_radius_m for p in points) + max(p.radius_m for p in points)
    reach = max(reach, margin_m + limits.loiter_radius_m)
    terrain = terrain_around([p for p in points if p.kind != "takeoff"], dem_paths, reach, dem_crs)
    return check_mission(items, terrain, zones_to_local(zones, terrain.frame), limits, clearance_m), terrain


def terrain_lookup(items: Sequence[MissionItem], dem_paths: Sequence, margin_m: float = 500.0, dem_crs=None):
    """``f(lat, lon) -> terrain AMSL`` from the DEM around a mission's flown positions."""
    points = _positions(items, VehicleLimits())
    return terrain_around(points, dem_paths, margin_m, dem_crs).amsl_at
