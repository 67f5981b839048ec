"""The judge of a flown track (mavplan.sim.judge), its terrain (RawPixels) and the track files, without
flying: tracks made here from pyproj's geodesics, compared with rasterio's own pixel sampling."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import rasterio
from pyproj import Geod

from mavplan.check_dem import check_against_dem
from mavplan.dem import mosaic_of
from mavplan.sim.judge import LiveJudge, ModelMatch, judge_track
from mavplan.sim.state import AircraftState
from mavplan.sim.track import COLUMNS, TrackRecorder, track_text
from mavplan.terrain_io import RawPixels
from mavplan.zones import DangerZone

from .conftest import GOOD, HOME, mission

GEOD = Geod(ellps="WGS84")


def state(lat, lon, alt, t=0.0):
    return AircraftState(t, lat, lon, alt, 0.0, 22.0, 0.0, 0.0, 0.0, 0.0, eas_mps=22.0, tas_mps=22.3)


def along_leg(a, b, offset_m=0.0, n=50):
    """Points along the geodesic a->b (lat, lon), shifted offset_m to its right."""
    az, _, dist = GEOD.inv(a[1], a[0], b[1], b[0])
    lons, lats = [], []
    for s in np.linspace(0.2, 0.8, n) * dist:  # away from the turns at its ends
        lo, la, az_here = GEOD.fwd(a[1], a[0], az, s)
        lo, la, _ = GEOD.fwd(lo, la, az_here + 90.0, offset_m)
        lons.append(lo)
        lats.append(la)
    return np.array(lats), np.array(lons)


@pytest.fixture(scope="module")
def checked(flat_dem):
    items = mission(GOOD)
    result, terrain = check_against_dem(items, [flat_dem])
    assert result.ok, result.problems
    return items, result, terrain


def test_raw_pixels_are_rasterios_own(dems, tmp_path):
    """RawPixels gives the pixel rasterio's sample() reads, on the geographic DEM and on a UTM copy of it."""
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    src_path = dems / "daklak.tif"
    utm = tmp_path / "utm.tif"
    with rasterio.open(src_path) as src:
        transform, w, h = calculate_default_transform(src.crs, "EPSG:32649", src.width, src.height, *src.bounds)
        profile = dict(src.profile, crs="EPSG:32649", transform=transform, width=w, height=h)
        with rasterio.open(utm, "w", **profile) as dst:
            reproject(rasterio.band(src, 1), rasterio.band(dst, 1), resampling=Resampling.nearest)
    rng = np.random.default_rng(3)
    lat, lon = rng.uniform(13.21, 13.26, 400), rng.uniform(108.01, 108.1, 400)
    from pyproj import Transformer

    for path in (src_path, utm):
        with mosaic_of([path]) as mosaic, rasterio.open(path) as ds:
            got = RawPixels(mosaic, lat, lon, 100.0).many(lat, lon)
            x, y = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True).transform(lon, lat)
            want = np.array([v[0] for v in ds.sample(zip(x, y))], float)
            assert np.array_equal(got, want)
            assert RawPixels(mosaic, lat, lon, 100.0).at(lat[0], lon[0]) == want[0]


def test_lateral_deviation_is_the_offset(checked):
    """A track 25 m to the side of a straight leg is 25 m off the model; on it, 0."""
    items, result, terrain = checked
    match = ModelMatch(result, terrain)
    a, b = (GOOD[1][0], GOOD[1][1]), (GOOD[2][0], GOOD[2][1])  # the leg flown towards item 3
    for offset in (0.0, 25.0, -60.0):
        lat, lon = along_leg(a, b, offset)
        x, y = terrain.frame.to_local(lat, lon)
        alt = np.full(len(lat), 200.0 + 110.0)  # the leg climbs from 100 to 120 m above home
        lateral, vertical = match.deviation(np.asarray(x), np.asarray(y), alt, np.full(len(lat), 3))
        assert np.allclose(lateral, abs(offset), atol=1.2)  # the trace is points 2 m apart
        assert vertical.max() <= 10.0 + 1e-6 and vertical.min() >= -10.0 - 1e-6


def test_judge_finds_the_low_point_and_the_zone(checked, flat_dem):
    """A track over the flat 200 m DEM at 260 m, with one sample at 240 m: the lowest is 40 m there, under the
    50 m clearance; a zone 300 m from the track's nearest point is 300 m away (pyproj)."""
    items, result, terrain = checked
    a, b = (GOOD[1][0], GOOD[1][1]), (GOOD[2][0], GOOD[2][1])
    lat, lon = along_leg(a, b, 0.0, n=100)
    rec = TrackRecorder()
    for k, (la, lo) in enumerate(zip(lat, lon)):
        alt = 240.0 if k == 37 else 260.0
        rec.add(100.0 + k * 0.1, state(la, lo, alt), 3)
    track = rec.track("end of mission")
    zlo, zla, _ = GEOD.fwd(lon[50], lat[50], 0.0, 300.0 + 400.0)  # a 400 m zone, its edge 300 m north
    zone = DangerZone(zla, zlo, 800.0, "Z")
    with mosaic_of([flat_dem]) as mosaic:
        pixels = RawPixels(mosaic, lat, lon, 1000.0)
        verdict = judge_track(track, result, terrain, pixels, [zone])
        live = LiveJudge(result, terrain, pixels, [zone])
        warnings = [w for k in range(len(track)) for w in live.feed(
            track.t_s[k], state(lat[k], lon[k], track.alt_m[k]), 3)]  # fmt: skip
    assert verdict.lowest.height_m == pytest.approx(40.0)
    assert verdict.lowest.t_s == pytest.approx(103.7)
    assert verdict.lowest.needed_m == 50.0
    assert not verdict.ok and "40.0 m above the terrain" in verdict.problems[0]
    approach = verdict.zones[0]
    assert approach.closest_m == pytest.approx(300.0, abs=2.0)  # the samples are ~30 m apart along the leg
    low = [w for w in warnings if "above the terrain" in w]
    assert len(low) == 1 and low[0].startswith("40.0 m above the terrain") and "t 103.7 s" in low[0]
    # the leg is planned at 300-320 m: 260 m is ~50 m under it, past the tolerance, said once
    assert len([w for w in warnings if "planned altitude" in w]) == 1
    assert verdict.distance_m == pytest.approx(GEOD.line_length(lon, lat), rel=1e-9)


def level_on_leg_3(alt_m: float):
    """A track along GOOD's second leg (item 3) at ``alt_m`` AMSL, 10 Hz: the recorder and its lat, lon."""
    lat, lon = along_leg((GOOD[1][0], GOOD[1][1]), (GOOD[2][0], GOOD[2][1]))
    rec = TrackRecorder()
    for k, (la, lo) in enumerate(zip(lat, lon)):
        rec.add(k * 0.1, state(la, lo, alt_m), 3)
    return rec, lat, lon


def test_judge_a_zone_entered(checked, flat_dem):
    items, result, terrain = checked
    rec, lat, lon = level_on_leg_3(300.0)
    zone = DangerZone(float(lat[25]), float(lon[25]), 100.0, "")
    with mosaic_of([flat_dem]) as mosaic:
        verdict = judge_track(rec.track(), result, terrain, RawPixels(mosaic, lat, lon, 500.0), [zone])
    assert verdict.zones[0].closest_m == pytest.approx(-50.0, abs=0.01)
    assert any("enters danger zone zone 1, 50 m inside" in p for p in verdict.problems)


def test_track_files(tmp_path):
    rec = TrackRecorder()
    for k in range(30):
        rec.add(k * 0.1, state(HOME[0] + k * 1e-5, HOME[1], 250.0 + k), 1 + k // 10)
    rec.event(1.0, "reached item 1")
    track = rec.track("end of mission")
    rows = np.loadtxt(track_text(track, "csv").splitlines(), delimiter=",", skiprows=1)
    assert rows.shape == (30, len(COLUMNS))
    assert np.allclose(rows[:, COLUMNS.index("lat_deg")], track.lat_deg, atol=1e-7)
    assert list(rows[:, -1].astype(int)) == list(track.seq)
    doc = json.loads(track_text(track, "geojson"))
    line = doc["features"][0]["geometry"]["coordinates"]
    assert len(line) == 30 and line[5][2] == pytest.approx(255.0)
    assert doc["features"][1]["properties"]["event"] == "reached item 1"
    kml = ET.fromstring(track_text(track, "kml"))
    coords = kml.find(".//{http://www.opengis.net/kml/2.2}LineString/{http://www.opengis.net/kml/2.2}coordinates")
    assert len(coords.text.split()) == 30


def test_gaps_are_found():
    rec = TrackRecorder()
    for t in (0.0, 0.1, 0.2, 1.5, 1.6):
        rec.add(t, state(HOME[0], HOME[1], 300.0, t), 1)
    assert rec.track().gaps == [(0.2, 1.5)]


def test_a_flight_cut_short_fails(checked, flat_dem):
    """A track that ends in a timeout (or any ending short of the mission's end) is a problem: what follows
    was never flown, so never judged."""
    items, result, terrain = checked
    rec, lat, lon = level_on_leg_3(310.0)
    with mosaic_of([flat_dem]) as mosaic:
        pixels = RawPixels(mosaic, lat, lon, 500.0)
        done = judge_track(rec.track("end of mission"), result, terrain, pixels)
        cut = judge_track(rec.track("timeout"), result, terrain, pixels)
    assert done.ok, done.problems
    assert not cut.ok and "did not reach the mission's end (timeout" in cut.problems[0]
