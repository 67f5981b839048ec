"""The ``mavplan`` command: parses options, calls the library, prints. No logic of its own."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
import traceback
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import click

from . import __version__
from .errors import InfeasiblePlanError, InputError, MavplanError, MavplanWarning

if TYPE_CHECKING:
    from .planner import Plan


class _WaypointCount(click.ParamType):
    """``--waypoints``: a whole number, or ``auto``."""

    name = "N|auto"

    def convert(self, value, param, ctx):
        if isinstance(value, int) or value == "auto":
            return value
        text = str(value).strip().lower()
        if text == "auto":
            return "auto"
        if text.isascii() and text.isdigit():
            return int(text)
        self.fail(f"{value!r} is not a whole number or 'auto'", param, ctx)


_WAYPOINTS = _WaypointCount()


class _Group(click.Group):
    """The one place where outcomes become exit codes; every message is one line on stderr.

    0 done; 1 no safe path, a failed check or a failed link; 2 bad input (including a
    malformed option); 3 an internal error (a bug: ``--debug`` shows its trace); 130
    interrupted (Ctrl-C or SIGTERM). Output files are written at one commit point, so an
    exit other than 0 or 1 leaves none behind.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        # GDAL's own error printer would add lines to ours; its errors reach us as exceptions
        os.environ.setdefault("CPL_LOG", os.devnull)
        previous = _handle_signals()
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _NO_ARGS_IS_HELP as exc:
            exc.show()
            code = 0
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "mavplan"
            click.echo(f"mavplan: error: {_one_line(exc.format_message())} (see '{where} --help')", err=True)
            code = exc.exit_code
        except click.ClickException as exc:
            click.echo(f"mavplan: error: {_one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except (click.exceptions.Abort, KeyboardInterrupt):
            click.echo("mavplan: interrupted", err=True)
            code = EXIT_INTERRUPTED
        finally:
            _restore_signals(previous)
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: click.Context):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("ignore")  # third-party deprecation noise is not the user's business
            warnings.simplefilter("always", MavplanWarning)
            try:
                result = super().invoke(ctx)
                if not interrupted():
                    return result
            except MavplanError as exc:
                if not interrupted():  # after a signal an error is its echo (a read cut short): say interrupted
                    _flush_warnings(caught)
                    click.echo(f"mavplan: error: {_one_line(str(exc))}", err=True)
                    ctx.exit(exc.exit_code)
            except KeyboardInterrupt:
                pass
            except BrokenPipeError:  # the reader went away (mavplan ... | head): stop quietly, as Unix tools do
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (nothing more is written, and exit flushes it)
                ctx.exit(EXIT_BROKEN_PIPE)
            except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
                raise
            except Exception as exc:  # a bug: say so in one line, never a bare traceback
                _flush_warnings(caught)
                if ctx.params.get("debug") or os.environ.get("MAVPLAN_DEBUG"):
                    traceback.print_exc()
                    hint = "please report it with the trace above"
                else:
                    hint = "run 'mavplan --debug ...' for the trace, and please report it"
                click.echo(f"mavplan: internal error: {type(exc).__name__}: {_one_line(str(exc))} ({hint})", err=True)
                ctx.exit(EXIT_INTERNAL)
            finally:
                _flush_warnings(caught)
            # Ctrl-C or SIGTERM, even one whose KeyboardInterrupt a library swallowed
            click.echo("mavplan: interrupted", err=True)
            ctx.exit(EXIT_INTERRUPTED)


EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 3, 130, 141
#: click >= 8.2 raises this for a bare ``mavplan``; older versions print the help themselves
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return "; ".join(lines)[:500] or "(no message)"


#: signals received: a KeyboardInterrupt raised inside a C library's callback can be swallowed
#: there, so the commit point and the exit also look here
_SIGNALLED: list[int] = []


def _raise_interrupt(signum, frame):
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt


def interrupted() -> bool:
    """True once Ctrl-C or SIGTERM has arrived (even if its KeyboardInterrupt was lost)."""
    return bool(_SIGNALLED)


def _quiet_unraisable(unraisable) -> None:
    """A KeyboardInterrupt that a C callback could not pass on is not printed (it is in _SIGNALLED)."""
    if not issubclass(unraisable.exc_type, KeyboardInterrupt):
        sys.__unraisablehook__(unraisable)


def _handle_signals():
    """Ctrl-C and SIGTERM both end a run at once (staged output discarded, exit 130); returns the old handlers."""
    if threading.current_thread() is not threading.main_thread():
        return None
    _SIGNALLED.clear()
    old = (signal.signal(signal.SIGTERM, _raise_interrupt), signal.signal(signal.SIGINT, _raise_interrupt))
    old += (sys.unraisablehook,)
    sys.unraisablehook = _quiet_unraisable
    return old


def _restore_signals(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
        sys.unraisablehook = previous[2]


def _flush_warnings(caught: list) -> None:
    for w in caught:
        click.echo(f"mavplan: warning: {_one_line(str(w.message))}", err=True)
    caught.clear()


_VEHICLE_OPTIONS = [
    click.option(
        "--params",
        "params_file",
        type=click.Path(path_type=Path),
        help="ArduPilot parameter file (NAME VALUE per line) for the aircraft's limits.",
    ),
    click.option("--airspeed", "airspeed_mps", type=float, help="Cruise airspeed, m/s [AIRSPEED_CRUISE, 22]."),
    click.option("--roll-limit", "roll_limit_deg", type=float, help="Bank limit, degrees [ROLL_LIMIT_DEG, 45]."),
    click.option("--climb-max", "climb_max_mps", type=float, help="Climb rate, m/s [TECS_CLMB_MAX, 5]."),
    click.option("--sink-max", "sink_max_mps", type=float, help="Sink rate, m/s [TECS_SINK_MAX, 5]."),
    click.option("--wp-radius", "wp_radius_m", type=float, help="Waypoint radius, m [WP_RADIUS, 90]."),
    click.option("--wind", "wind_mps", type=float, help="Wind margin added to the airspeed for turns, m/s [0]."),
]


def _dem_option(help_text: str, required: bool = False):
    """``--dem`` (repeatable: tiles are mosaicked) as every command takes it."""
    return click.option(
        "--dem", "dems", multiple=True, required=required, type=click.Path(path_type=Path), help=help_text
    )


_format_option = click.option(
    "--format",
    "out_format",
    type=click.Choice(["wpl", "plan", "geojson", "kml"], case_sensitive=False),
    help="Output format [default from the extension: .waypoints/.txt QGC WPL 110, .plan, .geojson, .kml].",
)


def _vehicle_options(f):
    for option in reversed(_VEHICLE_OPTIONS):
        f = option(f)
    return f


def _limits(params_file, **overrides):
    from .vehicle import limits_from_params, read_params

    return limits_from_params(read_params(params_file) if params_file else None, **overrides)


def _pop_vehicle(options: dict) -> dict:
    names = (
        "params_file",
        "airspeed_mps",
        "roll_limit_deg",
        "climb_max_mps",
        "sink_max_mps",
        "wp_radius_m",
        "wind_mps",
    )
    return {n: options.pop(n) for n in names}


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mavplan")
@click.option("--debug", is_flag=True, default=False, help="Show the Python trace of an internal error.")
def main(debug: bool) -> None:
    """Plan terrain-safe fixed-wing missions from DEM tiles and danger zones."""


@main.command(short_help="Plan a terrain-safe mission from START to GOAL.")
@_dem_option("DEM tile (GeoTIFF, SRTM .hgt, any raster with a CRS); repeat to mosaic tiles.")
@click.option("--dem-crs", help="CRS for DEM tiles that carry none, e.g. EPSG:4326.")
@click.option(
    "--scenario",
    type=click.Path(path_type=Path),
    help="TOML scenario with DEM, start, goal, zones and settings; options override it.",
)
@click.option("--start", help="Start as LAT,LON or LAT,LON,ALT (ALT metres AMSL).")
@click.option("--goal", help="Goal as LAT,LON or LAT,LON,ALT.")
@click.option(
    "--zones", type=click.Path(path_type=Path), help="GeoJSON FeatureCollection of Points with radius_m or diameter_m."
)
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path),
    help="Mission file to write: .waypoints/.txt (QGC WPL 110), .plan, .geojson or .kml (or --format).",
)
@click.option(
    "--clearance",
    "clearance_m",
    type=float,
    help="Minimum height above terrain, metres [default 50; 0 is the paper's model].",
)
@click.option(
    "--margin", "margin_m", type=float, help="Search area around start, goal and zones, metres [default 1500]."
)
@click.option(
    "--waypoints",
    type=_WAYPOINTS,
    help="Intermediate waypoints to optimise: a number, or auto (the route's own count; 5 unseeded) [default auto].",
)
@click.option(
    "--algorithm",
    type=click.Choice(["mpso", "apso", "pso", "ga", "de"], case_sensitive=False),
    help="mpso: the paper's PSO with adaptive mutation; apso: time-varying coefficients;"
    " pso: standard; ga: real-coded GA; de: scipy's differential evolution [default mpso].",
)
@click.option("--swarm-size", type=int, help="Particles, or GA/DE population [default 60].")
@click.option("--iterations", type=int, help="Iterations at most [default 150].")
@click.option(
    "--evaluations",
    type=int,
    help="Budget of cost evaluations, the same for every algorithm [default swarm x (iterations + 1)].",
)
@click.option("--w", type=float, help="Inertia weight w of eq. 12 [default 0.7298].")
@click.option("--a1", type=float, help="Personal influence a1 of eq. 12 [default 1.49618].")
@click.option("--a2", type=float, help="Social influence a2 of eq. 12 [default 1.49618].")
@click.option("--seed", type=int, help="Random seed; the same seed gives the same mission [default 0].")
@click.option(
    "--frame",
    type=click.Choice(["amsl", "relative", "terrain"], case_sensitive=False),
    help="Altitude frame of the items: 0 AMSL, 3 above home, 10 above terrain [default amsl].",
)
@click.option(
    "--end",
    type=click.Choice(["loiter", "rtl", "land", "return"], case_sensitive=False),
    help="At the goal: loiter there, RTL (its straight line home), land, or return: fly a planned way home"
    " and loiter over home [default loiter].",
)
@click.option(
    "--paper",
    is_flag=True,
    default=False,
    help="The paper's exact model, unseeded: no clearance, terrain compared at the Bresenham cell only.",
)
@click.option(
    "--no-seed",
    "no_seed",
    is_flag=True,
    default=False,
    help="Start the swarm at random (the paper's algorithm) instead of from the grid search's safe path.",
)
@click.option(
    "--time-limit",
    "time_limit_s",
    type=float,
    help="Seconds of planning within which further runs are made while the best path is infeasible [default 10].",
)
@click.option(
    "--force", is_flag=True, default=False, help="Write the mission even if it hits terrain or enters a danger zone."
)
@click.option(
    "--upload",
    "upload_to",
    metavar="CONNECT",
    help="Then upload the mission to this MAVLink connection (e.g. udpout:127.0.0.1:14550) and verify it.",
)
@click.option("--fence", is_flag=True, default=False, help="With --upload: also upload the zones as exclusion fences.")
@click.option("--baud", default=115200, help="With --upload to a serial port [default 115200].")
@_vehicle_options
@_format_option
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(path_type=Path),
    help="Also draw the plan view, profile, 3D view and convergence into this folder.",
)
@click.option("--quiet", is_flag=True, default=False, help="No progress bar on stderr.")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    default=False,
    help="Print a machine-readable summary (costs, checks, timings, outputs) on stdout instead of text.",
)
def plan(
    dems,
    dem_crs,
    scenario,
    start,
    goal,
    zones,
    out,
    paper,
    no_seed,
    force,
    upload_to,
    fence,
    baud,
    out_format,
    plot_dir,
    quiet,
    as_json,
    **options,
) -> None:
    """Optimise a path from START to GOAL and write it as a mission file."""
    from .fileio import OutputSet, check_folder, check_writable
    from .formats import format_of, mission_text
    from .planner import PlanSettings, plan_mission
    from .scenario import plan_inputs

    t0 = time.perf_counter()
    # everything that can be refused is refused before the work
    check_writable(out)
    fmt = format_of(out, out_format)
    if plot_dir is not None:
        check_folder(plot_dir, "--plot folder")
    if upload_to:
        from .link import LinkError, parse_connection  # (pymavlink's import costs 0.1 s a plan)

        parse_connection(upload_to)
        if force:
            raise InputError("--force writes an unsafe mission to a file only; it is never uploaded (drop --upload)")
    sc, demo = plan_inputs(scenario, dems=dems, start=start, goal=goal, zones=zones)
    if demo:
        click.echo(f"no --dem or --scenario: planning the built-in demo on {sc.name}", err=True)
    dem_paths, start_pt, goal_pt, zone_list = sc.dem_paths, sc.start, sc.goal, sc.zones
    limits = _limits(**_pop_vehicle(options))
    settings = PlanSettings.resolve(sc.settings, dict(options, dem_crs=dem_crs), paper=paper, no_seed=no_seed)
    bar = None if quiet else _optimise_progress()

    def progress(*state) -> None:  # a signal whose KeyboardInterrupt a library swallowed still stops the run
        if interrupted():
            raise KeyboardInterrupt
        if bar is not None:
            bar(*state)

    result = plan_mission(dem_paths, start_pt, goal_pt, zone_list, settings, limits, progress=progress)
    say = (lambda *a, **k: None) if as_json else click.echo
    outputs: list[str] = []
    _print_summary(result, say)
    if not result.feasible:
        reasons = "; ".join(result.check.problems) or "it hits terrain"
        if not force:
            if as_json:
                click.echo(json.dumps(_summary_json(result, outputs, written=False), indent=2))
            raise InfeasiblePlanError(
                f"no safe path found ({reasons}); nothing written (use --force to write it anyway)"
            )
        click.echo(f"mavplan: warning: writing an UNSAFE mission because of --force: {reasons}", err=True)
    terrain = result.problem.terrain
    link_error = None
    # one commit point: the mission and the figures appear together after all of them are
    # written (and after an upload), or none of them does
    with OutputSet() as staged:
        text = mission_text(
            result.items,
            fmt,
            name=Path(out).stem,
            zones=result.problem.zones,
            terrain_amsl=terrain.amsl_at,
            cruise_speed_mps=limits.airspeed_mps,
        )
        staged.add_text(out, text)
        outputs.append(str(out))
        figures = []
        if plot_dir is not None:
            from .plots import mission_figures

            r = result.result
            figures = mission_figures(
                terrain,
                result.check,
                result.problem.zones_m,
                result.problem.clearance_m,
                plot_dir,
                Path(out).stem,
                history=(r.history_evaluations, r.history),
                outputs=staged,
                zone_names=[z.name for z in result.problem.zones],
            )
            outputs += [str(f) for f in figures]
        if upload_to:
            try:
                _upload(result.items, upload_to, fence=result.problem.zones if fence else (), baud=baud, quiet=quiet)
            except LinkError as exc:  # the mission is good: write it, then report the link's failure
                link_error = exc
        if interrupted():
            raise KeyboardInterrupt  # never commit after a signal, even one a library swallowed
        staged.commit()
    say(f"wrote {out} ({fmt}, {len(result.items)} items) in {time.perf_counter() - t0:.2f} s")
    if figures:
        say("wrote " + ", ".join(str(f) for f in figures))
    if as_json:
        click.echo(json.dumps(_summary_json(result, outputs, written=True), indent=2))
    if link_error is not None:
        raise link_error


@main.command(short_help="Reproduce the paper's Table 2 and Figure 5.")
@click.option(
    "--scenario",
    "scenarios",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Scenario TOML (repeatable) [default missions/*.toml].",
)
@click.option(
    "--algorithms",
    default="ga,pso,apso,mpso,de,mpso+seed",
    help="Comma-separated algorithms, in the table's column order; NAME+seed starts from the grid search's path"
    " [default ga,pso,apso,mpso,de,mpso+seed].",
)
@click.option("--runs", default=10, type=click.IntRange(1), help="Seeded runs: seeds 0..runs-1 [default 10].")
@click.option(
    "--evaluations",
    default=9060,
    type=click.IntRange(1),
    help="Cost evaluations per run, the same for every algorithm [default 9060].",
)
@click.option("--swarm-size", default=60, type=click.IntRange(1), help="Particles, or GA/DE population [default 60].")
@click.option("--jobs", type=click.IntRange(1), help="Worker processes [default every core].")
@click.option(
    "--out",
    "out_dir",
    default="results",
    type=click.Path(path_type=Path),
    help="Folder for table2.md, table2.csv, runs.csv and the figures [default results].",
)
def experiment(scenarios, algorithms, runs, evaluations, swarm_size, jobs, out_dir) -> None:
    """Reproduce the paper's Table 2 and Figure 5: every algorithm, seeded runs, equal budgets."""
    from .experiment import SEEDED, run_experiment, summarise, table_markdown, write_results
    from .fileio import check_folder
    from .optimisers import ALGORITHMS

    check_folder(out_dir, "--out folder")
    names = [a.strip() for a in algorithms.split(",") if a.strip()]
    unknown = [a for a in names if a.removesuffix(SEEDED) not in ALGORITHMS]
    if unknown or not names:
        raise InputError(
            f"unknown algorithm(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(ALGORITHMS)}"
            f" (NAME{SEEDED} starts from the grid search's path)"
        )
    paths = list(scenarios) or sorted(Path("missions").glob("*.toml"))
    if not paths:
        raise InputError("no scenarios: give --scenario or run where missions/*.toml exists")
    total = len(paths) * len(names) * runs
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            click.echo(f"\r{done}/{total} runs, {time.perf_counter() - t0:.0f} s", err=True, nl=done == total)

    records = run_experiment(
        paths, names, range(runs), evaluations=evaluations, population=swarm_size, jobs=jobs, progress=progress
    )
    click.echo(table_markdown(summarise(records)))
    written = write_results(records, out_dir)
    click.echo(f"{total} runs in {time.perf_counter() - t0:.1f} s; wrote {', '.join(str(p) for p in written)}")


_LINK_OPTIONS = [
    click.option(
        "--connect",
        required=True,
        metavar="CONNECT",
        help="pymavlink connection: udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT, /dev/ttyACM0.",
    ),
    click.option("--baud", default=115200, help="Serial baud rate [default 115200]."),
    click.option(
        "--heartbeat-timeout",
        "heartbeat_timeout_s",
        default=10.0,
        help="Seconds to wait for the vehicle's HEARTBEAT [default 10].",
    ),
    click.option("--target-system", type=int, help="Vehicle system id, 1-255 [default from its heartbeat]."),
    click.option("--target-component", type=int, help="Vehicle component id, 1-255 [default from its heartbeat]."),
    click.option(
        "--timeout",
        "deadline_s",
        type=float,
        help="Seconds each transfer (upload, download, read-back) may take in all [default 30 + 2 per item].",
    ),
]


def _link_options(f):
    for option in reversed(
        [*_LINK_OPTIONS, click.option("--quiet", is_flag=True, default=False, help="No progress line on stderr.")]
    ):
        f = option(f)
    return f


def _progress(label: str, quiet: bool = False):
    """An items-done/total line on stderr, redrawn in place on a terminal (none if ``quiet``)."""
    tty = sys.stderr.isatty() and not quiet

    def show(done: int, total: int) -> None:
        if tty:
            click.echo(f"\r{label} {done}/{total}", err=True, nl=done == total)

    return show


def _retries(stats) -> str:
    return f"{stats.resent} resends, {stats.restarts} restarts"


def _upload(items, connect, *, fence=(), verify=True, quiet=False, **link_options) -> None:
    from .link import MissionLink, MissionMismatch, upload_mission
    from .mission import fence_items, validate_items

    fence = fence_items(fence)
    validate_items(items, "the mission to upload")  # before any connection is made
    with MissionLink(connect, progress=_progress("items", quiet), **link_options) as link:
        click.echo(f"vehicle {link.target_system}:{link.target_component} on {connect}")
        try:
            report = upload_mission(link, items, fence=fence, verify=verify)
        except MissionMismatch as exc:
            for line in exc.differences:
                click.echo(f"  {line}", err=True)
            raise
    m = report.mission
    click.echo(f"uploaded {len(items)} items in {m.elapsed_s:.2f} s ({_retries(m)})")
    if report.fence:
        click.echo(
            f"uploaded {len(fence)} fence circles in {report.fence.elapsed_s:.2f} s ({report.fence.resent} resends)"
        )
    if report.verify:
        click.echo(
            f"verified: the vehicle holds exactly this mission{' and fence' if fence else ''}"
            f" (read back in {report.verify.elapsed_s:.2f} s, {_retries(report.verify)})"
        )


@main.command(short_help="Check a mission, upload it to a vehicle and verify it.")
@click.argument("mission", type=click.Path(path_type=Path))
@_link_options
@click.option("--no-verify", is_flag=True, default=False, help="Do not read the mission back to compare it.")
@_dem_option("DEM tile(s) to check the mission against before it is sent (required unless --no-check).")
@click.option("--dem-crs", help="CRS for DEM tiles that carry none.")
@click.option(
    "--zones",
    type=click.Path(path_type=Path),
    help="GeoJSON danger zones: checked against, and with --fence uploaded as exclusion circles.",
)
@click.option("--fence", is_flag=True, default=False, help="Also upload the --zones as exclusion circle fences.")
@click.option(
    "--clearance", "clearance_m", type=float, default=50.0, help="Required height above terrain, metres [50]."
)
@_vehicle_options
@click.option("--no-check", is_flag=True, default=False, help="Send the mission without checking it first.")
@click.option("--force", is_flag=True, default=False, help="Send a mission that fails the check all the same.")
def upload(mission, connect, no_verify, dems, dem_crs, zones, fence, clearance_m, no_check, force, **options) -> None:
    """Check a MISSION (QGC WPL 110 or .plan) against the terrain, upload it to a vehicle and
    verify it by reading it back."""
    from .check import check_before_upload, fallback_line
    from .errors import CheckFailed
    from .formats import mission_zones, read_mission
    from .link import check_link_settings

    vehicle = _pop_vehicle(options)
    items = read_mission(mission)
    check_link_settings(connect, **{k: v for k, v in options.items() if k != "quiet"})
    if no_check and (dems or force):
        raise InputError("--no-check sends the mission unchecked: drop --dem and --force, or --no-check")
    zone_list, zones_from = mission_zones(mission, zones)
    if zones is None and zone_list:
        click.echo(f"note: judged against the {len(zone_list)} exclusion circles of {zones_from}", err=True)
    if fence and not zone_list:
        raise InputError("--fence needs --zones (the danger zones to upload), or a .plan with a geofence")
    try:
        result = check_before_upload(
            items, list(dems), zones=zone_list, limits=_limits(**vehicle), clearance_m=clearance_m,
            dem_crs=dem_crs, skip=no_check, force=force,
        )  # fmt: skip
    except CheckFailed as exc:
        for problem in exc.result.problems:
            click.echo(f"  - {problem}", err=True)
        raise
    if result is None:
        click.echo("mavplan: warning: --no-check: the mission is sent without a check against the terrain", err=True)
    elif not result.ok:
        for problem in result.problems:
            click.echo(f"  - {problem}", err=True)
        click.echo(f"mavplan: warning: --force: uploading a mission that fails the check ({len(result.problems)} "
                   "problems)", err=True)  # fmt: skip
    else:
        click.echo(
            f"checked: clears the terrain by {result.min_clearance_m:.1f} m (>= {clearance_m:g}), enters no zone,"
            " every turn and climb within the aircraft's limits"
        )
    if result is not None and fallback_line(result):
        click.echo(f"mavplan: warning: {fallback_line(result)}", err=True)
    _upload(items, connect, fence=zone_list if fence else [], verify=not no_verify, **options)


@main.command(short_help="Check any mission against terrain, zones and the aircraft.")
@click.argument("mission", type=click.Path(path_type=Path))
@_dem_option("DEM tile(s) under the mission; repeat to mosaic.", required=True)
@click.option("--dem-crs", help="CRS for DEM tiles that carry none.")
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones the mission must avoid.")
@click.option(
    "--clearance",
    "clearance_m",
    default=50.0,
    type=float,
    help="Required height above terrain, metres [default 50].",
)
@_vehicle_options
def check(mission, dems, dem_crs, zones, clearance_m, **vehicle) -> None:
    """Check any MISSION (QGC WPL 110 or .plan): terrain clearance, zones, turns, climbs. Exit 1 if it fails."""
    from .check import check_against_dem, fallback_line, rtl_advice
    from .errors import CheckFailed
    from .formats import mission_zones, read_mission
    from .zones import zones_to_local

    items = read_mission(mission)
    zone_list, zones_from = mission_zones(mission, zones)
    if zones is None and zone_list:
        click.echo(f"note: judged against the {len(zone_list)} exclusion circles of {zones_from}", err=True)
    result, terrain = check_against_dem(
        items, list(dems), zones=zone_list, limits=_limits(**vehicle), clearance_m=clearance_m, dem_crs=dem_crs
    )
    click.echo(
        f"{'leg':>3} {'items':>7} {'length m':>9} {'gradient':>9} {'limit':>6} {'clearance m':>11}"
        f" {'lowest at (lat, lon)':>24} {'zone m':>7} {'turn needs/room m':>18}"
    )
    for leg in result.legs:
        lat, lon = terrain.frame.to_geo(*leg.lowest_at_m)
        turn = f"{leg.turn_needed_m:.0f}/{max(leg.turn_room_m, 0):.0f}" if leg.turn_needed_m else "-"
        flags = "".join(f" {flag}" for flag in leg.flags)
        click.echo(
            f"{leg.index:3d} {leg.start_seq:>3}-{leg.end_seq:<3} {leg.run_m:9.0f} {100 * leg.gradient:8.1f}%"
            f" {100 * leg.gradient_limit:5.1f}% {leg.min_clearance_m:11.1f} {float(lat):11.6f},{float(lon):12.6f}"
            f" {leg.zone_m:7.0f} {turn:>18}{flags}"
        )
    for note in result.notes:
        click.echo(f"note: {note}")
    click.echo(_flight_line(result))
    if fallback_line(result):
        click.echo(f"warning: {fallback_line(result)}")
    if result.ok:
        click.echo(
            f"PASS: clears the terrain by {result.min_clearance_m:.1f} m (>= {clearance_m:g}), enters no zone,"
            " every turn and climb is within the aircraft's limits"
        )
        return
    for problem in result.problems:
        click.echo(f"  - {problem}")
    advice = rtl_advice(items, result, terrain, zones_to_local(zone_list, terrain.frame), clearance_m)
    if advice:
        click.echo(f"  {advice}")
    click.echo(f"FAIL: {len(result.problems)} problem(s)")
    raise CheckFailed(f"the mission fails the check ({len(result.problems)} problems)", result)


@main.command(short_help="Read the mission on board a vehicle into a file.")
@_link_options
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="File to write: QGC WPL 110, or .plan, .geojson, .kml by extension or --format.",
)
@_format_option
def download(connect, out, out_format, quiet, **link_options) -> None:
    """Read the mission on board a vehicle into a mission file."""
    from .fileio import check_writable
    from .formats import format_of, write_mission
    from .link import MissionLink

    check_writable(out)
    format_of(out, out_format)
    with MissionLink(connect, progress=_progress("items", quiet), **link_options) as link:
        items, stats = link.download()
    write_mission(items, out, out_format)
    click.echo(f"downloaded {len(items)} items in {stats.elapsed_s:.2f} s ({_retries(stats)}); wrote {out}")


@main.command(short_help="Convert a mission between WPL, .plan, GeoJSON and KML.")
@click.argument("source", type=click.Path(path_type=Path))
@click.argument("target", type=click.Path(path_type=Path))
@_format_option
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones to include (.plan fence, maps).")
@_dem_option("DEM, for absolute altitudes of terrain-relative items in GeoJSON and KML.")
@click.option("--dem-crs", help="CRS for DEM tiles that carry none.")
def convert(source, target, out_format, zones, dems, dem_crs) -> None:
    """Convert a mission between QGC WPL 110 and .plan, or draw it as GeoJSON or KML."""
    from .fileio import check_writable
    from .formats import format_of, read_mission, write_mission
    from .zones import read_zones_geojson

    check_writable(target)
    fmt = format_of(target, out_format)
    items = read_mission(source)
    terrain_amsl = None
    if dems:
        from .check import terrain_lookup

        terrain_amsl = terrain_lookup(items, list(dems), dem_crs=dem_crs)
    write_mission(items, target, fmt, zones=read_zones_geojson(zones) if zones else [], terrain_amsl=terrain_amsl)
    click.echo(f"wrote {target} ({fmt}, {len(items)} items)")


@main.command(short_help="Draw a mission over its terrain, failures in red.")
@click.argument("mission", type=click.Path(path_type=Path))
@_dem_option("DEM tile(s).", required=True)
@click.option("--dem-crs", help="CRS for DEM tiles that carry none.")
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones.")
@click.option("--clearance", "clearance_m", default=50.0, type=float, help="Clearance band, metres [default 50].")
@click.option(
    "--out-dir",
    default="figures",
    type=click.Path(path_type=Path),
    help="Folder the figures are written into, made if missing [default figures].",
)
@click.option("--svg", is_flag=True, default=False, help="Also write SVG (slower) beside each PNG.")
@_vehicle_options
def plot(mission, dems, dem_crs, zones, clearance_m, out_dir, svg, **vehicle) -> None:
    """Draw a MISSION over its terrain as check judges it: plan view, elevation profile and 3D
    view (PNG; --svg also SVG), what fails in red. Exit 1 if it fails the check (after drawing)."""
    from .check import check_against_dem
    from .errors import CheckFailed
    from .fileio import check_folder
    from .formats import mission_zones, read_mission
    from .plots import mission_figures
    from .zones import zones_to_local

    check_folder(out_dir, "--out-dir folder")
    items = read_mission(mission)
    zone_list, zones_from = mission_zones(mission, zones)
    if zones is None and zone_list:
        click.echo(f"note: judged against the {len(zone_list)} exclusion circles of {zones_from}", err=True)
    result, terrain = check_against_dem(
        items, list(dems), zones=zone_list, limits=_limits(**vehicle), clearance_m=clearance_m, dem_crs=dem_crs
    )
    if not result.legs:
        raise InputError("the mission has no leg to draw")
    files = mission_figures(
        terrain, result, zones_to_local(zone_list, terrain.frame), clearance_m, out_dir, Path(mission).stem,
        formats=("png", "svg") if svg else ("png",), zone_names=[z.name for z in zone_list],
    )  # fmt: skip
    click.echo("wrote " + ", ".join(str(f) for f in files))
    if not result.ok:
        for problem in result.problems:
            click.echo(f"  - {problem}")
        raise CheckFailed(f"the mission fails the check ({len(result.problems)} problems, drawn in red)", result)


def _flight_line(check) -> str:
    turn, steep = check.tightest_turn, check.steepest
    parts = []
    if turn is not None:
        parts.append(f"tightest turn needs {turn.turn_needed_m:.0f} m of {max(turn.turn_room_m, 0):.0f} m")
    if steep is not None:
        parts.append(f"steepest leg {100 * steep.gradient:+.1f} % (limit {100 * steep.gradient_limit:.1f} %)")
    lim = check.limits
    return f"aircraft: R {lim.turn_radius_m:.0f} m, climb {100 * lim.climb_gradient:.1f} %; " + "; ".join(parts)


def _summary_json(p: Plan, outputs: list[str], written: bool) -> dict:
    """The plan's summary for --json."""
    c = p.check
    turn, steep = c.tightest_turn, c.steepest
    return {
        "cost": p.terms,
        "feasible": p.feasible,
        "written": written,
        "outputs": outputs,
        "path_km": p.length_m / 1000,
        "algorithm": p.settings.algorithm,
        "seed": p.settings.seed,
        "seeded": p.seed is not None,
        "waypoints": p.problem.n_waypoints,
        "runs": p.runs,
        "notes": p.notes,
        "evaluations": p.result.evaluations,
        "iterations": p.result.iterations,
        "check": {
            "ok": c.ok,
            "problems": c.problems,
            "min_clearance_m": c.min_clearance_m,
            "required_clearance_m": c.clearance_m,
            "zone_incursion_m": c.zone_m,
            "tightest_turn_m": None if turn is None else {"needed": turn.turn_needed_m, "room": turn.turn_room_m},
            "steepest_gradient": None if steep is None else steep.gradient,
        },
        "timings_s": p.timings_s,
    }


def _optimise_progress():
    """A one-line progress bar on stderr while optimising, or None when stderr is not a terminal."""
    if not sys.stderr.isatty():
        return None
    state = {"last": 0.0}

    def show(done: int, total: int, best: float, best_feasible: bool) -> None:
        now = time.monotonic()
        if now - state["last"] < 0.1 and done < total:
            return
        state["last"] = now
        width = 30
        filled = int(width * min(done / max(total, 1), 1.0))
        feasible = "yes" if best_feasible else "not yet"
        click.echo(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} evaluations, best {best:.4f},"
            f" feasible {feasible}",
            err=True,
            nl=done >= total,
        )

    return show


def _print_summary(p: Plan, say=click.echo) -> None:
    t = p.terms
    say(
        f"cost {t['total']:.4f} = length {t['length']:.4f} + altitude {t['altitude']:.4f}"
        f" + collision {t['collision']:.4f} + danger {t['danger']:.4f}"
        + (f" + turn {t['turn']:.4f} + climb {t['climb']:.4f}" if p.settings.flyable else " (paper's model)")
    )
    say(
        f"feasible: {'yes' if p.feasible else 'NO'}; path {p.length_m / 1000:.2f} km;"
        f" min clearance {p.check.min_clearance_m:.1f} m (required {p.problem.clearance_m:g} m);"
        f" zone incursion {p.check.zone_m:.0f} m"
    )
    say(_flight_line(p.check))
    r = p.result
    start = "from the grid search's path" if p.seed is not None else "unseeded"
    stopped = r.stopped
    if stopped == "iterations" and p.settings.evaluations is not None:  # the iterations came from the budget
        stopped = f"the budget of {p.settings.evaluations} evaluations (whole swarms of {p.settings.swarm_size})"
    say(
        f"{p.settings.algorithm} ({start}, {p.problem.n_waypoints} waypoints): {r.iterations} iterations,"
        f" {r.evaluations} evaluations, stopped on {stopped}; seed {p.settings.seed}; plan time"
        f" {p.timings_s['total']:.2f} s"
    )
    for note in p.notes:
        say(f"note: {note}")
    from .check import fallback_line

    if fallback_line(p.check):
        say(f"warning: {fallback_line(p.check)}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
