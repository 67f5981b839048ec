"""Is a mission safe to fly over this terrain? The check behind ``mavplan check`` and the planner.

:func:`check_mission` takes any mission (QGC WPL items from any tool), resolves its frames
(0/5 AMSL, 3/6 above home = item 0, 10/11 above terrain from the DEM) and follows what a
fixed-wing aircraft flies:

* the climb-out from home along the first leg at the TECS climb gradient, which must not
  meet rising terrain;
* each leg, and the fillet arc of the minimum turn radius at each waypoint: sampled every
  quarter cell against the *highest* of the four cells around each sample (conservative
  between cells), with the required clearance;
* each turn: the room it needs (``max(R tan(theta/2), WP_RADIUS min(theta/90, 1))``) must
  fit in both adjacent legs together with the neighbouring turns and the climb-out;
* each leg's climb or sink gradient against the TECS limits;
* loiter circles (their radius, or WP_LOITER_RAD), and RTL's return to home at RTL_ALTITUDE;
* the length of each leg inside danger zones, which must be zero.

The planner's collision term walks Bresenham cells; this check shares none of that code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .kernel import turn_room
from .mission import Command, Frame, MissionItem
from .terrain import TerrainGrid
from .vehicle import VehicleLimits
from .zones import zone_fractions

#: commands flown to a position
NAV_POSITION = {16, 17, 18, 19, 21, 22, 31, 82}
LOITERS = {17, 18, 19, 31}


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


#: frames a position may be given in: GLOBAL (2 = MISSION, read as GLOBAL as ArduPilot does),
#: above home, above terrain, and their _INT twins
POSITION_FRAMES = {0, 2, 3, 5, 6, 10, 11}
DO_JUMP = 177


def resolve_path(items: Sequence[MissionItem], terrain_amsl: Callable[[float, float], float], limits: VehicleLimits):
    """The flown points ``[(seq, lat, lon, alt AMSL, kind, loiter radius)]`` of a mission, home first.

    Stops at RTL (a return to home at RTL_ALTITUDE, or the current altitude if that is
    negative) or NAV_LAND. A NAV_TAKEOFF climbs over home whatever its lat/lon, as ArduPlane does.

    Raises:
        InputError: a position or altitude that is not a finite number, an unsupported frame,
            a home without position.
    """
    from .errors import InputError

    if not items:
        raise InputError("the mission is empty")
    home = items[0]
    if (home.lat_deg, home.lon_deg) == (0.0, 0.0) or not all(
        map(math.isfinite, (home.lat_deg, home.lon_deg, home.alt_m))
    ):
        raise InputError("item 0 (home) has no valid position")
    # home's altitude is item 0's when absolute; a home written "0 m above home" (some tools)
    # is taken to be on the ground the DEM gives there
    home_alt = home.alt_m if home.frame in (0, 2, 5) else terrain_amsl(home.lat_deg, home.lon_deg)
    points = [(home.seq, home.lat_deg, home.lon_deg, home_alt, "home", 0.0)]
    for it in items[1:]:
        if it.command == Command.NAV_RETURN_TO_LAUNCH:
            alt = points[-1][3] if limits.rtl_altitude_m < 0 else home_alt + limits.rtl_altitude_m
            points.append((it.seq, home.lat_deg, home.lon_deg, alt, "rtl", limits.loiter_radius_m))
            break
        if it.command not in NAV_POSITION:
            continue
        values = (it.lat_deg, it.lon_deg, it.alt_m, it.param2, it.param3)
        if not all(map(math.isfinite, values)) or abs(it.lat_deg) > 90 or abs(it.lon_deg) > 180:
            raise InputError(f"item {it.seq} has a position, altitude or radius that is not a valid number")
        if it.frame not in POSITION_FRAMES:
            raise InputError(f"item {it.seq} uses frame {it.frame}, which an autopilot does not fly to")
        if it.command == Command.NAV_TAKEOFF:
            lat, lon = home.lat_deg, home.lon_deg
        elif (it.lat_deg, it.lon_deg) == (0.0, 0.0):  # "here": the previous position
            lat, lon = points[-1][1], points[-1][2]
        else:
            lat, lon = it.lat_deg, it.lon_deg
        if it.frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
            alt = it.alt_m + home_alt
        elif it.frame in (Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT):
            alt = it.alt_m + terrain_amsl(lat, lon)
        else:
            alt = it.alt_m
        kind = {22: "takeoff", 21: "landing"}.get(int(it.command), "loiter" if it.command in LOITERS else "wp")
        radius = 0.0
        if it.command in LOITERS:  # LOITER_TO_ALT keeps its radius in param 2, the others in param 3
            radius = abs(it.param2 if it.command == 31 else it.param3) or limits.loiter_radius_m
        points.append((it.seq, lat, lon, alt, kind, radius))
        if it.command == Command.NAV_LAND:
            break
    return points


def check_mission(
    items: Sequence[MissionItem],
    terrain: TerrainGrid,
    zones_m: np.ndarray,
    limits: VehicleLimits,
    clearance_m: float,
) -> MissionCheck:
    """Check a mission against terrain, zones and the aircraft's limits (see the module docstring)."""
    frame = terrain.frame

    def terrain_amsl(lat: float, lon: float) -> float:
        return float(terrain.height_at(*frame.to_local(lat, lon)))

    points = resolve_path(items, terrain_amsl, limits)
    xy = [frame.to_local(p[1], p[2]) for p in points]
    pts = [np.array([float(x), float(y), p[3]]) for (x, y), p in zip(xy, points)]
    result = MissionCheck([], float(clearance_m), limits)
    home_m = pts[0]
    if any(it.command == DO_JUMP for it in items):
        result.problems.append("the mission has DO_JUMP (177) items: the check does not follow jumps")

    # The flown polyline from the takeoff point at home. A point that repeats the previous
    # position (a loiter at the last waypoint, a takeoff at home) is merged into it: the
    # aircraft arrives at the first altitude (z_in) and leaves at the last (z_out).
    flown, seqs, kinds, radii = [], [], [], []  # flown: [x, y, z_in, z_out]
    for p, (seq, *_latlonalt, kind, radius) in zip(pts[1:], points[1:]):
        if not flown and kind != "takeoff":  # no NAV_TAKEOFF: the aircraft starts in the air over home
            flown.append(np.array([home_m[0], home_m[1], p[2], p[2]]))
            seqs.append(points[0][0])
            kinds.append("start")
            radii.append(0.0)
        if flown and np.allclose(flown[-1][:2], p[:2], atol=0.01) and kind != "landing":
            flown[-1][3] = p[2]
            seqs[-1] = seq
            if kinds[-1] not in ("takeoff", "start") and kind != "wp":
                kinds[-1] = kind
            radii[-1] = max(radii[-1], radius)
            continue
        flown.append(np.array([p[0], p[1], p[2], p[2]]))
        seqs.append(seq)
        kinds.append(kind)
        radii.append(radius)
    if len(flown) < 2:
        result.problems.append("the mission has no leg to fly")
        return result

    takeoff_run = 0.0
    if kinds[0] == "takeoff":
        first = np.array([flown[0][0], flown[0][1], flown[0][2]])
        takeoff_run = max(first[2] - home_m[2], 0.0) / limits.climb_gradient
        result.climb_out_clearance_m = _climb_out(terrain, home_m, first, flown[1][:3], takeoff_run)
        if result.climb_out_clearance_m < 0:
            result.problems.append(
                f"the climb-out from home meets terrain {-result.climb_out_clearance_m:.0f} m above the "
                f"{100 * limits.climb_gradient:.0f} % climb"
            )

    # turn room at each interior point
    rooms = [takeoff_run] + [0.0] * (len(flown) - 1)
    for j in range(1, len(flown) - 1):
        u, v = flown[j][:2] - flown[j - 1][:2], flown[j + 1][:2] - flown[j][:2]
        nu, nv = np.hypot(*u), np.hypot(*v)
        if nu > 0 and nv > 0 and kinds[j] not in ("landing",):
            rooms[j] = turn_room(u[0] / nu, u[1] / nu, v[0] / nv, v[1] / nv, limits.turn_radius_m, limits.wp_radius_m)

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
        leg.gradient_limit = limits.climb_gradient if dz > 0 else limits.sink_gradient
        leg.turn_needed_m = rooms[j + 1]
        leg.turn_room_m = leg.run_m - rooms[j]
        if len(zones_m):
            leg.zone_m = float(zone_fractions(a[None, :2], b[None, :2], zones_m).sum() * np.linalg.norm(b - a))
        start = a if j else _point_along(a, b, takeoff_run, a[2])
        if kind != "landing":
            _clearance(terrain, leg, _samples(start, b, step_m))
        result.legs.append(leg)

    # the fillet arcs flown at each turn, and the loiter circles (never tighter than R), at
    # the lower of the altitudes they join; both also for zones
    for j in range(1, len(flown) - 1):
        a3 = np.array([flown[j - 1][0], flown[j - 1][1], flown[j - 1][3]])
        w3 = np.array([flown[j][0], flown[j][1], min(flown[j][2], flown[j][3])])
        b3 = np.array([flown[j + 1][0], flown[j + 1][1], flown[j + 1][2]])
        arc = _fillet(a3, w3, b3, limits.turn_radius_m, step_m)
        if arc is not None and kinds[j + 1] != "landing":
            _clearance(terrain, result.legs[j - 1], arc)
            result.legs[j - 1].zone_m += _zone_length(arc, zones_m, step_m)
    for j, radius in enumerate(radii):
        if radius > 0:
            centre = np.array([flown[j][0], flown[j][1], min(flown[j][2], flown[j][3])])
            circle = _circle(centre, max(radius, limits.turn_radius_m), step_m)
            target = result.legs[j - 1] if j else result.legs[0]
            _clearance(terrain, target, circle)
            target.zone_m += _zone_length(circle, zones_m, step_m)

    for leg in result.legs:
        if leg.kind == "landing":
            result.notes.append(f"leg {leg.index} is the landing approach: its clearance is not checked")
            continue
        name = f"leg {leg.index}"
        if leg.kind == "rtl":
            at = "its altitude" if limits.rtl_altitude_m < 0 else f"{limits.rtl_altitude_m:g} m above home"
            name = f"the RTL return (leg {leg.index}, at {at})"
        if leg.off_dem:
            result.problems.append(f"{name} (or its turn or loiter) leaves the area the DEM covers")
        if leg.min_clearance_m < clearance_m - 1e-6:
            result.problems.append(f"{name} passes {leg.min_clearance_m:.1f} m above terrain (needs {clearance_m:g} m)")
        if leg.zone_m > 0:
            result.problems.append(f"{name} flies {leg.zone_m:.0f} m inside danger zones")
        if not leg.gradient_ok:
            what = "climbs" if leg.gradient > 0 else "sinks"
            result.problems.append(
                f"{name} {what} at {100 * abs(leg.gradient):.0f} % (limit {100 * leg.gradient_limit:.0f} %)"
            )
        if not leg.turn_ok:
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


def _clearance(terrain: TerrainGrid, leg: Leg, pts: np.ndarray) -> None:
    """Lower ``leg.min_clearance_m`` to the lowest clearance of ``pts`` over the highest nearby cell."""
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


def _circle(centre: np.ndarray, radius: float, step_m: float) -> np.ndarray:
    n = max(int(np.ceil(2 * math.pi * radius / step_m)), 8)
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang), np.full(n, centre[2])])


def flown_items(items: Sequence[MissionItem]) -> list[MissionItem]:
    """Home and the items the aircraft flies to a position, up to RTL or NAV_LAND (takeoff excluded)."""
    flown = []
    for it in items:
        if it.seq == items[0].seq or it.command in NAV_POSITION:
            if (it.lat_deg, it.lon_deg) != (0.0, 0.0) and it.command != Command.NAV_TAKEOFF:
                flown.append(it)
        if it.command in (Command.NAV_RETURN_TO_LAUNCH, Command.NAV_LAND):
            break
    return flown


def terrain_around(
    points: Sequence[MissionItem], dem_paths: Sequence, reach_m: float, dem_crs: str | None = None
) -> TerrainGrid:
    """The DEM on a local grid around the given mission points, ``reach_m`` beyond them.

    Raises:
        DEMError: the DEM cannot be read or does not cover one of the points.
    """
    from .errors import DEMError
    from .geodesy import LocalFrame
    from .terrain import Bounds, dem_bounds_local, load_terrain

    lat = np.array([it.lat_deg for it in points])
    lon = np.array([it.lon_deg for it in points])
    frame = LocalFrame(float((lat.min() + lat.max()) / 2), float((lon.min() + lon.max()) / 2))
    x, y = frame.to_local(lat, lon)
    coverage = dem_bounds_local(dem_paths, frame, dem_crs)
    for it, xi, yi in zip(points, x, y):
        if not coverage.contains(float(xi), float(yi)):
            raise DEMError(f"item {it.seq} at {it.lat_deg:.6f},{it.lon_deg:.6f} is outside the DEM")
    area = Bounds(float(x.min()), float(y.min()), float(x.max()), float(y.max())).expand(reach_m).intersect(coverage)
    return load_terrain(dem_paths, frame, area, dem_crs=dem_crs)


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
    from .errors import InputError
    from .zones import zones_to_local

    limits = limits or VehicleLimits()
    if not items:
        raise InputError("the mission has no items")
    resolve_path(items, lambda lat, lon: 0.0, limits)  # refuses bad numbers and frames before any reading
    flown = flown_items(items)
    if len(flown) < 2 and not any(it.command == Command.NAV_RETURN_TO_LAUNCH for it in items):
        raise InputError("the mission has no leg to fly (it needs home and a position to fly to)")
    radii = [abs(it.param2 if it.command == 31 else it.param3) for it in items if it.command in LOITERS]
    reach = margin_m + max(limits.loiter_radius_m, limits.turn_radius_m, *radii, 0.0)
    terrain = terrain_around(flown, dem_paths, reach, dem_crs)
    return check_mission(items, terrain, zones_to_local(zones, terrain.frame), limits, clearance_m), terrain


def terrain_lookup(items: Sequence[MissionItem], dem_paths: Sequence, margin_m: float = 500.0):
    """``f(lat, lon) -> terrain AMSL`` from the DEM around a mission's flown positions."""
    terrain = terrain_around(flown_items(items), dem_paths, margin_m)
    return lambda la, lo: float(terrain.height_at(*terrain.frame.to_local(la, lo)))
