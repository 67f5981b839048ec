"""A batch's job and the batch: :func:`plan_route` plans one route wherever
:func:`~mavplan.executors.map_jobs` runs it; :func:`run_batch` plans every route of a routes
file into one folder, keeping each route's record as it arrives."""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..dem import VSI_NETWORK, dem_files, is_vsi
from ..errors import InputError, MavplanError, MavplanWarning
from ..executors import Scheduler, map_jobs
from ..fileio import check_folder, load_json
from ..formats import EXTENSIONS, FORMATS, mission_text
from ..provenance import dem_identity
from ..request import PlanSettings
from .records import RouteResult, _BatchFolder, route_key
from .routes import _ID, RESERVED_IDS, BadRoute, Route, read_routes
from .summary import SUMMARIES, write_summaries

#: formats whose kept mission can be read back and re-checked against the DEM
RECHECKABLE = ("wpl", "plan")
#: optimiser runs a route may take while its best path is infeasible (a count, not the plan
#: command's time limit: a batch's missions then do not depend on how busy its workers are)
BATCH_MAX_RUNS = 3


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
    from ..check_dem import check_against_dem
    from ..formats.qgcplan import parse_plan
    from ..formats.wpl import parse_wpl
    from ..zones import read_zones_geojson

    r, s, t0 = job.route, job.settings, time.perf_counter()
    try:
        items = parse_wpl(job.kept, r.id) if job.fmt == "wpl" else parse_plan(load_json(job.kept, r.id), r.id)
        zones = read_zones_geojson(r.zones) if r.zones else []
        check, _ = check_against_dem(items, list(job.dem_paths), zones=zones, clearance_m=s.clearance_m,
                                     dem_crs=s.dem_crs, dem_band=s.dem_band, strict_failsafe=s.strict_failsafe,
                                     failsafe_clearance_m=s.failsafe_clearance_m)  # fmt: skip
    except Exception:  # unreadable, or a DEM that cannot be read now: planning says why
        return None
    if not check.ok:
        return None
    return dataclasses.replace(job.previous, key=job.key, text=None, rechecked=True, seconds=time.perf_counter() - t0)


def _plan(job: RouteJob) -> RouteResult:
    from ..planner import plan_mission
    from ..zones import read_zones_geojson

    r, t0 = job.route, time.perf_counter()
    try:
        if job.settings.rally:  # its mission would be judged with rally points no batch output holds
            raise InputError("batch writes no rally points: plan this route with mavplan plan --rally auto")
        zones = read_zones_geojson(r.zones) if r.zones else []
        plan = plan_mission(list(job.dem_paths), r.start, r.goal, zones, job.settings)
    except MavplanError as exc:
        from ..seed import NoPathError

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
    ``summary.csv`` and ``summary.geojson`` (see :mod:`mavplan.batch`).

    ``settings``: planner settings for every route; they win over a route's own columns, which
    win over the defaults (:meth:`~mavplan.request.PlanSettings.resolve`, as ``plan``'s options
    win over a scenario).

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
    base = PlanSettings().updated(max_runs=BATCH_MAX_RUNS)  # the batch's defaults
    options = settings or {}
    base.updated(**options)  # a bad option refuses the whole batch, before any route
    ext = next(e for e, f in EXTENSIONS.items() if f == fmt)
    routes = read_routes(routes_path)
    folder = _BatchFolder(out)
    try:
        return _run(folder, routes, Path(routes_path), dems, base, options, fmt, ext, scheduler, workers, progress,
                    t0)  # fmt: skip
    finally:
        folder.close()


def _run(folder: _BatchFolder, routes, routes_path: Path, dems, base, options, fmt, ext, scheduler, workers, progress,
         t0):  # fmt: skip
    dem = dem_identity(dems, folder.cache)
    folder.add_input(routes_path, "the routes file")
    for f in dem.files:
        folder.add_input(f, "a file of the DEM")
    for route in routes:
        if isinstance(route, Route) and route.zones and not is_vsi(route.zones):
            folder.add_input(route.zones, f"the zones file of route {route.id}")
    for name in SUMMARIES:  # (the whole batch's outputs: refused as a whole)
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

    overridden: dict[str, list[str]] = {}  # a setting a route's column gives and an option overrides: its routes
    for i, route in enumerate(routes):
        if isinstance(route, BadRoute):
            refused(i, route.id, route.reason)
            continue
        for name, value in route.settings.items():
            if options.get(name) is not None and options[name] != value:
                overridden.setdefault(name, []).append(f"{route.id}: {value} -> {options[name]}")
        try:
            s = PlanSettings.resolve(route.settings, options, base=base)  # the options win over the route's columns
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
    if overridden:  # the rule is plan's, but a pilot who set a route's own clearance must hear it was overruled
        said = "; ".join(f"{name} in {len(ids)} route(s) ({', '.join(ids[:3])}{', ...' if len(ids) > 3 else ''})"
                         for name, ids in overridden.items())  # fmt: skip
        warnings.warn(f"the options given override the routes' own columns: {said}", MavplanWarning, stacklevel=2)
    folder.claim([f"{job.route.id}{ext}" for _, job in jobs] + list(SUMMARIES))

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
    written = write_summaries(folder, final, ext)
    folder.save()
    rechecked = sum(r.rechecked for r in final)
    return BatchReport(final, len(jobs) - rechecked, skipped, time.perf_counter() - t0, written, rechecked,
                       list(folder.errors))  # fmt: skip
