"""The terrain grid against the raw pixels: any affine geotransform, bounded memory, one void rule, tile order.

The judge here is independent of mavplan's grid code: raw heights read with rasterio, each
pixel's footprint built from the file's own geotransform and taken to the frame with a pyproj
transformer of its own, and its overlap with every grid cell's square measured with shapely.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import rasterio
import shapely
from affine import Affine
from click.testing import CliRunner
from pyproj import CRS, Geod, Transformer
from rasterio.transform import from_origin
from rasterio.warp import Resampling, reproject

from mavplan.cli import main
from mavplan.dem import DemMosaic, open_dem, pixel_scale
from mavplan.errors import DEMError, MavplanWarning
from mavplan.formats import read_wpl
from mavplan.geodesy import LocalFrame
from mavplan.planner import PlanSettings, plan_mission
from mavplan.problem import GeoPoint, build_problem
from mavplan.terrain import Bounds
from mavplan.terrain_io import MAX_FILL_M, coverage, load_terrain

from .conftest import DEMS
from .raw_pixels import dense_points, raw_pixel_margins

UTM49 = "EPSG:32649"  # daklak's UTM zone
CENTRE = (13.235, 108.055)  # lat, lon inside daklak.tif
START, GOAL = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)  # missions/daklak.toml's route
QUICK = PlanSettings(swarm_size=20, iterations=30, waypoints=3)


# ----------------------------------------------------------------------------- synthetic DEMs


def daklak_crop(n: int = 100, peaks: int = 0) -> np.ndarray:
    """Real terrain (daklak.tif's heights), with ``peaks`` single pixels raised 400 m."""
    with rasterio.open(DEMS / "daklak.tif") as ds:
        h = ds.read(1)[60 : 60 + n, 120 : 120 + n].astype(np.int16)
    rng = np.random.default_rng(n + peaks)
    h.flat[rng.choice(h.size, peaks, replace=False)] += 400
    return h


def write(path, heights: np.ndarray, transform: Affine, crs: str, nodata=None):
    rows, cols = heights.shape
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype=heights.dtype, crs=crs,
        transform=transform, nodata=nodata,
    ) as dst:  # fmt: skip
        dst.write(heights, 1)
    return path


def turned(centre_xy, pixel, shape, angle_deg: float, shear_deg: float = 0.0) -> Affine:
    """A geotransform of ``pixel``-sized pixels rotated by ``angle_deg`` (and sheared) about ``centre_xy``."""
    rows, cols = shape
    return (
        Affine.translation(*centre_xy)
        * Affine.rotation(angle_deg)
        * Affine.shear(shear_deg, 0.0)
        * Affine.scale(pixel[0], -pixel[1])
        * Affine.translation(-cols / 2, -rows / 2)
    )


def centre_in(crs: str) -> tuple[float, float]:
    return Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(CENTRE[1], CENTRE[0])


# ----------------------------------------------------------------------------- the judge


def undercut(grid, dem_path, tol: float = 1e-6):
    """The (pixel, cell) pairs where a raw pixel's footprint overlaps a grid cell's square by
    more than ``tol`` of its area (shapely) and the cell is lower than the pixel.

    Returns ``(pairs, lower, heights, cells)``: how many pairs' boxes meet, how many of those
    have the cell lower (only they are measured), and the undercut pixels' heights and cells.
    """
    with rasterio.open(dem_path) as ds:
        h = ds.read(1, masked=True).astype(float).filled(np.nan)
        t, crs = ds.transform, ds.crs
    f = grid.frame
    local = CRS.from_proj4(f"+proj=aeqd +lat_0={f.lat0_deg} +lon_0={f.lon0_deg} +ellps=WGS84 +units=m")
    lx, ly = Transformer.from_crs(crs, local, always_xy=True).transform(
        *(t * np.meshgrid(np.arange(h.shape[1] + 1.0), np.arange(h.shape[0] + 1.0)))
    )
    corners = np.stack(
        [np.stack([x[:-1, :-1], x[:-1, 1:], x[1:, 1:], x[1:, :-1]], -1) for x in (lx, ly)], -1
    )  # (rows, cols, 4 corners, xy)
    ok = np.isfinite(h)
    quads, vals = corners[ok], h[ok]
    s = grid.cell_m
    c0 = np.floor((quads[..., 0].min(1) - grid.x0_m) / s).astype(int)
    c1 = np.floor((quads[..., 0].max(1) - grid.x0_m) / s).astype(int)
    r0 = np.floor((grid.y0_m - quads[..., 1].max(1)) / s).astype(int)
    r1 = np.floor((grid.y0_m - quads[..., 1].min(1)) / s).astype(int)
    pix, rr, cc = [], [], []
    for dr in range(int((r1 - r0).max()) + 1):
        for dc in range(int((c1 - c0).max()) + 1):
            m = (r0 + dr <= r1) & (c0 + dc <= c1)
            pix.append(np.nonzero(m)[0])
            rr.append(r0[m] + dr)
            cc.append(c0[m] + dc)
    pix, rr, cc = np.concatenate(pix), np.concatenate(rr), np.concatenate(cc)
    inside = (rr >= 0) & (rr < grid.shape[0]) & (cc >= 0) & (cc < grid.shape[1])
    pix, rr, cc = pix[inside], rr[inside], cc[inside]
    lower = grid.heights_m[rr, cc] < vals[pix]  # a pair where the cell is not lower cannot fail
    pix, rr, cc = pix[lower], rr[lower], cc[lower]
    squares = shapely.box(grid.x0_m + cc * s, grid.y0_m - (rr + 1) * s, grid.x0_m + (cc + 1) * s, grid.y0_m - rr * s)
    area = shapely.area(shapely.intersection(shapely.polygons(quads[pix]), squares))
    over = area > tol * s * s
    return int(inside.sum()), int(lower.sum()), vals[pix[over]], (rr[over], cc[over])


def assert_every_pixel_counts(grid, dem_path) -> tuple[int, int]:
    pairs, lower, heights, cells = undercut(grid, dem_path)
    assert not heights.size, (
        f"{heights.size} (pixel, cell) overlaps have the cell lower than the pixel, by up to "
        f"{(heights - grid.heights_m[cells]).max():.0f} m"
    )
    return pairs, lower


def whole(path):
    frame = LocalFrame(*CENTRE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MavplanWarning)  # a turned raster's corners: off the DEM
        with DemMosaic.open([path]) as dem:
            return load_terrain(dem, frame, coverage(dem, frame))


# ----------------------------------------------------------------------------- any affine geotransform

TURNS = [(a, 0.0) for a in (0, 30, 45, 60, 88, 89, 90, 135, 180)] + [(0, 20.0), (30, -15.0)]


@pytest.mark.parametrize(("angle", "shear"), TURNS)
def test_every_raw_pixel_counts_in_the_cells_it_overlaps_projected(tmp_path, angle, shear):
    """A UTM DEM turned or sheared: the cell is the pixel's true size (not a cos(angle), nor
    refused at 90 degrees), and no cell is lower than a raw pixel overlapping it (GDAL's max
    warp alone left cells up to 400 m under a single-pixel peak, even unturned)."""
    h = daklak_crop(peaks=40)
    path = write(tmp_path / "t.tif", h, turned(centre_in(UTM49), (30.0, 30.0), h.shape, angle, shear), UTM49)
    grid = whole(path)
    # the pixel's shorter edge in the frame: 30 m (x 0.9996 UTM scale, x cos(shear) for a sheared row step)
    assert grid.cell_m == pytest.approx(30.0 * min(1.0, 1 / np.cos(np.radians(shear))), rel=2e-3)
    assert grid.shape[0] * grid.shape[1] < 4 * 102 * 102  # bounded: about the raster's own size
    assert assert_every_pixel_counts(grid, path)[0] > 30_000  # pixel and cell pairs whose boxes meet


@pytest.mark.parametrize(("angle", "peaks"), [(0, 0), (45, 0), (90, 40), (135, 40)])
def test_every_raw_pixel_counts_in_the_cells_it_overlaps_geographic(tmp_path, angle, peaks):
    h = daklak_crop(peaks=peaks)
    t = turned((CENTRE[1], CENTRE[0]), (1 / 3600, 1 / 3600), h.shape, angle)
    path = write(tmp_path / "g.tif", h, t, "EPSG:4326")
    grid = whole(path)
    assert 29.0 < grid.cell_m < 31.0
    assert assert_every_pixel_counts(grid, path)[0] > 30_000  # pixel and cell pairs whose boxes meet


def test_the_shipped_dem_grid_holds_every_raw_pixel(dems):
    """Unturned 1" EPSG:4326 (daklak.tif, whole): GDAL's window missed slivers of pixels (235 of
    447,502 overlaps, up to 10 m); the grid now holds every one."""
    path = dems / "daklak.tif"
    frame = LocalFrame(*CENTRE)
    with DemMosaic.open([path]) as dem:
        grid = load_terrain(dem, frame, coverage(dem, frame))
    assert assert_every_pixel_counts(grid, path)[0] > 400_000


def test_a_plan_over_a_turned_dem_with_a_peak_clears_the_raw_pixels(tmp_path):
    """One short plan over a DEM turned 30 degrees, a 400 m single-pixel peak on the straight
    line: its mission clears the raw pixels (sampled every 5 m by ``tests/raw_pixels.py``). (The route
    is 4 km: at 2.7 km its start had no room to climb once climbs were flown behind their line.)"""
    h = daklak_crop(n=140)
    h[70, 70] += 400  # the DEM's centre: on the line between start and goal
    path = write(tmp_path / "turned.tif", h, turned((CENTRE[1], CENTRE[0]), (1 / 3600,) * 2, h.shape, 30), "EPSG:4326")
    start = GeoPoint(CENTRE[0] - 0.010, CENTRE[1] - 0.010)
    goal = GeoPoint(CENTRE[0] + 0.010, CENTRE[1] + 0.010)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MavplanWarning)
        plan = plan_mission([path], start, goal, settings=QUICK.updated(margin_m=300.0))
    assert plan.feasible
    lowest, _ = raw_pixel_margins(plan.items, path)
    assert lowest >= 50.0 - 1e-6


def test_a_tile_is_measured_at_its_point_nearest_the_mission(tmp_path):
    """A geographic tile whose rectangle does not hold the frame's origin is measured where it is
    nearest it (its southern edge here), not at the origin 0.5 degrees south of it."""
    path = write(
        tmp_path / "n.tif", np.zeros((360, 360), np.int16), from_origin(10.0, 60.6, 1 / 3600, 1 / 3600), "EPSG:4326"
    )
    frame = LocalFrame(59.5, 10.05)
    with open_dem(path) as dem:
        scale = pixel_scale(
            dem,
            Transformer.from_crs(dem.crs, frame.crs, always_xy=True),
            Transformer.from_crs(frame.crs, dem.crs, always_xy=True),
        )
    geod = Geod(ellps="WGS84")
    edge_lat = 60.6 - 360 / 3600
    _, _, east_m = geod.inv(10.05 - 0.5 / 3600, edge_lat, 10.05 + 0.5 / 3600, edge_lat)
    assert scale.col_m == pytest.approx(east_m, rel=1e-3)  # at 60 N, not at 59.5 N (1.5 % more)
    assert scale.distance_m == pytest.approx(geod.inv(10.05, 59.5, 10.05, edge_lat)[2], rel=1e-3)


def test_a_rotated_and_holed_grid_does_not_depend_on_its_extent(tmp_path):
    """The planner and ``check`` read other extents of one frame: they must agree cell for cell,
    footprint raise and void fill included."""
    h = daklak_crop(n=160, peaks=30)
    h[70:80, 90:100] = -32768
    path = write(tmp_path / "r.tif", h, turned(centre_in(UTM49), (30.0, 30.0), h.shape, 37), UTM49, nodata=-32768)
    frame = LocalFrame(*CENTRE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MavplanWarning)
        with DemMosaic.open([path]) as dem:
            a = load_terrain(dem, frame, Bounds(-2500.0, -2500.0, 2500.0, 2500.0))
            b = load_terrain(dem, frame, Bounds(-1234.5, -987.0, 1321.0, 1500.0))
    dc, dr = round((b.x0_m - a.x0_m) / a.cell_m), round((a.y0_m - b.y0_m) / a.cell_m)
    rows, cols = b.shape
    assert a.cell_m == b.cell_m and dc > 0 and dr > 0
    assert np.array_equal(a.known[dr : dr + rows, dc : dc + cols], b.known)
    assert np.array_equal(a.heights_m[dr : dr + rows, dc : dc + cols][b.known], b.heights_m[b.known])


# ----------------------------------------------------------------------------- bounded memory


def near_pole(tmp_path):
    """1" x 1" geographic pixels at 89.7 N: 0.16 m east-west, 31 m north-south."""
    h = (200 + np.random.default_rng(0).random((360, 3600)) * 50).astype(np.int16)
    return write(tmp_path / "pole.tif", h, from_origin(0.0, 89.75, 1 / 3600, 1 / 3600), "EPSG:4326")


def test_a_grid_beyond_the_memory_bound_is_refused_in_one_line(tmp_path):
    """It took a MemoryError (or 53 s and 3.3 GB before one); now one line, exit 2, nothing written."""
    out = tmp_path / "m.waypoints"
    args = ["plan", "--dem", str(near_pole(tmp_path)), "--start", "89.70,0.2", "--goal", "89.71,0.8", "--out", str(out)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2, r.output
    err = r.output.strip().splitlines()
    assert len(err) == 1 and "2 GB bound" in err[0] and "cells of 0.16 m" in err[0], r.output
    assert not out.exists()


def test_a_read_beyond_the_memory_bound_is_refused(dems):
    frame = LocalFrame(*CENTRE)
    area = Bounds(-3000.0, -3000.0, 3000.0, 3000.0)
    with DemMosaic.open([dems / "daklak.tif"]) as dem:
        with pytest.raises(DEMError, match=r"daklak.tif: the part under the mission area is \d+ x \d+ pixels"):
            load_terrain(dem, frame, area, cell_m=300.0, max_bytes=1e6)
        with pytest.raises(DEMError, match=r"cells of 30.1 m .* more than its 0.001 GB bound"):
            load_terrain(dem, frame, area, max_bytes=1e6)


# ----------------------------------------------------------------------------- one rule for voids


def holed(dems, path, rows: slice, cols: slice, nan: bool = False):
    with rasterio.open(dems / "daklak.tif") as ds:
        a = ds.read(1).astype(np.float32 if nan else np.int16)
        prof = dict(ds.profile, dtype=a.dtype, nodata=None if nan else -32768)
    a[rows, cols] = np.nan if nan else -32768
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(a, 1)
    return path


#: a 40 x 41 pixel hole (1.5 % of daklak.tif) under the straight line of missions/daklak.toml's route
HOLE = (slice(108, 148), slice(196, 237))


def test_a_small_void_under_the_route_is_planned_and_passes_the_check(dems, tmp_path):
    """The planner filled a 1.5 % hole but kept it unknown, and the check refused every leg over
    it ("leaves the area the DEM covers"; "no safe path" where the route had to cross it): now both
    take it as terrain, filled with the highest height around it, and the mission crosses it."""
    path = holed(dems, tmp_path / "holed.tif", *HOLE)
    out = tmp_path / "m.waypoints"
    runner = CliRunner()
    route = ["--start", "13.21,108.005", "--goal", "13.262,108.105"]
    r = runner.invoke(main, ["plan", "--dem", str(path), *route, "--out", str(out), "--waypoints", "3"])
    assert r.exit_code == 0, r.output
    # the mission flies over the hole (else this proves nothing about the check)
    pts = dense_points(read_wpl(out), 0.0)
    with rasterio.open(path) as ds:
        rows, cols = rasterio.transform.rowcol(ds.transform, pts[:, 1], pts[:, 0])
    rows, cols = np.array(rows), np.array(cols)
    over = (rows >= HOLE[0].start) & (rows < HOLE[0].stop) & (cols >= HOLE[1].start) & (cols < HOLE[1].stop)
    assert over.sum() > 50
    c = runner.invoke(main, ["check", str(out), "--dem", str(path)])
    assert c.exit_code == 0 and "PASS" in c.output, c.output
    assert "filled 1681 cells without data" in r.output and "filled 1681 cells without data" in c.output
    # the same mission over a void grown past MAX_FILL_M (60 pixels, 1.85 km): a wall to the check
    wider = holed(dems, tmp_path / "wider.tif", slice(98, 158), slice(186, 246))
    w = runner.invoke(main, ["check", str(out), "--dem", str(wider)])
    assert w.exit_code == 1 and "crosses a void too wide to fill" in w.output, w.output


@pytest.mark.parametrize("nan", [False, True], ids=["nodata", "NaN"])
def test_a_void_is_filled_with_the_highest_raw_pixel_around_it(dems, tmp_path, nan):
    path = holed(dems, tmp_path / "holed.tif", *HOLE, nan=nan)
    with rasterio.open(dems / "daklak.tif") as ds:
        raw = ds.read(1).astype(float)
        transform = ds.transform
    (r0, r1), (c0, c1) = (HOLE[0].start, HOLE[0].stop), (HOLE[1].start, HOLE[1].stop)
    ring = np.concatenate([raw[r0 - 1, c0 - 1 : c1 + 1], raw[r1, c0 - 1 : c1 + 1], raw[r0:r1, c0 - 1], raw[r0:r1, c1]])
    assert ring.max() > np.percentile(ring, 90)  # the highest neighbour, not a typical one
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = build_problem([path], START, GOAL)
    t = p.terrain
    # the cells whose centres lie 2 pixels or more inside the hole
    rr, cc = np.mgrid[0 : t.shape[0], 0 : t.shape[1]]
    lat, lon = t.frame.to_geo(t.x0_m + (cc + 0.5) * t.cell_m, t.y0_m - (rr + 0.5) * t.cell_m)
    pr, pc = rasterio.transform.rowcol(transform, lon.ravel(), lat.ravel())
    pr, pc = np.reshape(pr, rr.shape), np.reshape(pc, rr.shape)
    deep = (pr >= r0 + 2) & (pr < r1 - 2) & (pc >= c0 + 2) & (pc < c1 - 2)
    assert deep.sum() > 1000
    assert t.known[deep].all()
    assert (t.heights_m[deep] == ring.max()).all()
    assert any(f"highest {ring.max():.1f} m" in str(w.message) for w in caught)  # and the warning says so


def test_a_void_too_wide_to_fill_is_a_wall_the_plan_avoids(dems, tmp_path):
    """An 80 x 80 pixel void (2.5 km, 5.8 % of the DEM) across the route was refused; now it is a
    wall the mission goes round, and the check agrees."""
    path = holed(dems, tmp_path / "void.tif", slice(60, 140), slice(250, 330))
    out = tmp_path / "m.waypoints"
    runner = CliRunner()
    r = runner.invoke(main, ["plan", "--scenario", "missions/daklak.toml", "--dem", str(path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert f"voids wider than {MAX_FILL_M:g} m" in r.output and "walls" in r.output
    assert runner.invoke(main, ["check", str(out), "--dem", str(path)]).exit_code == 0
    items = read_wpl(out)
    with rasterio.open(path) as ds:
        pts = dense_points(items, float(next(ds.sample([(items[0].lon_deg, items[0].lat_deg)]))[0]))
        ground = np.array([v[0] for v in ds.sample(zip(pts[:, 1], pts[:, 0]))])
    assert (ground != -32768).all()  # never over the void
    assert raw_pixel_margins(items, path)[0] >= 50.0 - 1e-6


# ----------------------------------------------------------------------------- tiles of two resolutions


def raised_coarse(dems, path, raise_m: float = 400.0):
    """A 3" tile over a wider area than daklak.tif, its heights the highest under each pixel + ``raise_m``."""
    t = from_origin(107.95, 13.32, 3 / 3600, 3 / 3600)
    a = np.full((204, 264), 500, np.int16)
    with rasterio.open(dems / "daklak.tif") as ds:
        reproject(
            rasterio.band(ds, 1), a, dst_transform=t, dst_crs=ds.crs, resampling=Resampling.max, init_dest_nodata=False
        )
    return write(path, (a + raise_m).astype(np.int16), t, "EPSG:4326")


def test_the_finest_tile_is_the_terrain_whatever_the_order(dems, tmp_path):
    """A raised coarse tile listed before a fine one that covers the route refused a valid start
    altitude ("below the terrain (802.5 m AMSL)"); now the fine tile is the terrain and the coarse
    one fills only beyond it, in either order."""
    coarse, fine = raised_coarse(dems, tmp_path / "coarse.tif"), dems / "daklak.tif"
    start, goal = GeoPoint(13.21, 108.005, 700.0), GeoPoint(13.262, 108.105, 900.0)
    a = build_problem([coarse, fine], start, goal)
    b = build_problem([fine, coarse], start, goal)
    alone = build_problem([fine], start, goal)
    assert a.terrain.cell_m == b.terrain.cell_m == alone.terrain.cell_m  # the fine tile's
    assert np.array_equal(a.terrain.heights_m, b.terrain.heights_m)
    # inside the fine tile the terrain is the fine tile's alone; beyond it the coarse tile's
    from scipy.ndimage import binary_erosion

    inner = binary_erosion(alone.terrain.known, iterations=2)
    assert inner.mean() > 0.9
    dc, dr = (
        round((alone.terrain.x0_m - a.terrain.x0_m) / a.terrain.cell_m),
        round((a.terrain.y0_m - alone.terrain.y0_m) / a.terrain.cell_m),
    )
    rows, cols = alone.terrain.shape
    assert np.array_equal(a.terrain.heights_m[dr : dr + rows, dc : dc + cols][inner], alone.terrain.heights_m[inner])
    assert a.terrain.known.all() and not alone.terrain.known.all()


def test_a_coarser_tile_fills_a_finer_tiles_void_with_its_own_heights(tmp_path):
    """A filled void is no finer knowledge than a coarser tile's data: a 2000 m summit that a 3"
    tile holds inside a 1" tile's 600 m void was dropped for the void's 1000 m rim fill."""
    import rasterio
    from rasterio.transform import from_origin

    from mavplan.dem import DemMosaic
    from mavplan.geodesy import LocalFrame
    from mavplan.terrain import Bounds
    from mavplan.terrain_io import load_terrain

    res = 1 / 3600
    fine = np.full((400, 400), 1000, np.float32)
    fine[190:210, 190:210] = -32768
    coarse = np.full((140, 140), 1000, np.float32)
    coarse[63:70, 63:70] = 2000  # inside the void
    for name, data, px, nodata in (("fine.tif", fine, res, -32768), ("coarse.tif", coarse, 3 * res, None)):
        with rasterio.open(tmp_path / name, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                           dtype="float32", crs="EPSG:4326", transform=from_origin(10, 47, px, px),
                           nodata=nodata) as d:  # fmt: skip
            d.write(data, 1)
    frame = LocalFrame(47 - 200 * res, 10 + 200 * res)
    with DemMosaic.open([tmp_path / "fine.tif", tmp_path / "coarse.tif"]) as dem:
        with pytest.warns(MavplanWarning, match="filled"):
            g = load_terrain(dem, frame, Bounds(-2000, -2000, 2000, 2000))
    assert g.max_height_within(0.0, 0.0, 300.0) >= 2000.0
    assert g.max_height_within(1500.0, 1500.0, 100.0) == 1000.0  # (the fine tile's own data elsewhere)
