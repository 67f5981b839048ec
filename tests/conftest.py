"""Shared fixtures: the real DEMs beside the repository, and small synthetic problems."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mavplan.geodesy import LocalFrame
from mavplan.mission import Command, Frame, MissionItem
from mavplan.problem import Problem
from mavplan.terrain import Bounds, TerrainGrid

ROOT = Path(__file__).resolve().parents[1]
DEMS = Path(os.environ.get("MAVPLAN_DEMS", ROOT.parent / "shared" / "dems"))
MISSIONS = ROOT / "missions"
SCENARIOS = sorted(MISSIONS.glob("*.toml"))


@pytest.fixture(scope="session")
def dems() -> Path:
    assert (DEMS / "daklak.tif").exists(), f"the shared DEMs are expected at {DEMS}"
    return DEMS


@pytest.fixture(scope="module")
def daklak(dems):
    """The Daklak DEM's raw heights and its rasterio profile (for variants written at test time)."""
    import rasterio

    with rasterio.open(dems / "daklak.tif") as src:
        return src.read(1), dict(src.profile)


def write_without_crs(src_path: Path, dst_path: Path) -> Path:
    """A copy of a DEM's heights and transform with no CRS (GDAL's warning about it silenced)."""
    import warnings

    import rasterio

    with rasterio.open(src_path) as ds, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(
            dst_path,
            "w",
            driver="GTiff",
            width=ds.width,
            height=ds.height,
            count=1,
            dtype="int16",
            transform=ds.transform,
        ) as dst:
            dst.write(ds.read(1), 1)
    return dst_path


def assert_mavwp_reads(path, items) -> None:
    """pymavlink's own QGC WPL reader (``mavwp``) reads ``path`` as exactly ``items``."""
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(items)
    for it in items:
        w = loader.wp(it.seq)
        fields = (w.seq, w.current, w.frame, w.command, w.autocontinue, w.param1, w.param2, w.param3, w.param4)
        assert fields == (it.seq, it.current, it.frame, it.command, it.autocontinue, *it.params)
        assert (w.x, w.y, w.z) == (it.lat_deg, it.lon_deg, it.alt_m)


def flat_terrain(rows: int = 50, cols: int = 50, cell_m: float = 10.0, height_m: float = 100.0) -> TerrainGrid:
    """A flat grid whose cell (r, c) has its centre at x = 10 c + 5, y = -(10 r + 5)."""
    return TerrainGrid(np.full((rows, cols), height_m), 0.0, 0.0, cell_m, LocalFrame(0.0, 0.0))


def make_problem(
    terrain: TerrainGrid,
    start,
    goal,
    zones=(),
    clearance_m=0.0,
    z_min_m=0.0,
    z_max_m=1000.0,
    n_waypoints: int = 1,
    home_alt_m: float | None = None,
) -> Problem:
    """A problem on a hand-made grid (no DEM), for cost terms computed by hand.

    Home is on the grid's first cell unless ``home_alt_m`` is given (at the start's altitude:
    no climb-out, the first leg is flown from the start as it is).
    """
    zones_m = np.array(zones, float).reshape(-1, 3)
    b = terrain.centre_bounds
    return Problem(
        terrain=terrain,
        start_m=np.array(start, float),
        goal_m=np.array(goal, float),
        zones=[],
        zones_m=zones_m,
        clearance_m=clearance_m,
        search=Bounds(b.xmin_m, b.ymin_m, b.xmax_m, b.ymax_m),
        z_min_m=z_min_m,
        z_max_m=z_max_m,
        n_waypoints=n_waypoints,
        home_alt_m=float(terrain.heights_m[0, 0]) if home_alt_m is None else float(home_alt_m),
    )


# ----------------------------------------------------------------------------- hand-made missions

HOME = (10.0, 100.0)
M_PER_DEG = 110_574.0  # metres per degree of latitude at 10 N (WGS84), close enough for placing points


def north(m: float) -> float:
    return HOME[0] + m / M_PER_DEG


def east(m: float) -> float:
    return HOME[1] + m / (M_PER_DEG * np.cos(np.radians(HOME[0])))


@pytest.fixture(scope="module")
def flat_dem(tmp_path_factory):
    """A flat 200 m DEM, 1 arc-second pixels, about 12 x 12 km around HOME."""
    import rasterio
    from rasterio.transform import from_origin

    path = tmp_path_factory.mktemp("dem") / "flat.tif"
    n = 400
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=n,
        height=n,
        count=1,
        dtype="int16",
        crs="EPSG:4326",
        transform=from_origin(HOME[1] - 0.05, HOME[0] + 0.05, 1 / 3600, 1 / 3600),
    ) as dst:
        dst.write(np.full((n, n), 200, np.int16), 1)
    return path


def mission(points, frame=Frame.GLOBAL_RELATIVE_ALT, end=Command.NAV_LOITER_UNLIM):
    """Home on the ground at HOME (200 m), takeoff to the first altitude, waypoints, an end item."""
    items = [
        MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=200.0, current=1)
    ]
    items.append(
        MissionItem(1, frame, Command.NAV_TAKEOFF, param1=15, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=points[0][2])
    )
    for la, lo, alt in points[1:]:
        items.append(MissionItem(len(items), frame, Command.NAV_WAYPOINT, lat_deg=la, lon_deg=lo, alt_m=alt))
    la, lo, alt = points[-1]
    items.append(MissionItem(len(items), frame, end, lat_deg=la, lon_deg=lo, alt_m=alt))
    return items


def run_check(tmp_path, items, dem, *extra):
    """``mavplan check`` (in process) of ``items`` written as a QGC WPL file."""
    from click.testing import CliRunner

    from mavplan.cli import main
    from mavplan.formats import write_mission

    path = tmp_path / "m.waypoints"
    write_mission(items, path)
    return CliRunner().invoke(main, ["check", str(path), "--dem", str(dem), *map(str, extra)])


GOOD = [
    (HOME[0], HOME[1], 100),
    (north(3000), HOME[1], 100),
    (north(3000), east(3000), 120),
    (north(500), east(4000), 120),
]
