"""``mavplan batch``: many routes over one DEM mosaic, on this machine or a Dask cluster."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from ..errors import IncompleteOutput, InfeasiblePlanError, InputError
from ..formats import FORMATS
from ..request import PlanSettings
from .app import main
from .options import (
    ALGORITHM_CHOICE,
    END_CHOICE,
    FRAME_CHOICE,
    WAYPOINTS,
    choice,
    dem_band_option,
    dem_option,
    scheduler_options,
)


@main.command(short_help="Plan many routes (a CSV or GeoJSON) into one folder.")
@click.argument("routes", type=click.Path(path_type=Path))
@dem_option("DEM tile, folder of tiles, or /vsicurl/ or /vsis3/ URL (repeatable; mosaicked).", required=True)
@dem_band_option
@click.option("--out-dir", required=True, type=click.Path(path_type=Path), help="Folder for the missions and summary.")
@click.option(
    "--format",
    "out_format",
    default="wpl",
    type=choice(FORMATS),
    help=f"Mission format: {', '.join(FORMATS)} [default wpl, written as .waypoints].",
)
# a planner option is every route's: it wins over the route's column, which wins over the default
@click.option(
    "--clearance",
    "clearance_m",
    type=float,
    help=f"Height above terrain, metres [default {PlanSettings.clearance_m:g}].",
)
@click.option(
    "--algorithm", type=ALGORITHM_CHOICE, help=f"Optimiser for every route [default {PlanSettings.algorithm}]."
)
@click.option(
    "--waypoints", type=WAYPOINTS, help=f"Intermediate waypoints, N or auto [default {PlanSettings.waypoints}]."
)
@click.option(
    "--seed", type=int, help=f"Random seed of every route, over its seed column [default {PlanSettings.seed}]."
)
@click.option("--frame", type=FRAME_CHOICE, help=f"Altitude frame [default {PlanSettings.frame}].")
@click.option("--end", type=END_CHOICE, help=f"What the mission does at the goal [default {PlanSettings.end}].")
@click.option("--jobs", type=click.IntRange(1), help="Worker processes of the local pool [default every core].")
@scheduler_options("routes")
@click.option("--quiet", is_flag=True, default=False, help="No progress bar on stderr.")
def batch(routes, dems, dem_band, out_dir, out_format, clearance_m, algorithm, waypoints, seed, frame, end, jobs,
          scheduler, scheduler_timeout_s, quiet) -> None:  # fmt: skip
    """Plan every route of ROUTES (CSV with id,start_lat,start_lon,goal_lat,goal_lon and optional
    start_alt, goal_alt, zones and planner-setting columns; or a GeoJSON FeatureCollection of
    LineStrings) and write OUT_DIR/<id>.<ext>, summary.csv and summary.geojson. A rerun skips
    the routes whose inputs are unchanged. Exit 0 when every route has a mission, 1 otherwise."""
    from ..batch import run_batch
    from ..executors import parse_scheduler

    where = parse_scheduler(scheduler, scheduler_timeout_s)
    settings = dict(clearance_m=clearance_m, algorithm=algorithm, waypoints=waypoints, seed=seed, frame=frame,
                    end=end, dem_band=dem_band)  # fmt: skip
    t0 = time.perf_counter()
    show = not quiet and sys.stderr.isatty()

    def progress(done: int, total: int) -> None:
        if show:
            bar = "#" * (30 * done // total)
            click.echo(f"\r[{bar:<30}] {done}/{total} routes, {time.perf_counter() - t0:.0f} s", err=True,
                       nl=done == total)  # fmt: skip

    report = run_batch(routes, dems, out_dir, fmt=out_format.lower(), settings=settings, scheduler=where,
                       workers=jobs, progress=progress)  # fmt: skip
    ordered = sorted(report.counts().items(), key=lambda c: (c[0] != "ok", c))  # ok first
    counts = ", ".join(f"{n} {status}" for status, n in ordered)
    total = len(report.results)
    rate = report.planned / report.seconds if report.seconds > 0 else 0.0
    rechecked = f", {report.rechecked} re-checked" if report.rechecked else ""
    click.echo(
        f"{total} routes ({counts}): {report.planned} planned, {report.skipped} unchanged{rechecked}, in "
        f"{report.seconds:.1f} s ({rate:.2f} routes/s) on {where.describe()}; wrote "
        f"{', '.join(str(p) for p in report.outputs) or 'no summary'}"
    )
    failed = [r for r in report.results if not r.written]
    see = f"; see {report.outputs[0]}" if report.outputs else ""
    if report.write_errors:  # a record or summary not written: never exit 0; 2 without a summary (no result)
        errors = report.write_errors
        also = f"; {len(failed)} of {total} routes have no mission" if failed else ""
        message = f"{len(errors)} of the batch's files could not be written (first: {errors[0][:200]}){also}{see}"
        raise (IncompleteOutput if report.summary_written else InputError)(message)
    if failed:
        first = failed[0]
        raise InfeasiblePlanError(
            f"{len(failed)} of {total} routes have no mission (first: {first.id}, {first.status}: "
            f"{first.reason.removeprefix('no path: ')[:200]}){see}"
        )
