"""DEM sources (issue 20): one band chosen on purpose, no complex values, every file GDAL reads
stat'ed before it reads it (VRT sources followed), ``/vsizip//abs`` paths, bounded remote reads.

The judge of the band is independent of mavplan: band 2's raw pixels read with rasterio.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
import warnings
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rasterio.windows import Window

from mavplan.cli import main
from mavplan.dem import READ_ATTEMPTS, open_dem, remote_request_bound_s, says_elevation, source_files
from mavplan.errors import DEMError, InputError
from mavplan.formats import mission_text, write_mission
from mavplan.mission import Command, Frame, MissionItem
from mavplan.planner import PlanSettings, plan_mission
from mavplan.problem import GeoPoint

from .raw_pixels import dense_points

START, GOAL = GeoPoint(13.21, 108.005), GeoPoint(13.262, 108.105)
QUICK = PlanSettings(swarm_size=20, iterations=20, waypoints=3)


def two_bands(path: Path, daklak, descriptions=("quality mask", "elevation"), dtype="int16") -> Path:
    """Band 1 a quality mask (0..3), band 2 the real Daklak heights, with ``descriptions``."""
    heights, profile = daklak
    mask = np.random.default_rng(0).integers(0, 4, heights.shape)
    with rasterio.open(path, "w", **{**profile, "count": 2, "dtype": dtype}) as dst:
        dst.write(np.stack([mask, heights]).astype(dtype))
        for band, text in enumerate(descriptions, 1):
            if text is not None:
                dst.set_band_description(band, text)
    return path


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, code: int = 2) -> str:
    """The single stderr line of a refused command (exit ``code``, no traceback)."""
    assert r.exit_code == code, (r.exit_code, r.output, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavplan: error:"), r.stderr
    assert "Traceback" not in r.output
    return lines[0]


def low_mission(path: Path, alt_m: float = 200.0) -> Path:
    """START to GOAL at ``alt_m`` AMSL: far above band 1's 0-3 m, under every Daklak pixel (252-848 m)."""
    items = [
        MissionItem(0, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=START.lat_deg, lon_deg=START.lon_deg, alt_m=0.0,
                    current=1),
        MissionItem(1, Frame.GLOBAL, Command.NAV_TAKEOFF, param1=15, lat_deg=START.lat_deg, lon_deg=START.lon_deg,
                    alt_m=alt_m),
        MissionItem(2, Frame.GLOBAL, Command.NAV_WAYPOINT, lat_deg=GOAL.lat_deg, lon_deg=GOAL.lon_deg, alt_m=alt_m),
        MissionItem(3, Frame.GLOBAL, Command.NAV_LOITER_UNLIM, lat_deg=GOAL.lat_deg, lon_deg=GOAL.lon_deg, alt_m=alt_m),
    ]  # fmt: skip
    write_mission(items, path)
    return path


# ----------------------------------------------------------------------------- one band, chosen on purpose


def test_the_band_described_as_elevation_is_planned_over_judged_on_its_raw_pixels(tmp_path, daklak):
    # band 1 read as the heights (the old rule) put this mission hundreds of metres under the terrain
    dem = two_bands(tmp_path / "two.tif", daklak)
    plan = plan_mission([dem], START, GOAL, settings=QUICK)
    assert plan.feasible
    with rasterio.open(dem) as ds:  # the judge: band 2's own pixels, sampled by rasterio
        home = float(next(ds.sample([(START.lon_deg, START.lat_deg)], indexes=2))[0])
        pts = dense_points(plan.items, home)
        ground = np.array([v[0] for v in ds.sample(zip(pts[:, 1], pts[:, 0]), indexes=2)], float)
    assert float((pts[:, 2] - ground).min()) >= 50.0
    with open_dem(dem) as src:
        assert src.band == 2
        np.testing.assert_array_equal(src.read_metres(Window(0, 0, 427, 259)), daklak[0].astype(float))


def test_check_reads_the_elevation_band_and_dem_band_chooses_another(tmp_path, daklak):
    dem = two_bands(tmp_path / "two.tif", daklak)
    mission = low_mission(tmp_path / "low.waypoints")
    under = run("check", mission, "--dem", dem)
    assert under.exit_code == 1 and "FAIL" in under.output  # 200 m AMSL is under band 2's terrain
    # told to: the mask, 0-3 m. Its noise rises up to 3 m from one 30 m cell to the next, 10 % of
    # the distance: the take-off surface there needs a climb of 3 + 3 m in the first judged 30 m,
    # more than the default 80 % design climb (17.9 %, 5.4 m) gives and less than the full climb
    over = run("check", mission, "--dem", dem, "--dem-band", "1", "--climb-margin", "1")
    assert over.exit_code == 0 and "PASS" in over.output, over.output


@pytest.mark.parametrize(
    ("descriptions", "says"),
    [
        ((None, None), "none says it holds elevation"),
        (("quality mask", "height error"), "none says it holds elevation"),
        (("elevation", "DEM heights"), "2 bands say they hold elevation"),
    ],
)
def test_several_bands_without_one_elevation_band_are_refused_with_their_list(tmp_path, daklak, descriptions, says):
    dem = two_bands(tmp_path / "two.tif", daklak, descriptions)
    with pytest.raises(DEMError, match=says) as info:
        open_dem(dem)
    message = str(info.value)
    assert "--dem-band N" in message and "1 " in message and "2 " in message
    for text in descriptions:
        assert text is None or text in message
    line = one_error_line(run("check", low_mission(tmp_path / "m.waypoints"), "--dem", dem))
    assert says in line and "--dem-band N" in line


def test_dem_band_is_range_checked_against_the_file(tmp_path, daklak):
    dem = two_bands(tmp_path / "two.tif", daklak)
    with pytest.raises(DEMError, match=r"--dem-band 3: DEM .* has 2 bands .*give 1 to 2"):
        open_dem(dem, dem_band=3)
    mission = low_mission(tmp_path / "m.waypoints")
    assert "give 1 to 2" in one_error_line(run("check", mission, "--dem", dem, "--dem-band", "3"))
    assert "--dem-band" in one_error_line(run("check", mission, "--dem", dem, "--dem-band", "0"))
    for bad in (0, True, "2", 1.5, 70000):
        with pytest.raises(InputError, match="dem_band"):
            PlanSettings(dem_band=bad).validate()
    assert PlanSettings().updated(dem_band=2).dem_band == 2
    # a scenario's top-level dem_band, like its dem_crs, is a planner setting
    from mavplan.scenario import parse_scenario

    sc = parse_scenario("dem_band = 2\n", tmp_path / "s.toml", partial=True)
    assert PlanSettings.resolve(sc.settings, {}).dem_band == 2
    with pytest.raises(InputError, match="dem_band"):
        PlanSettings.resolve(parse_scenario('dem_band = "2"\n', tmp_path / "s.toml", partial=True).settings, {})


def test_scale_offset_units_and_nodata_are_the_chosen_band_s(tmp_path, daklak):
    # a VRT gives each band its own nodata, scale, offset and unit: band 1's must not be applied to band 2
    heights, profile = daklak
    stored = np.round((heights - 100.0) / 0.3048).astype(np.int16)  # band 2: (stored + 328.084) ft
    stored[100:103, 200:204] = -9999  # a small void
    for name, data in (("b1.tif", np.ones_like(heights)), ("b2.tif", stored)):
        with rasterio.open(tmp_path / name, "w", **profile) as dst:
            dst.write(data, 1)
    offset_ft = 100.0 / 0.3048
    band = """<VRTRasterBand dataType="Int16" band="{n}"><Description>{d}</Description><NoDataValue>{nd}</NoDataValue>
      <Offset>{off}</Offset><Scale>1</Scale><UnitType>{u}</UnitType>
      <SimpleSource><SourceFilename relativeToVRT="1">{f}</SourceFilename><SourceBand>1</SourceBand></SimpleSource>
      </VRTRasterBand>"""
    with rasterio.open(tmp_path / "b1.tif") as ds:
        t = ds.transform
        srs = ds.crs.to_wkt().replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")
    vrt = tmp_path / "bands.vrt"
    vrt.write_text(
        f'<VRTDataset rasterXSize="{heights.shape[1]}" rasterYSize="{heights.shape[0]}"><SRS>{srs}</SRS>'
        f"<GeoTransform>{t.c!r}, {t.a!r}, {t.b!r}, {t.f!r}, {t.d!r}, {t.e!r}</GeoTransform>"
        + band.format(n=1, d="quality flag", nd=0, off=0, u="m", f="b1.tif")
        + band.format(n=2, d="elevation", nd=-9999, off=offset_ft, u="ft", f="b2.tif")
        + "</VRTDataset>"
    )
    with rasterio.open(vrt) as ds:  # the expected heights, from the file's own numbers for band 2
        raw = ds.read(2, masked=True)
        want = ((raw.astype(float) * ds.scales[1] + ds.offsets[1]) * 0.3048).filled(np.nan)
    with open_dem(vrt) as src:
        assert (src.band, src.unit) == (2, "ft")
        got = src.read_metres(Window(0, 0, heights.shape[1], heights.shape[0]))
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    assert np.isnan(got).sum() == 12
    np.testing.assert_allclose(got, want, equal_nan=True)
    assert np.nanmax(np.abs(got - heights)) < 0.2  # within a stored foot of the true terrain


@pytest.mark.parametrize(
    ("text", "elevation"),
    [("elevation", True), ("Height above mean sea level", True), ("HeightAboveSeaLevel", True), ("DTM", True),
     ("surface_altitude", True), ("quality mask", False), ("elevation error", False), ("geoid height", False),
     ("", False), ("band 1", False), ("nDSM", False), ("building height", False), ("tree height", False),
     ("height above nearest drainage", False), ("Height above ground", False), ("normalized DSM", False)],
)  # fmt: skip
def test_says_elevation(text, elevation):
    assert says_elevation(text) is elevation


def test_complex_bands_are_refused_also_through_a_vrt(tmp_path, daklak):
    heights, profile = daklak
    cfloat = tmp_path / "c.tif"
    with rasterio.open(cfloat, "w", **{**profile, "dtype": "complex64"}) as dst:
        dst.write(heights.astype(np.complex64), 1)
    vrt = tmp_path / "cint.vrt"  # a complex VRT band over any source
    vrt.write_text(VRT.format(band=SIMPLE.format(src="c.tif", rel=1).replace('"Int16"', '"CInt16"')))
    for path, dtype in ((cfloat, "complex64"), (vrt, "complex_int16")):
        with pytest.raises(DEMError, match=f"band 1 holds complex numbers \\({dtype}\\)"):
            open_dem(path)
        assert "complex" in one_error_line(run("check", low_mission(tmp_path / "m.waypoints"), "--dem", path))


# ----------------------------------------------------------------------------- every file stat'ed first

VRT = """<VRTDataset rasterXSize="20" rasterYSize="20"><SRS>EPSG:4326</SRS>
<GeoTransform>108, 0.000277, 0, 13.27, 0, -0.000277</GeoTransform>{band}</VRTDataset>"""
SIMPLE = """<VRTRasterBand dataType="Int16" band="1"><SimpleSource>
<SourceFilename relativeToVRT="{rel}">{src}</SourceFilename><SourceBand>1</SourceBand></SimpleSource></VRTRasterBand>"""
RAW = """<VRTRasterBand dataType="Int16" band="1" subClass="VRTRawRasterBand">
<SourceFilename relativetoVRT="0">{src}</SourceFilename><ImageOffset>0</ImageOffset><PixelOffset>2</PixelOffset>
<LineOffset>40</LineOffset></VRTRasterBand>"""


def vrt_over(path: Path, src: str, raw: bool = False, rel: int = 0) -> Path:
    path.write_text(VRT.format(band=(RAW if raw else SIMPLE).format(src=src, rel=rel)))
    return path


def small_tif(path: Path, value: int = 300) -> Path:
    from rasterio.transform import from_origin

    profile = dict(driver="GTiff", width=20, height=20, count=1, dtype="int16", crs="EPSG:4326",
                   transform=from_origin(108, 13.27, 0.000277, 0.000277))  # fmt: skip
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.full((20, 20), value, np.int16), 1)
    return path


def within(seconds: float, f):
    """``f()``, failing the test if it blocks (on a FIFO, as GDAL did) for more than ``seconds``.

    A thread cannot guard it (GDAL blocks holding the GIL): SIGALRM, repeated, interrupts the
    blocked open or read (EINTR) until the handler's exception gets through.
    """

    def expired(signum, frame):
        raise TimeoutError(f"blocked for more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds, 0.2)
    try:
        return f()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def read_all(path):
    with open_dem(path) as src:
        return src.read_metres(Window(0, 0, 20, 20))


def test_vrt_sources_that_are_devices_or_fifos_are_refused_before_gdal_reads(tmp_path):
    fifo = tmp_path / "tile.tif"
    os.mkfifo(fifo)
    nested_fifo = vrt_over(tmp_path / "outer.vrt", "inner.vrt", rel=1)
    vrt_over(tmp_path / "inner.vrt", str(fifo))
    cases = [
        (vrt_over(tmp_path / "zero.vrt", "/dev/zero", raw=True), "/dev/zero is not a regular file"),
        (vrt_over(tmp_path / "fifo.vrt", "tile.tif", rel=1), f"{fifo} is not a regular file"),
        (vrt_over(tmp_path / "rawfifo.vrt", str(fifo), raw=True), f"{fifo} is not a regular file"),
        (nested_fifo, f"{fifo} is not a regular file"),
        (vrt_over(tmp_path / "stdin.vrt", "/vsistdin/"), "virtual file system is not read"),
    ]
    mission = low_mission(tmp_path / "m.waypoints")
    for vrt, message in cases:
        with pytest.raises(DEMError, match=re.escape(message)):
            within(5, lambda vrt=vrt: read_all(vrt))
        assert message in within(5, lambda vrt=vrt: one_error_line(run("check", mission, "--dem", vrt)))


def test_a_fifo_sidecar_or_archive_is_refused_before_gdal_opens_it(tmp_path):
    tif = small_tif(tmp_path / "dem.tif")
    os.mkfifo(tmp_path / "dem.tif.aux.xml")  # GDAL reads a PAM sidecar when it opens the tile
    with pytest.raises(DEMError, match=r"dem\.tif\.aux\.xml is not a regular file"):
        within(5, lambda: open_dem(tif).ds.close())
    os.mkfifo(tmp_path / "fifo.zip")
    with pytest.raises(DEMError, match=r"fifo\.zip is not a regular file"):
        within(5, lambda: open_dem(f"/vsizip/{tmp_path}/fifo.zip/dem.tif"))


def test_a_vrt_with_a_missing_source_names_it(tmp_path):
    # GDAL opens it and then says only "Read failed. See previous exception for details."
    vrt = vrt_over(tmp_path / "mosaic.vrt", "tiles/n13e108.tif", rel=1)
    missing = str(tmp_path / "tiles" / "n13e108.tif")
    with pytest.raises(DEMError, match=re.escape(f"not found: {missing}")):
        read_all(vrt)
    line = one_error_line(run("check", low_mission(tmp_path / "m.waypoints"), "--dem", vrt))
    assert "source of VRT mosaic.vrt" in line and missing in line


def test_plan_refuses_each_bad_dem_in_one_line_and_writes_nothing(tmp_path, daklak):
    os.mkfifo(tmp_path / "fifo.tif")
    complex_tif = tmp_path / "c.tif"
    with rasterio.open(complex_tif, "w", **{**daklak[1], "dtype": "complex64"}) as dst:
        dst.write(daklak[0].astype(np.complex64), 1)
    cases = [
        ([vrt_over(tmp_path / "fifo.vrt", "fifo.tif", rel=1)], "is not a regular file"),
        ([vrt_over(tmp_path / "zero.vrt", "/dev/zero", raw=True)], "/dev/zero is not a regular file"),
        ([vrt_over(tmp_path / "gone.vrt", "gone.tif", rel=1)], f"not found: {tmp_path / 'gone.tif'}"),
        ([complex_tif], "complex numbers"),
        ([two_bands(tmp_path / "none.tif", daklak, (None, None))], "--dem-band N"),
        ([two_bands(tmp_path / "two.tif", daklak), "--dem-band", "3"], "give 1 to 2"),
    ]
    out = tmp_path / "m.waypoints"
    for dem, message in cases:
        args = ["plan", "--dem", *dem, "--start", "13.21,108.005", "--goal", "13.262,108.105", "--out", out]
        assert message in within(5, lambda args=args: one_error_line(run(*args)))
        assert not out.exists()


ANY_SIMPLE = """<VRTRasterBand dataType="Int16" band="{n}"><SimpleSource><{tag} relativeToVRT="{rel}">{src}</{tag}>
<SourceBand>1</SourceBand></SimpleSource></VRTRasterBand>"""
ANY_RAW = """<VRTRasterBand dataType="Int16" band="{n}" subClass="VRTRawRasterBand">
<{tag} relativetoVRT="{rel}">{src}</{tag}><ImageOffset>0</ImageOffset><PixelOffset>2</PixelOffset>
<LineOffset>40</LineOffset></VRTRasterBand>"""
SOURCES = st.one_of(
    st.sampled_from(["/dev/zero", "/dev/null", "fifo", "tile.tif", "missing.tif", "self.vrt", "inner.vrt",
                     "../tile.tif", "/vsistdin/", "/vsizip/fifo.zip/x.tif", "/vsimem/none.tif", "vrt://tile.tif?bands=1",
                     "vrt://fifo", "", " ", "tiles/", "\n tile.tif", "tile.tif ", "tile.tif\n"]),
    st.text(max_size=30),
)  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["SourceFilename", "sourcefilename", "SOURCEFILENAME", "SourceDataset"]),
            st.sampled_from(["0", "1", "true", "", " 1 ", "2"]),
            SOURCES,
            st.booleans(),
        ),
        min_size=1,
        max_size=3,
    ),
    st.text(max_size=12),
)
def test_any_vrt_is_read_or_refused_in_one_line_never_blocking(tmp_path_factory, sources, garbage):
    folder = tmp_path_factory.mktemp("vrt")
    small_tif(folder / "tile.tif")
    os.mkfifo(folder / "fifo")
    os.mkfifo(folder / "fifo.zip")
    vrt_over(folder / "inner.vrt", "fifo", rel=1)
    bands = "".join(
        (ANY_RAW if raw else ANY_SIMPLE).format(n=n, tag=tag, rel=rel, src=escape(src))
        for n, (tag, rel, src, raw) in enumerate(sources, 1)
    )
    (folder / "self.vrt").write_text(VRT.format(band=bands.replace("<VRTRasterBand", garbage + "<VRTRasterBand", 1)))
    try:
        files = within(5, lambda: source_files(folder / "self.vrt"))
    except DEMError as exc:
        assert "\n" not in str(exc)
        return
    assert all(stat.S_ISREG(os.stat(f).st_mode) for f in files)  # read: then only regular files


def test_a_vrt_that_is_its_own_source_is_refused(tmp_path):
    a = vrt_over(tmp_path / "a.vrt", "b.vrt", rel=1)
    vrt_over(tmp_path / "b.vrt", "a.vrt", rel=1)
    with pytest.raises(DEMError, match="cannot be its own source"):
        open_dem(a)


def test_source_files_lists_what_gdal_reads(tmp_path):
    tif = small_tif(tmp_path / "tile.tif")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an external overview (as gdaladdo -ro writes it) has no georeference
        with rasterio.open(tmp_path / "tile.tif.ovr", "w", driver="GTiff", width=10, height=10, count=1,
                           dtype="int16") as ovr:  # fmt: skip
            ovr.write(np.full((10, 10), 300, np.int16), 1)
    (tmp_path / "tile.tif.aux.xml").write_text(
        '<PAMDataset><PAMRasterBand band="1"><Offset>10</Offset><Scale>1</Scale></PAMRasterBand></PAMDataset>'
    )
    (tmp_path / "tile.tfw").write_text("0.000277\n0\n0\n-0.000277\n108\n13.27\n")
    (tmp_path / "unrelated.tif.aux.xml").write_text("<PAMDataset/>")
    inner = vrt_over(tmp_path / "inner.vrt", "tile.tif", rel=1)
    (tmp_path / "sub").mkdir()
    outer = vrt_over(tmp_path / "sub" / "outer.vrt", str(inner))
    want_tile = [str(tif), *(str(tmp_path / n) for n in ("tile.tif.aux.xml", "tile.tif.ovr", "tile.tfw"))]
    assert sorted(source_files(tif)) == sorted(want_tile)
    with rasterio.open(tif) as ds:  # GDAL's own list is a part of it
        assert {os.path.abspath(f) for f in ds.files} <= set(want_tile)
    assert sorted(source_files(outer)) == sorted([str(outer), str(inner), *want_tile])
    with open_dem(outer) as src:
        assert sorted(src.files) == sorted(source_files(outer))
    archive = tmp_path / "dem.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.write(tif, "tile.tif")
    assert source_files(f"/vsizip/{archive}/tile.tif") == [str(archive)]
    assert source_files(f"/vsizip/{{{archive}}}/tile.tif") == [str(archive)]


# ----------------------------------------------------------------------------- /vsizip//abs on the command line


def test_an_absolute_vsizip_path_passes_the_command_line(tmp_path, dems):
    archive = tmp_path / "dem.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.write(dems / "daklak.tif", "daklak.tif")
    path = f"/vsizip/{archive}/daklak.tif"  # /vsizip//tmp/...: a Path() made it /vsizip/tmp/...
    assert path.startswith("/vsizip//")
    r = run("check", low_mission(tmp_path / "m.waypoints"), "--dem", path)
    assert r.exit_code == 1 and "FAIL" in r.output, r.stderr  # read, and 200 m is under Daklak
    out = tmp_path / "plan.waypoints"
    r = run("plan", "--dem", path, "--start", "13.21,108.005", "--goal", "13.262,108.105", "--out", out,
            "--swarm-size", "20", "--iterations", "20", "--waypoints", "3", "--quiet")  # fmt: skip
    assert r.exit_code == 0, r.stderr
    local = plan_mission([dems / "daklak.tif"], START, GOAL, settings=QUICK)
    assert out.read_text() == mission_text(local.items, "wpl")
    routes = tmp_path / "routes.csv"
    routes.write_text(
        "id,start_lat,start_lon,goal_lat,goal_lon,swarm_size,iterations\nr1,13.21,108.005,13.262,108.105,20,20\n"
    )
    r = run(
        "batch", routes, "--dem", path, "--dem-band", "1", "--out-dir", tmp_path / "fleet", "--jobs", "1", "--quiet"
    )
    assert r.exit_code == 0 and (tmp_path / "fleet" / "r1.waypoints").exists(), r.stderr


def test_every_command_with_dem_crs_takes_dem_band():
    commands = {name: {p.name for p in cmd.params} for name, cmd in main.commands.items()}
    with_crs = [name for name, params in commands.items() if "dem_crs" in params]
    assert {"plan", "check", "convert", "plot", "upload"} <= set(with_crs)
    for name in [*with_crs, "batch"]:
        assert "dem_band" in commands[name], name


# ----------------------------------------------------------------------------- remote reads are bounded


class _Silent:
    """A TCP server on 127.0.0.1 that accepts every connection and never answers."""

    def __init__(self):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.accepted: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted.append(conn)

    def close(self):
        self.sock.close()
        for conn in self.accepted:
            conn.close()


@pytest.fixture
def silent_server():
    server = _Silent()
    yield server
    server.close()


def test_a_server_that_never_answers_ends_the_read_within_the_stated_bound(monkeypatch, silent_server, tmp_path):
    # GDAL's 30 s retry delay made one retry 30 s and two 100 s, its folder listing one timeout more
    monkeypatch.setenv("GDAL_HTTP_TIMEOUT", "0.5")
    monkeypatch.setenv("GDAL_HTTP_MAX_RETRY", "1")  # the user's settings win; the retry delay is ours (1 s)
    bound = remote_request_bound_s()
    assert bound == pytest.approx(2 * 0.5 + 1.0)
    url = f"/vsicurl/http://127.0.0.1:{silent_server.port}/dem.tif"
    t0 = time.monotonic()
    with pytest.raises(DEMError, match="timed out"):
        open_dem(url)
    elapsed = time.monotonic() - t0
    assert bound - 0.1 <= elapsed <= bound + 1.0, elapsed
    assert len(silent_server.accepted) == 2  # the request and its one retry: nothing more
    monkeypatch.setenv("GDAL_HTTP_RETRY_DELAY", "0.1")
    t0 = time.monotonic()
    line = one_error_line(run("check", low_mission(tmp_path / "m.waypoints"), "--dem", url + "?again"))
    assert "timed out" in line and time.monotonic() - t0 <= remote_request_bound_s() + 1.5


#: an HTTP server with byte ranges (what GDAL's /vsicurl/ needs) over one file, ``/dem.tif``,
#: that stops answering after ``answer`` requests; it runs in its own process, because GDAL
#: holds the GIL in some of its requests (a server thread of ours would never answer them)
RANGE_SERVER = r"""
import http.server, re, sys, time
data, answer, count = open(sys.argv[1], "rb").read(), int(sys.argv[2]), [0]

class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def reply(self, body):
        count[0] += 1
        if count[0] > answer:
            time.sleep(3600)
        if self.path != "/dem.tif":
            self.send_response(404)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        part, ranged = data, re.match(r"bytes=(\d+)-(\d*)", self.headers.get("Range", ""))
        if ranged:
            a = int(ranged[1])
            b = min(int(ranged[2]) if ranged[2] else len(data) - 1, len(data) - 1)
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {a}-{b}/{len(data)}")
            part = data[a : b + 1]
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(part)))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        if body:
            self.wfile.write(part)

    def do_GET(self):
        self.reply(True)

    def do_HEAD(self):
        self.reply(False)

server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
server.daemon_threads = True
print(server.server_address[1], flush=True)
server.serve_forever()
"""


@pytest.fixture
def serve():
    servers = []

    def start(path: Path, answer: int = 10**9) -> str:
        proc = subprocess.Popen([sys.executable, "-c", RANGE_SERVER, str(path), str(answer)], stdout=subprocess.PIPE,
                                text=True)  # fmt: skip
        servers.append(proc)
        port = int(proc.stdout.readline())
        return f"/vsicurl/http://127.0.0.1:{port}/dem.tif"

    yield start
    for proc in servers:
        proc.kill()
        proc.wait()


def test_a_remote_dem_plans_the_mission_of_the_local_file(dems, serve):
    url = serve(dems / "daklak.tif")
    remote = plan_mission([url], START, GOAL, settings=QUICK)
    local = plan_mission([dems / "daklak.tif"], START, GOAL, settings=QUICK)
    assert remote.feasible and mission_text(remote.items, "wpl") == mission_text(local.items, "wpl")
    assert source_files(url) == []  # nothing local: a remote DEM is keyed otherwise


def test_a_server_that_stops_answering_mid_read_ends_it_within_the_stated_bound(monkeypatch, dems, serve):
    monkeypatch.setenv("GDAL_HTTP_TIMEOUT", "0.5")
    monkeypatch.setenv("GDAL_HTTP_MAX_RETRY", "1")
    monkeypatch.setenv("GDAL_HTTP_RETRY_DELAY", "0.1")
    url = serve(dems / "daklak.tif", answer=2)  # its size and header, then silence
    with open_dem(url) as src:
        t0 = time.monotonic()
        with pytest.raises(DEMError, match="cannot read DEM"):
            src.read_metres(Window(0, 0, 427, 259))
    assert time.monotonic() - t0 <= READ_ATTEMPTS * remote_request_bound_s() + 1.0


def test_a_vrt_inside_an_archive_is_refused_before_gdal_opens_it(tmp_path):
    """A warped VRT inside a zip whose source is a FIFO hung the open (GDAL opens that source while
    opening the VRT, and our parse cannot see inside the archive): such VRTs are refused in one line."""
    import zipfile

    from mavplan.dem import open_dem

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    vrt = (f'<VRTDataset rasterXSize="10" rasterYSize="10"><VRTRasterBand dataType="Int16" band="1"><SimpleSource>'
           f"<SourceFilename>{fifo}</SourceFilename></SimpleSource></VRTRasterBand></VRTDataset>")  # fmt: skip
    with zipfile.ZipFile(tmp_path / "a.zip", "w") as z:
        z.writestr("a.vrt", vrt)
    with pytest.raises(DEMError, match="VRT inside an archive"):
        open_dem(f"/vsizip/{tmp_path}/a.zip/a.vrt")
