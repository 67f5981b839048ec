"""Reading real DEMs: georeference, heights, mosaics, other CRSs and formats, voids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.shutil
from pyproj import Geod
from rasterio.transform import from_origin
from rasterio.warp import Resampling, calculate_default_transform, reproject
from rasterio.windows import Window

from mavplan.dem import DemMosaic
from mavplan.errors import DEMError, MavplanWarning
from mavplan.geodesy import LocalFrame
from mavplan.planner import PlanSettings, plan_mission
from mavplan.problem import GeoPoint, build_problem
from mavplan.terrain_io import coverage, load_terrain

from .conftest import write_without_crs  # noqa: E402

GEOD = Geod(ellps="WGS84")
SHIPPED = ["daklak.tif", "ngoanmuc.tif", "danang.tif"]
QUICK = PlanSettings(swarm_size=20, iterations=30, waypoints=3)


def centre_deg(dem: DemMosaic) -> tuple[float, float]:
    """Latitude and longitude of the centre of the tiles' union (to centre a frame on)."""
    boxes = dem.bounds_in("EPSG:4326")
    west, south = min(b[0] for b in boxes), min(b[1] for b in boxes)
    east, north = max(b[2] for b in boxes), max(b[3] for b in boxes)
    return (south + north) / 2, (west + east) / 2


def whole_grid(path):
    with DemMosaic.open([path]) as dem:
        frame = LocalFrame(*centre_deg(dem))
        return load_terrain(dem, frame, coverage(dem, frame))


@pytest.mark.parametrize("name", SHIPPED)
def test_round_trip_latlon_grid_latlon_within_half_a_metre(dems, name):
    path = dems / name
    grid = whole_grid(path)
    with rasterio.open(path) as ds:
        b = ds.bounds
    rng = np.random.default_rng(1)
    lat = rng.uniform(b.bottom, b.top, 500)
    lon = rng.uniform(b.left, b.right, 500)
    x, y = grid.frame.to_local(lat, lon)
    col, row = grid.fractional_index(x, y)
    # back from grid indices to metres to degrees
    x2 = grid.x0_m + (col + 0.5) * grid.cell_m
    y2 = grid.y0_m - (row + 0.5) * grid.cell_m
    lat2, lon2 = grid.frame.to_geo(x2, y2)
    _, _, dist = GEOD.inv(lon, lat, lon2, lat2)
    assert np.max(dist) < 0.5
    # and the grid really is metric: grid distance equals the geodesic distance
    _, _, geodesic = GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    grid_dist = np.hypot(np.diff(col), np.diff(row)) * grid.cell_m
    assert np.max(np.abs(grid_dist - geodesic) / geodesic) < 2e-4


@pytest.mark.parametrize("name", SHIPPED)
def test_grid_heights_bound_the_source_pixels_they_cover(dems, name):
    """With max resampling a cell is at least the source pixel under its centre and at most
    the highest source pixel within two pixels: a misplaced georeference breaks either."""
    path = dems / name
    grid = whole_grid(path)
    with rasterio.open(path) as ds:
        src = ds.read(1).astype(float)
        rows, cols = grid.shape
        rr, cc = np.mgrid[2 : rows - 2 : 7, 2 : cols - 2 : 7]
        x = grid.x0_m + (cc + 0.5) * grid.cell_m
        y = grid.y0_m - (rr + 0.5) * grid.cell_m
        lat, lon = grid.frame.to_geo(x, y)
        sr, sc = rasterio.transform.rowcol(ds.transform, lon.ravel(), lat.ravel())
    sr, sc = np.array(sr), np.array(sc)
    inside = (sr >= 2) & (sr < src.shape[0] - 2) & (sc >= 2) & (sc < src.shape[1] - 2)
    cell = grid.heights_m[rr.ravel()[inside], cc.ravel()[inside]]
    under = src[sr[inside], sc[inside]]
    from scipy.ndimage import maximum_filter

    near_max = maximum_filter(src, size=5)[sr[inside], sc[inside]]
    assert inside.sum() > 100
    assert np.all(cell >= under)
    assert np.all(cell <= near_max)


def cut_tiles(src_path, tmp_path):
    """Two overlapping GeoTIFF tiles cut from one DEM (west and east)."""
    with rasterio.open(src_path) as ds:
        w = ds.width
        profile = ds.profile
        out = []
        for name, win in (
            ("west", Window(0, 0, w // 2 + 5, ds.height)),
            ("east", Window(w // 2 - 5, 0, w - (w // 2 - 5), ds.height)),
        ):
            p = tmp_path / f"{name}.tif"
            prof = dict(profile, width=win.width, height=win.height, transform=ds.window_transform(win))
            with rasterio.open(p, "w", **prof) as dst:
                dst.write(ds.read(1, window=win), 1)
            out.append(p)
    return out


def test_mosaic_of_two_tiles_gives_the_same_plan_as_the_whole_file(dems, tmp_path):
    tiles = cut_tiles(dems / "daklak.tif", tmp_path)
    start, goal = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)
    whole = plan_mission([dems / "daklak.tif"], start, goal, settings=QUICK)
    mosaic = plan_mission(tiles, start, goal, settings=QUICK)
    assert np.array_equal(whole.problem.terrain.heights_m, mosaic.problem.terrain.heights_m)
    assert whole.items == mosaic.items
    # a single tile does not cover the goal
    with pytest.raises(DEMError, match="goal .* outside the DEM"):
        build_problem(tiles[:1], start, goal)


def opens_of(monkeypatch):
    """Count GDAL opens per file name (every DEM open goes through ``rasterio.open``), and keep
    the datasets opened, to see that each is closed."""
    import collections

    counts, opened = collections.Counter(), []
    real = rasterio.open

    def counting(path, *args, **kwargs):
        ds = real(path, *args, **kwargs)
        counts[Path(str(path)).name] += 1
        opened.append(ds)
        return ds

    monkeypatch.setattr(rasterio, "open", counting)
    return counts, opened


def test_each_tile_is_opened_once_for_a_plan_and_once_for_a_check(dems, tmp_path, monkeypatch):
    """A plan opened every tile 3 times (its bounds, its pixel, its read), a check too; now the
    tiles are one DemMosaic, opened once and closed when the plan or check is done."""
    from mavplan.check_dem import check_against_dem

    tiles = cut_tiles(dems / "daklak.tif", tmp_path)
    counts, opened = opens_of(monkeypatch)
    plan = plan_mission(tiles, GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105), settings=QUICK)
    assert dict(counts) == {"west.tif": 1, "east.tif": 1}
    assert all(ds.closed for ds in opened)
    counts.clear()
    result, _ = check_against_dem(plan.items, tiles)
    assert result.ok and dict(counts) == {"west.tif": 1, "east.tif": 1}
    assert all(ds.closed for ds in opened)


def test_a_mosaic_closes_its_tiles_and_is_never_pickled(dems, tmp_path, monkeypatch):
    import pickle

    from mavplan.batch import plan_route

    counts, opened = opens_of(monkeypatch)
    with DemMosaic.open([dems / "daklak.tif"]) as dem:
        assert not dem.sources[0].ds.closed
        with pytest.raises(TypeError, match="send a worker the DEM's paths"):
            pickle.dumps(dem)
    assert dem.sources[0].ds.closed
    # a tile that fails to open closes those opened before it
    with pytest.raises(DEMError, match="missing.tif"):
        DemMosaic.open([dems / "daklak.tif", tmp_path / "missing.tif"])
    assert counts["daklak.tif"] == 2 and all(ds.closed for ds in opened)
    with pytest.raises(DEMError, match="no DEM given"):
        DemMosaic.open([])
    # workers are sent paths and open their own mosaic: the job function pickles by name
    assert pickle.loads(pickle.dumps(plan_route)) is plan_route


def test_projected_crs_tile_plans_like_the_geographic_one(dems, tmp_path):
    src_path = dems / "daklak.tif"
    utm = tmp_path / "daklak_utm49.tif"
    with rasterio.open(src_path) as ds:
        transform, w, h = calculate_default_transform(ds.crs, "EPSG:32649", ds.width, ds.height, *ds.bounds)
        prof = dict(ds.profile, crs="EPSG:32649", transform=transform, width=w, height=h, nodata=-32768)
        with rasterio.open(utm, "w", **prof) as dst:
            reproject(rasterio.band(ds, 1), rasterio.band(dst, 1), resampling=Resampling.bilinear, dst_nodata=-32768)
    start, goal = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)
    geo = build_problem([src_path], start, goal)
    with pytest.warns(MavplanWarning, match="no data"):  # the reprojected raster's nodata corners
        proj = build_problem([utm], start, goal)
    assert abs(proj.terrain.cell_m - geo.terrain.cell_m) < 1.0
    # same terrain to within the resampling of two grids (about one cell's relief)
    assert abs(proj.start_m[2] - geo.start_m[2]) < 15
    assert abs(proj.goal_m[2] - geo.goal_m[2]) < 15
    assert abs(proj.terrain.known_range_m()[1] - geo.terrain.known_range_m()[1]) < 15


def test_srtm_hgt_tile(dems, tmp_path):
    """A real SRTM .hgt (3 arc-second, 1201 x 1201) made by GDAL from daklak.tif's heights."""
    with rasterio.open(dems / "daklak.tif") as ds:
        tile = np.full((1201, 1201), -32768, dtype=np.int16)
        dst_t = from_origin(108.0 - 1.5 / 3600, 14.0 + 1.5 / 3600, 3 / 3600, 3 / 3600)  # N13E108, centres on the degree
        reproject(
            rasterio.band(ds, 1),
            tile,
            dst_transform=dst_t,
            dst_crs="EPSG:4326",
            dst_nodata=-32768,
            resampling=Resampling.max,
        )
    tif = tmp_path / "tile.tif"
    with rasterio.open(
        tif,
        "w",
        driver="GTiff",
        width=1201,
        height=1201,
        count=1,
        dtype="int16",
        crs="EPSG:4326",
        transform=dst_t,
        nodata=-32768,
    ) as dst:
        dst.write(tile, 1)
    hgt = tmp_path / "N13E108.hgt"
    with rasterio.open(tif) as src:
        rasterio.shutil.copy(src, hgt, driver="SRTMHGT")
    with rasterio.open(hgt) as ds:
        assert ds.driver == "SRTMHGT" and ds.crs.to_epsg() == 4326
    with pytest.warns(MavplanWarning, match="no data"):  # the tile is void outside daklak.tif's footprint
        p = plan_mission([hgt], GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105), settings=QUICK)
    assert p.feasible
    assert 252 <= p.problem.home_alt_m <= 848


def test_dem_without_crs_needs_dem_crs(dems, tmp_path):
    bare = write_without_crs(dems / "daklak.tif", tmp_path / "bare.tif")
    start, goal = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)
    with pytest.raises(DEMError, match="no CRS"):
        build_problem([bare], start, goal)
    assert build_problem([bare], start, goal, dem_crs="EPSG:4326").terrain.shape[0] > 100


def with_void(src_path, dst_path, rows: slice, cols: slice):
    with rasterio.open(src_path) as ds:
        a = ds.read(1)
        a[rows, cols] = -32768
        with rasterio.open(dst_path, "w", **dict(ds.profile, nodata=-32768)) as dst:
            dst.write(a, 1)


def test_small_void_is_filled_with_a_warning(dems, tmp_path):
    holed = tmp_path / "holed.tif"
    with_void(dems / "daklak.tif", holed, slice(120, 126), slice(200, 206))
    with pytest.warns(MavplanWarning, match="filled .* cells without data"):
        p = build_problem([holed], GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105))
    assert np.isfinite(p.terrain.heights_m).all()
    lo, hi = p.terrain.known_range_m()
    assert 252 <= lo and hi <= 848


def test_large_void_is_a_wall(dems, tmp_path):
    """A void too wide to fill (4.6 km) is unknown terrain the planner keeps out of (issue 20: one
    rule for voids; it was refused before)."""
    holed = tmp_path / "holed.tif"
    with_void(dems / "daklak.tif", holed, slice(50, 200), slice(150, 300))
    with pytest.warns(MavplanWarning, match="voids wider than 1500 m .* walls"):
        p = build_problem([holed], GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105))
    wall = ~p.terrain.known
    assert wall.sum() > 20_000  # the void's 150 x 150 pixels of about 30 m
    assert (p.terrain.heights_m[wall] > p.z_max_m).all()


def test_unknown_terrain_outside_the_dem_is_a_wall(dems):
    # near the DEM's corner the local box reaches past the geographic footprint
    p = build_problem([dems / "daklak.tif"], GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105))
    assert (~p.terrain.known).any()
    assert p.terrain.heights_m[~p.terrain.known].min() > p.z_max_m


def test_nodata_at_the_dem_edge_is_a_wall_with_a_warning(dems, tmp_path):
    edged = tmp_path / "edged.tif"
    with_void(dems / "daklak.tif", edged, slice(0, 110), slice(150, 300))
    with pytest.warns(MavplanWarning, match="% of the mission area inside the DEM has no data"):
        p = build_problem([edged], GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105))
    assert (p.terrain.heights_m[~p.terrain.known] > p.z_max_m).all()
    assert (~p.terrain.known).sum() > 0.1 * p.terrain.known.size


def test_small_chunks_give_the_same_collision_lengths(dems, monkeypatch):
    from . import reference_cost

    p = build_problem([dems / "ngoanmuc.tif"], GeoPoint(11.835, 108.560), GeoPoint(11.800, 108.770))
    u = np.random.default_rng(0).random((40, p.dim))
    whole = reference_cost.ReferenceCost(p).terms(p.decode(u))
    monkeypatch.setattr(reference_cost, "CHUNK_CELLS", 700)
    chunked = reference_cost.ReferenceCost(p).terms(p.decode(u))
    assert np.array_equal(whole.collision, chunked.collision)
    assert (whole.collision > 0).any()


def test_max_3x3_equals_scipy():
    from scipy.ndimage import maximum_filter

    from mavplan.terrain import max_3x3

    a = np.random.default_rng(0).normal(size=(37, 23))
    assert np.array_equal(max_3x3(a), maximum_filter(a, size=3, mode="nearest"))


def test_void_at_a_window_cut_is_a_hole_but_at_the_tile_border_is_outside():
    from mavplan.terrain_io import _inside_mask

    nodata = np.zeros((6, 6), bool)
    nodata[2:4, 0:2] = True  # touches the left side
    assert _inside_mask(nodata)[2, 0] == 0  # the tile's own border: outside its data
    assert _inside_mask(nodata, (True, True, False, True))[2, 0] == 1  # a window cut: a void to fill
    assert _inside_mask(nodata).sum() == 36 - 4


@pytest.mark.parametrize("name", ["daklak.tif", "ngoanmuc.tif"])
def test_a_cell_has_one_height_whatever_the_grid_extent(dems, name):
    """The planner reads the terrain around its route, ``check`` around the mission: two grids of
    one frame and other extents must agree cell for cell, or a path tuned to the planner's
    clearance is refused by the check (GDAL's warper, run over the whole extent, gave cells
    that differed by up to 24 m)."""
    from mavplan.terrain import Bounds

    with DemMosaic.open([dems / name]) as dem:
        frame = LocalFrame(*centre_deg(dem))
        a = load_terrain(dem, frame, Bounds(-6000.0, -5000.0, 6000.0, 5000.0))
        b = load_terrain(dem, frame, Bounds(-1234.5, -2987.0, 4321.0, 2500.0))
    assert a.cell_m == b.cell_m
    # b's first cell in a's indices
    dc, dr = round((b.x0_m - a.x0_m) / a.cell_m), round((a.y0_m - b.y0_m) / a.cell_m)
    assert dc > 0 and dr > 0
    rows, cols = b.shape
    sub_h = a.heights_m[dr : dr + rows, dc : dc + cols]
    sub_known = a.known[dr : dr + rows, dc : dc + cols]
    assert np.array_equal(sub_known, b.known)
    assert np.array_equal(sub_h[b.known], b.heights_m[b.known])
    assert b.known.mean() > 0.99  # the comparison covered real terrain


def test_a_folder_of_many_tiles_opens_under_a_low_file_limit_or_is_refused_in_one_line(tmp_path):
    """A mosaic holds its tiles open: 300 tiles under a soft limit of 80 open files are opened
    (the soft limit is raised towards the hard one); with the hard limit at 80 too, the mosaic
    is refused with a one-line DEMError, not an internal OSError (found by a review)."""
    import resource
    import subprocess
    import sys

    paths = []
    for k in range(300):
        p = tmp_path / f"t{k:03d}.tif"
        with rasterio.open(p, "w", driver="GTiff", height=4, width=4, count=1, dtype="int16", crs="EPSG:4326",
                           transform=from_origin(108.0 + 0.001 * k, 13.0, 0.00025, 0.00025)) as dst:  # fmt: skip
            dst.write(np.full((4, 4), 100, np.int16), 1)
        paths.append(str(p))
    script = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_NOFILE, (80, int(sys.argv[1])))\n"
        "from mavplan.dem import DemMosaic\n"
        "from mavplan.errors import DEMError\n"
        "try:\n"
        "    with DemMosaic.open(sys.argv[2:]) as m:\n"
        "        print('opened', len(m.sources))\n"
        "except DEMError as exc:\n"
        "    print('refused', exc)\n"
    )
    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1000:
        pytest.skip("this process's hard limit on open files is below 1000")
    cap = str(hard if hard != resource.RLIM_INFINITY and hard < 4096 else 4096)
    soft_only = subprocess.run([sys.executable, "-c", script, cap, *paths], capture_output=True, text=True)
    assert soft_only.stdout.strip() == "opened 300", soft_only.stderr[-500:]
    both = subprocess.run([sys.executable, "-c", script, "80", *paths], capture_output=True, text=True)
    out = both.stdout.strip()
    assert out.startswith("refused too many files open to hold 300 DEM tiles") and "\n" not in out, both.stderr[-500:]
