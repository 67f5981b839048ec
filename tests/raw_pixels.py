"""An independent test of a written mission against the raw DEM pixels (no mavplan geometry).

Points every few metres along the straight legs between the items' positions (great-circle,
pyproj), after the climb-out, and around the loiter circles; each compared with the DEM pixel
under it (rasterio's ``sample``), and its geodesic distance to each zone's centre. Used by the
tests and by ``scripts/routes.py``.
"""

from __future__ import annotations

import numpy as np
import rasterio
from pyproj import Geod

GEOD = Geod(ellps="WGS84")
#: ArduPlane's defaults, as the missions are planned: TECS_CLMB_MAX 5 m/s at 22 m/s, WP_LOITER_RAD 60 m
CLIMB = 5.0 / np.sqrt(22.0**2 - 5.0**2)
LOITER_R_M = 60.0
NAV = (16, 17, 22, 31)  # WAYPOINT, LOITER_UNLIM, TAKEOFF, LOITER_TO_ALT


def dense_points(items, home_ground_m: float, step_m: float = 5.0) -> np.ndarray:
    """``(lat, lon, alt AMSL)`` every ``step_m`` along a frame-0 mission's legs and loiter circles.

    ArduPlane climbs from home on the first leg's course at its steepest climb until the
    takeoff altitude, then flies straight on; a NAV_LOITER_TO_ALT over home climbs on in its
    circle (tested at the lower altitude), after the turn back from the climb-out's end (both
    circles of the 49 m turn radius there, at the takeoff altitude) and the line back to it;
    the first leg then leaves home at its altitude.
    """
    nav = [it for it in items[1:] if it.command in NAV]
    assert all(it.frame == 0 for it in nav), "the reference reads AMSL (frame 0) missions"
    pts = [(it.lat_deg, it.lon_deg, it.alt_m) for it in nav]
    out = []
    for k, it in enumerate(nav):
        if it.command in (17, 31):  # a NAV_LOITER_TO_ALT climbs or descends from where it is reached
            alt = it.alt_m if it.command == 17 else min(it.alt_m, nav[k - 1].alt_m)
            az = np.linspace(-180.0, 180.0, int(2 * np.pi * LOITER_R_M / step_m), endpoint=False)
            n = az.size
            lon, lat, _ = GEOD.fwd(np.full(n, it.lon_deg), np.full(n, it.lat_deg), az, np.full(n, LOITER_R_M))
            out.append(np.column_stack([lat, lon, np.full(n, alt)]))
    if nav[1].command == 31:  # the way back from the climb-out's end to the loiter over home
        (la0, lo0, a0), (la2, lo2, _) = pts[0], pts[2]
        course, _, _ = GEOD.inv(lo0, la0, lo2, la2)
        run = (a0 - home_ground_m) / CLIMB
        lo_e, la_e, _ = GEOD.fwd(lo0, la0, course, run)
        turn_r = 22.0**2 / (9.80665 * np.tan(np.radians(45.0)))
        for side in (-90.0, 90.0):  # either way the autopilot turns back: both circles
            lo_c, la_c, _ = GEOD.fwd(lo_e, la_e, course + side, turn_r)
            az = np.linspace(-180.0, 180.0, int(2 * np.pi * turn_r / step_m), endpoint=False)
            n = az.size
            lon, lat, _ = GEOD.fwd(np.full(n, lo_c), np.full(n, la_c), az, np.full(n, turn_r))
            out.append(np.column_stack([lat, lon, np.full(n, a0)]))
        n = max(int((run - LOITER_R_M) / step_m), 1)
        lon, lat, _ = GEOD.fwd(np.full(n, lo0), np.full(n, la0), np.full(n, course), np.linspace(LOITER_R_M, run, n))
        out.append(np.column_stack([lat, lon, np.full(n, a0)]))
    else:
        (la0, lo0, a0), (la1, lo1, _) = pts[0], pts[1]
        course, _, _ = GEOD.inv(lo0, la0, lo1, la1)
        lon, lat, _ = GEOD.fwd(lo0, la0, course, (a0 - home_ground_m) / CLIMB)
        pts[0] = (lat, lon, a0)
    for (la0, lo0, a0), (la1, lo1, a1) in zip(pts[:-1], pts[1:]):
        _, _, d = GEOD.inv(lo0, la0, lo1, la1)
        n = max(int(np.ceil(d / step_m)), 1)
        inner = GEOD.npts(lo0, la0, lo1, la1, n - 1) if n > 1 else []
        lons = np.array([lo0, *(p[0] for p in inner), lo1])
        lats = np.array([la0, *(p[1] for p in inner), la1])
        out.append(np.column_stack([lats, lons, np.linspace(a0, a1, len(lats))]))
    return np.vstack(out)


def raw_pixel_margins(items, dem_path, zones=()) -> tuple[float, float]:
    """The lowest height above the raw DEM pixels along the flown mission, and the smallest
    distance outside a zone's edge (inf without zones), metres."""
    with rasterio.open(dem_path) as ds:
        assert ds.scales[0] == 1 and ds.offsets[0] == 0, "raw pixels must be heights in metres"
        band = ds.read(1)
        outside = ds.nodata or 0

        def sample(lon, lat) -> np.ndarray:
            """The pixel under each point, as ``ds.sample`` picks it (its row and column by ``rowcol``, and
            nodata, or 0, off the raster), from the band read once."""
            rows, cols = (np.asarray(v, np.int64) for v in rasterio.transform.rowcol(ds.transform, lon, lat))
            inside = (rows >= 0) & (rows < ds.height) & (cols >= 0) & (cols < ds.width)
            picked = np.full(rows.shape, outside, band.dtype)
            picked[inside] = band[rows[inside], cols[inside]]
            return picked.astype(float)

        home_ground = float(sample([items[0].lon_deg], [items[0].lat_deg])[0])
        pts = dense_points(items, home_ground)
        ground = sample(pts[:, 1], pts[:, 0])
    lowest = float((pts[:, 2] - ground).min())
    margin = np.inf
    for z in zones:
        n = len(pts)
        _, _, d = GEOD.inv(np.full(n, z.lon_deg), np.full(n, z.lat_deg), pts[:, 1], pts[:, 0])
        margin = min(margin, float(d.min() - z.radius_m))
    return lowest, margin
