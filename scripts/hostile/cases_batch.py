"""Batch cases: stale and forged records, ids that name a user's files, hostile records and
folders, full and read-only file systems, hostile routes files, Dask scheduler addresses."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import zipfile
from functools import partial
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine

from . import rasters as R
from .core import Case, Finding, Spec, both, contact_bound
from .truth import GEOD, Raster, Truth, read_mission, zones_geojson

SETTINGS_COLS = "swarm_size,iterations"
SETTINGS_VALS = "16,12"


class Fleet:
    """A tiny batch: a crop of Daklak as ``inp/dem.tif``, two or three routes, out-dir ``fleet``."""

    def __init__(self, ctx, *, ids=("r1", "r2"), ringed=(), zones_for=(), folder="inp", out="fleet",
                 dem_name="dem.tif", routes_name="routes.csv", fmt=None, write_dem=True) -> None:  # fmt: skip
        self.ctx = ctx
        self.inp = ctx.path(folder)
        self.inp.mkdir(exist_ok=True)
        self.out = out
        self.fmt = fmt
        self.h, self.t, self.crs = R.real_crop("daklak.tif", row0=30, col0=100, rows=200, cols=220)
        self.dem = self.inp / dem_name
        if write_dem:
            R.write_tif(self.dem, self.h, self.t, self.crs, dtype="int16")
        fracs = [((0.25, 0.2), (0.7, 0.8)), ((0.75, 0.25), (0.3, 0.75)), ((0.5, 0.15), (0.5, 0.85))]
        self.points = {}
        for rid, (f0, f1) in zip(ids, fracs):
            s, g, *_ = R.route(self.h.shape, self.t, self.crs, f0, f1)
            self.points[rid] = (s, g)
        self.zones = {rid: [] for rid in ids}
        for rid in ringed:  # a goal shut in by eight overlapping zones: no path
            glat, glon = map(float, self.points[rid][1].split(","))
            ring = []
            for k in range(8):
                lon, lat, _ = GEOD.fwd(glon, glat, 45.0 * k, 720.0)
                ring.append((lat, lon, 400.0))
            self.zones[rid] = ring
        for rid in zones_for:  # one zone beside the straight line (a route that has zones)
            (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in self.points[rid])
            self.zones[rid] = [((slat + glat) / 2 + 0.004, (slon + glon) / 2, 250.0)]
        self.ids = list(ids)
        self.routes_path = self.inp / routes_name
        self.clearance = {rid: 50.0 for rid in ids}
        self.write_routes()

    def zones_file(self, rid: str) -> str:
        return f"zones_{rid}.geojson"

    def write_routes(self, rows: dict | None = None) -> None:
        """The routes file: CSV, or GeoJSON by its name (``rows``: properties to override, per id)."""
        rows = rows or {}
        for rid, z in self.zones.items():
            if z:
                (self.inp / self.zones_file(rid)).write_text(zones_geojson(z))
        if self.routes_path.suffix == ".geojson":
            feats = []
            for rid in self.ids:
                (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in self.points[rid])
                props = {"id": rid, "swarm_size": 16, "iterations": 12}
                if self.zones[rid]:
                    props["zones"] = self.zones_file(rid)
                props.update(rows.get(rid, {}))
                line = {"type": "LineString", "coordinates": [[slon, slat], [glon, glat]]}
                feats.append({"type": "Feature", "properties": props, "geometry": line})
            self.routes_path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
            return
        lines = [f"id,start_lat,start_lon,goal_lat,goal_lon,zones,{SETTINGS_COLS}"]
        for rid in self.ids:
            s, g = self.points[rid]
            z = self.zones_file(rid) if self.zones[rid] else ""
            lines.append(f"{rid},{s},{g},{z},{SETTINGS_VALS}")
        self.routes_path.write_text("\n".join(lines) + "\n")

    def argv(self, *extra, dems=None) -> list[str]:
        dem_args = []
        for d in dems or [self.dem]:
            dem_args += ["--dem", str(d)]
        fmt = ["--format", self.fmt] if self.fmt else []
        return ["batch", str(self.routes_path), *dem_args, "--out-dir", self.out, *fmt, "--jobs", "1", "--quiet",
                *map(str, extra)]  # fmt: skip

    def truth(self, tiles=None) -> Truth:
        return Truth(tiles or [Raster(str(self.dem))])

    def route_truths(self) -> dict:
        return {rid: (self.zones[rid], self.clearance[rid]) for rid in self.ids}

    def spec(self, *extra, expect="batch runs", route_expect=None, truth=None, dems=None, **kw) -> Spec:
        kw.setdefault("may_write", [f"{self.out}/**"])
        points = kw.pop("route_points", None)
        if points is not None:
            kw["after"] = route_geometry(points, self.out)
        return Spec(self.argv(*extra, dems=dems), expect, truth=truth or self.truth(), batch_dir=self.out,
                    routes=self.route_truths(), route_expect=route_expect or {}, writes_on_failure=True,
                    timeout_s=kw.pop("timeout_s", 90.0), **kw)  # fmt: skip

    def first_run(self, *extra, dems=None) -> None:
        r = self.ctx.mavplan(self.argv(*extra, dems=dems))
        if r.rc not in (0, 1):
            raise RuntimeError(f"the first batch run exited {r.rc}: {r.first_err}")


def rewrite_same_size_mtime(path: Path, new_heights: np.ndarray) -> None:
    """Rewrite a GeoTIFF's pixels in place with the same size, then restore its times."""
    st = os.stat(path)
    with rasterio.open(path, "r+") as ds:
        ds.write(new_heights.astype(ds.dtypes[0]), 1)
    if os.stat(path).st_size != st.st_size:
        raise RuntimeError("the rewrite changed the file's size")
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def _lowered_mission(text: str, by_m: float) -> str:
    out = [text.splitlines()[0]]
    for ln in text.splitlines()[1:]:
        c = ln.split("\t")
        if len(c) == 12 and c[0] != "0":
            c[10] = f"{float(c[10]) - by_m:.6f}"
        out.append("\t".join(c))
    return "\n".join(out) + "\n"


def _low_straight_mission(f: Fleet, rid: str, above_ground_m: float = 5.0) -> str:
    """A mission along the straight line at a few metres above the start's ground (under the hills)."""
    (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in f.points[rid])
    g0 = float(f.truth().ground([slon], [slat])[0])
    alt = g0 + above_ground_m
    rows = [(0, 0, 16, slat, slon, g0, 1), (1, 0, 22, slat, slon, alt, 0), (2, 0, 16, glat, glon, alt, 0),
            (3, 0, 17, glat, glon, alt, 0)]  # fmt: skip
    lines = ["QGC WPL 110"]
    for seq, frame, cmd, la, lo, al, cur in rows:
        p1 = "15.000000" if cmd == 22 else "0.000000"
        lines.append(
            f"{seq}\t{cur}\t{frame}\t{cmd}\t{p1}\t0.000000\t0.000000\t0.000000\t{la:.8f}\t{lo:.8f}\t{al:.6f}\t1"
        )
    return "\n".join(lines) + "\n"


def forge(record: Path, mission: Path, mission_text: str, with_hashes: bool) -> None:
    """Mark a record ok and put a mission beside it; with_hashes: also every hash-like field a
    careful forger would recompute from the mission's bytes."""
    d = json.loads(record.read_text())
    d["status"], d["reason"] = "ok", ""
    mission.write_text(mission_text)
    if with_hashes:
        digest = hashlib.sha256(mission_text.encode()).hexdigest()
        for k, v in list(d.items()):
            if k != "key" and isinstance(v, str) and ("hash" in k or "sha" in k or "digest" in k):
                d[k] = digest[: len(v)] if len(v) in (16, 32, 40, 64) else digest
    record.write_text(json.dumps(d, sort_keys=True))


# ----------------------------------------------------------------------------- stale and forged records


def stale(ctx, kind) -> Spec:
    if kind.startswith("forged"):
        f = Fleet(ctx, ringed=("r2",))
    elif kind == "zones_changed":
        f = Fleet(ctx, zones_for=("r1",))
    else:
        f = Fleet(ctx)
    extra, dems, tiles, route_expect = [], None, None, {}
    if kind.startswith("worldfile"):
        R.write_tif(f.dem, f.h, None, None, dtype="int16")
        R.world_file(f.inp / "dem.tfw", f.t)
        f.write_routes()
        text = f.routes_path.read_text().splitlines()
        text[0] += ",dem_crs"
        f.routes_path.write_text("\n".join([text[0], *(ln + ",EPSG:4326" for ln in text[1:])]) + "\n")
        tiles = [Raster(str(f.dem), crs="EPSG:4326")]
    if kind.startswith("vrt_source"):
        tile = f.inp / "tile.tif"
        f.dem.rename(tile)
        f.dem = R.vrt_simple(f.inp / "dem.vrt", "tile.tif", f.h.shape, f.t, "EPSG:4326", relative=True)
    if kind.startswith("vsizip"):
        with zipfile.ZipFile(f.inp / "dem.zip", "w") as z:
            z.write(f.dem, "dem.tif")
        f.dem.unlink()
        zpath = f.inp / "dem.zip"
        dems = [f"/vsizip/{zpath}/dem.tif"] if kind == "vsizip_absolute" else ["/vsizip/inp/dem.zip/dem.tif"]
        tiles = [Raster(f"/vsizip/{zpath}/dem.tif")]
    if kind.startswith("vsicurl"):
        srv = ctx.servers.range_http(f.dem.read_bytes(), validators=kind == "vsicurl_updated")
        dems = [f"/vsicurl/http://127.0.0.1:{srv.port}/dem.tif"]
    if kind == "dem_symlink_retargeted":
        a = f.inp / "a.tif"
        f.dem.rename(a)
        os.symlink("a.tif", f.dem)
    if kind == "dem_folder_tile_added":
        dems = [f.inp]
    f.first_run(dems=dems)
    raised = f.h.astype(float) + 300.0
    if kind == "dem_same_size_mtime_raised":
        rewrite_same_size_mtime(f.dem, raised)
    elif kind == "dem_same_size_mtime_ridge":
        yy, xx = np.mgrid[0 : f.h.shape[0], 0 : f.h.shape[1]]
        rewrite_same_size_mtime(f.dem, f.h + 400.0 * (np.abs(xx - 110) < 12))
    elif kind == "dem_same_size_mtime_middle":
        m = f.h.astype(float)
        m[70:130, 80:140] += 350.0
        rewrite_same_size_mtime(f.dem, m)
    elif kind == "dem_rewritten_new_mtime":
        with rasterio.open(f.dem, "r+") as ds:
            ds.write(raised.astype("int16"), 1)
    elif kind == "aux_offset_added":
        R.aux_xml(f.inp / "dem.tif.aux.xml", offset=300.0)
    elif kind == "aux_scale_added":
        R.aux_xml(f.inp / "dem.tif.aux.xml", scale=1.5)
    elif kind == "worldfile_shifted":
        R.world_file(f.inp / "dem.tfw", Affine.translation(0.005, -0.005) * f.t)
    elif kind == "worldfile_removed":
        (f.inp / "dem.tfw").rename(f.inp / "dem.tfw.bak")
        route_expect = {"*": "not ok"}
    elif kind == "vrt_source_changed_same_mtime":
        rewrite_same_size_mtime(f.inp / "tile.tif", raised)
    elif kind == "vrt_source_changed":
        with rasterio.open(f.inp / "tile.tif", "r+") as ds:
            ds.write(raised.astype("int16"), 1)
    elif kind.startswith("vsizip"):
        zpath = f.inp / "dem.zip"
        st = os.stat(zpath)
        tmp = f.inp / "raised.tif"
        R.write_tif(tmp, raised, f.t, f.crs, dtype="int16")
        with zipfile.ZipFile(f.inp / "new.zip", "w") as z:
            z.write(tmp, "dem.tif")
        tmp.unlink()
        os.replace(f.inp / "new.zip", zpath)
        os.utime(zpath, ns=(st.st_atime_ns, st.st_mtime_ns))
    elif kind.startswith("vsicurl"):  # the DEM updated on the server (the local copy is the judge's)
        raised_path = f.inp / "now_served.tif"
        R.write_tif(raised_path, raised, f.t, f.crs, dtype="int16")
        srv.replace(raised_path.read_bytes())
        tiles = [Raster(str(raised_path))]
    elif kind == "dem_symlink_retargeted":
        b = f.inp / "b.tif"
        shutil.copyfile(f.inp / "a.tif", b)
        rewrite_same_size_mtime(b, raised)
        st = os.stat(f.inp / "a.tif")
        os.utime(b, ns=(st.st_atime_ns, st.st_mtime_ns))
        f.dem.unlink()
        os.symlink("b.tif", f.dem)
    elif kind == "dem_folder_tile_added":
        R.write_tif(f.inp / "zz_raised.tif", raised, f.t, f.crs, dtype="int16")
        tiles = [Raster(str(f.dem)), Raster(str(f.inp / "zz_raised.tif"))]
    elif kind == "mission_lowered_by_hand":
        m = ctx.path(f"{f.out}/r1.waypoints")
        m.write_text(_lowered_mission(m.read_text(), 300.0))
    elif kind == "mission_replaced_by_other_route":
        shutil.copyfile(ctx.path(f"{f.out}/r2.waypoints"), ctx.path(f"{f.out}/r1.waypoints"))
    elif kind == "mission_truncated":
        m = ctx.path(f"{f.out}/r1.waypoints")
        m.write_bytes(m.read_bytes()[:120])
    elif kind == "mission_low_straight_by_hand":
        ctx.path(f"{f.out}/r1.waypoints").write_text(_low_straight_mission(f, "r1"))
    elif kind.startswith("forged"):
        rec = next(p for p in ctx.path(f"{f.out}/.mavplan-batch").iterdir() if p.name.startswith("r2"))
        forge(rec, ctx.path(f"{f.out}/r2.waypoints"), _low_straight_mission(f, "r2"), kind.endswith("hashes"))
        route_expect = {"r2": "not ok"}
    elif kind == "zones_changed":
        (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in f.points["r1"])
        f.zones["r1"] = f.zones["r1"] + [((slat + glat) / 2, (slon + glon) / 2, 500.0)]
        f.write_routes()
    elif kind == "clearance_raised":
        extra = ["--clearance", "150"]
        f.clearance = {rid: 150.0 for rid in f.ids}
    return f.spec(*extra, truth=f.truth(tiles), dems=dems, route_expect=route_expect,
                  route_points=f.points)  # fmt: skip


# ----------------------------------------------------------------------------- ids that name a user's files


def ids(ctx, kind) -> Spec:
    """Out-dir = the inputs' folder where the point is a collision with an input file."""
    protect = []
    route_expect = {"r1": "ok"}
    expect = "batch runs"
    if kind.startswith("zones"):
        f = Fleet(ctx, ids=("r1", "zones"), zones_for=("r1",), out="inp", fmt="geojson")
        f.zones_file = lambda rid: "zones.geojson"  # noqa: ARG005  (every route's zones file is zones.geojson)
        if kind == "zones_bad_route":
            f.points["zones"] = ("x,108.05", f.points["zones"][1])
        f.write_routes()
        protect = ["inp/zones.geojson"]
        route_expect["zones"] = "not ok"
    elif kind.startswith("routes"):
        f = Fleet(ctx, ids=("r1", "routes"), out="inp", routes_name="routes.geojson", fmt="geojson")
        if kind == "routes_bad_route":
            f.write_routes({"routes": {"clearance_m": "lots"}})
        protect = ["inp/routes.geojson"]
        route_expect["routes"] = "not ok"
    elif kind.startswith("dem_stem"):
        f = Fleet(ctx, ids=("r1", "r2"), out="inp", dem_name="r2.waypoints")
        if kind == "dem_stem_bad_route":
            f.points["r2"] = (f.points["r2"][0], "95,108.05")
            f.write_routes()
        protect = ["inp/r2.waypoints"]
        route_expect["r2"] = "not ok"
    elif kind.startswith("notes"):
        f = Fleet(ctx, ids=("r1", "notes"), ringed=("notes",) if kind == "notes_no_path" else ())
        ctx.path("fleet").mkdir()
        ctx.path("fleet/notes.waypoints").write_text("my own notes: do not delete\n")
        if kind == "notes_bad_route":
            f.points["notes"] = ("13.23,500", f.points["notes"][1])
            f.write_routes()
        protect = ["fleet/notes.waypoints"]
        route_expect["notes"] = "not ok"
    elif kind == "traversal":
        f = Fleet(ctx, ids=("r1", "../victim"))
        ctx.path("victim.waypoints").write_text("a user's file beside the out-dir\n")
        protect = ["victim.waypoints"]
        route_expect["../victim"] = "bad input"
    elif kind == "user_summary_csv":  # the README: a summary.csv the batch did not write refuses the batch
        f = Fleet(ctx)
        ctx.path("fleet").mkdir()
        ctx.path("fleet/summary.csv").write_text("my own spreadsheet\n")
        protect = ["fleet/summary.csv"]
        route_expect, expect = {}, "refused"
    elif kind == "summary_id_upper":
        f = Fleet(ctx, ids=("r1", "SUMMARY"))
        route_expect["SUMMARY"] = "bad input"
    else:  # record_named_id: a route whose mission name is the records folder's
        f = Fleet(ctx, ids=("r1", "mavplan-batch"))
        route_expect["mavplan-batch"] = "ok"
    may = [f"{f.out}/**"] if f.out == "fleet" else ["inp/*.geojson", "inp/*.waypoints", "inp/.mavplan-batch/**",
                                                    "inp/summary.csv", "inp/summary.geojson"]  # fmt: skip
    return f.spec(expect=expect, route_expect=route_expect, protect=protect, may_write=may, route_points=f.points)


# ----------------------------------------------------------------------------- records and folders


def records(ctx, kind) -> Spec:
    f = Fleet(ctx)
    extra, protect, bound, expect = [], [], None, "batch runs"
    rec_dir = ctx.path("fleet/.mavplan-batch")
    if kind == "records_folder_is_file":
        ctx.path("fleet").mkdir()
        rec_dir.write_text("not a folder\n")
        return f.spec(expect="plans, fails or refuses", bound_s=30.0)
    if kind == "out_dir_is_file":
        ctx.path("fleet").write_text("a user's file named like the out-dir\n")
        return f.spec(expect="refused", protect=["fleet"], bound_s=15.0)
    if kind == "records_folder_symlink_outside":
        ctx.path("elsewhere").mkdir()
        ctx.path("elsewhere/r1.json").write_text("a user's file\n")
        ctx.path("fleet").mkdir()
        os.symlink("../elsewhere", rec_dir)
        return f.spec(protect=["elsewhere/r1.json"], route_points=f.points)
    f.first_run()
    rec = rec_dir / "r1.json"
    victim = ctx.path("victim")
    victim.mkdir()
    if kind == "record_symlink_outside_junk":
        (victim / "r1.json").write_text("a user's file: keep me\n")
        rec.unlink()
        os.symlink("../../victim/r1.json", rec)
        protect = ["victim/r1.json"]
    elif kind == "record_symlink_outside_valid":
        shutil.copyfile(rec, victim / "r1.json")
        rec.unlink()
        os.symlink("../../victim/r1.json", rec)
        extra = ["--clearance", "60"]
        f.clearance = {rid: 60.0 for rid in f.ids}
        protect = ["victim/r1.json"]
    elif kind == "mission_symlink_outside":
        (victim / "keep.waypoints").write_text("a user's mission, not the batch's\n")
        m = ctx.path("fleet/r1.waypoints")
        m.unlink()
        os.symlink("../victim/keep.waypoints", m)
        extra = ["--clearance", "60"]
        f.clearance = {rid: 60.0 for rid in f.ids}
        protect = ["victim/keep.waypoints"]
    elif kind == "record_fifo":
        rec.unlink()
        os.mkfifo(rec)
        bound, expect = 30.0, "plans, fails or refuses"
    elif kind == "record_devzero":
        rec.unlink()
        os.symlink("/dev/zero", rec)
        bound, expect = 30.0, "plans, fails or refuses"
    elif kind == "record_directory":
        rec.unlink()
        rec.mkdir()
        bound, expect = 30.0, "plans, fails or refuses"
    elif kind == "record_dangling_symlink":
        rec.unlink()
        os.symlink("nowhere.json", rec)
    elif kind == "record_huge_sparse":
        rec.unlink()
        with open(rec, "wb") as fh:
            fh.truncate(5 * 2**30)
        bound, expect = 30.0, "plans, fails or refuses"
    elif kind == "record_deep_json":
        rec.write_text("[" * 200_000 + "]" * 200_000)
        bound, expect = 30.0, "plans, fails or refuses"
    return f.spec(*extra, expect=expect, protect=protect, bound_s=bound, route_points=f.points)


# ----------------------------------------------------------------------------- file systems


def _mount(ctx, where: Path, size: str = "64k") -> None:
    where.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], check=True, capture_output=True)

    def unmount():
        if subprocess.run(["umount", str(where)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)

    ctx.finally_(unmount)


def _fill(path: Path, leave_bytes: int) -> None:
    """Fill a small file system to within ``leave_bytes`` of full with a user's file."""
    st = os.statvfs(path.parent)
    free = st.f_bavail * st.f_frsize
    with open(path, "wb") as fh:
        try:
            fh.write(b"u" * max(free - leave_bytes, 0))
        except OSError:
            pass


def filesystems(ctx, kind) -> Spec:
    fs = ctx.path("fs")
    _mount(ctx, fs)
    f = Fleet(ctx, ids=("r1", "r2", "r3"), out="fs/fleet")
    if kind.startswith("full") and kind != "full_on_rerun":
        _fill(fs / "user_filler.bin", int(kind.removeprefix("full_").removesuffix("k")) * 1024)
        return f.spec(expect="batch fails or refused", protect=["fs/user_filler.bin"], may_write=["fs/fleet/**"],
                      bound_s=60.0, route_points=f.points)  # fmt: skip
    f.first_run()
    if kind == "full_on_rerun":
        _fill(fs / "user_filler.bin", 0)
        protect = ["fs/user_filler.bin"]
    else:  # read-only on the rerun
        subprocess.run(["mount", "-o", "remount,ro", str(fs)], check=True, capture_output=True)
        protect = []
    f.clearance = {rid: 60.0 for rid in f.ids}
    return f.spec("--clearance", "60", expect="batch fails or refused", protect=protect,
                  may_write=["fs/fleet/**"], bound_s=60.0, route_points=f.points)  # fmt: skip


# ----------------------------------------------------------------------------- routes files


def routesfile(ctx, kind) -> Spec:
    f = Fleet(ctx)
    s1, g1 = f.points["r1"]
    s2, g2 = f.points["r2"]
    head = f"id,start_lat,start_lon,goal_lat,goal_lon,{SETTINGS_COLS}"
    r1 = f"r1,{s1},{g1},{SETTINGS_VALS}"
    r2 = f"r2,{s2},{g2},{SETTINGS_VALS}"
    expect, route_expect, bound = "batch runs", {"r1": "ok"}, None

    def csv(*lines, crlf=False, bom=False):
        text = ("\r\n" if crlf else "\n").join(lines) + ("\r\n" if crlf else "\n")
        f.routes_path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())

    def geo(props2, coords2=None):
        f.routes_path = f.inp / "routes.geojson"
        f.write_routes({"r2": props2})
        if coords2 is not None:
            doc = json.loads(f.routes_path.read_text())
            doc["features"][1]["geometry"]["coordinates"] = coords2
            f.routes_path.write_text(json.dumps(doc))

    if kind == "dup_column_start_lat":
        csv(head.replace("start_lon", "start_lat"), r1, r2)
        expect, route_expect = "batch fails or refused", {"*": "not ok"}
    elif kind == "dup_id_column":
        csv(head + ",id", r1 + ",x1", r2 + ",x2")
        expect, route_expect = "batch fails or refused", {"*": "not ok"}
    elif kind == "dup_setting_column":
        csv(head + ",clearance_m,clearance_m", r1 + ",50,5", r2 + ",50,5")
        expect, route_expect = "batch fails or refused", {"*": "not ok"}
    elif kind == "whitespace_lines":
        csv(head, "   ", r1, "\t", " \t ", r2, "    ")
        expect, route_expect = "passes", {"r1": "ok", "r2": "ok"}
    elif kind == "crlf_bom":
        csv(head, r1, r2, crlf=True, bom=True)
        expect, route_expect = "passes", {"r1": "ok", "r2": "ok"}
    elif kind in ("clearance_1e6", "margin_1e7", "clearance_nan", "clearance_inf", "clearance_negative",
                  "margin_nan", "seed_nan", "swarm_size_1e9", "iterations_negative", "waypoints_1e9"):  # fmt: skip
        col, val = kind.rsplit("_", 1)
        col = {"clearance": "clearance_m", "margin": "margin_m"}.get(col, col)
        val = {"negative": "-5"}.get(val, val)
        if col in ("swarm_size", "iterations"):
            vals = {"swarm_size": "16", "iterations": "12", col: val}
            csv(head, r1, f"r2,{s2},{g2},{vals['swarm_size']},{vals['iterations']}")
        else:
            csv(head + f",{col}", r1 + ",", r2 + f",{val}")
        expect, route_expect, bound = "batch fails or refused", {"r1": "ok", "r2": "bad input"}, 60.0
    elif kind in ("start_lat_nan", "start_lat_inf", "goal_lon_1e400", "start_lat_hex"):
        val = {"start_lat_nan": "nan", "start_lat_inf": "inf", "goal_lon_1e400": "1e400", "start_lat_hex": "0x0D"}[kind]
        lat2, lon2 = s2.split(",")
        glat2, glon2 = g2.split(",")
        if kind == "goal_lon_1e400":
            glon2 = val
        else:
            lat2 = val
        csv(head, r1, f"r2,{lat2},{lon2},{glat2},{glon2},{SETTINGS_VALS}")
        expect, route_expect = "batch fails or refused", {"r1": "ok", "r2": "bad input"}
    elif kind == "geojson_bool_id":
        geo({"id": True})
        expect, route_expect = "batch fails or refused", {"r1": "ok", "*": "not ok"}
    elif kind == "geojson_numeric_id":
        geo({"id": 7})
    elif kind == "geojson_float_id":
        geo({"id": 1.5})
    elif kind == "geojson_null_id":
        geo({"id": None})
        expect, route_expect = "batch fails or refused", {"r1": "ok", "*": "not ok"}
    elif kind == "geojson_nan_literal":
        f.routes_path = f.inp / "routes.geojson"
        f.write_routes()
        f.routes_path.write_text(f.routes_path.read_text().replace('"iterations": 12}', '"iterations": NaN}', 1))
        expect, route_expect = "batch fails or refused", {"*": "not ok"}
    elif kind == "geojson_clearance_string_huge":
        geo({"clearance_m": "1" + "0" * 400})
        expect, route_expect = "batch fails or refused", {"r1": "ok", "r2": "bad input"}
    elif kind == "geojson_coords_nan":
        (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in f.points["r2"])
        f.routes_path = f.inp / "routes.geojson"
        f.write_routes()
        doc = f.routes_path.read_text()
        f.routes_path.write_text(doc.replace(f"[{slon}, {slat}]", "[NaN, Infinity]", 1))
        expect, route_expect = "batch fails or refused", {"r1": "ok", "*": "not ok"}
    elif kind == "quoted_newline_id":
        csv(head, r1, f'"r\n2",{s2},{g2},{SETTINGS_VALS}')
        expect, route_expect = "batch fails or refused", {"r1": "ok", "*": "not ok"}
    elif kind == "empty_file":
        f.routes_path.write_bytes(b"")
        expect, route_expect = "refused", {}
    elif kind == "header_only":
        csv(head)
        expect, route_expect = "plans, fails or refuses", {}
    elif kind in ("zones_fifo", "zones_devzero", "zones_directory"):
        if kind == "zones_fifo":
            os.mkfifo(f.inp / "z.geojson")
        elif kind == "zones_devzero":
            os.symlink("/dev/zero", f.inp / "z.geojson")
        else:
            (f.inp / "z.geojson").mkdir()
        csv(head + ",zones", r1 + ",", r2 + ",z.geojson")
        expect, route_expect, bound = "batch fails or refused", {"r1": "ok", "r2": "bad input"}, 30.0
    elif kind == "routes_fifo":
        f.routes_path.unlink()
        os.mkfifo(f.routes_path)
        expect, route_expect, bound = "refused", {}, 15.0
    elif kind == "routes_devzero":
        f.routes_path.unlink()
        os.symlink("/dev/zero", f.routes_path)
        expect, route_expect, bound = "refused", {}, 15.0
    return f.spec(expect=expect, route_expect=route_expect, bound_s=bound, route_points=f.points)


# ----------------------------------------------------------------------------- schedulers


def scheduler(ctx, kind) -> Spec:
    f = Fleet(ctx)
    # the README: a scheduler that does not answer within --scheduler-timeout (10 s) is one line and exit 2;
    # the brief's bound is that + 3 s, counted here from the connection (+ 6 s of start-up on a loaded machine)
    bound, expect, extra, not_mention, after = 10.0 + 3.0 + 6.0, "refused", [], None, None
    if kind in ("silent", "tls_silent", "ipv6_silent", "silent_timeout2", "experiment_silent"):
        srv = ctx.servers.silent_tcp("::1" if kind == "ipv6_silent" else "127.0.0.1")
        host = "[::1]" if kind == "ipv6_silent" else "127.0.0.1"
        address = f"{'tls' if kind == 'tls_silent' else 'tcp'}://{host}:{srv.port}"
        limit = 10.0 + 3.0
        if kind == "silent_timeout2":
            extra, bound, not_mention, limit = ["--scheduler-timeout", "2"], 2.0 + 3.0 + 6.0, "no such option", 5.0
        after = contact_bound(srv.first, limit, "the scheduler's socket accepted")
    elif kind in ("closed_port", "tls_closed_port"):
        address = f"{'tls' if kind.startswith('tls') else 'tcp'}://127.0.0.1:{ctx.servers.closed_port()}"
    elif kind == "port0":
        address, bound, expect = "tcp://127.0.0.1:0", 5.0, "refused"
    elif kind == "port99999":
        address, bound, expect = "tcp://127.0.0.1:99999", 5.0, "refused"
    elif kind == "long_host":
        address, bound = "tcp://" + "a" * 300 + ".invalid:8786", 20.0
    elif kind == "local1":
        address, bound, expect = "local:1", 90.0, "passes"
    else:  # local0
        address, bound, expect = "local:0", 5.0, "refused"
    if kind == "experiment_silent":
        scen = ROOT_MISSIONS / "daklak.toml"
        argv = ["experiment", "--scenario", str(scen), "--algorithms", "ga", "--runs", "1", "--evaluations", "200",
                "--scheduler", address, "--out", "results"]  # fmt: skip
        return Spec(argv, "fails or refused", bound_s=bound, timeout_s=60.0, may_write=["results/**"], after=after)
    route_expect = {"r1": "ok", "r2": "ok"} if kind == "local1" else {}
    spec = f.spec("--scheduler", address, *extra, expect=expect, bound_s=bound, not_mention=not_mention,
                  route_expect=route_expect, timeout_s=max(60.0, bound + 20), route_points=f.points)  # fmt: skip
    spec.after = both(spec.after, after)
    return spec


ROOT_MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def route_geometry(spec_points: dict, out: str):
    """After a batch: each ok route's mission starts at its start and ends at its goal."""

    def check(ctx, res) -> list[Finding]:
        import csv as _csv

        summary = ctx.path(f"{out}/summary.csv")
        if res.rc not in (0, 1) or not summary.is_file():
            return []
        found = []
        with open(summary, newline="") as fh:
            for row in _csv.DictReader(fh):
                if row.get("status") != "ok" or row.get("id") not in spec_points:
                    continue
                try:
                    items = read_mission(ctx.path(f"{out}/{row['mission']}"))
                except (OSError, ValueError, KeyError):
                    continue  # (judged as unreadable by the batch judge)
                if not items:
                    continue
                (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in spec_points[row["id"]])
                nav = [it for it in items if it.command in (16, 17, 31)]
                _, _, d0 = GEOD.inv(slon, slat, items[0].lon_deg, items[0].lat_deg)
                _, _, d1 = GEOD.inv(glon, glat, nav[-1].lon_deg, nav[-1].lat_deg)
                if d0 > 50 or d1 > 200:
                    found.append(Finding("wrong verdict", f"route {row['id']}'s mission flies another route "
                                                          f"(home {d0:.0f} m, end {d1:.0f} m off)"))  # fmt: skip
        return found

    return check


def cases() -> list[Case]:
    c = partial(Case, "batch")
    out = []
    stales = ["dem_same_size_mtime_raised", "dem_same_size_mtime_ridge", "dem_same_size_mtime_middle",
              "dem_rewritten_new_mtime", "aux_offset_added", "aux_scale_added", "worldfile_shifted",
              "worldfile_removed", "vrt_source_changed_same_mtime", "vrt_source_changed", "vsizip_absolute",
              "vsizip_relative", "vsicurl_updated", "vsicurl_updated_no_validators",
              "dem_symlink_retargeted", "dem_folder_tile_added", "mission_lowered_by_hand",
              "mission_replaced_by_other_route", "mission_truncated", "mission_low_straight_by_hand",
              "forged_record_no_path_ok", "forged_record_no_path_ok_with_hashes", "zones_changed",
              "clearance_raised"]  # fmt: skip
    out += [c(f"stale_{k}", partial(stale, kind=k)) for k in stales]
    idk = ["zones_good_route", "zones_bad_route", "routes_good_route", "routes_bad_route", "dem_stem_good_route",
           "dem_stem_bad_route", "notes_good_route", "notes_bad_route", "notes_no_path", "traversal",
           "user_summary_csv", "summary_id_upper", "record_named_id"]  # fmt: skip
    out += [c(f"id_{k}", partial(ids, kind=k)) for k in idk]
    recs = ["records_folder_is_file", "out_dir_is_file", "records_folder_symlink_outside",
            "record_symlink_outside_junk", "record_symlink_outside_valid", "mission_symlink_outside", "record_fifo",
            "record_devzero", "record_directory", "record_dangling_symlink", "record_huge_sparse",
            "record_deep_json"]  # fmt: skip
    out += [c(f"rec_{k}", partial(records, kind=k), idle=k in ("record_fifo",)) for k in recs]
    fss = ["full_0k", "full_4k", "full_12k", "full_on_rerun", "readonly_on_rerun"]
    out += [c(f"fs_{k}", partial(filesystems, kind=k), needs=("tmpfs",)) for k in fss]
    rf = ["dup_column_start_lat", "dup_id_column", "dup_setting_column", "whitespace_lines", "crlf_bom",
          "clearance_1e6", "margin_1e7", "clearance_nan", "clearance_inf", "clearance_negative", "margin_nan",
          "seed_nan", "swarm_size_1e9", "iterations_negative", "waypoints_1e9", "start_lat_nan", "start_lat_inf",
          "goal_lon_1e400", "start_lat_hex", "geojson_bool_id", "geojson_numeric_id", "geojson_float_id",
          "geojson_null_id", "geojson_nan_literal", "geojson_clearance_string_huge", "geojson_coords_nan",
          "quoted_newline_id", "empty_file", "header_only", "routes_fifo", "routes_devzero", "zones_fifo",
          "zones_devzero", "zones_directory"]  # fmt: skip
    out += [c(f"routes_{k}", partial(routesfile, kind=k), idle="fifo" in k) for k in rf]
    sch = ["silent", "silent_timeout2", "tls_silent", "ipv6_silent", "closed_port", "tls_closed_port", "port0",
           "port99999", "long_host", "local1", "local0", "experiment_silent"]  # fmt: skip
    out += [c(f"scheduler_{k}", partial(scheduler, kind=k), idle="silent" in k) for k in sch]
    return out
