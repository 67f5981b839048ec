"""DEM heights as the file means them: scale, offset, vertical units, orientation, plausibility.

Every variant is derived at test time from the real daklak.tif: the same terrain stored
another way must give the same mission (byte for byte), or be refused with one line.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import rasterio
from pyproj import CRS as ProjCRS
from rasterio.transform import Affine

from mavplan.dem import open_dem
from mavplan.errors import DEMError
from mavplan.formats import mission_text
from mavplan.planner import PlanSettings, plan_mission
from mavplan.problem import GeoPoint

START, GOAL = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)
SETTINGS = PlanSettings(swarm_size=30, iterations=40, waypoints=3)


def variant(tmp_path, daklak, name, stored, *, dtype=None, scale=None, offset=None, units=None, **profile):
    heights, base = daklak
    p = {**base, **profile, "dtype": dtype or str(stored.dtype)}
    path = tmp_path / name
    with rasterio.open(path, "w", **p) as dst:
        dst.write(stored.astype(p["dtype"]), 1)
        if scale is not None:
            dst.scales = (scale,)
        if offset is not None:
            dst.offsets = (offset,)
        if units is not None:
            dst.units = (units,)
    return path


def mission_of(path) -> str:
    plan = plan_mission([path], START, GOAL, settings=SETTINGS)
    assert plan.feasible
    return mission_text(plan.items, "wpl")


@pytest.fixture(scope="module")
def plain_mission(dems):
    return mission_of(dems / "daklak.tif")


def test_a_band_offset_is_applied(tmp_path, daklak, plain_mission):
    # stored = height - 1000: read raw, home would be at -598 m and every leg far under the terrain
    h = daklak[0].astype(np.int32)
    path = variant(tmp_path, daklak, "offset.tif", (h - 1000).astype(np.int16), offset=1000.0)
    assert mission_of(path) == plain_mission


def test_a_band_scale_is_applied(tmp_path, daklak, plain_mission):
    h = daklak[0].astype(np.float32)
    path = variant(tmp_path, daklak, "scale.tif", h / 2, scale=2.0)  # halves are exact in float32
    assert mission_of(path) == plain_mission


@pytest.mark.parametrize("unit, metres", [("ft", 0.3048), ("US survey foot", 1200 / 3937), ("metre", 1.0)])
def test_heights_in_feet_are_converted(tmp_path, daklak, plain_mission, unit, metres):
    # float64 keeps h / 0.3048 * 0.3048 within 1e-13 m of h, so the kernel's float32 surface is the same
    path = variant(tmp_path, daklak, "feet.tif", daklak[0] / metres, dtype="float64", units=unit)
    assert mission_of(path) == plain_mission


def test_feet_in_float32_plan_a_mission_that_is_safe_over_the_true_heights(tmp_path, daklak, dems):
    from mavplan.check_dem import check_against_dem

    path = variant(tmp_path, daklak, "feet32.tif", (daklak[0] / 0.3048).astype(np.float32), units="ft")
    plan = plan_mission([path], START, GOAL, settings=SETTINGS)
    result, _ = check_against_dem(plan.items, [dems / "daklak.tif"], clearance_m=49.9)
    assert plan.feasible and result.ok, result.problems


def test_a_vertical_crs_in_feet_is_converted_and_a_disagreeing_band_unit_refused(tmp_path, daklak, plain_mission):
    # EPSG:6360 is NAVD88 height in US survey feet: its axis says the unit
    path = variant(tmp_path, daklak, "navd_ft.tif", daklak[0] / (1200 / 3937), dtype="float64", crs="EPSG:4326+6360")
    with open_dem(path) as src:
        assert src.metres_per_unit == pytest.approx(1200 / 3937)
    assert mission_of(path) == plain_mission
    wrong = variant(tmp_path, daklak, "clash.tif", daklak[0], crs="EPSG:4326+6360", units="m")
    with pytest.raises(DEMError, match="disagrees with its vertical CRS"):
        open_dem(wrong)


def test_unknown_units_ellipsoidal_heights_and_feet_grids_without_a_height_unit_are_refused(tmp_path, daklak):
    furlong = variant(tmp_path, daklak, "furlong.tif", daklak[0], units="furlong")
    with pytest.raises(DEMError, match="height unit 'furlong' is not one mavplan converts"):
        open_dem(furlong)
    ellipsoidal = variant(tmp_path, daklak, "wgs84_3d.tif", daklak[0], crs="EPSG:4979")
    with pytest.raises(DEMError, match="ellipsoidal heights"):
        open_dem(ellipsoidal)
    # a drone survey's DSM: UTM with ellipsoidal heights (a projected 3D CRS)
    t = Affine(30.0, 0, 170_000, 0, -30.0, 1_470_000)
    utm3d = ProjCRS.from_epsg(32649).to_3d().to_wkt()
    dsm = variant(tmp_path, daklak, "dsm.tif", daklak[0], crs=utm3d, transform=t)
    with pytest.raises(DEMError, match="ellipsoidal heights"):
        open_dem(dsm)
    depths = variant(tmp_path, daklak, "depth.tif", -daklak[0], crs="EPSG:4326+5715")  # MSL depth, positive down
    with pytest.raises(DEMError, match="holds depths"):
        open_dem(depths)
    # a State Plane grid in US survey feet: its heights are probably feet too, but it does not say so
    t = Affine(100.0, 0, 1_900_000, 0, -100.0, 700_000)
    ftus = variant(tmp_path, daklak, "stateplane.tif", daklak[0], crs="EPSG:2264", transform=t)
    with pytest.raises(DEMError, match="does not say the unit of its heights"):
        open_dem(ftus)
    labelled = variant(tmp_path, daklak, "stateplane_m.tif", daklak[0], crs="EPSG:2264", transform=t, units="m")
    with open_dem(labelled) as src:
        assert src.metres_per_unit == 1.0


@pytest.mark.parametrize(
    "what, change, message",
    [
        ("infinite", lambda h: np.where(np.arange(h.size).reshape(h.shape) == 5000, np.inf, h), "infinite heights"),
        ("spike", lambda h: np.where(np.arange(h.size).reshape(h.shape) == 5000, 3e38, h), "outside -500 .. 9000 m"),
        ("centimetres read as metres", lambda h: h * 100, "outside -500 .. 9000 m"),
    ],
)
def test_implausible_heights_are_refused(tmp_path, daklak, what, change, message):
    path = variant(tmp_path, daklak, "bad.tif", change(daklak[0].astype(np.float32)))
    with pytest.raises(DEMError, match=message):
        plan_mission([path], START, GOAL, settings=SETTINGS)


def test_a_wrong_scale_says_what_was_applied(tmp_path, daklak):
    path = variant(tmp_path, daklak, "x100.tif", daklak[0], scale=100.0)
    with pytest.raises(DEMError, match=r"scale 100 and offset 0 applied"):
        plan_mission([path], START, GOAL, settings=SETTINGS)


def test_a_south_up_dem_plans_like_the_north_up_one(tmp_path, daklak, plain_mission):
    heights, base = daklak
    t = base["transform"]
    south_up = Affine(t.a, 0, t.c, 0, -t.e, t.f + t.e * base["height"])  # positive y pixel size
    path = variant(tmp_path, daklak, "south_up.tif", heights[::-1], transform=south_up)
    with rasterio.open(path) as ds:
        assert ds.transform.e > 0
    assert mission_of(path) == plain_mission


def test_a_flat_dem_plans(tmp_path, daklak):
    """The altitude band leaves room above the clearance even where the terrain has no relief."""
    path = variant(tmp_path, daklak, "flat.tif", np.full_like(daklak[0], 500))
    plan = plan_mission([path], START, GOAL, settings=SETTINGS)
    assert plan.feasible and plan.check.min_clearance_m >= 50 - 1e-6
    assert plan.problem.z_max_m >= 500 + 50 + 100


def test_margin_zero_still_reads_the_ground_around_start_and_goal(dems):
    plan = plan_mission([dems / "daklak.tif"], START, GOAL, settings=SETTINGS.updated(margin_m=0.0))
    assert plan.feasible


def test_a_dem_that_is_not_a_regular_file_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "dem.tif"
    os.mkfifo(fifo)  # GDAL would wait on it forever
    with pytest.raises(DEMError, match="is not a regular file"):
        open_dem(fifo)
    with pytest.raises(DEMError, match="is not a regular file"):
        open_dem("/dev/zero")


def test_a_crs_not_tied_to_the_earth_is_refused(tmp_path, daklak):
    from .conftest import write_without_crs

    nocrs = write_without_crs(variant(tmp_path, daklak, "x.tif", daklak[0]), tmp_path / "nocrs.tif")
    with pytest.raises(DEMError, match="is not tied to the Earth"):
        open_dem(nocrs, 'LOCAL_CS["x",UNIT["metre",1]]')
    with pytest.raises(DEMError, match="--dem-crs '\\+proj=evil' is not a CRS"):
        open_dem(nocrs, "+proj=evil")


def test_gdal_and_proj_print_nothing_of_their_own(tmp_path, daklak):
    """Their errors reach the user as mavplan's one line, not as extra 'ERROR 1: PROJ: ...' lines."""
    import subprocess
    import sys

    from .conftest import write_without_crs

    nocrs = write_without_crs(variant(tmp_path, daklak, "x.tif", daklak[0]), tmp_path / "nocrs.tif")
    for crs in ("+proj=evil", 'LOCAL_CS["x",UNIT["metre",1]]'):
        p = subprocess.run(
            [sys.executable, "-m", "mavplan", "plan", "--dem", str(nocrs), "--dem-crs", crs, "--start",
             "13.21,108.005", "--goal", "13.262,108.105", "--out", str(tmp_path / "m.waypoints")],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_a_dem_of_another_planet_is_refused(tmp_path, daklak):
    mars = variant(tmp_path, daklak, "mars.tif", daklak[0], crs="IAU_2015:49900")
    with pytest.raises(DEMError, match="is not on the Earth"):
        open_dem(mars)
