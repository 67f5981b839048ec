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
content hash of its inputs (:func:`route_key`): a rerun skips every route whose hash is
unchanged, a killed batch resumes where it stopped. A route's bad input or failure is
recorded and never stops the others. ``summary.csv`` and ``summary.geojson`` are written
last, from every route's record.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .dem import is_vsi
from .errors import InputError, MavplanError
from .executors import Scheduler, map_jobs
from .fileio import as_number, check_folder, load_json, parse_float, parse_int, read_text, shown, write_text_atomic
from .formats import EXTENSIONS, FORMATS, mission_text
from .planner import PlanSettings
from .problem import GeoPoint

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
#: optimiser runs a route may take while its best path is infeasible (a count, not the plan
#: command's time limit: a batch's missions then do not depend on how busy its workers are)
BATCH_MAX_RUNS = 3
#: ids whose mission file would be the summary's
RESERVED_IDS = ("summary",)
DEM_SUFFIXES = (".tif", ".tiff", ".vrt", ".hgt", ".dem", ".asc", ".img", ".dt0", ".dt1", ".dt2")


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
        rid = str(row.get("id", "") or "").strip()
        try:
            # (a bad row's id counts too: ids name the files, and some file systems ignore case)
            if rid.casefold() in seen:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is used twice (ignoring case)")
            seen.add(rid.casefold())
            if rid.casefold() in RESERVED_IDS:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is the name of the batch's summary")
            routes.append(_route(row, p.parent, f"{p.name}: {where}"))
        except InputError as exc:
            routes.append(BadRoute(rid or f"({where})", str(exc)))
    return routes


def _csv_rows(text: str, name: str) -> list[tuple[str, dict]]:
    reader = csv.DictReader(io.StringIO(text, newline=""), strict=True)
    try:
        header = reader.fieldnames or []
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise InputError(f"{name}: the header lacks {', '.join(missing)} (needs {','.join(REQUIRED)})")
        unknown = [c for c in header if c not in (*REQUIRED, *OPTIONAL, *SETTINGS)]
        if unknown:
            raise InputError(f"{name}: unknown column(s) {', '.join(map(repr, unknown[:5]))}; the planner settings"
                             f" are {', '.join(SETTINGS)}")  # fmt: skip
        rows = []
        for row in reader:
            if None in row or any(v is None for v in row.values()):
                rows.append((f"line {reader.line_num}", {"id": row.get("id"), "_bad": "the wrong number of columns"}))
                continue
            if not any(v.strip() for v in row.values()):
                continue  # a blank line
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
    rid = str(row.get("id", "") or "").strip()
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
    if isinstance(default, int) or key in ("waypoints", "evaluations"):
        value = parse_int(text)  # (its range is the planner's check)
        if value is None:
            raise InputError(f"{where}: {key} must be an integer, got {text[:40]!r}")
        return value
    if isinstance(default, float):
        return _number(text, f"{where}: {key}")
    return text.lower() if key in ("algorithm", "frame", "end") else text


# ----------------------------------------------------------------------------- one route


def dem_files(paths: Sequence[str | Path]) -> list[str]:
    """``--dem`` as files: a folder stands for the rasters in it (sorted); URLs pass as they are.

    Raises:
        InputError: a path that is not there, or a folder with no raster in it.
    """
    out: list[str] = []
    for p in paths:
        s = str(p)
        if not is_vsi(s) and Path(s).is_dir():
            found = sorted(os.path.abspath(f) for f in Path(s).iterdir() if f.suffix.lower() in DEM_SUFFIXES
                           and f.is_file())  # fmt: skip
            if not found:
                raise InputError(f"--dem {s}: the folder holds no raster ({', '.join(DEM_SUFFIXES)})")
            out += found
        elif not is_vsi(s) and not Path(s).is_file():
            raise InputError(f"--dem {s}: no such file or folder")
        else:
            out.append(s if is_vsi(s) else os.path.abspath(s))
    return out


def _identity(path: str) -> list:
    """What identifies a file's content cheaply: its path, size and modification time (a URL: itself)."""
    if is_vsi(path):
        return [path]
    try:
        st = os.stat(path)
        return [os.path.abspath(path), st.st_size, st.st_mtime_ns]
    except OSError:
        return [os.path.abspath(path), None]


def route_key(route: Route, dem_paths: Sequence[str], settings: PlanSettings, fmt: str) -> str:
    """The content hash of everything a route's mission depends on: the route, its zones
    file's bytes, the DEM files (path, size, mtime), the settings, the format and mavplan's
    version. Equal keys give equal missions (a DEM rewritten in place within the same
    nanosecond and at the same size is the one change it cannot see)."""
    from . import __version__

    zones_bytes = None
    if route.zones and not is_vsi(route.zones):
        try:
            zones_bytes = hashlib.sha256(Path(route.zones).read_bytes()).hexdigest()
        except OSError:
            zones_bytes = "unreadable"
    doc = {
        "route": {"id": route.id, "start": asdict(route.start), "goal": asdict(route.goal)},
        # a local zones file by its bytes (the routes file may move), a URL by itself
        "zones": zones_bytes if zones_bytes is not None else route.zones,
        "dems": [_identity(p) for p in dem_paths],
        "settings": asdict(settings),
        "format": fmt,
        "mavplan": __version__,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:32]


def plan_route(job: RouteJob) -> RouteResult:
    """Plan one route: the job function of a batch, pure (its result depends on ``job`` only,
    but for ``seconds``) and safe to run on any worker. Never raises for the route's own
    failure: it is the result's status and reason."""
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
    """What a batch did: every route's result (file order), how many were planned now and
    how many skipped as unchanged, and the files written."""

    results: list[RouteResult]
    planned: int
    skipped: int
    seconds: float
    outputs: list[Path]

    @property
    def all_written(self) -> bool:
        return all(r.written for r in self.results)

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
        InputError: a routes file, DEM list, format or folder that is unusable as a whole.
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
    records = out / RECORDS
    records.mkdir(parents=True, exist_ok=True)

    results: list[RouteResult | None] = [None] * len(routes)
    jobs: list[tuple[int, RouteJob]] = []
    good_ids = {r.id.casefold() for r in routes if isinstance(r, Route)}

    def refused(i: int, rid: str, reason: str) -> None:
        results[i] = RouteResult(rid, "bad input", "", reason=reason)
        if _ID.match(rid) and rid.casefold() not in good_ids and rid.casefold() not in RESERVED_IDS:
            _forget(out, records, rid, ext)  # what it held no longer stands for the route's inputs

    for i, route in enumerate(routes):
        if isinstance(route, BadRoute):
            refused(i, route.id, route.reason)
            continue
        try:
            s = base.updated(**route.settings)
        except InputError as exc:
            good_ids.discard(route.id.casefold())
            refused(i, route.id, str(exc))
            continue
        key = route_key(route, dems, s, fmt)
        done = _previous(records / f"{route.id}.json", key, out / f"{route.id}{ext}")
        if done is not None:
            results[i] = done
        else:
            jobs.append((i, RouteJob(route, tuple(dems), s, fmt, key)))

    def arrived(j: int, result: RouteResult) -> None:
        i = jobs[j][0]
        try:
            if result.text is not None:
                write_text_atomic(out / f"{result.id}{ext}", result.text)
            else:
                _forget(out, records, result.id, ext)
        except (InputError, OSError) as exc:  # (a folder in the mission's place, a full disk)
            result = RouteResult(result.id, "error", result.key, reason=f"cannot write its mission: {exc}",
                                 seconds=result.seconds)  # fmt: skip
        results[i] = result
        write_text_atomic(records / f"{result.id}.json", json.dumps(_record(result), sort_keys=True))

    def lost(j: int, exc: BaseException) -> RouteResult:
        route = jobs[j][1].route
        return RouteResult(route.id, "error", jobs[j][1].key, reason=f"its worker was lost ({type(exc).__name__})")

    map_jobs(plan_route, [job for _, job in jobs], scheduler=scheduler, workers=workers, progress=progress,
             on_result=arrived, on_error=lost)  # fmt: skip
    final = [r for r in results if r is not None]
    summary_csv, summary_geojson = out / "summary.csv", out / "summary.geojson"
    write_text_atomic(summary_csv, summary_csv_text(final, ext))
    write_text_atomic(summary_geojson, json.dumps(summary_geojson_doc(final, ext), indent=1) + "\n")
    refused_now = sum(r.status == "bad input" and not r.key for r in final)
    return BatchReport(final, len(jobs), len(routes) - len(jobs) - refused_now, time.perf_counter() - t0,
                       [summary_csv, summary_geojson])  # fmt: skip


def _forget(out: Path, records: Path, rid: str, ext: str) -> None:
    """Remove a route's mission and record: it has none now."""
    for path in (out / f"{rid}{ext}", records / f"{rid}.json"):
        if path.is_file():
            path.unlink()


def _record(r: RouteResult) -> dict:
    d = asdict(r)
    d.pop("text")
    return d


def _previous(record: Path, key: str, mission: Path) -> RouteResult | None:
    """The route's earlier result, if its inputs are unchanged (and its mission is still there)."""
    try:
        d = json.loads(record.read_text())
        r = RouteResult(**d)
    except (OSError, ValueError, TypeError):
        return None
    if r.key != key or r.status == "error" or (r.written and not mission.is_file()):
        return None  # (an error may be passing: a URL that timed out, a worker lost)
    return r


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
