"""``mavplan plan``: plan a mission, write it (and figures), and optionally upload it."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from ..errors import InfeasiblePlanError, InputError
from ..link import LinkError, LinkSettings
from ..request import DEFAULT_WAYPOINTS, PlanSettings
from .app import interrupted, main
from .options import (
    ALGORITHM_CHOICE,
    END_CHOICE,
    FRAME_CHOICE,
    WAYPOINTS,
    choice,
    climb_out_line,
    dem_band_option,
    dem_crs_option,
    dem_option,
    failsafe_options,
    flight_line,
    format_option,
    pop_vehicle,
    upload_and_report,
    vehicle_options,
)
from .sim import FLIGHT_OPTION_NAMES, flight_options, fly_before, pop_flights, refuse_unflown


@main.command(short_help="Plan a terrain-safe mission from START to GOAL.")
@dem_option("DEM tile (GeoTIFF, SRTM .hgt, any raster with a CRS); repeat to mosaic tiles.")
@dem_crs_option
@dem_band_option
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
    help=f"Minimum height above terrain, metres [default {PlanSettings.clearance_m:g}; 0 is the paper's model].",
)
@click.option(
    "--margin",
    "margin_m",
    type=float,
    help=f"Search area around start, goal and zones, metres [default {PlanSettings.margin_m:g}].",
)
@click.option(
    "--waypoints",
    type=WAYPOINTS,
    help="Intermediate waypoints to optimise: a number, or auto (the route's own count;"
    f" {DEFAULT_WAYPOINTS} unseeded) [default {PlanSettings.waypoints}].",
)
@click.option(
    "--algorithm",
    type=ALGORITHM_CHOICE,
    help="mpso: the paper's PSO with adaptive mutation; apso: time-varying coefficients;"
    f" pso: standard; ga: real-coded GA; de: scipy's differential evolution [default {PlanSettings.algorithm}].",
)
@click.option("--swarm-size", type=int, help=f"Particles, or GA/DE population [default {PlanSettings.swarm_size}].")
@click.option("--iterations", type=int, help=f"Iterations at most [default {PlanSettings.iterations}].")
@click.option(
    "--evaluations",
    type=int,
    help="Budget of cost evaluations, the same for every algorithm [default swarm x (iterations + 1)].",
)
@click.option("--w", type=float, help=f"Inertia weight w of eq. 12 [default {PlanSettings.w:g}].")
@click.option("--a1", type=float, help=f"Personal influence a1 of eq. 12 [default {PlanSettings.a1:g}].")
@click.option("--a2", type=float, help=f"Social influence a2 of eq. 12 [default {PlanSettings.a2:g}].")
@click.option(
    "--seed", type=int, help=f"Random seed; the same seed gives the same mission [default {PlanSettings.seed}]."
)
@click.option(
    "--frame",
    type=FRAME_CHOICE,
    help=f"Altitude frame of the items: amsl (0), relative to home (3), terrain (10) [default {PlanSettings.frame}].",
)
@click.option(
    "--end",
    type=END_CHOICE,
    help="At the goal: loiter there, RTL (its straight line home), land, or return: fly a planned way home"
    f" and loiter over home [default {PlanSettings.end}].",
)
@click.option(
    "--rally",
    type=choice(("auto",)),
    help="auto: place the fewest rally points that make a failsafe RTL from every point of the route safe; "
    "written into a .plan (or beside a .waypoints as NAME.rally.waypoints) and uploaded with the mission.",
)
@failsafe_options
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
    help="Seconds of planning within which further runs are made while the best path is infeasible"
    f" [default {PlanSettings.time_limit_s:g}].",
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
@click.option(
    "--baud", default=LinkSettings.baud, help=f"With --upload to a serial port [default {LinkSettings.baud}]."
)
@vehicle_options
@click.option("--simulate", is_flag=True, default=False,
              help="Fly the mission in JSBSim before writing it (see `mavplan simulate`); a flight that fails is "
              "refused like a failed check.")  # fmt: skip
@flight_options
@format_option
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
    dem_band,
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
    simulate,
    **options,
) -> None:
    """Optimise a path from START to GOAL and write it as a mission file."""
    from ..fileio import OutputSet, check_folder, check_writable
    from ..formats import (
        SIDECAR_FORMATS,
        check_rally_format,
        commit_removing,
        format_of,
        mission_text,
        rally_sidecar,
        stage_rally,
    )
    from ..planner import plan_mission
    from ..request import plan_inputs

    t0 = time.perf_counter()
    # everything that can be refused is refused before the work
    check_writable(out)
    fmt = format_of(out, out_format)
    if plot_dir is not None:
        check_folder(plot_dir, "--plot folder")
    link_settings = None
    if upload_to:
        link_settings = LinkSettings(upload_to, baud=baud)
        if force:
            raise InputError("--force writes an unsafe mission to a file only; it is never uploaded (drop --upload)")
    sc, demo = plan_inputs(scenario, dems=dems, start=start, goal=goal, zones=zones)
    if demo:
        click.echo(f"no --dem or --scenario: planning the built-in demo on {sc.name}", err=True)
    limits, params = pop_vehicle(options)
    flight_opts = {k: options.pop(k) for k in FLIGHT_OPTION_NAMES}
    if not simulate:
        refuse_unflown(flight_opts)
    settings = PlanSettings.resolve(
        sc.settings, dict(options, dem_crs=dem_crs, dem_band=dem_band), paper=paper, no_seed=no_seed
    )
    if settings.rally:
        check_rally_format(fmt)
    bar = None if quiet else optimise_progress()

    def progress(*state) -> None:  # a signal whose KeyboardInterrupt a library swallowed still stops the run
        if interrupted():
            raise KeyboardInterrupt
        if bar is not None:
            bar(*state)

    result = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings, limits, progress=progress)
    summary = result.summary()
    say = (lambda *a, **k: None) if as_json else click.echo
    for line in summary_lines(summary):
        say(line)
    outputs: list[str] = []
    if not result.feasible:
        reasons = "; ".join(result.check.problems) or "it hits terrain"
        if not force:
            if as_json:
                click.echo(json.dumps(dict(summary, written=False, outputs=outputs), indent=2))
            raise InfeasiblePlanError(
                f"no safe path found ({reasons}); nothing written (use --force to write it anyway)"
            )
        click.echo(f"mavplan: warning: writing an UNSAFE mission because of --force: {reasons}", err=True)
    terrain = result.problem.terrain
    simulated = None
    if simulate and result.feasible:
        flights = pop_flights(limits, flight_opts, settings.seed)
        simulated = fly_before(result.items, sc.dem_paths, zones=result.problem.zones, limits=limits, params=params,
                             clearance_m=result.problem.clearance_m, rally=result.rally, flights=flights,
                             options=flight_opts, check=(result.check, terrain), dem_crs=settings.dem_crs,
                             dem_band=settings.dem_band, as_json=as_json)  # fmt: skip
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
            rally=result.rally,
        )
        staged.add_text(out, text)
        outputs.append(str(out))
        stale = stage_rally(staged, out, fmt, result.rally)  # the rally points beside a .waypoints
        if result.rally and fmt in SIDECAR_FORMATS:
            outputs.append(str(rally_sidecar(out)))
        figures = []
        if plot_dir is not None:
            from ..plots import mission_figures

            figures = mission_figures(
                terrain,
                result.check,
                result.problem.zones_m,
                result.problem.clearance_m,
                plot_dir,
                Path(out).stem,
                trace=result.trace,
                outputs=staged,
                zone_names=[z.name for z in result.problem.zones],
            )
            outputs += [str(f) for f in figures]
        if upload_to:
            try:
                fence_zones = result.problem.zones if fence else ()
                upload_and_report(link_settings, result.items, fence_zones=fence_zones, rally=result.rally, quiet=quiet)
            except LinkError as exc:  # the mission is good: write it, then report the link's failure
                link_error = exc
        if interrupted():
            raise KeyboardInterrupt  # never commit after a signal, even one a library swallowed
        commit_removing(staged, stale)
    say(f"wrote {out} ({fmt}, {len(result.items)} items) in {time.perf_counter() - t0:.2f} s")
    if result.rally and fmt in SIDECAR_FORMATS:
        say(f"wrote {rally_sidecar(out)} ({len(result.rally)} rally points, QGC WPL 110)")
    if figures:
        say("wrote " + ", ".join(str(f) for f in figures))
    if as_json:
        extra = {} if simulated is None else {"simulated": simulated.summary()}
        click.echo(json.dumps(dict(summary, written=True, outputs=outputs, **extra), indent=2))
    if link_error is not None:
        raise link_error


def summary_lines(s: dict) -> list[str]:
    """The text of :meth:`~mavplan.planner.Plan.summary`, as ``mavplan plan`` prints it."""
    t, c = s["cost"], s["check"]
    flight = f" + turn {t['turn']:.4f} + climb {t['climb']:.4f}" if s["model"] == "flight" else " (paper's model)"
    lowest = "none" if c["min_clearance_m"] is None else f"{c['min_clearance_m']:.1f} m"
    start = "from the grid search's path" if s["seeded"] else "unseeded"
    stopped = s["stopped"]
    if stopped == "budget":
        stopped = f"the budget of {s['budget']} evaluations (whole swarms of {s['swarm_size']})"
    lines = [
        f"cost {t['total']:.4f} = length {t['length']:.4f} + altitude {t['altitude']:.4f}"
        f" + collision {t['collision']:.4f} + danger {t['danger']:.4f}{flight}",
        f"feasible: {'yes' if s['feasible'] else 'NO'}; path {s['path_km']:.2f} km; min clearance {lowest}"
        f" (required {c['required_clearance_m']:g} m); zone incursion {c['zone_incursion_m']:.0f} m",
        *([climb_out_line(c["climb_out"])] if c["climb_out"] else []),
        flight_line(c),
        f"{s['algorithm']} ({start}, {s['waypoints']} waypoints): {s['iterations']} iterations,"
        f" {s['evaluations']} evaluations, stopped on {stopped}; seed {s['seed']}; plan time"
        f" {s['timings_s']['total']:.2f} s",
    ]
    lines += [f"note: {note}" for note in s["notes"]]
    if c["failsafe"] and c["failsafe"]["ok"]:
        lines.append(f"note: {c['failsafe']['line']}")
    lines += [f"warning: {line}" for line in c["warnings"]]
    return lines


def optimise_progress():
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
