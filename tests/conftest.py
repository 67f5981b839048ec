"""Shared fixtures: the real DEMs beside the repository, and small synthetic problems."""

from __future__ import annotations

import atexit
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mavplan.geodesy import LocalFrame
from mavplan.mission import Command, Frame, MissionItem
from mavplan.problem import Problem
from mavplan.terrain import Bounds, TerrainGrid

ROOT = Path(__file__).resolve().parents[1]
# the processes the tests start (``python -m mavplan``, Dask's workers) run the code under test, as this one
# does, even where another copy of mavplan is installed
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
#: the shared DEMs: ``$MAVPLAN_DEMS``, or ``../shared/dems`` beside the repository
DEMS = Path(os.environ.get("MAVPLAN_DEMS", ROOT.parent / "shared" / "dems"))


def rerooted_missions(dems: Path) -> Path:
    """A copy of ``missions/`` whose scenarios name their DEMs under ``dems``.

    The shipped scenarios reach the DEMs by a relative ``../../shared/dems/...``, true only beside
    ``../shared``; the tests read every scenario through this copy, so they find the DEMs where
    :data:`DEMS` says, wherever the repository is (the library's own reading is unchanged).
    """
    copy = Path(tempfile.mkdtemp(prefix="tests-missions-")) / "missions"
    atexit.register(shutil.rmtree, copy.parent, True)
    shutil.copytree(ROOT / "missions", copy)
    shared = re.compile(r'"(?:\.\./)+shared/dems/([^"]+)"')
    for toml in copy.rglob("*.toml"):
        text = toml.read_text()
        toml.write_text(shared.sub(lambda m: json.dumps(str(dems.absolute() / m[1])), text))
    return copy


#: ``missions/`` as the tests read it (its DEMs under :data:`DEMS`): see :func:`rerooted_missions`
MISSIONS = rerooted_missions(DEMS)
SCENARIOS = sorted(MISSIONS.glob("*.toml"))


def invoke(*args, catch_exceptions: bool = True):
    """``mavplan ARGS`` in this process (each argument ``str``-ed): click's ``Result``.

    ``catch_exceptions=False`` lets an exception escape the command, so that it fails the test
    with its traceback instead of ending as exit 1.
    """
    from click.testing import CliRunner

    from mavplan.cli import main

    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=catch_exceptions)


@pytest.fixture(scope="session")
def dems() -> Path:
    assert (DEMS / "daklak.tif").exists(), f"the shared DEMs are expected at {DEMS}"
    return DEMS


@pytest.fixture(scope="session")
def default_plan(tmp_path_factory, dems):
    """``mavplan plan --scenario S --out m.waypoints`` at the defaults, run once a session for each scenario
    (several modules judge the same default missions): ``default_plan(S)`` gives the command's click result
    and the mission file, to read and never to change."""
    runs: dict = {}

    def plan(scenario):
        if scenario not in runs:
            out = tmp_path_factory.mktemp(f"default-{Path(scenario).stem}") / "m.waypoints"
            runs[scenario] = invoke("plan", "--scenario", scenario, "--out", out, catch_exceptions=False), out
        return runs[scenario]

    return plan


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
    from mavplan.formats import write_mission

    path = tmp_path / "m.waypoints"
    write_mission(items, path)
    return invoke("check", path, "--dem", dem, *extra)


GOOD = [
    (HOME[0], HOME[1], 100),
    (north(3000), HOME[1], 100),
    (north(3000), east(3000), 120),
    (north(500), east(4000), 120),
]


# ----------------------------------------------------------------------------- the suite's time

#: modules that compile no numba kernel: a whole run starts with them (:func:`pytest_collection_modifyitems`)
KERNEL_FREE = ("test_fuzz.py", "test_link_faults.py", "test_validation.py", "test_inputs.py")
#: the planner's kernels, compiled and cached by two small plans (the flown path's model and the paper's)
WARM_KERNELS = """
import sys
from mavplan.cli import main
quick = ["--swarm-size", "10", "--iterations", "5", "--waypoints", "3", "--quiet", "--out", sys.argv[2]]
for extra in ([], ["--paper", "--force"]):
    try:
        main(["plan", "--scenario", sys.argv[1], *quick, *extra])
    except SystemExit:
        pass
"""
_warmer: list = []


def pytest_collection_modifyitems(session, config, items) -> None:
    """In a run of many tests, compile the kernels in a second process while the kernel-free modules run.

    In a fresh clone numba compiles the planner's kernels at their first call (about 25 s, then cached
    beside the code): the first test that plans, or both workers of the first batch, would wait for it
    on one core while the other idles. Under pytest-xdist (``addopts``) the workers share the work
    instead: the kernel-free files come first, and no warmer is started.
    """
    if len(items) < 100 or config.option.collectonly or not (DEMS / "daklak.tif").exists():
        return
    first = [it for it in items if it.path.name in KERNEL_FREE]
    items[:] = first + [it for it in items if it.path.name not in KERNEL_FREE]
    if "PYTEST_XDIST_WORKER" in os.environ:
        # two workers: the one that draws the kernel-free files first runs them while the other
        # compiles at its first plan (a third process compiling too would slow both)
        return
    import subprocess
    import sys

    out = Path(tempfile.mkdtemp(prefix="tests-warm-"))
    atexit.register(shutil.rmtree, out, True)
    cmd = [sys.executable, "-c", WARM_KERNELS, str(MISSIONS / "daklak.toml"), str(out / "m.waypoints")]
    _warmer.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))


def pytest_sessionfinish(session, exitstatus) -> None:
    for p in _warmer:  # (done long before the end of a whole run; cut short, it is stopped)
        p.kill()
        p.wait()
