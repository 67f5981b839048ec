"""Shared fixtures: the real DEMs beside the repository, and small synthetic problems."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mavplan.geodesy import LocalFrame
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


def flat_terrain(rows: int = 50, cols: int = 50, cell_m: float = 10.0, height_m: float = 100.0) -> TerrainGrid:
    """A flat grid whose cell (r, c) has its centre at x = 10 c + 5, y = -(10 r + 5)."""
    return TerrainGrid(np.full((rows, cols), height_m), 0.0, 0.0, cell_m, LocalFrame(0.0, 0.0))


def make_problem(
    terrain: TerrainGrid, start, goal, zones=(), clearance_m=0.0, z_min_m=0.0, z_max_m=1000.0, n_waypoints: int = 1
) -> Problem:
    """A problem on a hand-made grid (no DEM), for cost terms computed by hand."""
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
        home_alt_m=float(terrain.heights_m[0, 0]),
    )
