"""Many routes over one DEM mosaic: ``mavplan batch``.

A routes file (:func:`read_routes`: CSV or GeoJSON) gives each route's id, start and goal,
and optionally its altitudes, zones and planner settings under their scenario-file names.
:func:`run_batch` plans each one with :func:`plan_route`, the one job function, wherever
:func:`~mavplan.executors.map_jobs` runs it (the process pool or a Dask cluster). A job
carries only paths and numbers: each worker reads the DEM window its route needs from the
paths (local files, or ``/vsicurl/`` and ``/vsis3/`` Cloud-Optimised GeoTIFFs all workers
can reach), so no terrain travels with a task. A job's result depends on the job alone,
so every scheduler writes the same missions.

Each route's outcome is kept in ``DIR/.mavplan-batch/<id>.json`` as it arrives, with the
content hash of its inputs (:func:`route_key`: the bytes of every file the DEM is made of,
:mod:`~mavplan.provenance`), its mission file's own SHA-256 and a seal over the whole record.
A rerun skips a route only when its key, its mission's bytes and the seal all match; a key
that cannot be verified (a remote DEM whose server gives no ETag) has the kept mission
re-checked against the DEM as it now reads before it is trusted. A killed batch resumes
where it stopped. Records are read only as regular files of that folder, never through a
link, and within a size bound.

The batch touches only what it wrote: ``.mavplan-batch/.manifest.json`` lists its files, and
a route whose mission file would replace one of the batch's inputs (the routes file, a zones
file, a file of the DEM) or a file the manifest does not list is that route's error, the
file left alone. Missions and records are written atomically and never through a link. A
route's bad input or failure, or a mission that cannot be written (a full disk), is recorded
and never stops the others. ``summary.csv`` and ``summary.geojson`` are written last, from
every route's result; a record, summary or manifest that cannot be written is in
:attr:`BatchReport.write_errors`.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import stat
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .dem import VSI_NETWORK, dem_files, is_vsi
from .errors import InputError, MavplanError, MavplanWarning
from .executors import Scheduler, map_jobs
from .fileio import (
    MAX_FILE_BYTES,
    as_number,
    check_folder,
    load_json,
    parse_float,
    parse_int,
    read_text,
    replace_file,
    shown,
)
from .formats import EXTENSIONS, FORMATS, mission_text
from .planner import PlanSettings
from .problem import GeoPoint
from .provenance import DigestCache, Identity, dem_identity, small_file_digest

#: the columns (CSV) or properties (GeoJSON) every route has
REQUIRED = ("id", "start_lat", "start_lon", "goal_lat", "goal_lon")
OPTIONAL = ("start_alt", "goal_alt", "zones")
SETTINGS = tuple(f.name for f in fields(PlanSettings))
#: a route id is a file name: letters, digits, '.', '_' and '-', not starting with '.'
_ID = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,99}$")
MAX_ROUTES = 100_000
#: what summary.csv holds for each route, in order
SUMMARY_FIELDS = (
    "id", "status", "written", "mission", "reason", "cost", "length", "altitude", "collision", "danger",
    "turn", "climb", "length_km", "min_clearance_m", "seconds", "key",
)  # fmt: skip
RECORDS = ".mavplan-batch"
#: in the records folder (hidden names: no route id starts with '.'): the files the batch wrote,
#: and the digest cache of its DEM files (:class:`~mavplan.provenance.DigestCache`)
MANIFEST, DIGESTS = ".manifest.json", ".digests.json"
#: a record is a few kB; anything larger is not one
MAX_RECORD_BYTES = 1 << 20
#: the largest zones file read (as :func:`mavplan.zones.read_zones_geojson` reads it)
MAX_ZONES_BYTES = 16 * 2**20
#: what a record's status may be (an "error" is never trusted: it may be passing)
STATUSES = ("ok", "no path", "unsafe", "bad input", "error")
#: formats whose kept mission can be read back and re-checked against the DEM
RECHECKABLE = ("wpl", "plan")
#: optimiser runs a route may take while its best path is infeasible (a count, not the plan
#: command's time limit: a batch's missions then do not depend on how busy its workers are)
BATCH_MAX_RUNS = 3
#: ids whose mission file would be the summary's
RESERVED_IDS = ("summary",)


@dataclass
class Route:
    """One route of a routes file: its id, where it starts and ends, and what it changes."""

    id: str
    start: GeoPoint
    goal: GeoPoint
    #: a zones GeoJSON, resolved against the routes file's folder
    zones: str | None = None
    #: planner settings by scenario-file name, as typed values
    settings: dict = field(default_factory=dict)


@dataclass
class BadRoute:
    """A route whose inputs were refused: recorded, never planned."""

    id: str
    reason: str


@dataclass
class RouteJob:
    """Everything one route's plan needs, as paths and numbers (picklable, small)."""

    route: Route
    dem_paths: tuple[str, ...]
    settings: PlanSettings
    fmt: str
    key: str
    #: a kept mission's text to re-check against the DEM before planning (its inputs could not
    #: be verified unchanged), and the result it was recorded with
    kept: str | None = None
    previous: RouteResult | None = None


@dataclass
class RouteResult:
    """One route's outcome: ``status`` "ok" (mission written), "no path", "unsafe" (the best
    path failed the check), "bad input" or "error"; the mission file's text when ok."""

    id: str
    status: str
    key: str
    reason: str = ""
    terms: dict = field(default_factory=dict)
    length_km: float | None = None
    min_clearance_m: float | None = None
    seconds: float = 0.0
    #: start, waypoints and goal as [lon, lat, alt AMSL] (GeoJSON order)
    path: list = field(default_factory=list)
    text: str | None = None
    #: the kept mission passed the check against the DEM as it now reads (not planned again)
    rechecked: bool = False

    @property
    def written(self) -> bool:
        return self.status == "ok"


# ----------------------------------------------------------------------------- reading routes


def read_routes(path: str | Path) -> list[Route | BadRoute]:
    """The routes of a CSV or GeoJSON file, in file order; a row with bad values is a
    :class:`BadRoute` (with its reason), not an error of the whole file.

    Raises:
        InputError: a file that is not a routes file at all (no header, missing required
            columns, not a FeatureCollection of LineStrings, too many routes).
    """
    p = Path(path)
    text = read_text(p, "routes file").removeprefix("\ufeff")  # (a spreadsheet's byte-order mark)
    if p.suffix.lower() in (".geojson", ".json"):
        rows = _geojson_rows(text, p.name)
    else:
        rows = _csv_rows(text, p.name)
    if len(rows) > MAX_ROUTES:
        raise InputError(f"{p.name}: {len(rows)} routes; at most {MAX_ROUTES} in one batch")
    routes: list[Route | BadRoute] = []
    seen: set[str] = set()
    for where, row in rows:
        rid = _id_of(row.get("id")) or ""
        try:
            # (a bad row's id counts too: ids name the files, and some file systems ignore case)
            if rid and rid.casefold() in seen:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is used twice (ignoring case)")
            seen.add(rid.casefold())
            if rid.casefold() in RESERVED_IDS:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is the name of the batch's summary")
            routes.append(_route(row, p.parent, f"{p.name}: {where}"))
        except InputError as exc:
            routes.append(BadRoute(rid or f"({where})", str(exc)))
    return routes


def _id_of(value) -> str | None:
    """A route's id as text: a string (stripped) or an integer, as a GeoJSON may type it; None
    for any other kind (a boolean is not an id: ``true`` would name a file "True")."""
    if isinstance(value, str):
        return value.strip()
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) < 10**100:
        return str(value)
    return None


def _csv_rows(text: str, name: str) -> list[tuple[str, dict]]:
    reader = csv.DictReader(io.StringIO(text, newline=""), strict=True)
    try:
        header = reader.fieldnames or []
        twice = sorted({c for c in header if header.count(c) > 1})
        if twice:  # (csv would keep the last and drop the others without a word)
            raise InputError(f"{name}: the header names column(s) {', '.join(map(repr, twice[:5]))} more than once")
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise InputError(f"{name}: the header lacks {', '.join(missing)} (needs {','.join(REQUIRED)})")
        unknown = [c for c in header if c not in (*REQUIRED, *OPTIONAL, *SETTINGS)]
        if unknown:
            raise InputError(f"{name}: unknown column(s) {', '.join(map(repr, unknown[:5]))}; the planner settings"
                             f" are {', '.join(SETTINGS)}")  # fmt: skip
        rows = []
        for row in reader:
            cells = [v for k, v in row.items() if k is not None] + list(row.get(None) or [])
            if not any(v.strip(" \t") for v in cells if isinstance(v, str)):
                continue  # a blank line, or one of spaces, tabs and commas only
            if None in row or any(v is None for v in row.values()):
                rows.append((f"line {reader.line_num}", {"id": row.get("id"), "_bad": "the wrong number of columns"}))
                continue
            rows.append((f"line {reader.line_num}", row))
    except csv.Error as exc:
        raise InputError(f"{name}: line {reader.line_num}: {exc}") from None
    return rows


def _geojson_rows(text: str, name: str) -> list[tuple[str, dict]]:
    doc = load_json(text, name)
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" or not isinstance(doc.get("features"), list):
        raise InputError(f"{name}: a routes GeoJSON must be a FeatureCollection of LineString features")
    rows = []
    for i, f in enumerate(doc["features"]):
        where = f"feature {i}"
        props = f.get("properties") if isinstance(f, dict) else None
        geom = f.get("geometry") if isinstance(f, dict) else None
        row = dict(props) if isinstance(props, dict) else {}
        coords = geom.get("coordinates") if isinstance(geom, dict) and geom.get("type") == "LineString" else None
        if (
            not isinstance(coords, list)
            or len(coords) < 2
            or not all(isinstance(c, list) and len(c) >= 2 for c in (coords[0], coords[-1]))
        ):
            rows.append((where, {"id": row.get("id"), "_bad": "needs a LineString geometry of two or more points"}))
            continue
        (row["start_lon"], row["start_lat"]), (row["goal_lon"], row["goal_lat"]) = coords[0][:2], coords[-1][:2]
        unknown = [k for k in row if k not in (*REQUIRED, *OPTIONAL, *SETTINGS)]
        if unknown:
            row["_bad"] = f"unknown propert{'y' if len(unknown) == 1 else 'ies'} {', '.join(map(repr, unknown[:5]))}"
        rows.append((where, row))
    return rows


def _route(row: dict, base: Path, where: str) -> Route:
    if "_bad" in row:
        raise InputError(f"{where}: {row['_bad']}")
    rid = _id_of(row.get("id"))
    if rid is None:
        raise InputError(f"{where}: id must be text or an integer (it names a file), got {shown(row.get('id'))}")
    if not _ID.match(rid):
        raise InputError(f"{where}: id {rid[:40]!r} must be 1-100 letters, digits, '.', '_' or '-' (it names a file)")

    def value(key: str):
        v = row.get(key)
        return None if v is None or (isinstance(v, str) and not v.strip()) else v

    def point(prefix: str) -> GeoPoint:
        names = [f"{prefix}_{k}" for k in ("lat", "lon", "alt")]
        vals = [value(n) for n in names]
        if vals[0] is None or vals[1] is None:
            raise InputError(f"{where}: {prefix}_lat and {prefix}_lon are required")
        nums = [_number(v, f"{where}: {n}") for n, v in zip(names, vals) if v is not None]
        return GeoPoint.from_sequence(nums, f"{where}: {prefix}")

    start, goal = point("start"), point("goal")
    zones = value("zones")
    if zones is not None:
        z = str(zones).strip()
        zones = z if is_vsi(z) else os.path.abspath(base / z)  # (workers elsewhere get the whole path)
    settings = {k: _setting(k, row[k], where) for k in SETTINGS if value(k) is not None}
    try:
        PlanSettings().updated(**settings)  # refuse a bad value here, with the route's name
    except (TypeError, ValueError, OverflowError) as exc:  # a value of a kind no check expects
        raise InputError(f"{where}: a planner setting has a value of the wrong kind ({exc})") from None
    return Route(rid, start, goal, zones, settings)


def _number(v, what: str) -> float:
    """A cell (text) or a GeoJSON value as a finite float, by the project's own number rules."""
    x = parse_float(v) if isinstance(v, str) else None
    if x is None and not isinstance(v, str):
        try:
            x = as_number(v, what)
        except InputError:
            pass
    if x is None:
        raise InputError(f"{what} must be a finite number, got {shown(v)}")
    return x


def _setting(key: str, raw, where: str):
    """A setting's value typed as PlanSettings holds it (CSV cells are text; a GeoJSON's
    numbers and booleans must already be of the setting's kind)."""
    default = getattr(PlanSettings(), key)
    if not isinstance(raw, str):
        if isinstance(default, float) and not isinstance(raw, bool) and isinstance(raw, (int, float)):
            return _number(raw, f"{where}: {key}")
        if isinstance(raw, int) and not isinstance(raw, bool) and abs(raw) >= 2**63:
            raise InputError(f"{where}: {key} {str(raw)[:40]} is out of range")
        if isinstance(raw, (list, dict)):
            raise InputError(f"{where}: {key} must be a single value, got {str(raw)[:40]}")
        return raw
    text = raw.strip()
    if isinstance(default, bool):
        if text.lower() not in ("true", "false"):
            raise InputError(f"{where}: {key} must be true or false, got {text[:40]!r}")
        return text.lower() == "true"
    if key == "waypoints" and text.lower() == "auto":
        return "auto"
    if isinstance(default, int) or key in ("waypoints", "evaluations", "dem_band", "max_runs"):
        value = parse_int(text)  # (its range is the planner's check)
        if value is None:
            raise InputError(f"{where}: {key} must be an integer, got {text[:40]!r}")
        return value
    if isinstance(default, float):
        return _number(text, f"{where}: {key}")
    return text.lower() if key in ("algorithm", "frame", "end") else text


# ----------------------------------------------------------------------------- one route


def route_key(route: Route, dem: Identity, settings: PlanSettings, fmt: str) -> tuple[str, bool]:
    """The content hash of everything a route's mission depends on, and whether all of it
    could be verified: the route, its zones file's bytes, the DEM's identity (``dem``, from
    :func:`~mavplan.provenance.dem_identity`: the bytes of every file GDAL reads for it, or
    a remote file's ETag or Last-Modified with its size), the settings, the format and
    mavplan's version. Equal verified keys give equal missions.

    Raises:
        InputError: a local zones file that is missing, not a regular file (a FIFO, ``/dev/zero``) or too large.
    """
    from . import __version__

    zones, verified = route.zones, dem.verified
    if zones and not is_vsi(zones):
        # a local zones file by its bytes (the routes file may move), read within a bound
        zones = small_file_digest(zones, "zones file", MAX_ZONES_BYTES)
    elif zones:
        verified = False  # a URL says nothing of its content
    doc = {
        "route": {"id": route.id, "start": asdict(route.start), "goal": asdict(route.goal)},
        "zones": zones,
        "dems": dem.parts,
        "settings": asdict(settings),
        "format": fmt,
        "mavplan": __version__,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:32], verified


#: what a job sets for GDAL: remote files are read afresh, not from what this process read of
#: them before (a long-lived worker would otherwise plan a changed /vsicurl/ DEM on its old bytes)
_FRESH_READS = {"CPL_VSIL_CURL_NON_CACHED": ":".join(VSI_NETWORK)}


def plan_route(job: RouteJob) -> RouteResult:
    """Plan one route: the job function of a batch, pure (its result depends on ``job`` only,
    but for ``seconds``) and safe to run on any worker. Never raises for the route's own
    failure: it is the result's status and reason.

    A job with a kept mission (``job.kept``) first re-checks it against the DEM as it reads
    now; only if it passes is its recorded result returned (``rechecked``), else it is planned.
    """
    import rasterio

    with rasterio.Env(**_FRESH_READS):
        if job.kept is not None and job.previous is not None:
            kept = _recheck(job)
            if kept is not None:
                return kept
        return _plan(job)


def _recheck(job: RouteJob) -> RouteResult | None:
    """The kept mission's recorded result if it passes the check against the DEM as it reads
    now, with the route's zones and clearance; None: plan the route again."""
    from .check import check_against_dem
    from .formats.qgcplan import parse_plan
    from .formats.wpl import parse_wpl
    from .zones import read_zones_geojson

    r, s, t0 = job.route, job.settings, time.perf_counter()
    try:
        items = parse_wpl(job.kept, r.id) if job.fmt == "wpl" else parse_plan(load_json(job.kept, r.id), r.id)
        zones = read_zones_geojson(r.zones) if r.zones else []
        check, _ = check_against_dem(items, list(job.dem_paths), zones=zones, clearance_m=s.clearance_m,
                                     dem_crs=s.dem_crs, dem_band=s.dem_band)  # fmt: skip
    except Exception:  # unreadable, or a DEM that cannot be read now: planning says why
        return None
    if not check.ok:
        return None
    return dataclasses.replace(job.previous, key=job.key, text=None, rechecked=True, seconds=time.perf_counter() - t0)


def _plan(job: RouteJob) -> RouteResult:
    from .planner import plan_mission
    from .zones import read_zones_geojson

    r, t0 = job.route, time.perf_counter()
    try:
        zones = read_zones_geojson(r.zones) if r.zones else []
        plan = plan_mission(list(job.dem_paths), r.start, r.goal, zones, job.settings)
    except MavplanError as exc:
        from .seed import NoPathError

        status = "no path" if isinstance(exc, NoPathError) else "bad input" if isinstance(exc, InputError) else "error"
        return RouteResult(r.id, status, job.key, reason=str(exc), seconds=time.perf_counter() - t0)
    except Exception as exc:  # one route's bug must not end the batch; it is recorded
        return RouteResult(r.id, "error", job.key, reason=f"{type(exc).__name__}: {exc}",
                           seconds=time.perf_counter() - t0)  # fmt: skip
    summary = plan.summary()
    result = RouteResult(
        r.id,
        "ok" if plan.feasible else "unsafe",
        job.key,
        reason="" if plan.feasible else "; ".join(plan.check.problems) or "it fails the check",
        terms=summary["cost"],
        length_km=summary["path_km"],
        min_clearance_m=summary["check"]["min_clearance_m"],
        path=[[float(lo), float(la), float(al)] for lo, la, al in zip(plan.lon_deg, plan.lat_deg, plan.alt_amsl_m)],
    )
    if plan.feasible:
        result.text = mission_text(plan.items, job.fmt, name=r.id, zones=plan.problem.zones,
                                   terrain_amsl=plan.problem.terrain.amsl_at)  # fmt: skip
    result.seconds = time.perf_counter() - t0
    return result


# ----------------------------------------------------------------------------- the batch


@dataclass
class BatchReport:
    """What a batch did: every route's result (file order), how many were planned now, how
    many skipped as unchanged and how many kept after a re-check, the summaries written, and
    the files that could not be written (records, summaries, the manifest: one line each)."""

    results: list[RouteResult]
    planned: int
    skipped: int
    seconds: float
    outputs: list[Path]
    rechecked: int = 0
    write_errors: list[str] = field(default_factory=list)

    @property
    def summary_written(self) -> bool:
        """summary.csv, the batch's result, is there (without it a run has no result)."""
        return any(p.name == "summary.csv" for p in self.outputs)

    @property
    def all_written(self) -> bool:
        return all(r.written for r in self.results) and not self.write_errors

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.results:
            out[r.status] = out.get(r.status, 0) + 1
        return out


def run_batch(
    routes_path: str | Path,
    dem_paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    fmt: str = "wpl",
    settings: dict | None = None,
    scheduler: Scheduler | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BatchReport:
    """Plan every route of ``routes_path`` over ``dem_paths`` and write ``out_dir/<id>.<ext>``,
    ``summary.csv`` and ``summary.geojson`` (see the module docstring).

    ``settings``: planner settings for every route (a route's own columns win over them).

    Raises:
        InputError: a routes file, DEM list, format or folder that is unusable as a whole
            (a records folder that is a file, summaries the batch did not write, a manifest
            that cannot be written): nothing is written then.
    """
    t0 = time.perf_counter()
    if fmt not in FORMATS:
        raise InputError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out = check_folder(out_dir, "--out-dir folder")
    dems = dem_files(dem_paths)
    if not dems:
        raise InputError("no DEM: give --dem (files, a folder, or /vsicurl/ URLs)")
    base = PlanSettings().updated(max_runs=BATCH_MAX_RUNS).updated(**(settings or {}))
    ext = next(e for e, f in EXTENSIONS.items() if f == fmt)
    routes = read_routes(routes_path)
    folder = _BatchFolder(out)
    try:
        return _run(folder, routes, Path(routes_path), dems, base, fmt, ext, scheduler, workers, progress, t0)
    finally:
        folder.close()


def _run(folder: _BatchFolder, routes, routes_path: Path, dems, base, fmt, ext, scheduler, workers, progress, t0):
    dem = dem_identity(dems, folder.cache)
    folder.add_input(routes_path, "the routes file")
    for f in dem.files:
        folder.add_input(f, "a file of the DEM")
    for route in routes:
        if isinstance(route, Route) and route.zones and not is_vsi(route.zones):
            folder.add_input(route.zones, f"the zones file of route {route.id}")
    summaries = ("summary.csv", "summary.geojson")
    for name in summaries:  # (the whole batch's outputs: refused as a whole)
        if (why := folder.conflict(name)) is not None:
            raise InputError(f"--out-dir: {why}")

    results: list[RouteResult | None] = [None] * len(routes)
    jobs: list[tuple[int, RouteJob]] = []
    kept_sha: dict[str, str] = {}  # the mission hash of each route whose kept mission is re-checked
    skipped = 0
    good_ids = {r.id.casefold() for r in routes if isinstance(r, Route)}

    def refused(i: int, rid: str, reason: str) -> None:
        results[i] = RouteResult(rid, "bad input", "", reason=reason)
        if _ID.match(rid) and rid.casefold() not in good_ids and rid.casefold() not in RESERVED_IDS:
            folder.forget(f"{rid}{ext}", rid)  # what it held no longer stands for the route's inputs

    for i, route in enumerate(routes):
        if isinstance(route, BadRoute):
            refused(i, route.id, route.reason)
            continue
        try:
            s = base.updated(**route.settings)
            key, verified = route_key(route, dem, s, fmt)
        except InputError as exc:
            good_ids.discard(route.id.casefold())
            refused(i, route.id, str(exc))
            continue
        name = f"{route.id}{ext}"
        why = folder.conflict(name)
        if why is not None:  # never replace or delete what the batch did not write
            results[i] = RouteResult(route.id, "error", key, reason=why)
            continue
        previous, sha, text = folder.previous(route.id, key, name)
        if previous is not None and verified:
            results[i] = previous
            skipped += 1
        elif previous is not None and fmt in RECHECKABLE and text is not None:
            kept_sha[route.id] = sha
            jobs.append((i, RouteJob(route, tuple(dems), s, fmt, key, kept=text, previous=previous)))
        else:  # (a "no path" record over a DEM that cannot be verified too: it may have a path now)
            jobs.append((i, RouteJob(route, tuple(dems), s, fmt, key)))
    folder.claim([f"{job.route.id}{ext}" for _, job in jobs] + list(summaries))

    def arrived(j: int, result: RouteResult) -> None:
        i, job = jobs[j]
        name, sha = f"{result.id}{ext}", None
        try:
            if result.rechecked:
                sha = kept_sha[result.id]
            elif result.text is not None:
                sha = folder.put(name, result.text.encode())
            else:
                folder.forget(name)
        except InputError as exc:  # a full disk, a read-only file system, a folder in its place
            folder.forget(name)  # (an old mission would no longer stand for the route's inputs)
            result = RouteResult(result.id, "error", result.key, reason=f"cannot write its mission: {exc}",
                                 seconds=result.seconds)  # fmt: skip
        results[i] = result
        folder.put_record(result, sha)

    def lost(j: int, exc: BaseException) -> RouteResult:
        route = jobs[j][1].route
        return RouteResult(route.id, "error", jobs[j][1].key, reason=f"its worker was lost ({type(exc).__name__})")

    try:
        map_jobs(plan_route, [job for _, job in jobs], scheduler=scheduler, workers=workers, progress=progress,
                 on_result=arrived, on_error=lost)  # fmt: skip
    except BaseException:  # (Ctrl-C: the missions written so far are listed with their digests)
        folder.save()
        raise
    final = [r for r in results if r is not None]
    written = []
    for name, text in (("summary.csv", summary_csv_text(final, ext)),
                       ("summary.geojson", json.dumps(summary_geojson_doc(final, ext), indent=1) + "\n")):  # fmt: skip
        try:
            folder.put(name, text.encode())
            written.append(folder.out / name)
        except InputError as exc:
            folder.errors.append(f"summary: {exc}")
            folder.forget(name)  # not a summary of an earlier run in its place
    folder.save()
    rechecked = sum(r.rechecked for r in final)
    return BatchReport(final, len(jobs) - rechecked, skipped, time.perf_counter() - t0, written, rechecked,
                       list(folder.errors))  # fmt: skip


class _BatchFolder:
    """The out-dir as a batch keeps it: the records folder (a real folder of its own: a link in
    its place is replaced by one; its files are read only as regular files, never through a
    link, within a size bound), the manifest of the files the batch wrote, the digest cache,
    and the inputs no output may replace. Writes never follow a link
    (:func:`~mavplan.fileio.replace_file`)."""

    def __init__(self, out: Path) -> None:
        """Read what the out-dir holds; nothing is created or changed before :meth:`claim`.

        Raises:
            InputError: a records folder that is not a folder.
        """
        self.out, self.records = out, out / RECORDS
        self.fd: int | None = None
        self.inputs: dict[tuple[int, int], str] = {}
        self.errors: list[str] = []
        self.link = False  # a link in the records folder's place, replaced at the claim
        try:
            st = os.lstat(self.records)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise InputError(f"cannot look at the records folder {self.records}: {exc.strerror or exc}") from None
        if st is not None and stat.S_ISLNK(st.st_mode):
            self.link, st = True, None  # (what it points to is not the batch's: not read, never written)
        if st is not None and not stat.S_ISDIR(st.st_mode):
            raise InputError(f"{self.records} exists and is not a folder; the batch keeps its records there "
                             "(move it away)")  # fmt: skip
        if st is not None:
            self._open()
        self.manifest = self._manifest()
        self.saved_manifest = dict(self.manifest)
        self.cache = DigestCache.from_bytes(self.read(DIGESTS, 64 * MAX_RECORD_BYTES))

    def _open(self) -> None:
        try:
            self.fd = os.open(self.records, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except OSError as exc:
            raise InputError(f"cannot open the records folder {self.records}: {exc.strerror or exc}") from None

    def _make(self) -> None:
        """The out-dir and its records folder, made now (a link in the folder's place goes, its target left alone)."""
        if self.fd is not None:
            return
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            if self.link:
                os.unlink(self.records)
                warnings.warn(f"{self.records} was a symbolic link; the batch keeps its records in a folder of its "
                              "own there now (the link's target is left as it was)", MavplanWarning,
                              stacklevel=4)  # fmt: skip
                self.link = False
            self.records.mkdir(exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the records folder {self.records}: {exc.strerror or exc}") from None
        self._open()

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    # ---- reading, never through a link

    def read(self, name: str, max_bytes: int = MAX_RECORD_BYTES) -> bytes | None:
        """A file of the records folder, or None: missing, a link, not a regular file (a FIFO,
        a device), larger than ``max_bytes`` or unreadable."""
        return None if self.fd is None else _read_regular(name, max_bytes, self.fd)

    def mission_bytes(self, name: str) -> bytes | None:
        return _read_regular(str(self.out / name), MAX_FILE_BYTES)

    def _manifest(self) -> dict[str, str | None]:
        data = self.read(MANIFEST, 64 * MAX_RECORD_BYTES)
        try:
            doc = json.loads(data) if data else {}
        except (ValueError, RecursionError):
            doc = {}  # (then no file counts as the batch's: none is replaced or deleted)
        files = doc.get("files") if isinstance(doc, dict) else None
        if not isinstance(files, dict):
            return {}
        return {n: h for n, h in files.items() if _safe_name(n) and (h is None or isinstance(h, str))}

    # ---- what the batch may touch

    def add_input(self, path: str | Path, role: str) -> None:
        for follow in (False, True):
            try:
                st = os.stat(path, follow_symlinks=follow)
            except (OSError, ValueError):
                continue
            self.inputs.setdefault((st.st_dev, st.st_ino), role)

    def conflict(self, name: str) -> str | None:
        """Why the batch may not replace or delete ``out/name``: it is one of the batch's inputs,
        or it exists and the manifest does not list it; None: it may."""
        path = self.out / name
        found = []
        for follow in (False, True):
            try:
                st = os.stat(path, follow_symlinks=follow)
            except FileNotFoundError:
                continue
            except (OSError, ValueError) as exc:
                return f"cannot look at {path}: {getattr(exc, 'strerror', None) or exc}; it is left alone"
            found.append(st)
        if not found:
            return None
        role = next((self.inputs[(st.st_dev, st.st_ino)] for st in found if (st.st_dev, st.st_ino) in self.inputs),
                    None)  # fmt: skip
        if role is not None:
            return f"{path} is {role}, one of the batch's inputs; it is left alone (rename the route)"
        if name not in self.manifest:
            return (f"{path} exists and this batch did not write it (not in {RECORDS}/{MANIFEST}); it is left "
                    "alone: move it away, or rename the route")  # fmt: skip
        written = self.manifest[name]
        if written is None:  # claimed by a batch that stopped before it listed the file's digest
            record = self.read(f"{Path(name).stem}.json")
            try:
                written = json.loads(record).get("mission_sha256") if record else None
            except (ValueError, RecursionError, AttributeError):
                written = None
            if not isinstance(written, str):
                return (f"{path} exists and the batch has no digest of it (a batch stopped before writing it?); it "
                        "is left alone: move it away")  # fmt: skip
        if stat.S_ISREG(found[0].st_mode):
            now = _read_regular(str(path), MAX_FILE_BYTES)
            if now is None or hashlib.sha256(now).hexdigest() != written:  # (edited by hand: the user's now)
                return (f"{path} was changed since the batch wrote it; it is left alone: move it away to have the "
                        "route planned again")  # fmt: skip
        return None

    def claim(self, names: list[str]) -> None:
        """List ``names`` in the manifest before any of them is written (a batch killed
        between the two then finds its own file, never a stranger's).

        Raises:
            InputError: the manifest cannot be written: nothing else is.
        """
        self._make()
        new = [n for n in names if n not in self.manifest]
        if not new:
            return
        self.manifest.update(dict.fromkeys(new))
        self._write(MANIFEST, self._manifest_bytes(self.manifest), fatal=True)
        self.saved_manifest = dict(self.manifest)

    def forget(self, name: str, rid: str | None = None) -> None:
        """Remove a route's mission (only if the batch wrote it) and its record: it has none now."""
        if name in self.manifest and self.conflict(name) is None:
            try:
                os.unlink(self.out / name)  # (a link there is removed, never its target)
            except FileNotFoundError:
                pass
            except OSError as exc:
                self.errors.append(f"cannot remove {self.out / name}: {exc.strerror or exc}")
        rid = rid if rid is not None else Path(name).stem
        if self.fd is None:
            return
        try:
            os.unlink(f"{rid}.json", dir_fd=self.fd)
        except FileNotFoundError:
            pass
        except OSError as exc:
            self.errors.append(f"cannot remove the record of route {rid}: {exc.strerror or exc}")

    # ---- writing, never through a link

    def put(self, name: str, data: bytes) -> str:
        """Write ``out/name`` (listed by :meth:`claim`); returns its SHA-256.

        Raises:
            InputError: the write failed (nothing of it is left).
        """
        if (why := self.conflict(name)) is not None:  # (it may have appeared while the batch ran)
            raise InputError(why)
        replace_file(self.out / name, data)
        digest = hashlib.sha256(data).hexdigest()
        self.manifest[name] = digest
        return digest

    def put_record(self, result: RouteResult, mission_sha: str | None) -> None:
        d = _record(result)
        d["mission_sha256"] = mission_sha
        d["seal"] = _seal(d)
        try:  # an empty folder in a record's place (of the batch's own folder) goes; anything else is refused
            os.rmdir(f"{result.id}.json", dir_fd=self.fd)
        except OSError:
            pass
        if not self._write(f"{result.id}.json", json.dumps(d, sort_keys=True).encode()):
            try:  # a stale record must not outlive a failed write
                os.unlink(f"{result.id}.json", dir_fd=self.fd)
            except OSError:
                pass

    def _write(self, name: str, data: bytes, fatal: bool = False) -> bool:
        try:
            replace_file(self.records / name, data)
        except InputError as exc:
            if fatal:
                raise
            self.errors.append(str(exc))
            return False
        return True

    @staticmethod
    def _manifest_bytes(files: dict) -> bytes:
        return json.dumps({"files": files}, sort_keys=True, indent=0).encode()

    def save(self) -> None:
        """The manifest as the folder now is (the files the batch wrote that are there), and the digest cache."""
        files = {n: h for n, h in self.manifest.items() if os.path.lexists(self.out / n)}
        if files != self.saved_manifest:
            self._write(MANIFEST, self._manifest_bytes(files))
        if self.cache.changed:
            self._write(DIGESTS, self.cache.to_bytes())

    # ---- the earlier result

    def previous(self, rid: str, key: str, mission: str) -> tuple[RouteResult | None, str | None, str | None]:
        """The route's recorded result if it stands for ``key``: the record is a regular file
        whose seal matches, its status one the batch writes (not "error": it may be passing),
        and for "ok" the mission file the batch wrote is there with the recorded SHA-256.
        Returns it, the mission's SHA-256 and its text; ``(None, None, None)``: plan it again."""
        none = (None, None, None)
        data = self.read(f"{rid}.json")
        try:
            d = json.loads(data) if data else None
        except (ValueError, RecursionError):
            return none
        if not isinstance(d, dict) or d.pop("seal", None) != _seal(d):
            return none  # edited, forged or damaged
        sha = d.pop("mission_sha256", None)
        d.pop("rechecked", None)
        try:
            r = RouteResult(**d)
        except TypeError:
            return none
        if r.id != rid or r.key != key or r.status not in STATUSES or r.status == "error":
            return none
        if not r.written:
            return r, None, None
        kept = self.mission_bytes(mission) if mission in self.manifest else None
        if not isinstance(sha, str) or kept is None or hashlib.sha256(kept).hexdigest() != sha:
            return none  # the mission was replaced, removed, or never was the batch's
        try:
            return r, sha, kept.decode("utf-8")
        except UnicodeDecodeError:
            return none


def _safe_name(name) -> bool:
    """A name the manifest may hold: a plain file name of the out-dir (never a path)."""
    return isinstance(name, str) and bool(name) and "/" not in name and "\x00" not in name and name not in (".", "..")


def _read_regular(path: str, max_bytes: int, dir_fd: int | None = None) -> bytes | None:
    """A regular file's bytes, opened without following a link and without blocking (a FIFO),
    within ``max_bytes``; None for anything else."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dir_fd)
    except (OSError, ValueError):
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > max_bytes:
            return None
        chunks, n = [], 0
        while n <= max_bytes and (chunk := os.read(fd, min(1 << 20, max_bytes + 1 - n))):
            chunks.append(chunk)
            n += len(chunk)
    except OSError:
        return None
    finally:
        os.close(fd)
    return b"".join(chunks) if n <= max_bytes else None


def _record(r: RouteResult) -> dict:
    d = asdict(r)
    d.pop("text")
    return d


def _seal(d: dict) -> str:
    """A record's seal: the hash of all else it holds. A record edited by hand or by another
    tool (a status turned "ok", a mission hash changed) no longer matches it."""
    body = {k: v for k, v in d.items() if k != "seal"}
    return hashlib.sha256(b"mavplan batch record 2\n" + json.dumps(body, sort_keys=True).encode()).hexdigest()


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def summary_csv_text(results: Sequence[RouteResult], ext: str) -> str:
    """summary.csv: one row per route (:data:`SUMMARY_FIELDS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_FIELDS)
    for r in results:
        terms = r.terms or {}
        w.writerow([
            r.id, r.status, "yes" if r.written else "no", f"{r.id}{ext}" if r.written else "", r.reason,
            _fmt(terms.get("total")), *(_fmt(terms.get(k)) for k in ("length", "altitude", "collision", "danger",
                                                                      "turn", "climb")),
            _fmt(r.length_km), _fmt(r.min_clearance_m), f"{r.seconds:.3f}", r.key,
        ])  # fmt: skip
    return buf.getvalue()


def summary_geojson_doc(results: Sequence[RouteResult], ext: str) -> dict:
    """summary.geojson: each route's planned path (a LineString; a straight start-goal line
    for a route with no mission is not drawn: its geometry is null), with the summary's fields."""
    features = []
    for r in results:
        props = {
            "id": r.id, "status": r.status, "written": r.written, "mission": f"{r.id}{ext}" if r.written else None,
            "reason": r.reason or None, "cost": (r.terms or {}).get("total"), "length_km": r.length_km,
            "min_clearance_m": r.min_clearance_m, "seconds": round(r.seconds, 3), "key": r.key,
        }  # fmt: skip
        geom = {"type": "LineString", "coordinates": [[round(c, 7) for c in p[:2]] + [round(p[2], 1)]
                                                      for p in r.path]} if r.path else None  # fmt: skip
        features.append({"type": "Feature", "geometry": geom, "properties": props})
    return {"type": "FeatureCollection", "features": features}
