"""``mavplan batch`` fails safe (issue 20): a rerun never trusts a record that no longer
describes the truth, the batch never touches a file it did not write, a failed write is never
exit 0, and hostile records, zones files and routes files are one line, never a hang.

Each resume case of the issue is rebuilt on a crop of the real Daklak DEM: the first run plans
the route, the DEM (or the mission, or the record) is changed the way the issue changed it, and
the rerun must plan it again. The mission it then writes is judged against the raw pixels of the
DEM as it now reads (``tests/raw_pixels.py``, rasterio and pyproj only), written out as a plain
GeoTIFF by numpy, independently of mavplan.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import warnings
import zipfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rasterio.errors import NotGeoreferencedWarning
from rasterio.io import MemoryFile
from rasterio.transform import Affine
from rasterio.windows import Window

from mavplan import provenance
from mavplan.batch import RECORDS, BadRoute, Route, read_routes, run_batch
from mavplan.errors import InputError
from mavplan.formats import read_wpl, write_mission
from mavplan.planner import PlanSettings

from .conftest import DEMS, invoke
from .raw_pixels import raw_pixel_margins
from .test_batch import HEADER

#: a small budget: the grid search's seed does the work, the swarm only polishes it
BUDGET = "swarm_size,iterations"
ROUTE = "r1,13.215,108.02,13.24,108.05,10,5"
#: a route whose goal is shut in by the eight zones of missions/routes/goal_ringed.toml: no path
BOXED = "boxed,13.215,108.02,13.24,108.08,10,5,ringed.geojson"
RAISE_M = 300
CLEARANCE_M = 50.0


@lru_cache(maxsize=1)
def _crop() -> tuple[np.ndarray, dict]:
    """Daklak's pixels over 360 x 220 of its cells (10 x 7 km), and a plain GeoTIFF profile for them."""
    with rasterio.open(DEMS / "daklak.tif") as src:
        w = Window(40, 20, 360, 220)
        profile = dict(driver="GTiff", width=w.width, height=w.height, count=1, dtype="int16", crs=src.crs,
                       transform=src.window_transform(w))  # fmt: skip
        return src.read(1, window=w), profile


def dem_bytes(add_m: int = 0, transform: Affine | None = None, georeferenced: bool = True) -> bytes:
    """The crop as an uncompressed GeoTIFF (so that a change of heights keeps its size)."""
    heights, profile = _crop()
    profile = dict(profile, transform=transform or profile["transform"])
    if not georeferenced:
        profile.pop("transform")
    with MemoryFile() as mem, warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)  # (wanted: the world file places it)
        with mem.open(**profile) as dst:
            dst.write((heights + add_m).astype(np.int16), 1)
        return mem.read()


def write_dem(path: Path, add_m: int = 0, transform: Affine | None = None, georeferenced: bool = True) -> Path:
    path.write_bytes(dem_bytes(add_m, transform, georeferenced))
    return path


def write_routes(folder: Path, *rows: str, name: str = "routes.csv") -> Path:
    zones = any(r.count(",") > 6 for r in rows)
    if zones:
        rows = tuple(r if r.count(",") > 6 else r + "," for r in rows)
    path = folder / name
    path.write_text("\n".join([f"{HEADER},{BUDGET}" + (",zones" if zones else ""), *rows]) + "\n")
    if any("ringed.geojson" in r for r in rows):
        from mavplan.scenario import load_scenario
        from mavplan.zones import zones_to_geojson

        ringed = load_scenario(Path(__file__).parents[1] / "missions" / "routes" / "goal_ringed.toml")
        (folder / "ringed.geojson").write_text(json.dumps(zones_to_geojson(ringed.zones)))
    return path


def batch(routes, dems, out, **kw):
    return run_batch(routes, [str(d) for d in dems], out, workers=1, **kw)


def lowest_m(mission: Path | list, reference: Path) -> float:
    """The mission's lowest height above the raw pixels of ``reference`` (a plain GeoTIFF)."""
    items = read_wpl(mission) if isinstance(mission, Path) else mission
    return raw_pixel_margins(items, reference)[0]


def replanned_and_safe(report, mission: Path, reference: Path, old_items) -> None:
    """The rerun planned the route again (not "unchanged"), and its mission is safe over the DEM
    as it now reads, where the old one was not."""
    (r,) = report.results
    assert report.skipped == 0 and report.planned == 1 and r.status == "ok", (report, r.reason)
    assert lowest_m(old_items, reference) < CLEARANCE_M - 1  # (the change matters: the old mission is unsafe)
    assert lowest_m(mission, reference) >= CLEARANCE_M - 1e-6


def first_run(tmp_path, dem_path: str | Path):
    routes = write_routes(tmp_path, ROUTE)
    out = tmp_path / "out"
    first = batch(routes, [dem_path], out)
    assert first.counts() == {"ok": 1}, first.results[0].reason
    again = batch(routes, [dem_path], out)  # unchanged: nothing planned
    assert again.planned == 0 and again.skipped == 1
    return routes, out, read_wpl(out / "r1.waypoints")


# ----------------------------------------------------------------------------- the 8 resume cases


def test_a_dem_rewritten_with_the_same_size_and_mtime_is_replanned(tmp_path, monkeypatch):
    """Its bytes change in place (same inode, same size, mtime put back): only ctime tells.
    The digest cache is allowed to hold the first digest (RACY_S 0), so it is ctime that catches it."""
    monkeypatch.setattr(provenance, "RACY_S", 0.0)
    dem = write_dem(tmp_path / "dem.tif")
    routes, out, old = first_run(tmp_path, dem)
    cache = out / RECORDS / ".digests.json"
    cached = cache.exists() and str(dem) in json.loads(cache.read_text())["files"]
    before = os.stat(dem)
    time.sleep(0.05)  # (past the file system clock's tick)
    with open(dem, "r+b") as f:
        f.write(dem_bytes(RAISE_M))
    os.utime(dem, ns=(before.st_atime_ns, before.st_mtime_ns))
    after = os.stat(dem)
    assert (after.st_size, after.st_mtime_ns, after.st_ino) == (before.st_size, before.st_mtime_ns, before.st_ino)
    report = batch(routes, [dem], out)
    replanned_and_safe(report, out / "r1.waypoints", write_dem(tmp_path / "ref.tif", RAISE_M), old)
    assert cached  # (the digest cache held the old bytes' digest: its stamp, not a re-read, caught the change)


def test_an_aux_xml_sidecar_adding_an_offset_is_replanned(tmp_path):
    dem = write_dem(tmp_path / "dem.tif")
    routes, out, old = first_run(tmp_path, dem)
    (tmp_path / "dem.tif.aux.xml").write_text(
        f'<PAMDataset><PAMRasterBand band="1"><Offset>{RAISE_M}</Offset><Scale>1</Scale></PAMRasterBand></PAMDataset>'
    )
    with rasterio.open(dem) as ds:
        assert ds.offsets[0] == RAISE_M  # GDAL applies it
    report = batch(routes, [dem], out)
    replanned_and_safe(report, out / "r1.waypoints", write_dem(tmp_path / "ref.tif", RAISE_M), old)


def _world_file(t: Affine) -> str:
    # a world file gives the centre of the top-left pixel
    return "\n".join(f"{v:.12f}" for v in (t.a, t.d, t.b, t.e, t.c + t.a / 2, t.f + t.e / 2)) + "\n"


def test_a_world_file_moved_is_replanned(tmp_path):
    """A GeoTIFF without its own georeference, placed by its .tfw; the .tfw then moves it 500 m."""
    t = _crop()[1]["transform"]
    dem = write_dem(tmp_path / "dem.tif", georeferenced=False)
    (tmp_path / "dem.tfw").write_text(_world_file(t))
    with rasterio.open(dem) as ds:
        assert ds.transform.almost_equals(t)
    routes, out, old = first_run(tmp_path, dem)
    moved = Affine(t.a, t.b, t.c + 0.005, t.d, t.e, t.f + 0.005)
    (tmp_path / "dem.tfw").write_text(_world_file(moved))
    report = batch(routes, [dem], out)
    replanned_and_safe(report, out / "r1.waypoints", write_dem(tmp_path / "ref.tif", transform=moved), old)


def test_a_vrt_whose_source_tile_changed_is_replanned(tmp_path):
    heights, profile = _crop()
    tile = write_dem(tmp_path / "tile.tif")
    t = profile["transform"]
    vrt = tmp_path / "mosaic.vrt"
    vrt.write_text(
        f'<VRTDataset rasterXSize="{profile["width"]}" rasterYSize="{profile["height"]}">'
        f"<SRS>{profile['crs'].to_wkt()}</SRS><GeoTransform>{t.c}, {t.a}, {t.b}, {t.f}, {t.d}, {t.e}</GeoTransform>"
        '<VRTRasterBand dataType="Int16" band="1"><SimpleSource>'
        '<SourceFilename relativeToVRT="1">tile.tif</SourceFilename><SourceBand>1</SourceBand>'
        "</SimpleSource></VRTRasterBand></VRTDataset>"
    )
    routes, out, old = first_run(tmp_path, vrt)
    write_dem(tile, RAISE_M)  # the VRT itself is untouched
    report = batch(routes, [vrt], out)
    replanned_and_safe(report, out / "r1.waypoints", tile, old)


def test_a_vsizip_archive_replaced_is_replanned(tmp_path):
    archive = tmp_path / "dem.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("d/dem.tif", dem_bytes())
    path = f"/vsizip/{archive}/d/dem.tif"
    routes, out, old = first_run(tmp_path, path)
    with zipfile.ZipFile(tmp_path / "new.zip", "w") as z:
        z.writestr("d/dem.tif", dem_bytes(RAISE_M))
    os.replace(tmp_path / "new.zip", archive)
    report = batch(routes, [path], out)
    replanned_and_safe(report, out / "r1.waypoints", write_dem(tmp_path / "ref.tif", RAISE_M), old)


#: a static file server with Range requests (GDAL's /vsicurl/ reads by ranges), run in its own
#: process: GDAL holds the GIL while it waits on the network, so a server thread here would starve.
#: It serves argv[1] as /dem.tif, with an ETag and Last-Modified from its stat unless argv[2] is
#: "bare", and ends itself after 120 s whatever happens.
SERVER = r"""
import email.utils, http.server, os, re, sys, threading
path, bare = sys.argv[1], sys.argv[2] == "bare"
threading.Timer(120, os._exit, (0,)).start()
class Handler(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass
    def reply(self, body):
        if self.path != "/dem.tif":
            self.send_error(404)
            return
        data, st = open(path, "rb").read(), os.stat(path)
        m = re.fullmatch(r"bytes=(\d+)-(\d*)", self.headers.get("Range") or "")
        lo, hi = (int(m[1]), min(int(m[2] or len(data) - 1), len(data) - 1)) if m else (0, len(data) - 1)
        self.send_response(206 if m else 200)
        self.send_header("Content-Length", str(hi - lo + 1))
        self.send_header("Accept-Ranges", "bytes")
        if m:
            self.send_header("Content-Range", f"bytes {lo}-{hi}/{len(data)}")
        if not bare:
            self.send_header("ETag", f'"{st.st_mtime_ns:x}-{st.st_size:x}"')
            self.send_header("Last-Modified", email.utils.formatdate(st.st_mtime, usegmt=True))
        self.end_headers()
        if body:
            self.wfile.write(data[lo : hi + 1])
    def do_HEAD(self):
        self.reply(False)
    def do_GET(self):
        self.reply(True)
server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
print(server.server_address[1], flush=True)
server.serve_forever()
"""


@contextmanager
def served(path: Path, mode: str = "etag"):
    """``/vsicurl/http://127.0.0.1:PORT/dem.tif`` serving ``path`` as it is on disk at each request."""
    proc = subprocess.Popen([sys.executable, "-c", SERVER, str(path), mode], stdout=subprocess.PIPE, text=True)
    try:
        port = int(proc.stdout.readline())
        yield f"/vsicurl/http://127.0.0.1:{port}/dem.tif"
    finally:
        proc.kill()
        proc.wait(timeout=10)


def test_a_vsicurl_dem_updated_on_the_server_is_replanned(tmp_path):
    """The server's ETag and Last-Modified change with the file. The rerun plans in this same
    process, which read the old bytes through GDAL's /vsicurl/ cache: it must read the new ones."""
    served_file = write_dem(tmp_path / "served.tif")
    with served(served_file) as url:
        routes, out, old = first_run(tmp_path, url)
        time.sleep(0.01)
        write_dem(tmp_path / "new.tif", RAISE_M)
        os.replace(tmp_path / "new.tif", served_file)
        report = batch(routes, [url], out)
    replanned_and_safe(report, out / "r1.waypoints", served_file, old)


def test_a_vsicurl_dem_that_cannot_be_verified_has_its_kept_mission_rechecked(tmp_path):
    """A server that gives neither ETag nor Last-Modified: the key cannot be verified, so the
    kept mission is checked against the DEM as it reads now. Unchanged, it passes (re-checked,
    not planned); after the terrain rose under it, it fails and the route is planned again."""
    served_file = write_dem(tmp_path / "served.tif")
    with served(served_file, "bare") as url:
        routes, out = write_routes(tmp_path, ROUTE), tmp_path / "out"
        assert batch(routes, [url], out).counts() == {"ok": 1}
        old = read_wpl(out / "r1.waypoints")
        again = batch(routes, [url], out)
        assert (again.planned, again.skipped, getattr(again, "rechecked", 0)) == (0, 0, 1) and again.all_written
        write_dem(tmp_path / "new.tif", RAISE_M)
        os.replace(tmp_path / "new.tif", served_file)
        report = batch(routes, [url], out)
    assert report.rechecked == 0
    replanned_and_safe(report, out / "r1.waypoints", served_file, old)


def test_a_mission_replaced_by_hand_is_never_reported_ok_nor_overwritten(tmp_path):
    """A mission edited by hand while its record stayed (it was reported "ok", 250 m under the terrain):
    it is the user's file now, so the route is an error and the file is left as it is; moved away,
    the route is planned again."""
    dem = write_dem(tmp_path / "dem.tif")
    routes, out, good = first_run(tmp_path, dem)
    lowered = [dataclasses.replace(it, alt_m=it.alt_m - RAISE_M) if k else it for k, it in enumerate(good)]
    write_mission(lowered, out / "r1.waypoints")  # its record stays as it was
    edited = (out / "r1.waypoints").read_bytes()
    report = batch(routes, [dem], out)
    (r1,) = report.results
    assert r1.status == "error" and "changed since the batch wrote it" in r1.reason and not report.all_written
    assert (out / "r1.waypoints").read_bytes() == edited
    (out / "r1.waypoints").rename(tmp_path / "mine.waypoints")
    report = batch(routes, [dem], out)
    assert report.all_written and report.planned == 1
    assert read_wpl(out / "r1.waypoints") == good  # (the same inputs, the same mission)


def test_a_forged_record_marking_a_no_path_route_ok_is_not_trusted(tmp_path):
    dem = write_dem(tmp_path / "dem.tif")
    routes = write_routes(tmp_path, ROUTE, BOXED)
    out = tmp_path / "out"
    assert batch(routes, [dem], out).counts() == {"ok": 1, "no path": 1}
    record = out / RECORDS / "boxed.json"
    forged = json.loads(record.read_text())
    ok = json.loads((out / RECORDS / "r1.json").read_text())
    forged.update(status="ok", reason="")
    if "mission_sha256" in ok:  # (even with the hash of a mission that is there: r1's, copied below)
        forged["mission_sha256"] = ok["mission_sha256"]
    record.write_text(json.dumps(forged))
    shutil.copy(out / "r1.waypoints", out / "boxed.waypoints")
    report = batch(routes, [dem], out)
    r1, boxed = report.results
    assert r1.status == "ok" and boxed.status != "ok"
    assert "did not write it" in boxed.reason  # the copied mission is not the batch's: left alone, not flown
    assert (out / "boxed.waypoints").read_bytes() == (out / "r1.waypoints").read_bytes()
    (out / "boxed.waypoints").unlink()
    forged["status"] = "ok"  # no mission at all now
    record.write_text(json.dumps(forged))
    again = batch(routes, [dem], out)
    assert [r.status for r in again.results] == ["ok", "no path"] and again.planned == 1
    # the seal covers the whole record: any field edited, and the route is planned again
    record = out / RECORDS / "r1.json"
    d = json.loads(record.read_text())
    d["min_clearance_m"] = 500.0
    record.write_text(json.dumps(d))
    assert batch(routes, [dem], out).planned == 1


# ----------------------------------------------------------------------------- records that are not files


@contextmanager
def deadline(seconds: int):
    """Fail, instead of hanging the suite, if the block takes longer than ``seconds``."""

    def expired(signum, frame):
        raise AssertionError(f"took more than {seconds} s: a blocking read")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_a_symlinked_record_or_mission_never_has_its_target_written(tmp_path):
    dem = write_dem(tmp_path / "dem.tif")
    routes, out, _ = first_run(tmp_path, dem)
    precious = tmp_path / "precious.txt"
    precious.write_text("the user's own file\n")
    record, mission = out / RECORDS / "r1.json", out / "r1.waypoints"
    record.unlink()
    record.symlink_to(precious)
    report = batch(routes, [dem], out)
    assert report.planned == 1 and report.all_written  # a link is no record: planned again
    assert precious.read_text() == "the user's own file\n"
    assert not record.is_symlink() and json.loads(record.read_text())["status"] == "ok"
    mission.unlink()
    mission.symlink_to(precious)  # in the place of a mission the batch wrote: the link is replaced
    report = batch(routes, [dem], out)
    assert report.planned == 1 and report.all_written
    assert precious.read_text() == "the user's own file\n" and not mission.is_symlink()


def test_a_records_folder_that_is_a_file_is_one_line_and_exit_2_and_a_link_is_replaced(tmp_path):
    dem = write_dem(tmp_path / "dem.tif")
    routes = write_routes(tmp_path, ROUTE)
    out = tmp_path / "a"
    out.mkdir()
    (out / RECORDS).write_text("not a folder")
    r = invoke("batch", routes, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1, r.output
    assert "exists and is not a folder" in r.stderr and "Traceback" not in r.output
    assert sorted(p.name for p in out.iterdir()) == [RECORDS] and (out / RECORDS).read_text() == "not a folder"
    elsewhere, out = tmp_path / "elsewhere", tmp_path / "b"
    elsewhere.mkdir()
    (elsewhere / "r1.json").write_text("a user's file\n")
    out.mkdir()
    (out / RECORDS).symlink_to(elsewhere)
    r = invoke("batch", routes, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 0 and "was a symbolic link" in r.stderr, r.output
    assert not (out / RECORDS).is_symlink() and (out / RECORDS / "r1.json").is_file()
    assert [p.name for p in elsewhere.iterdir()] == ["r1.json"]
    assert (elsewhere / "r1.json").read_text() == "a user's file\n"


def test_a_record_that_is_a_fifo_a_device_or_huge_is_replanned_at_once(tmp_path):
    """Each in turn in the record's place: no hang, no MemoryError; the route is planned again
    and its record is a regular file again."""
    dem = write_dem(tmp_path / "dem.tif")
    routes, out, _ = first_run(tmp_path, dem)
    record = out / RECORDS / "r1.json"
    for kind in ("fifo", "device", "link to /dev/zero", "huge"):
        record.unlink()
        if kind == "fifo":
            os.mkfifo(record)
        elif kind == "device":
            os.mknod(record, stat.S_IFCHR | 0o600, os.makedev(1, 5))  # /dev/zero's own device
        elif kind == "huge":
            with open(record, "wb") as f:
                f.truncate(2**33)  # 8 GiB, sparse
        else:
            record.symlink_to("/dev/zero")
        with deadline(30):
            report = batch(routes, [dem], out)
        assert report.planned == 1 and report.all_written, kind
        assert stat.S_ISREG(os.lstat(record).st_mode) and os.path.getsize(record) < 10_000


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero"])
def test_a_zones_file_that_is_a_fifo_or_a_device_is_that_routes_bad_input(tmp_path, kind):
    dem = write_dem(tmp_path / "dem.tif")
    zones = tmp_path / "z.geojson"
    if kind == "fifo":
        os.mkfifo(zones)
    routes = write_routes(tmp_path, ROUTE + f",{zones if kind == 'fifo' else '/dev/zero'}")
    with deadline(30):
        r = invoke("batch", routes, "--dem", dem, "--out-dir", tmp_path / "out")
    assert r.exit_code == 1 and len(r.stderr.strip().splitlines()) == 1, r.output
    row = (tmp_path / "out" / "summary.csv").read_text().splitlines()[1]
    assert "bad input" in row and "not a regular file" in row


# ----------------------------------------------------------------------------- never touch what the batch did not write


def test_route_ids_naming_the_users_files_never_delete_or_overwrite_them(tmp_path):
    """In the out-dir: the routes file (routes.geojson), a zones file (zones.geojson) and a note
    (notes.geojson) the batch never wrote; routes named routes and zones, and a bad route
    named notes, with --format geojson. Each is that route's error and every file is left as it was."""
    dem = write_dem(tmp_path / "dem.tif")
    out = tmp_path / "fleet"
    out.mkdir()
    (out / "zones.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    (out / "notes.geojson").write_text("my notes\n")

    def feature(rid, **props):
        return {"type": "Feature", "properties": {"id": rid, "swarm_size": 10, "iterations": 5, **props},
                "geometry": {"type": "LineString", "coordinates": [[108.02, 13.215], [108.05, 13.24]]}}  # fmt: skip

    doc = {"type": "FeatureCollection", "features": [
        feature("routes"), feature("zones", zones="zones.geojson"), feature("notes", start_alt="high"), feature("r1"),
    ]}  # fmt: skip
    routes = out / "routes.geojson"
    routes.write_text(json.dumps(doc))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    report = batch(routes, [dem], out, fmt="geojson")
    got = {r.id: r for r in report.results}
    assert got["r1"].status == "ok" and got["notes"].status == "bad input"
    assert got["routes"].status == "error" and "the routes file" in got["routes"].reason
    assert got["zones"].status == "error" and "zones file of route zones" in got["zones"].reason
    assert {n: (out / n).read_bytes() for n in before} == before
    report = batch(routes, [dem], out, fmt="geojson")  # and again, with the manifest in place
    assert {n: (out / n).read_bytes() for n in before} == before


def test_a_bad_route_never_deletes_a_file_the_batch_did_not_write(tmp_path):
    """The issue's case: a bad route named notes, and fleet/notes.waypoints (the user's)."""
    dem = write_dem(tmp_path / "dem.tif")
    out = tmp_path / "fleet"
    out.mkdir()
    (out / "notes.waypoints").write_text("QGC WPL 110\n")
    routes = write_routes(tmp_path, ROUTE, "notes,95,108.02,13.24,108.05,10,5")
    r = invoke("batch", routes, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 1 and (out / "notes.waypoints").read_text() == "QGC WPL 110\n", r.output
    manifest = json.loads((out / RECORDS / ".manifest.json").read_text())["files"]
    assert "notes.waypoints" not in manifest and "r1.waypoints" in manifest


def test_an_existing_mission_the_manifest_does_not_list_is_left_alone(tmp_path):
    dem = write_dem(tmp_path / "dem.tif")
    out = tmp_path / "out"
    out.mkdir()
    (out / "r1.waypoints").write_text("mine\n")
    (out / "summary.csv").write_text("mine too\n")
    routes = write_routes(tmp_path, ROUTE)
    r = invoke("batch", routes, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 2 and "summary.csv exists and this batch did not write it" in r.stderr, r.output
    assert sorted(p.name for p in out.iterdir()) == ["r1.waypoints", "summary.csv"]  # (refused: nothing made)
    (out / "summary.csv").unlink()
    report = batch(routes, [dem], out)
    assert report.results[0].status == "error" and "did not write it" in report.results[0].reason
    assert (out / "r1.waypoints").read_text() == "mine\n"


# ----------------------------------------------------------------------------- failed writes


def _mount(*args) -> None:
    done = subprocess.run(["mount", *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount here ({done.stderr.strip()[:80]})")


@pytest.fixture
def tiny_fs(tmp_path):
    """A 64 kB tmpfs, unmounted afterwards."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a tmpfs needs root")
    where = tmp_path / "tiny"
    where.mkdir()
    _mount("-t", "tmpfs", "-o", "size=64k", "tmpfs", where)
    yield where
    subprocess.run(["umount", "-l", str(where)], check=False)


def _fill(folder: Path) -> None:
    """Fill the file system of ``folder`` to the last byte."""
    with open(folder / "filler", "ab", buffering=0) as f:
        try:
            while f.write(b"\0" * 512):
                pass
        except OSError:
            pass


def test_a_batch_into_a_full_file_system_is_never_exit_0(tmp_path, tiny_fs):
    """A 64 kB tmpfs, filled to the last byte after a first batch. A route moved so that its
    mission must be written again is that route's error (exit 1), and its old mission, to the
    old goal, is gone. Filled again, a rerun exits 1 or 2 (2 when nothing at all could be
    written), one line. No temporary file is left; with room again the batch completes (exit 0)."""
    dem = write_dem(tmp_path / "dem.tif")
    routes = write_routes(tmp_path, ROUTE)
    out = tiny_fs / "fleet"
    assert invoke("batch", routes, "--dem", dem, "--out-dir", out).exit_code == 0
    _fill(tiny_fs)
    moved = write_routes(tmp_path, ROUTE.replace("108.05", "108.052"), name="moved.csv")
    r = invoke("batch", moved, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 1 and len(r.stderr.strip().splitlines()) == 1, r.output
    assert "cannot write its mission" in r.stderr and "No space left" in r.stderr and "Traceback" not in r.output
    assert not (out / "r1.waypoints").exists()  # the old mission is not left to be flown
    for _ in range(2):
        _fill(tiny_fs)  # (what the removed files freed)
        r = invoke("batch", moved, "--dem", dem, "--out-dir", out)
        assert r.exit_code in (1, 2) and len(r.stderr.strip().splitlines()) == 1, r.output
        assert "No space left" in r.stderr and "Traceback" not in r.output
        assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # (fileio's staged names)
    (tiny_fs / "filler").unlink()  # room again
    r = invoke("batch", moved, "--dem", dem, "--out-dir", out)
    assert r.exit_code == 0 and (out / "r1.waypoints").is_file() and (out / "summary.csv").is_file(), r.output


def test_a_read_only_records_folder_or_out_dir_is_never_exit_0(tmp_path):
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("a read-only bind mount needs root")
    dem = write_dem(tmp_path / "dem.tif")
    routes = write_routes(tmp_path, ROUTE)
    out = tmp_path / "out"
    assert invoke("batch", routes, "--dem", dem, "--out-dir", out).exit_code == 0
    moved = write_routes(tmp_path, ROUTE.replace("108.05", "108.052"), name="moved.csv")
    for folder, code in ((out / RECORDS, 1), (out, 2)):
        _mount("--bind", folder, folder)
        try:
            _mount("-o", "remount,bind,ro", folder)
            before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
            r = invoke("batch", moved, "--dem", dem, "--out-dir", out)
            assert r.exit_code == code and len(r.stderr.strip().splitlines()) == 1, r.output
            assert "Read-only file system" in r.stderr or "not writable" in r.stderr, r.stderr
            if code == 2:  # nothing could be written: nothing is
                assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
        finally:
            subprocess.run(["umount", str(folder)], check=False)


# ----------------------------------------------------------------------------- routes files and settings


def test_duplicate_columns_are_refused_as_a_whole(tmp_path):
    f = tmp_path / "r.csv"
    for header in (f"{HEADER},clearance_m,clearance_m", f"id,{HEADER}"):
        f.write_text(f"{header}\na,13.2,108.0,13.3,108.1,60,70\n")
        with pytest.raises(InputError, match="more than once") as exc:
            read_routes(f)
        assert "\n" not in str(exc.value)


def test_a_boolean_id_is_a_bad_route_and_an_integer_id_is_its_digits(tmp_path):
    f = tmp_path / "r.geojson"

    def feature(rid):
        return {"type": "Feature", "properties": {"id": rid},
                "geometry": {"type": "LineString", "coordinates": [[108.0, 13.2], [108.1, 13.3]]}}  # fmt: skip

    f.write_text(json.dumps({"type": "FeatureCollection", "features": [feature(True), feature(7), feature(1.5)]}))
    flag, seven, half = read_routes(f)
    assert isinstance(flag, BadRoute) and "id must be text or an integer" in flag.reason and "True" in flag.reason
    assert isinstance(seven, Route) and seven.id == "7"
    assert isinstance(half, BadRoute)


def test_lines_of_spaces_and_tabs_are_skipped(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER}\n   \na,13.2,108.0,13.3,108.1\n\t\n \t , ,\nb,13.2,108.0,13.3,108.1\n  ")
    assert [r.id for r in read_routes(f) if isinstance(r, Route)] == ["a", "b"] and len(read_routes(f)) == 2


def test_an_absurd_clearance_or_margin_is_bad_input_for_batch_and_plan(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER},clearance_m,margin_m\na,13.2,108.0,13.3,108.1,1e6,\nb,13.2,108.0,13.3,108.1,,1e7\n"
                 "c,13.2,108.0,13.3,108.1,5000,100000\n")  # fmt: skip
    a, b, c = read_routes(f)
    assert isinstance(a, BadRoute) and "from 0 to 5000 m" in a.reason
    assert isinstance(b, BadRoute) and "from 0 to 100000 m" in b.reason
    assert isinstance(c, Route)  # the bounds themselves are allowed
    for option, value in (("--clearance", "1e6"), ("--margin", "1e7")):
        r = invoke("plan", "--dem", DEMS / "daklak.tif", "--start", "13.215,108.02", "--goal", "13.24,108.05",
                option, value, "--out", tmp_path / "m.waypoints")  # fmt: skip
        assert r.exit_code == 2 and option in r.stderr and not (tmp_path / "m.waypoints").exists(), r.output
    with pytest.raises(InputError, match="5000"):
        PlanSettings(clearance_m=5000.5).validate()


_COLUMN = st.sampled_from(["id", "start_lat", "start_lon", "goal_lat", "goal_lon", "seed", "clearance_m", "zones"])
_BLANK = st.text(alphabet=" \t", max_size=6)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(extra=st.lists(_COLUMN, max_size=4), blanks=st.lists(_BLANK, min_size=1, max_size=6),
       order=st.permutations(range(5)), n=st.integers(0, 4))  # fmt: skip
def test_csv_headers_with_duplicates_and_whitespace_lines(tmp_path, extra, blanks, order, n):
    """Any header of the required columns (in any order) and extra ones, some named twice, and
    rows among lines of spaces and tabs: a header naming a column twice is refused as a whole;
    otherwise every row is a route and no blank line is."""
    required = ["id", "start_lat", "start_lon", "goal_lat", "goal_lon"]
    header = [required[i] for i in order] + extra
    values = {"id": None, "start_lat": "13.2", "start_lon": "108.0", "goal_lat": "13.3", "goal_lon": "108.1",
              "seed": "3", "clearance_m": "60", "zones": ""}  # fmt: skip
    lines = [",".join(header)]
    for k in range(n):
        lines.append(blanks[k % len(blanks)])
        lines.append(",".join(f"r{k}" if c == "id" else values[c] for c in header))
    lines.append(blanks[-1])
    f = tmp_path / "r.csv"
    f.write_text("\n".join(lines), newline="")
    if len(set(header)) < len(header):
        with pytest.raises(InputError, match="more than once"):
            read_routes(f)
        return
    routes = read_routes(f)
    assert [r.id for r in routes] == [f"r{k}" for k in range(n)] and all(isinstance(r, Route) for r in routes)


_ID_VALUE = (st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12)
             | st.none() | st.lists(st.integers(), max_size=2)
             | st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))  # fmt: skip


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ids=st.lists(_ID_VALUE, min_size=1, max_size=4))
def test_geojson_ids_of_any_type(tmp_path, ids):
    """A route's id is a string (a file name) or an integer's digits; a boolean, a float, null,
    a list or an object is that route's bad input, never a file named "True"."""
    import re

    line = {"type": "LineString", "coordinates": [[108.0, 13.2], [108.1, 13.3]]}
    features = [{"type": "Feature", "properties": {"id": v}, "geometry": line} for v in ids]
    f = tmp_path / "r.geojson"
    f.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    seen: set[str] = set()
    for v, r in zip(ids, read_routes(f), strict=True):
        text = v.strip() if isinstance(v, str) else str(v) if isinstance(v, int) and not isinstance(v, bool) else None
        fine = text is not None and re.fullmatch(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,99}", text) is not None
        fine = fine and text.casefold() not in seen and text.casefold() != "summary"
        if text:
            seen.add(text.casefold())
        assert isinstance(r, Route) == fine, (v, r)
        if fine:
            assert r.id == text
        else:
            assert r.reason and "\n" not in r.reason


def test_integer_settings_in_a_routes_csv_are_typed_as_integers(tmp_path):
    """A CSV's dem_band and max_runs cells are text; they were refused as of the wrong kind, so a
    route could not choose its DEM band."""
    from mavplan.batch import Route, read_routes

    f = tmp_path / "r.csv"
    f.write_text("id,start_lat,start_lon,goal_lat,goal_lon,dem_band,max_runs\na,13.2,108.0,13.3,108.1,2,4\n"
                 "b,13.2,108.0,13.3,108.1,two,\n")  # fmt: skip
    a, b = read_routes(f)
    assert isinstance(a, Route) and a.settings == {"dem_band": 2, "max_runs": 4}
    assert not isinstance(b, Route) and "dem_band must be an integer" in b.reason


def test_a_vrt_whose_tiles_are_remote_is_never_a_verified_key(tmp_path, monkeypatch):
    """A remote VRT's ETag speaks for the VRT only, and a local VRT's /vsicurl/ tiles are not among the
    files hashed: a tile updated on its server left the key unchanged and the route was skipped "ok".
    Such keys are unverified, so the kept mission is re-checked."""
    from mavplan import provenance

    monkeypatch.setattr(provenance, "remote_identity", lambda path, timeout_s=None: ['"etag"', None, 100])
    assert provenance.dem_identity(["/vsicurl/http://127.0.0.1:9/m.tif"]).verified
    assert not provenance.dem_identity(["/vsicurl/http://127.0.0.1:9/mosaic.vrt"]).verified
    vrt = tmp_path / "m.vrt"
    vrt.write_text('<VRTDataset><VRTRasterBand><SimpleSource><SourceFilename relativeToVRT="0">'
                   "/vsicurl/https://example.invalid/t.tif</SourceFilename></SimpleSource></VRTRasterBand>"
                   "</VRTDataset>")  # fmt: skip
    assert provenance._names_remote(str(vrt))
    vrt.write_text(vrt.read_text().replace("/vsicurl/https://example.invalid/t.tif", "t.tif"))
    assert not provenance._names_remote(str(vrt))


def test_a_name_claimed_by_a_stopped_batch_does_not_make_a_users_file_the_batchs(tmp_path):
    """A batch lists its files before writing them (with no digest yet); one killed there left the
    names listed, and a user's file put at such a name later was replaced or deleted as the batch's."""
    from mavplan.batch import MANIFEST

    dem = write_dem(tmp_path / "dem.tif")
    routes, out, _ = first_run(tmp_path, dem)
    manifest = out / RECORDS / MANIFEST
    doc = json.loads(manifest.read_text())
    doc["files"]["r2.waypoints"] = None  # as the killed batch left it
    manifest.write_text(json.dumps(doc))
    mine = out / "r2.waypoints"
    mine.write_text("QGC WPL 110\nthe user's own\n")
    routes = write_routes(tmp_path, ROUTE, ROUTE.replace("r1,", "r2,", 1))
    report = batch(routes, [dem], out)
    r2 = next(r for r in report.results if r.id == "r2")
    assert r2.status == "error" and "no digest" in r2.reason
    assert mine.read_text() == "QGC WPL 110\nthe user's own\n"
    assert next(r for r in report.results if r.id == "r1").status == "ok"
