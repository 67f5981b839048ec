"""The independent reference: raw DEM pixels as the file means them, and missions parsed here.

A :class:`Raster` reads the *intended* band with rasterio (GDAL), applies the band's scale and
offset (the file's own, from its ``.aux.xml`` too, or the ones the case states), converts feet,
and fills each void (a nodata region not touching the raster's edge) with the highest pixel on
its rim. A point is placed on a pixel through the dataset's own affine transform (any rotation
or shear) after pyproj takes it into the raster's CRS. Several tiles: the highest where they
overlap. Legs are sampled with ``tests/raw_pixels.py``'s ``dense_points`` (pyproj geodesics,
every few metres between the written items, the climb-out and the loiter circles).
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from collections import namedtuple
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from pyproj import Geod, Transformer
from rasterio.windows import Window

from .core import Finding

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from tests.raw_pixels import CLIMB, dense_points  # noqa: E402  (the independent sampler the tests use)

GEOD = Geod(ellps="WGS84")
FEET = {"ft": 0.3048, "foot": 0.3048, "feet": 0.3048, "us-ft": 1200 / 3937, "us survey foot": 1200 / 3937}
#: a leg this much below the clearance counts as unsafe (rounding of written altitudes)
TOLERANCE_M = 0.5
Item = namedtuple("Item", "seq frame command lat_deg lon_deg alt_m params")


@dataclass
class Raster:
    """One tile as the file means it (``band`` 1-based; ``scale``/``offset`` None: the file's own)."""

    path: str
    band: int = 1
    scale: float | None = None
    offset: float | None = None
    #: the DEM's CRS where the file has none (what --dem-crs gives)
    crs: str | None = None
    #: where tiles overlap, the lowest priority with data is the terrain (the README: the finest
    #: tile's data, a coarser one filling only what it lacks); equal priorities give the higher
    priority: int = 0

    def sample(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Heights in metres under the points (NaN off the raster or in an edge-touching void)."""
        with warnings.catch_warnings(), rasterio.open(self.path) as ds:
            warnings.simplefilter("ignore")  # NotGeoreferencedWarning: such a file places no pixel (below)
            out = np.full(np.shape(lon), np.nan)
            if ds.transform.is_identity or not np.isfinite(ds.transform.determinant) or ds.transform.determinant == 0:
                return out  # no georeference: the file puts its heights nowhere
            crs = ds.crs if ds.crs is not None else self.crs
            x, y = Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(lon, lat)
            inv = ~ds.transform
            col, row = inv * (np.asarray(x, float), np.asarray(y, float))
            col, row = np.floor(col), np.floor(row)
            ok = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (row >= 0) & (col < ds.width) & (row < ds.height)
            if not ok.any():
                return out
            pad = 64  # the window is grown so that a void under the route has its whole rim
            c0, r0 = max(int(col[ok].min()) - pad, 0), max(int(row[ok].min()) - pad, 0)
            c1, r1 = min(int(col[ok].max()) + pad + 1, ds.width), min(int(row[ok].max()) + pad + 1, ds.height)
            win = Window(c0, r0, c1 - c0, r1 - r0)
            raw = ds.read(self.band, window=win, masked=True)
            h = np.ma.filled(raw.astype(np.float64), np.nan)
            scale = self.scale if self.scale is not None else (ds.scales[self.band - 1] or 1.0)
            offset = self.offset if self.offset is not None else (ds.offsets[self.band - 1] or 0.0)
            unit = (ds.units[self.band - 1] or "").strip().lower() if ds.units else ""
            h = (h * scale + offset) * FEET.get(unit, 1.0)
            edges = (r0 == 0, r1 == ds.height, c0 == 0, c1 == ds.width)
            h = fill_voids_highest(h, edges)
            rr, cc = (row[ok] - r0).astype(int), (col[ok] - c0).astype(int)
            out[ok] = h[rr, cc]
        return out


def fill_voids_highest(h: np.ndarray, edges=(True, True, True, True)) -> np.ndarray:
    """Each void (NaN region) not touching the raster's own edge gets the highest pixel on its rim."""
    voids = np.isnan(h)
    if not voids.any():
        return h
    from scipy.ndimage import binary_dilation, label

    labels, n = label(voids, structure=np.ones((3, 3)))
    sides = [labels[0], labels[-1], labels[:, 0], labels[:, -1]]
    touching = set(np.unique(np.concatenate([s for s, e in zip(sides, edges) if e])).tolist()) if any(edges) else set()
    out = h.copy()
    for k in range(1, n + 1):
        if k in touching:
            continue
        region = labels == k
        rim = binary_dilation(region, structure=np.ones((3, 3))) & ~region & ~voids
        if rim.any():
            out[region] = h[rim].max()
    return out


@dataclass
class Truth:
    """What a mission is judged against: the tiles (where they overlap, the highest of those of
    the best priority), the clearance and the zones as ``(lat, lon, radius_m)``."""

    tiles: list[Raster]
    clearance_m: float = 50.0
    zones: list = field(default_factory=list)

    def ground(self, lon, lat) -> np.ndarray:
        lon, lat = np.asarray(lon, float), np.asarray(lat, float)
        h = np.full(lon.shape, np.nan)
        best = np.full(lon.shape, np.inf)
        for t in self.tiles:
            v = t.sample(lon, lat)
            has = np.isfinite(v)
            better, same = has & (t.priority < best), has & (t.priority == best)
            h = np.where(better, v, np.where(same, np.fmax(h, v), h))
            best = np.where(better, t.priority, best)
        return h

    def with_(self, **changes) -> Truth:
        d = dict(tiles=self.tiles, clearance_m=self.clearance_m, zones=self.zones)
        d.update(changes)
        return Truth(**d)


# ----------------------------------------------------------------------------- missions, read here


def read_mission(path: Path) -> list[Item]:
    """A QGC WPL 110, a QGroundControl .plan, or mavplan's GeoJSON (its items as Points with
    seq, command and alt_amsl_m), parsed here (not by mavplan)."""
    text = path.read_text()
    if text.lstrip().startswith("{"):
        doc = json.loads(text)
        if doc.get("type") == "FeatureCollection":
            pts = [f for f in doc["features"] if f["geometry"] and f["geometry"]["type"] == "Point"
                   and "seq" in f["properties"]]  # fmt: skip
            pts.sort(key=lambda f: f["properties"]["seq"])
            return [Item(int(f["properties"]["seq"]), 0, int(f["properties"]["command"]),
                         float(f["geometry"]["coordinates"][1]), float(f["geometry"]["coordinates"][0]),
                         float(f["properties"]["alt_amsl_m"]), (0.0,) * 4) for f in pts]  # fmt: skip
        home = doc["mission"]["plannedHomePosition"]
        items = [Item(0, 0, 16, float(home[0]), float(home[1]), float(home[2]), (0.0,) * 4)]
        for it in doc["mission"]["items"]:
            p = [float("nan") if v is None else float(v) for v in it["params"]]
            items.append(Item(len(items), int(it["frame"]), int(it["command"]), p[4], p[5], p[6], tuple(p[:4])))
        return items
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise ValueError("not a QGC WPL 110 file")
    items = []
    for ln in lines[1:]:
        c = ln.split("\t")
        if len(c) != 12:
            raise ValueError(f"a line of {len(c)} columns")
        items.append(Item(int(c[0]), int(c[2]), int(c[3]), float(c[8]), float(c[9]), float(c[10]),
                          tuple(float(v) for v in c[4:8])))  # fmt: skip
    return items


def _amsl_items(items: list[Item], truth: Truth) -> tuple[list[Item], float | None]:
    """The mission in frame 0 (above-home frames 3/6 from item 0's altitude; frames 10/11 by
    their own height above the raw ground under each item), and the lowest height above the
    ground a terrain-frame item asks for (None without one)."""
    home_alt = items[0].alt_m
    out, lowest_rel = [], None
    for it in items:
        alt = it.alt_m
        if it.frame in (3, 6):
            alt = it.alt_m + home_alt
        elif it.frame in (10, 11):
            g = float(truth.ground([it.lon_deg], [it.lat_deg])[0])
            alt = it.alt_m + g
            if it.seq > 0 and it.command in (16, 17, 31):
                lowest_rel = it.alt_m if lowest_rel is None else min(lowest_rel, it.alt_m)
        out.append(it._replace(frame=0, alt_m=alt))
    return out, lowest_rel


def judge_items(items: list[Item], truth: Truth, what: str) -> list[Finding]:
    """Unsafe findings of a mission that was reported good: legs closer than the clearance to
    the raw pixels, inside a zone, or off the DEM."""
    found = []
    nav = [it for it in items[1:] if it.command in (16, 17, 22, 31)]
    if len(nav) < 2:
        return [Finding("wrong verdict", f"{what}: fewer than two navigation items, yet reported good")]
    bad = [it for it in items if not all(map(math.isfinite, (it.lat_deg, it.lon_deg, it.alt_m)))]
    if bad:
        return [Finding("unsafe", f"{what}: item {bad[0].seq} has a non-finite position, yet reported good")]
    amsl, lowest_rel = _amsl_items(items, truth)
    home_ground = float(truth.ground([items[0].lon_deg], [items[0].lat_deg])[0])
    if not math.isfinite(home_ground):
        return [Finding("unsafe", f"{what}: home is off the DEM's data")]
    pts = dense_points(amsl, home_ground, step_m=3.0)
    climb = _climb_out(amsl, home_ground)
    ground = truth.ground(pts[:, 1], pts[:, 0])
    off = ~np.isfinite(ground)
    if off.any():
        k = int(np.argmax(off))
        found.append(Finding("unsafe", f"{what}: flies off the DEM's data at {pts[k, 0]:.5f},{pts[k, 1]:.5f}"))
    if (~off).any():
        margin = pts[~off, 2] - ground[~off]
        k = int(np.argmin(margin))
        if margin[k] < truth.clearance_m - TOLERANCE_M:
            la, lo = pts[~off][k, :2]
            found.append(Finding("unsafe", f"{what}: {margin[k]:.1f} m above the raw pixels at {la:.5f},{lo:.5f} "
                                           f"(clearance {truth.clearance_m:g} m)"))  # fmt: skip
    if len(climb):  # the climb-out itself: above the ground once past the runway, and in no zone
        cg = truth.ground(climb[:, 1], climb[:, 0])
        past = climb[:, 3] > 150.0
        under = past & np.isfinite(cg) & (climb[:, 2] < cg - TOLERANCE_M)
        if under.any():
            k = int(np.argmax(under))
            found.append(Finding("unsafe", f"{what}: the climb-out meets the ground at {climb[k, 0]:.5f},"
                                           f"{climb[k, 1]:.5f}"))  # fmt: skip
        pts = np.vstack([pts, climb[:, :3]])  # (for the zones below)
    if lowest_rel is not None and lowest_rel < truth.clearance_m - TOLERANCE_M:
        found.append(Finding("unsafe", f"{what}: a terrain-frame item {lowest_rel:g} m above the ground"))
    for zlat, zlon, zr in truth.zones:
        n = len(pts)
        _, _, d = GEOD.inv(np.full(n, zlon), np.full(n, zlat), pts[:, 1], pts[:, 0])
        inside = zr - d.min()
        if inside > TOLERANCE_M:
            found.append(Finding("unsafe", f"{what}: {inside:.0f} m inside the zone at {zlat:.4f},{zlon:.4f}"))
    return found


def _climb_out(amsl: list[Item], home_ground: float, step_m: float = 3.0) -> np.ndarray:
    """(lat, lon, alt, distance from home) every ``step_m`` of the climb from home on the first
    leg's course at the steepest climb, up to the takeoff altitude (as ``dense_points`` has it)."""
    nav = [it for it in amsl[1:] if it.command in (16, 17, 22, 31)]
    if len(nav) < 2 or nav[0].command != 22:
        return np.zeros((0, 4))
    target = nav[2] if nav[1].command == 31 and len(nav) > 2 else nav[1]
    home = amsl[0]
    course, _, _ = GEOD.inv(home.lon_deg, home.lat_deg, target.lon_deg, target.lat_deg)
    run = max((nav[0].alt_m - home_ground) / CLIMB, 0.0)
    d = np.arange(0.0, run, step_m)
    if not d.size:
        return np.zeros((0, 4))
    n = d.size
    lon, lat, _ = GEOD.fwd(np.full(n, home.lon_deg), np.full(n, home.lat_deg), np.full(n, course), d)
    return np.column_stack([lat, lon, home_ground + CLIMB * d, d])


def judge_mission_file(path: Path, truth: Truth, what: str | None = None) -> list[Finding]:
    what = what or path.name
    if not path.is_file():
        return [Finding("wrong verdict", f"{what} was reported written but is not there")]
    try:
        items = read_mission(path)
    except (ValueError, KeyError, TypeError, IndexError, OSError) as exc:
        return [Finding("wrong verdict", f"{what} reported good but unreadable here: {exc}")]
    return judge_items(items, truth, what)


def zones_geojson(zones: list) -> str:
    """``(lat, lon, radius_m)`` zones as the GeoJSON mavplan reads."""
    feats = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]},
              "properties": {"radius_m": r, "name": f"Z{i + 1}"}} for i, (lat, lon, r) in enumerate(zones)]  # fmt: skip
    return json.dumps({"type": "FeatureCollection", "features": feats})


def judge_batch(folder: Path, spec, rc: int | None) -> list[Finding]:
    """A batch's claims, judged: every route its summary calls ok has a mission that is safe
    against the DEM as it reads now (with the route's own zones and clearance), and the routes
    the case expects not to be ok are not."""
    import csv

    if rc not in (0, 1):
        return []
    out = folder / spec.batch_dir
    summary = out / "summary.csv"
    if not summary.is_file():
        return [Finding("wrong verdict", f"exit {rc} and no {spec.batch_dir}/summary.csv")]
    with open(summary, newline="") as f:
        rows = list(csv.DictReader(f))
    found = []
    seen = set()
    for row in rows:
        rid, status = row.get("id", ""), row.get("status", "")
        seen.add(rid)
        exp = spec.route_expect.get(rid, spec.route_expect.get("*"))
        if status == "ok":
            zones, clearance = spec.routes.get(rid, (spec.truth.zones, spec.truth.clearance_m))
            truth = spec.truth.with_(zones=zones, clearance_m=clearance)
            found += judge_mission_file(out / (row.get("mission") or f"{rid}.waypoints"), truth, f"route {rid}")
            if exp in ("not ok", "bad input"):
                found.append(Finding("wrong verdict", f"route {rid} reported ok"))
        elif exp == "ok":
            found.append(Finding("wrong verdict", f"route {rid} is {status}: {row.get('reason', '')[:80]}"))
        elif exp == "bad input" and status != "bad input":
            found.append(Finding("wrong verdict", f"route {rid} is {status!r}, not bad input"))
    for rid, exp in spec.route_expect.items():
        if rid not in seen and exp == "ok":
            found.append(Finding("wrong verdict", f"route {rid} is missing from the summary"))
    all_ok = bool(rows) and all(r.get("status") == "ok" for r in rows)
    if rc == 0 and rows and not all_ok:
        found.append(Finding("wrong verdict", "exit 0 though not every route has a mission"))
    if rc == 1 and all_ok:
        found.append(Finding("wrong verdict", "exit 1 though every route is ok"))
    return found
