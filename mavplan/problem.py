"""The planning problem: terrain, start, goal, danger zones and the search space.

A :class:`Problem` holds everything in the local metric frame. It also defines the search
space the optimisers see: each intermediate waypoint is ``(x, y, z)`` inside the mission
area and the altitude band ``[z_min_m, z_max_m]``, normalised to ``[0, 1]`` per
coordinate (:meth:`Problem.decode`), so every optimiser works on the unit cube.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .air import SIZING_ALT_M
from .dem import DemMosaic, mosaic_of
from .errors import DEMError, InputError, MavplanWarning, ZoneError
from .fileio import as_number, parse_float, shown
from .flight import DEFAULT_CLEARANCE_M
from .geodesy import DEG_DECIMALS, LocalFrame, ceil_cm, mission_frame
from .terrain import Bounds, TerrainGrid
from .terrain_io import coverage as dem_coverage
from .terrain_io import load_terrain, pixel_under_m
from .vehicle import VehicleLimits
from .zones import DangerZone, zones_to_local

#: Without an ALT, start and goal fly at the highest terrain within this radius plus the
#: clearance: enough room for the climb-out at home and the loiter circle at the goal (within
#: the circle's radius and two cells, where a wind or thin air widens it beyond this).
ENDPOINT_FOOTPRINT_M = 150.0
#: The altitude band reaches at least this far above the lowest ground plus the clearance.
MIN_HEADROOM_M = 100.0
#: Altitudes a start or goal may be given at, metres AMSL.
MIN_ALT_M, MAX_ALT_M = -500.0, 20_000.0


@dataclass(frozen=True)
class GeoPoint:
    """A point given by the user: latitude, longitude and an optional altitude AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float | None = None

    @classmethod
    def parse(cls, text: str, what: str = "point") -> GeoPoint:
        """Parse ``LAT,LON`` or ``LAT,LON,ALT`` (degrees, metres AMSL)."""
        parts = str(text).split(",")
        values = [parse_float(p) for p in parts]
        if len(parts) not in (2, 3) or None in values:
            raise InputError(f"{what} must be LAT,LON or LAT,LON,ALT with decimal numbers, got {str(text)[:60]!r}")
        return cls.from_sequence(values, what)

    @classmethod
    def from_sequence(cls, values: Sequence[float], what: str = "point") -> GeoPoint:
        """From ``[lat, lon]`` or ``[lat, lon, alt]`` (a scenario file's array)."""
        if not isinstance(values, (list, tuple)) or len(values) not in (2, 3):
            raise InputError(f"{what} must be [lat, lon] or [lat, lon, alt] numbers, got {shown(values)}")
        lat, lon, *alt = (as_number(v, what) for v in values)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise InputError(f"{what}: latitude {lat:g} / longitude {lon:g} out of range")
        if alt and not MIN_ALT_M <= alt[0] <= MAX_ALT_M:
            raise InputError(f"{what}: altitude {alt[0]:g} m is outside {MIN_ALT_M:g} .. {MAX_ALT_M:g} m AMSL")
        return cls(lat, lon, alt[0] if alt else None)


@dataclass
class Problem:
    """Start, goal, zones and terrain in one local frame; the optimisers' search space."""

    terrain: TerrainGrid
    start_m: np.ndarray
    goal_m: np.ndarray
    zones: list[DangerZone]
    zones_m: np.ndarray
    clearance_m: float
    search: Bounds
    z_min_m: float
    z_max_m: float
    n_waypoints: int
    home_alt_m: float
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    #: what the mission does at the goal: "loiter", "rtl" or "land" (its last legs are judged too)
    end: str = "loiter"
    #: NAV_TAKEOFF's altitude; below the start's, the aircraft climbs on in a loiter over home
    takeoff_alt_m: float | None = None
    #: the altitude of the loiter at the goal (the path arrives at the goal's altitude)
    goal_loiter_alt_m: float | None = None
    #: the 2D line ``(K, 2)`` the waypoints are ordered along (the seed's); None: start to goal
    route_m: np.ndarray | None = None
    lower_m: np.ndarray = field(init=False, repr=False)
    upper_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # as the mission carries them (centimetres, rounded up), so that the cost lays the path
        # out exactly as the mission written from it is flown
        self.takeoff_alt_m = ceil_cm(self.start_m[2] if self.takeoff_alt_m is None else self.takeoff_alt_m)
        self.goal_loiter_alt_m = ceil_cm(self.goal_m[2] if self.goal_loiter_alt_m is None else self.goal_loiter_alt_m)
        self.limits = self.limits.at_home(self.home_alt_m)  # the air at home, as an ISA deviation
        self.lower_m = np.array([self.search.xmin_m, self.search.ymin_m, self.z_min_m])
        self.upper_m = np.array([self.search.xmax_m, self.search.ymax_m, self.z_max_m])
        if self.route_m is None:
            self.route_m = np.array([self.start_m[:2], self.goal_m[:2]], float)

    @property
    def frame(self) -> LocalFrame:
        return self.terrain.frame

    def climb_out_gradient(self, towards, top_z: float | None = None) -> float:
        """The design climb of the climb-out from home towards ``towards`` (x, y), up to ``top_z``
        (default the takeoff altitude): the flown path's own (:func:`mavplan.flown.fill_air`)."""
        from .flown import flight_config, of_planned

        z = self.takeoff_alt_m if top_z is None else top_z
        first = np.array([[self.start_m[0], self.start_m[1], z], [towards[0], towards[1], z]], float)
        return float(of_planned(first, flight_config(self, z)).climb_g[0])

    def climb_out_run_m(self, towards, top_z: float | None = None) -> float:
        """Horizontal run of the climb-out from home towards ``towards`` up to ``top_z`` (default
        the takeoff altitude)."""
        from .flightpath import takeoff_run_m

        z = self.takeoff_alt_m if top_z is None else top_z
        return takeoff_run_m(z, self.home_alt_m, self.climb_out_gradient(towards, z))

    # The search's own bound on the aircraft (the seed's grid and corners): the widest turn
    # anywhere the path may fly (the top of the altitude band). The flown path is judged with
    # each turn's own radius.
    @property
    def turn_radius_m(self) -> float:
        """The widest turn radius the path may need (at the top of the altitude band)."""
        return self.limits.turn_radius_at(self.z_max_m)

    @property
    def dim(self) -> int:
        """Dimension of the search space: x, y, z of each intermediate waypoint."""
        return 3 * self.n_waypoints

    def decode(self, u: np.ndarray) -> np.ndarray:
        """Map unit-cube positions ``(N, dim)`` to full paths ``(N, n_waypoints + 2, 3)`` in metres."""
        u = np.asarray(u, float).reshape(len(u), self.n_waypoints, 3)
        mid = self.lower_m + u * (self.upper_m - self.lower_m)
        # Waypoints are flown in the order of their progress along the route (start to goal,
        # or the seed's line): a path that doubles back is never better, and dropping the n!
        # orderings of the same points makes the swarm's search far more reliable.
        mid = np.take_along_axis(mid, np.argsort(self.progress_m(mid), axis=1, kind="stable")[..., None], axis=1)
        n = len(u)
        start = np.broadcast_to(self.start_m, (n, 1, 3))
        goal = np.broadcast_to(self.goal_m, (n, 1, 3))
        return np.concatenate([start, mid, goal], axis=1)

    def encode(self, waypoints_m: np.ndarray) -> np.ndarray:
        """The unit-cube positions ``(N, dim)`` of waypoints ``(N, n_waypoints, 3)``: :meth:`decode`'s inverse
        for waypoints in route order inside the search box."""
        w = np.asarray(waypoints_m, float).reshape(-1, self.n_waypoints, 3)
        return np.clip((w - self.lower_m) / (self.upper_m - self.lower_m), 0.0, 1.0).reshape(len(w), self.dim)

    def quantised(self, path_m: np.ndarray) -> np.ndarray:
        """A path ``(M, 3)`` as its mission carries it: positions at 1e-7 degree, altitudes at
        centimetres rounded up (what ``check`` will see of it)."""
        q = np.array(path_m, float)
        lat, lon = self.frame.to_geo(q[:, 0], q[:, 1])
        # Python's round, as build_mission's: correctly rounded (numpy's may differ in the last bit)
        lat = [round(float(v), DEG_DECIMALS) for v in np.atleast_1d(lat)]
        lon = [round(float(v), DEG_DECIMALS) for v in np.atleast_1d(lon)]
        x, y = self.frame.to_local(lat, lon)
        q[:, 0], q[:, 1] = x, y
        q[:, 2] = [ceil_cm(z) for z in q[:, 2]]
        return q

    def progress_m(self, points_m: np.ndarray) -> np.ndarray:
        """How far along the route each point ``(..., 2+)`` projects (metres from the start)."""
        p = np.asarray(points_m, float)[..., :2]
        a, b = self.route_m[:-1], self.route_m[1:]
        d = b - a
        seg = np.hypot(d[:, 0], d[:, 1])
        before = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        rel = p[..., None, :] - a  # (..., S, 2)
        t = np.clip((rel * d).sum(-1) / np.where(seg > 0, seg**2, 1.0), 0.0, 1.0)
        off = rel - t[..., None] * d
        nearest = np.argmin((off**2).sum(-1), axis=-1)
        t_near = np.take_along_axis(t, nearest[..., None], axis=-1)[..., 0]
        return before[nearest] + t_near * seg[nearest]


def build_problem(
    dem: DemMosaic | Sequence[str | Path],
    start: GeoPoint,
    goal: GeoPoint,
    zones: Sequence[DangerZone] = (),
    *,
    clearance_m: float = DEFAULT_CLEARANCE_M,
    margin_m: float = 1500.0,
    n_waypoints: int = 5,
    dem_crs: str | None = None,
    dem_band: int | None = None,
    limits: VehicleLimits | None = None,
    end: str = "loiter",
    round_trip: bool = False,
) -> Problem:
    """Read the terrain around start, goal and zones and set up the search space.

    ``dem`` is an open :class:`~mavplan.dem.DemMosaic`, or the tiles' paths, then opened once
    here (with ``dem_crs`` and ``dem_band``) and closed before it returns.

    The local frame is centred midway between start and goal, or at the start for a
    ``round_trip`` (a mission that ends back at home): the frame ``check`` builds for the
    mission from home to its last position, so both read the DEM onto the same grid.

    The mission area is the bounding box of start, goal and the zones' circles, grown by
    ``margin_m`` on every side and cut to the DEM's coverage. Without an ALT, start and
    goal fly ``clearance_m`` above the highest terrain within :data:`ENDPOINT_FOOTPRINT_M`.

    Raises:
        InputError: start or goal off the DEM, an ALT below the terrain or the clearance,
            start or goal inside a danger zone, or a meaningless setting.
        DEMError: the DEM cannot be read or does not cover the area.
    """
    if clearance_m < 0 or not math.isfinite(clearance_m):
        raise InputError(f"clearance must be >= 0 m, got {clearance_m:g}")
    if margin_m < 0 or not math.isfinite(margin_m):
        raise InputError(f"margin must be >= 0 m, got {margin_m:g}")
    if n_waypoints < 1:
        raise InputError(f"at least one intermediate waypoint is needed, got {n_waypoints}")
    zones = list(zones)
    # start and goal as the mission file will carry them (1e-7 degree), in the frame check builds
    start, goal = (
        GeoPoint(round(p.lat_deg, DEG_DECIMALS), round(p.lon_deg, DEG_DECIMALS), p.alt_m) for p in (start, goal)
    )
    far = start if round_trip else goal
    frame = mission_frame(start.lat_deg, start.lon_deg, far.lat_deg, far.lon_deg)
    sx, sy = (float(v) for v in frame.to_local(start.lat_deg, start.lon_deg))
    gx, gy = (float(v) for v in frame.to_local(goal.lat_deg, goal.lon_deg))
    if math.hypot(gx - sx, gy - sy) < 1.0:
        raise InputError("start and goal are the same place")
    zones_m = zones_to_local(zones, frame)

    # the tiles are opened once, here, for both their coverage and their heights
    with mosaic_of(dem, dem_crs, dem_band=dem_band) as mosaic:
        coverage = dem_coverage(mosaic, frame)
        for name, (x, y), p in (("start", (sx, sy), start), ("goal", (gx, gy), goal)):
            if not coverage.contains(x, y):
                raise DEMError(f"{name} {p.lat_deg:.6f},{p.lon_deg:.6f} is outside the DEM")
            for i, (zx, zy, d) in enumerate(zones_m):
                if math.hypot(x - zx, y - zy) < d / 2:
                    label = zones[i].name or f"#{i + 1}"
                    raise ZoneError(f"{name} {p.lat_deg:.6f},{p.lon_deg:.6f} is inside danger zone {label}")

        for i, (zx, zy, d) in enumerate(zones_m):
            # off the DEM a zone cannot touch the mission (which stays on the DEM): often lat and lon swapped
            gap = math.hypot(
                max(coverage.xmin_m - zx, 0, zx - coverage.xmax_m), max(coverage.ymin_m - zy, 0, zy - coverage.ymax_m)
            )
            if gap > d / 2:
                label = zones[i].name or f"#{i + 1}"
                warnings.warn(
                    f"danger zone {label} at {zones[i].lat_deg:.6f},{zones[i].lon_deg:.6f} lies off the DEM, "
                    f"{gap / 1000:.0f} km beyond its edge: it cannot touch this mission (are its lat and lon swapped?)",
                    MavplanWarning,
                    stacklevel=2,
                )
        xs = [sx, gx, *(zones_m[:, 0] - zones_m[:, 2] / 2), *(zones_m[:, 0] + zones_m[:, 2] / 2)]
        ys = [sy, gy, *(zones_m[:, 1] - zones_m[:, 2] / 2), *(zones_m[:, 1] + zones_m[:, 2] / 2)]
        # whatever the margin, the grid holds the ground around start and goal that the climb-out
        # and the loiter need (and that is checked below)
        lim = (limits or VehicleLimits()).at_home(0.0)
        # (home's air is not known yet, and this only sizes the grid)
        room = ENDPOINT_FOOTPRINT_M + max(lim.loiter_radius_m, lim.turn_radius_at(SIZING_ALT_M)) + 100.0
        area = Bounds(min(xs), min(ys), max(xs), max(ys)).expand(margin_m)
        area = area.union(*(Bounds(x, y, x, y).expand(room) for x, y in ((sx, sy), (gx, gy))))
        area = area.intersect(coverage)
        terrain = load_terrain(mosaic, frame, area)
        pixel_at_home = pixel_under_m(mosaic, start.lat_deg, start.lon_deg)

    ends = []
    lim_home = (limits or VehicleLimits()).at_home(_home_alt(float(terrain.height_at(sx, sy))))
    for name, (x, y), p in (("start", (sx, sy), start), ("goal", (gx, gy), goal)):
        if not terrain.known_within(x, y, ENDPOINT_FOOTPRINT_M):
            raise DEMError(
                f"{name} {p.lat_deg:.6f},{p.lon_deg:.6f} is within {ENDPOINT_FOOTPRINT_M:g} m of where the DEM "
                "has no data (its edge or a void); move it inside or add a tile"
            )
        ground = float(terrain.height_at(x, y))
        needed = terrain.max_height_within(x, y, ENDPOINT_FOOTPRINT_M) + clearance_m
        for _ in range(3):  # a loiter there never turns tighter than the turn radius at its altitude
            circle = max(lim_home.loiter_radius_m, lim_home.turn_radius_at(needed)) + 2 * terrain.cell_m
            if circle <= ENDPOINT_FOOTPRINT_M:
                break
            needed = max(needed, terrain.max_height_within(x, y, circle) + clearance_m)
        if p.alt_m is None:
            z = ceil_cm(needed)  # the mission's altitudes are in centimetres: round up, never below
        elif p.alt_m < ground:
            raise InputError(f"{name} altitude {p.alt_m:.1f} m is below the terrain ({ground:.1f} m AMSL)")
        elif p.alt_m < needed:
            raise InputError(
                f"{name} altitude {p.alt_m:.1f} m AMSL is less than {clearance_m:g} m above the terrain "
                f"around it (needs >= {needed:.1f} m; lower --clearance or raise the altitude)"
            )
        else:
            z = ceil_cm(p.alt_m)
        ends.append(np.array([x, y, z]))

    h_min, h_max = terrain.known_range_m()
    # Eq. 6's band "just outside the terrain's range"; it must reach above the highest terrain
    # by the clearance, or no path over the highest ridge would be feasible. On flat ground
    # that alone leaves a sliver (1 m) of flyable altitudes: the band then reaches at least
    # MIN_HEADROOM_M, or the clearance, above the lowest ground's clearance line.
    delta = max(1.0, 0.01 * (h_max - h_min))
    z_min = h_min - delta
    z_max = max(
        h_max + clearance_m + delta,
        ends[0][2] + delta,
        ends[1][2] + delta,
        h_min + clearance_m + max(clearance_m, MIN_HEADROOM_M),
    )
    return Problem(
        terrain=terrain,
        start_m=ends[0],
        goal_m=ends[1],
        zones=zones,
        zones_m=zones_m,
        clearance_m=float(clearance_m),
        search=terrain.centre_bounds,
        z_min_m=z_min,
        z_max_m=z_max,
        n_waypoints=int(n_waypoints),
        home_alt_m=_home_alt(float(terrain.height_at(sx, sy)), pixel_at_home),
        limits=limits or VehicleLimits(),
        end=end,
    )


def _home_alt(ground_m: float, pixel_m: float | None = None) -> float:
    """Home's altitude as ``check`` takes it from the mission: the lower of the grid's ground and
    item 0's altitude. Item 0 is written at the DEM's own pixel under home where that is lower
    (:func:`~mavplan.terrain_io.pixel_under_m`: the aircraft climbs out from the real ground,
    which the grid's highest-pixel cells over-state), to the centimetre, rounded down."""
    low = ground_m if pixel_m is None else min(ground_m, pixel_m)
    return min(ground_m, math.floor(low * 100.0) / 100.0)
