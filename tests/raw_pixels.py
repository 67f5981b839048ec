"""An independent test of a written mission against the raw DEM pixels (no mavplan geometry).

Points every few metres along the straight legs between the items' positions (great-circle,
pyproj), after the climb-out, and around the loiter circles; each compared with the DEM pixel
under it (rasterio's ``sample``), and its geodesic distance to each zone's centre. The
climb-out itself is judged against the take-off surface. Used by the tests and by
``scripts/routes.py``.

:func:`raw_failsafe_margins` judges the failsafe RTL from every 100 m of the route (to home or a
rally point) the same way: its turn, line and loiter as points every few metres, each against
the pixel under it and the zones.

The aircraft is ArduPlane at its defaults (AIRSPEED_CRUISE 22 m/s, an equivalent airspeed;
ROLL_LIMIT_DEG 45; TECS_CLMB_MAX 5 m/s; WP_LOITER_RAD 60 m) in the ISA troposphere, with its
own formulas here (ICAO Doc 7488), not mavplan's::

    T     = 288.15 - 0.0065 h + dT                      (K)
    sigma = (1 - 0.0065 h / 288.15) ** 5.25588 * 288.15 / T
    TAS   = 22 / sqrt(sigma)

* the design climb at altitude ``h``: ``vz = margin * 5 * sigma``, over the ground at
  ``sqrt(TAS^2 - vz^2 - cross^2) + along`` (the wind's components across and along the course;
  never less than the still air's ``sqrt(TAS^2 - vz^2)``), or ``sqrt(TAS^2 - vz^2) + W`` for a
  wind from any direction;
* the turn radius at ``h``: ``(TAS + W)^2 / (g tan 45)``; a loiter circle is never tighter.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import rasterio
from pyproj import Geod

GEOD = Geod(ellps="WGS84")
G = 9.80665
T0, LAPSE, R_AIR = 288.15, 0.0065, 287.05287  # ISA sea level (K), lapse rate (K/m), dry air (J/kg/K)
EAS, CLMB_MAX, ROLL_DEG = 22.0, 5.0, 45.0
LOITER_R_M = 60.0
#: the take-off surface: the climb-out keeps this share of its distance from home above the ground
TAKEOFF_SURFACE = 0.10
#: the steepest climb there is at the defaults: TECS_CLMB_MAX at 22 m/s, at sea level in ISA, no wind
#: nor margin. Every design climb above sea level in ISA or warmer air is flatter: an upper bound for
#: proofs that no climb-out clears a slope (the missions are laid out with :func:`climb_gradient`)
CLIMB = CLMB_MAX / np.sqrt(EAS**2 - CLMB_MAX**2)
NAV = (16, 17, 22, 31)  # WAYPOINT, LOITER_UNLIM, TAKEOFF, LOITER_TO_ALT


def sigma(h_m: float, isa_dev_k: float = 0.0) -> float:
    """ISA density ratio at ``h_m`` (pressure altitude), ``isa_dev_k`` warmer than ISA."""
    return (1.0 - LAPSE * h_m / T0) ** (G / (LAPSE * R_AIR)) * T0 / (T0 - LAPSE * h_m + isa_dev_k)


def tas(h_m: float, isa_dev_k: float = 0.0) -> float:
    """True airspeed at ``h_m`` of ArduPlane's 22 m/s equivalent airspeed."""
    return EAS / math.sqrt(sigma(h_m, isa_dev_k))


def turn_radius(h_m: float, wind_mps: float = 0.0, isa_dev_k: float = 0.0) -> float:
    """Tightest turn over the ground at ``h_m`` at 45 degrees of bank, downwind."""
    return (tas(h_m, isa_dev_k) + wind_mps) ** 2 / (G * math.tan(math.radians(ROLL_DEG)))


def climb_gradient(h_m, course_deg, wind_mps=0.0, wind_from_deg=None, climb_margin=0.8, isa_dev_k=0.0) -> float:
    """Design climb over the ground at ``h_m`` flying ``course_deg`` (true), rise over run."""
    s = sigma(h_m, isa_dev_k)
    vz = climb_margin * CLMB_MAX * s
    v = EAS / math.sqrt(s)
    if wind_from_deg is None or not math.isfinite(wind_from_deg):
        return vz / (math.sqrt(v * v - vz * vz) + wind_mps)
    rel = math.radians(course_deg - wind_from_deg)  # the wind blows towards wind_from_deg + 180
    along, cross = -wind_mps * math.cos(rel), wind_mps * math.sin(rel)
    still = math.sqrt(v * v - vz * vz)  # a headwind or crosswind, which would steepen it, is not credited
    return vz / max(math.sqrt(still * still - cross * cross) + along, still)


def _circle(lat, lon, radius, alt, step_m) -> np.ndarray:
    n = max(int(2 * np.pi * radius / step_m), 8)
    az = np.linspace(-180.0, 180.0, n, endpoint=False)
    lo, la, _ = GEOD.fwd(np.full(n, lon), np.full(n, lat), az, np.full(n, radius))
    return np.column_stack([la, lo, np.full(n, alt)])


def climb_out(items, home_ground_m, *, wind_mps=0.0, wind_from_deg=None, climb_margin=0.8, isa_dev_k=0.0):
    """The climb-out: NAV_TAKEOFF from home on the ground along the course to the first leg's end
    (past a loiter over home), at the design climb at the takeoff altitude. Returns
    ``(course_deg, run_m, gradient)``."""
    nav = [it for it in items[1:] if it.command in NAV]
    target = nav[2] if nav[1].command == 31 and len(nav) > 2 else nav[1]
    home = items[0]
    course, _, _ = GEOD.inv(home.lon_deg, home.lat_deg, target.lon_deg, target.lat_deg)
    g = climb_gradient(nav[0].alt_m, course, wind_mps, wind_from_deg, climb_margin, isa_dev_k)
    return course, max(nav[0].alt_m - home_ground_m, 0.0) / g, g


def dense_points(items, home_ground_m: float, step_m: float = 5.0, *, wind_mps=0.0, wind_from_deg=None,
                 climb_margin=0.8, isa_dev_k=0.0) -> np.ndarray:  # fmt: skip
    """``(lat, lon, alt AMSL)`` every ``step_m`` along a frame-0 mission's legs and loiter circles.

    ArduPlane climbs from home on the first leg's course at its design climb (:func:`climb_out`)
    until the takeoff altitude, then flies straight on; a NAV_LOITER_TO_ALT over home climbs on
    in its circle (tested at the lower altitude), after the turn back from the climb-out's end
    (both circles of the turn radius there, at the takeoff altitude) and the line back to it;
    the first leg then leaves home at its altitude. Each loiter circle has the radius
    ``max(60 m, turn radius)`` at the highest altitude it is flown at.
    """
    nav = [it for it in items[1:] if it.command in NAV]
    assert all(it.frame == 0 for it in nav), "the reference reads AMSL (frame 0) missions"
    air = dict(wind_mps=wind_mps, isa_dev_k=isa_dev_k)
    pts = [(it.lat_deg, it.lon_deg, it.alt_m) for it in nav]
    out = []
    loiter_r = {}
    for k, it in enumerate(nav):
        if it.command in (17, 31):  # a NAV_LOITER_TO_ALT climbs or descends from where it is reached
            low = it.alt_m if it.command == 17 else min(it.alt_m, nav[k - 1].alt_m)
            high = it.alt_m if it.command == 17 else max(it.alt_m, nav[k - 1].alt_m)
            loiter_r[k] = max(LOITER_R_M, turn_radius(high, **air))
            out.append(_circle(it.lat_deg, it.lon_deg, loiter_r[k], low, step_m))
    course, run, _ = climb_out(items, home_ground_m, wind_from_deg=wind_from_deg, climb_margin=climb_margin, **air)
    if nav[1].command == 31:  # the way back from the climb-out's end to the loiter over home
        la0, lo0, a0 = pts[0]
        lo_e, la_e, _ = GEOD.fwd(lo0, la0, course, run)
        turn_r = turn_radius(a0, **air)
        for side in (-90.0, 90.0):  # either way the autopilot turns back: both circles
            lo_c, la_c, _ = GEOD.fwd(lo_e, la_e, course + side, turn_r)
            out.append(_circle(la_c, lo_c, turn_r, a0, step_m))
        n = max(int((run - loiter_r[1]) / step_m), 1)
        d = np.linspace(min(loiter_r[1], run), run, n)
        lon, lat, _ = GEOD.fwd(np.full(n, lo0), np.full(n, la0), np.full(n, course), d)
        out.append(np.column_stack([lat, lon, np.full(n, a0)]))
    else:
        la0, lo0, a0 = pts[0]
        lon, lat, _ = GEOD.fwd(lo0, la0, course, run)
        pts[0] = (lat, lon, a0)
    for (la0, lo0, a0), (la1, lo1, a1) in zip(pts[:-1], pts[1:]):
        _, _, d = GEOD.inv(lo0, la0, lo1, la1)
        n = max(int(np.ceil(d / step_m)), 1)
        inner = GEOD.npts(lo0, la0, lo1, la1, n - 1) if n > 1 else []
        lons = np.array([lo0, *(p[0] for p in inner), lo1])
        lats = np.array([la0, *(p[1] for p in inner), la1])
        out.append(np.column_stack([lats, lons, np.linspace(a0, a1, len(lats))]))
    return np.vstack(out)


class _Margins(NamedTuple):
    lowest_m: float
    zone_margin_m: float


class RawMargins(_Margins):
    """What :func:`raw_pixel_margins` measures. It unpacks as ``(lowest_m, zone_margin_m)``, as it
    always did; ``climb_out_margin_m`` is read by name."""

    def __new__(cls, lowest_m: float, zone_margin_m: float, climb_out_margin_m: float = math.inf):
        self = super().__new__(cls, lowest_m, zone_margin_m)
        self.climb_out_margin_m = float(climb_out_margin_m)
        return self

    def __getnewargs__(self):
        return (self.lowest_m, self.zone_margin_m, self.climb_out_margin_m)

    def __repr__(self) -> str:
        return (f"RawMargins(lowest_m={self.lowest_m!r}, zone_margin_m={self.zone_margin_m!r}, "
                f"climb_out_margin_m={self.climb_out_margin_m!r})")  # fmt: skip


#: the rule's launch run, not judged: the first two pixels from home
LAUNCH_PIXELS = 2


def raw_pixel_margins(items, dem_path, zones=(), *, wind_mps=0.0, wind_from_deg=None, climb_margin=0.8,
                      clearance_m=50.0, isa_dev_k=0.0, step_m=5.0) -> RawMargins:  # fmt: skip
    """What a frame-0 mission keeps from the raw DEM pixels and the zones, metres (:class:`RawMargins`):

    * ``lowest_m``: the lowest height above the pixel under a point, along the flown mission
      after the climb-out (:func:`dense_points`);
    * ``zone_margin_m``: the smallest distance outside a zone's edge, the climb-out included
      (inf without zones);
    * ``climb_out_margin_m``: the smallest height over the take-off surface along the climb-out
      (inf where it is no longer than one pixel): points every ``step_m`` from home on the
      ground (the pixel under home) to the takeoff altitude at the design climb
      (:func:`climb_out`), beyond the first :data:`LAUNCH_PIXELS` pixels (their shorter side in metres
      at home's latitude: the launch and lift-off), each needing ``min(clearance_m, 0.10 * distance from home)``
      above the **highest of the raw pixels within half a pixel** of it: the pixels under the
      four corners of a one-pixel square centred on the point, which are the four whose centres
      surround it (no bilinear or nearest reading of the pixels there is higher). Not the 3 x 3
      pixels around the pixel under the point: they reach 1.5 pixels out, on a slope metres
      higher than any reading of the DEM at the point. Home's ground is the pixel under home,
      which may be lower than the mission's item 0 says.
    """
    air = dict(wind_mps=wind_mps, wind_from_deg=wind_from_deg, climb_margin=climb_margin, isa_dev_k=isa_dev_k)
    with rasterio.open(dem_path) as ds:
        assert ds.scales[0] == 1 and ds.offsets[0] == 0, "raw pixels must be heights in metres"
        assert ds.crs is None or ds.crs.is_geographic, "the reference reads DEMs in longitude and latitude"
        band = ds.read(1)
        outside = ds.nodata or 0

        def rowcol(lon, lat):
            return (np.asarray(v, np.int64) for v in rasterio.transform.rowcol(ds.transform, lon, lat))

        def pick(rows, cols) -> np.ndarray:
            """The pixels at ``rows, cols`` (nodata, or 0, off the raster), from the band read once."""
            inside = (rows >= 0) & (rows < ds.height) & (cols >= 0) & (cols < ds.width)
            picked = np.full(rows.shape, outside, band.dtype)
            picked[inside] = band[rows[inside], cols[inside]]
            return picked.astype(float)

        def sample(lon, lat) -> np.ndarray:
            """The pixel under each point, as ``ds.sample`` picks it (its row and column by ``rowcol``)."""
            return pick(*rowcol(lon, lat))

        def highest_within_half_a_pixel(lon, lat) -> np.ndarray:
            """The highest of the pixels within half a pixel of each point: those under the four corners
            of a one-pixel square centred on it (in the raster's own axes), the four whose centres
            surround it (nodata, or 0, off the raster)."""
            col, row = ~ds.transform * (np.asarray(lon, float), np.asarray(lat, float))
            return np.maximum.reduce([pick(np.floor(row + dr).astype(np.int64), np.floor(col + dc).astype(np.int64))
                                      for dr in (-0.5, 0.5) for dc in (-0.5, 0.5)])  # fmt: skip

        lon_h, lat_h = items[0].lon_deg, items[0].lat_deg
        home_ground = float(sample([lon_h], [lat_h])[0])
        pts = dense_points(items, home_ground, step_m, **air)
        ground = sample(pts[:, 1], pts[:, 0])
        # the climb-out against the take-off surface
        t = ds.transform
        pixel_m = min(GEOD.inv(lon_h, lat_h, lon_h + t.a, lat_h + t.d)[2], GEOD.inv(lon_h, lat_h, lon_h + t.b,
                                                                                    lat_h + t.e)[2])  # fmt: skip
        course, run, g = climb_out(items, home_ground, **air)
        d = np.arange(0.0, run, step_m)
        d = np.append(d, run) if run > 0 else d
        n = d.size
        lon_c, lat_c, _ = GEOD.fwd(np.full(n, lon_h), np.full(n, lat_h), np.full(n, course), d)
        z_c = home_ground + g * d
        judged = d > LAUNCH_PIXELS * pixel_m
        surface = highest_within_half_a_pixel(lon_c[judged], lat_c[judged])
        need = np.minimum(clearance_m, TAKEOFF_SURFACE * d[judged])
    lowest = float((pts[:, 2] - ground).min())
    climb_margin_m = float((z_c[judged] - surface - need).min(initial=np.inf))
    every = np.vstack([pts[:, :2], np.column_stack([lat_c, lon_c])])
    margin = np.inf
    for z in zones:
        n = len(every)
        _, _, dz = GEOD.inv(np.full(n, z.lon_deg), np.full(n, z.lat_deg), every[:, 1], every[:, 0])
        margin = min(margin, float(dz.min() - z.radius_m))
    return RawMargins(lowest, margin, climb_margin_m)


# ----------------------------------------------------------------------------- the failsafe RTL

SINK_MAX = 5.0  # TECS_SINK_MAX, m/s
NAV_RTL, NAV_LAND = 20, 21


def sink_gradient(h_m, wind_mps=0.0, isa_dev_k=0.0, sink_mps=SINK_MAX) -> float:
    """Steepest descent over the ground at ``h_m`` (TECS_SINK_MAX, no margin), a tailwind of ``wind_mps``."""
    v = tas(h_m, isa_dev_k)
    return sink_mps / (math.sqrt(v * v - sink_mps * sink_mps) + wind_mps)


def _loiter_radius(it) -> float:
    """The radius a loiter item gives (NAV_LOITER_TO_ALT param 2, else param 3; 0: WP_LOITER_RAD)."""
    r = abs(it.param2 if it.command == 31 else it.param3)
    return r if r > 1 else LOITER_R_M


class RawFailsafe(NamedTuple):
    """What :func:`raw_failsafe_margins` measures over every RTL path (metres)."""

    #: the lowest height above the pixel under a point of any RTL path
    lowest_m: float
    #: the smallest distance outside a zone's edge of any RTL path's point (inf without zones)
    zone_margin_m: float
    #: the RTL paths' points off the raster (none may be)
    off_dem: int
    #: the samples (lat, lon, alt AMSL, course deg) and their distance along the route
    samples: np.ndarray
    along_m: np.ndarray
    #: each sample's destination (-1 home, else the rally item's index) and its RTL path's lowest
    #: height above the pixels and zone margin (the destination's loiter included)
    dest: np.ndarray
    sample_lowest_m: np.ndarray
    sample_zone_m: np.ndarray
    #: the samples whose RTL keeps less than the failsafe clearance or enters a zone
    unsafe: int
    #: with ``keep_points``: every RTL path's point (lat, lon, alt, pixel, sample; a destination's
    #: loiter has sample -1 for home, -2 - q for rally point q), else None
    points: np.ndarray | None = None


def route_samples(items, home_alt_m, sample_m=100.0, *, wind_mps=0.0, climb_margin=0.8, isa_dev_k=0.0):
    """The points a failsafe may strike at: every ``sample_m`` along a frame-0 mission's legs after
    the climb-out (up to an RTL or a landing), and 8 around each loiter away from home.

    Returns ``(S, 4)`` rows (lat, lon, alt AMSL, course deg) and their distance along the route.
    Consecutive items at one position are one point of the route (a loiter there climbs or sinks
    on its circle from the first altitude to the last). Along a leg the altitude is the lower of
    the line between the items' altitudes and ArduPlane's line from where the climb-out levels
    off (at the takeoff altitude) to the leg's end. A loiter's samples are at its lower altitude,
    on ``max(its radius, turn radius at its higher altitude)``.
    """
    nav = [it for it in items[1:] if it.command in (*NAV, NAV_RTL, NAV_LAND)]
    assert all(it.frame == 0 for it in nav), "the reference reads AMSL (frame 0) missions"
    pts = []  # [lat, lon, z_in, z_out, radius, command]
    for it in nav:
        if pts and it.command != NAV_LAND:
            _, _, d = GEOD.inv(pts[-1][1], pts[-1][0], it.lon_deg, it.lat_deg)
            if d < 0.01:
                if it.command in (17, 31):
                    pts[-1][3] = it.alt_m
                    pts[-1][4] = max(pts[-1][4], _loiter_radius(it))
                pts[-1][5] = it.command if pts[-1][5] != 22 and it.command != 16 else pts[-1][5]
                continue
        r = _loiter_radius(it) if it.command in (17, 31) else 0.0
        pts.append([it.lat_deg, it.lon_deg, it.alt_m, it.alt_m, r, it.command])
    air = dict(wind_mps=wind_mps, isa_dev_k=isa_dev_k)
    _, run, _ = climb_out(items, home_alt_m, climb_margin=climb_margin, **air)
    rows, along, s0 = [], [], 0.0
    for j in range(len(pts) - 1):
        a, b = pts[j], pts[j + 1]
        if b[5] in (NAV_RTL, NAV_LAND):
            break
        az, _, d = GEOD.inv(a[1], a[0], b[1], b[0])
        if d <= 0.0:
            continue
        start = min(run, d) if j == 0 and a[4] <= 0.0 else 0.0
        t = np.append(np.arange(start, d, sample_m), d)
        lon, lat, back = GEOD.fwd(np.full(t.size, a[1]), np.full(t.size, a[0]), np.full(t.size, az), t)
        z = a[3] + (b[2] - a[3]) * t / d
        if start > 0.0 and d > start:  # ArduPlane: from the takeoff altitude where the climb-out ends
            z = np.minimum(z, a[3] + (b[2] - a[3]) * (t - start) / (d - start))
        rows.append(np.column_stack([lat, lon, z, (np.asarray(back) + 180.0) % 360.0]))
        along.append(s0 + t)
        s0 += d
    for p in pts[1:]:
        if p[4] <= 0.0 or p[5] == NAV_RTL:
            continue
        r = max(p[4], turn_radius(max(p[2], p[3]), **air))
        a = np.arange(8) * 45.0
        lon, lat, _ = GEOD.fwd(np.full(8, p[1]), np.full(8, p[0]), a, np.full(8, r))
        rows.append(np.column_stack([lat, lon, np.full(8, min(p[2], p[3])), (a + 90.0) % 360.0]))
        along.append(np.full(8, s0))
    return np.vstack(rows), np.concatenate(along)


def _towards(z, target, climb_g, sink_g, run):
    return min(z + climb_g * run, target) if target > z else max(z - sink_g * run, target)


def raw_failsafe_margins(items, rally_items, dem_path, zones=(), *, failsafe_clearance_m=25.0, rtl_altitude_m=100.0,
                         rally_limit_km=5.0, sample_m=100.0, step_m=5.0, wind_mps=0.0, climb_margin=0.8,
                         isa_dev_k=0.0, sink_mps=SINK_MAX, climb_in_turn=False, turn="towards",
                         keep_points=False) -> RawFailsafe:  # fmt: skip
    """The failsafe RTL from every sample of a frame-0 mission (:func:`route_samples`) against the
    raw DEM pixels and the zones (:class:`RawFailsafe`), no mavplan geometry.

    ArduPlane's RTL from a sample goes to the nearest rally point (geodesic distance) within
    ``rally_limit_km`` (RALLY_INCL_HOME 0: even when home is nearer), else home at item 0's
    altitude + ``rtl_altitude_m``. ``rally_items`` are frame 3 (metres above home). Its path, as
    points every ``step_m``, each compared with the pixel under it:

    * the turn, at the turn radius ``R`` at the higher of the sample's and the destination's
      altitude. ``turn="towards"`` (ArduPlane's L1, which turns towards the side the destination
      lies on): the arc on that side (both sides where it lies within 10 degrees of dead astern)
      until the course points at the destination (the tangent from it to the circle; the whole
      circle where the destination lies inside it), then the line from there. ``turn="either"``
      (more conservative): both whole circles, and the lines from the sample and from the ends
      of either half turn (``2 R`` to its side). With ``climb_in_turn`` False (the default) a
      climbing turn is judged at the sample's altitude (lower than it flies); a descending one,
      and with ``climb_in_turn`` a climbing one, linear along the arc from the sample's altitude
      to where the design climb (at the higher altitude) or the steepest sink takes it over the
      arc's length, never past the destination's altitude;
    * the geodesic line(s) to the destination, from the altitude the turn ends at: below the
      destination's altitude, climbing at once at the design climb at that altitude and then
      level; above it, gliding down in proportion to the distance, never steeper than the sink
      gradient at the start;
    * the loiter at the destination at its altitude, on ``max(60 m, turn radius there)``.
    """
    air = dict(wind_mps=wind_mps, isa_dev_k=isa_dev_k)
    home = items[0]
    home_alt = home.alt_m
    samples, along = route_samples(items, home_alt, sample_m, climb_margin=climb_margin, **air)
    assert all(it.frame == 3 for it in rally_items), "rally points are frame 3 (above home)"
    rally = np.array([[it.lat_deg, it.lon_deg, home_alt + it.alt_m] for it in rally_items], float).reshape(-1, 3)
    s = len(samples)
    dest = np.full(s, -1, np.int64)
    if len(rally):
        d = np.column_stack([GEOD.inv(samples[:, 1], samples[:, 0], np.full(s, lo), np.full(s, la))[2]
                             for la, lo, _ in rally])  # fmt: skip
        near = d.argmin(axis=1)
        use = d[np.arange(s), near] <= rally_limit_km * 1000.0 if rally_limit_km > 0 else np.ones(s, bool)
        dest[use] = near[use]
    dests = np.vstack([rally, [[home.lat_deg, home.lon_deg, home_alt + rtl_altitude_m]]])  # -1: home, the last

    lat_l, lon_l, z_l, who = [], [], [], []  # every RTL path's points, and the sample each is of

    def add(lat, lon, z, i):
        lat_l.append(np.asarray(lat, float))
        lon_l.append(np.asarray(lon, float))
        z_l.append(np.broadcast_to(np.asarray(z, float), np.shape(lat)))
        who.append(np.full(np.shape(lat), i, np.int64))

    def line_to(i, sla, slo, sz, dla, dlo, target):
        """The geodesic line from ``s`` to the destination at RTL's altitude profile."""
        az, _, run = GEOD.inv(slo, sla, dlo, dla)
        m = max(int(np.ceil(run / step_m)), 1) + 1
        line = GEOD.inv_intermediate(slo, sla, dlo, dla, npts=m, initial_idx=0, terminus_idx=0,
                                     return_back_azimuth=True)  # fmt: skip
        t = np.linspace(0.0, run, m)
        if target > sz:  # climbs at once, then holds the altitude
            z = np.minimum(sz + climb_gradient(target, az, climb_margin=climb_margin, **air) * t, target)
        else:  # glides down in proportion to the distance, reaching the altitude there (the lowest it flies)
            z = sz + (target - sz) * t / max(run, 1e-9)
        add(np.array(line.lats), np.array(line.lons), z, i)

    for i, (la, lo, pz, course) in enumerate(samples):
        dla, dlo, target = dests[dest[i]]
        high = max(pz, target)
        r = turn_radius(high, **air)
        climb_g = climb_gradient(high, course, climb_margin=climb_margin, **air)
        sink_g = sink_gradient(pz, sink_mps=sink_mps, **air)
        level = target > pz and not climb_in_turn  # a climbing turn judged at the sample's altitude

        def z_after(run, pz=pz, target=target, climb_g=climb_g, sink_g=sink_g, level=level):
            return pz if level else _towards(pz, target, climb_g, sink_g, run)

        def arc(side, sweep_deg, clat, clon, z_end=None, i=i, pz=pz, r=r, course=course):
            """The arc from the sample about the centre ``c`` (side 1: a right turn, clockwise), to
            ``z_end`` at its end (default: :func:`z_after` its length)."""
            n = max(int(np.ceil(np.radians(sweep_deg) * r / step_m)), 1)
            k = np.arange(n + 1) / n
            az = course - 90.0 * side + side * sweep_deg * k  # from the centre: the sample at k = 0
            plon, plat, _ = GEOD.fwd(np.full(n + 1, clon), np.full(n + 1, clat), az, np.full(n + 1, r))
            end = z_after(np.radians(sweep_deg) * r) if z_end is None else z_end
            add(plat, plon, pz + (end - pz) * k, i)
            return plat[-1], plon[-1]

        if turn == "either":  # both whole circles, the lines from the sample and the half turns' ends
            line_to(i, la, lo, pz, dla, dlo, target)
            for side in (-1.0, 1.0):
                clon, clat, _ = GEOD.fwd(lo, la, course + 90.0 * side, r)
                arc(side, 360.0, clat, clon)
                elon, elat, _ = GEOD.fwd(lo, la, course + 90.0 * side, 2 * r)
                line_to(i, elat, elon, z_after(np.pi * r), dla, dlo, target)
            continue
        # "towards": the turn on the destination's side (either within 10 deg of dead astern) to
        # where the course points at it, then the line; the whole circle where it lies inside it
        to_dest, _, _ = GEOD.inv(lo, la, dlo, dla)
        rel = (to_dest - course + 180.0) % 360.0 - 180.0  # + on the right
        sides = (-1.0, 1.0) if abs(rel) > 170.0 else (1.0 if rel > 0 else -1.0,)
        for side in sides:
            clon, clat, _ = GEOD.fwd(lo, la, course + 90.0 * side, r)
            beta, _, d = GEOD.inv(clon, clat, dlo, dla)
            if d <= r:
                arc(side, 360.0, clat, clon)
                line_to(i, la, lo, pz, dla, dlo, target)
                continue
            a_t = beta - side * np.degrees(np.arccos(r / d))  # the tangent point, from the centre
            sweep = (side * (a_t - (course - 90.0 * side))) % 360.0
            if sweep > 359.9:  # a destination dead ahead (a rally point on this leg): no turn, not a
                sweep = 0.0  # circle for the rounding of a turn of a few millionths of a degree
            turn_m = np.radians(sweep) * r
            z_t = z_after(turn_m)
            if target < pz:  # the glide in proportion to the whole way: the turn and the line
                z_t = pz - (pz - target) * turn_m / (turn_m + np.sqrt(d * d - r * r))
            tla, tlo = arc(side, sweep, clat, clon, z_t)
            line_to(i, tla, tlo, z_t, dla, dlo, target)
    for q in sorted(set(dest.tolist())):  # the loiter at each destination used, for its samples
        dla, dlo, target = dests[q]
        ring = _circle(dla, dlo, max(LOITER_R_M, turn_radius(target, **air)), target, step_m)
        add(ring[:, 0], ring[:, 1], ring[:, 2], -2 - q if q >= 0 else -1)  # tagged by destination

    lat, lon, z, who = (np.concatenate(v) for v in (lat_l, lon_l, z_l, who))
    with rasterio.open(dem_path) as ds:
        assert ds.scales[0] == 1 and ds.offsets[0] == 0, "raw pixels must be heights in metres"
        assert ds.crs is None or ds.crs.is_geographic, "the reference reads DEMs in longitude and latitude"
        band = ds.read(1)
        rows, cols = (np.asarray(v, np.int64) for v in rasterio.transform.rowcol(ds.transform, lon, lat))
        inside = (rows >= 0) & (rows < ds.height) & (cols >= 0) & (cols < ds.width)
        if ds.nodata is not None:
            inside[inside] &= band[rows[inside], cols[inside]] != ds.nodata
        ground = np.full(lat.shape, -np.inf)
        ground[inside] = band[rows[inside], cols[inside]]
    height = z - ground  # inf off the raster: counted in off_dem instead
    zone_m = np.full(lat.shape, np.inf)
    for zn in zones:
        _, _, dz = GEOD.inv(np.full(lat.size, zn.lon_deg), np.full(lat.size, zn.lat_deg), lon, lat)
        zone_m = np.minimum(zone_m, dz - zn.radius_m)

    def per_sample(values):
        out = np.full(s, np.inf)
        mine = who >= 0
        np.minimum.at(out, who[mine], values[mine])
        for q in sorted(set(dest.tolist())):  # each sample's destination loiter
            tag = -2 - q if q >= 0 else -1
            out[dest == q] = np.minimum(out[dest == q], values[who == tag].min())
        return out

    low, zm = per_sample(height), per_sample(zone_m)
    unsafe = int(((low < failsafe_clearance_m) | (zm <= 0.0)).sum())
    kept = np.column_stack([lat, lon, z, ground, who]) if keep_points else None
    return RawFailsafe(float(low.min()), float(zm.min()), int((~inside).sum()), samples, along, dest, low, zm,
                       unsafe, kept)  # fmt: skip
