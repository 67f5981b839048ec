"""Over 4 km terrain the air is thin: planned with true-airspeed turns and gradients, and the
old model's mission refused.

The DEM is the shipped Daklak DEM raised by 3,500 m (its terrain then runs about 3.9-4.0 km
AMSL). "The old model's mission" is the mission planned over the real Daklak DEM in sea-level
air at full climb (``--density-altitude 0 --climb-margin 1``, as the model used to fly every
altitude) with every altitude raised by the same 3,500 m: the same geometry over the same
relative terrain.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
import rasterio

from mavplan.formats import read_wpl, write_mission

from .conftest import DEMS, invoke
from .isa import isa_sigma

DAKLAK = ("--start", "13.21,108.005", "--goal", "13.262,108.105")
RAISE_M = 3500.0


@pytest.fixture(scope="module")
def high_dem(tmp_path_factory):
    """Daklak + 3,500 m, as a GeoTIFF with the same georeferencing."""
    path = tmp_path_factory.mktemp("high") / "daklak_high.tif"
    with rasterio.open(DEMS / "daklak.tif") as src:
        profile = src.profile
        h = src.read(1, masked=True).astype("float32")
    profile.update(dtype="float32", nodata=-32768.0)
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.ma.filled(h + RAISE_M, -32768.0), 1)
    return path


def test_a_route_over_4_km_terrain_is_planned_with_true_airspeed_turns_and_gradients(tmp_path, high_dem):
    out = tmp_path / "high.waypoints"
    r = invoke("plan", "--dem", high_dem, *DAKLAK, "--out", out)
    assert r.exit_code == 0, r.output
    # the printed aircraft at the route's highest point: TAS and R from the ISA textbook values
    m = re.search(r"aircraft at its highest, (\d+) m: TAS ([\d.]+) m/s, R (\d+) m, design climb ([\d.]+) %", r.output)
    assert m, r.output
    top, tas, radius, climb = float(m[1]), float(m[2]), float(m[3]), float(m[4]) / 100
    assert top > 3900
    sigma = isa_sigma(top)
    assert tas == pytest.approx(22.0 / math.sqrt(sigma), abs=0.06)
    assert radius == pytest.approx((22.0 / math.sqrt(sigma)) ** 2 / 9.80665, abs=0.6)  # tan 45 = 1
    vz = 0.8 * 5.0 * sigma
    assert climb == pytest.approx(vz / math.sqrt(22.0**2 / sigma - vz**2), abs=0.0006)
    assert radius > 70 and climb < 0.11  # not the 49 m and 23 % of sea level
    # and every leg of the written mission climbs within the gradient at its own height
    items = read_wpl(out)
    nav = [it for it in items[1:] if it.command in (16, 17, 31)]
    for a, b in zip(nav[:-1], nav[1:]):
        run = math.hypot((b.lat_deg - a.lat_deg) * 111_320, (b.lon_deg - a.lon_deg) * 111_320 * math.cos(0.23))
        if b.alt_m > a.alt_m and run > 200:
            s = isa_sigma(b.alt_m)
            limit = 0.8 * 5 * s / math.sqrt(22.0**2 / s - (0.8 * 5 * s) ** 2)
            assert (b.alt_m - a.alt_m) / run <= limit * 1.03, (a, b)  # (the run here is a flat-earth estimate)


def test_the_old_models_mission_is_refused_over_4_km_terrain_with_the_leg_and_its_gradient(tmp_path, high_dem):
    low = tmp_path / "low.waypoints"
    r = invoke("plan", "--dem", DEMS / "daklak.tif", *DAKLAK, "--density-altitude", "0", "--climb-margin", "1",
               "--out", low)  # fmt: skip
    assert r.exit_code == 0, r.output
    raised = [dataclasses.replace(it, alt_m=it.alt_m + RAISE_M) if it.frame == 0 else it for it in read_wpl(low)]
    old = tmp_path / "old.waypoints"
    write_mission(raised, old)
    # over the real DEM in sea-level air it passes, as it was planned
    r = invoke("check", low, "--dem", DEMS / "daklak.tif", "--density-altitude", "0", "--climb-margin", "1")
    assert r.exit_code == 0, r.output
    r = invoke("check", old, "--dem", high_dem)
    assert r.exit_code == 1, r.output
    steep = re.findall(r"leg (\d+) climbs at (\d+) % \(limit (\d+) %\)", r.output)
    assert steep, r.output
    for _, gradient, limit in steep:
        assert int(gradient) > int(limit) and int(limit) <= 11
