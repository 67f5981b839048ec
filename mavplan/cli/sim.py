"""``mavplan simulate``: fly a mission in JSBSim under the simulated ArduPlane and judge the flight."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..sim import TURBULENCE_LEVELS
from .app import main
from .options import (
    clearance_option,
    dem_band_option,
    dem_crs_option,
    dem_option,
    pop_vehicle,
    rally_file_option,
    vehicle_options,
    zones_note,
)

#: the options :func:`flight_options` adds, and their defaults (a command that only sometimes flies pops them)
FLIGHT_OPTION_DEFAULTS = {"turbulence": None, "wind_sweep_mps": None, "directions": 8, "runs": 1, "aircraft": None,
                          "workers": None}  # fmt: skip
FLIGHT_OPTION_NAMES = tuple(FLIGHT_OPTION_DEFAULTS)


def flight_options(f):
    """The air a simulated flight is flown in, as ``simulate``, ``check --simulate`` and ``plan --simulate`` take it."""
    for option in reversed(
        [
            click.option(
                "--turbulence",
                type=click.Choice(TURBULENCE_LEVELS, case_sensitive=False),
                help="Turbulence (JSBSim's MIL-F-8785C model) [none].",
            ),  # fmt: skip
            click.option(
                "--wind-sweep",
                "wind_sweep_mps",
                type=float,
                metavar="SPEED",
                help="Fly it in SPEED m/s from --directions directions; report the worst.",
            ),  # fmt: skip
            click.option(
                "--directions",
                type=int,
                default=8,
                help="Wind directions of --wind-sweep, evenly round the compass [default 8].",
            ),  # fmt: skip
            click.option(
                "--runs",
                type=int,
                default=1,
                help="Flights per wind, each with its own turbulence seed (seed, +1, ...) [default 1].",
            ),  # fmt: skip
            click.option(
                "--aircraft",
                type=click.Path(path_type=Path),
                help="A JSBSim aircraft model (XML) to fly instead of mavplan's UAV.",
            ),  # fmt: skip
            click.option("--workers", type=int, help="Processes for a sweep [every core]."),
        ]
    ):
        f = option(f)
    return f


def refuse_unflown(options: dict) -> None:
    """Flight options given to ``check`` or ``plan`` without ``--simulate`` are refused, not dropped."""
    from ..errors import InputError

    given = [name for name, default in FLIGHT_OPTION_DEFAULTS.items() if options.get(name, default) != default]
    if given:
        names = ", ".join("--" + n.replace("_mps", "").replace("_", "-") for n in given)
        raise InputError(f"{names} only with --simulate (they choose how the mission is flown)")


def pop_flights(limits, options: dict, seed: int = 0) -> list:
    """The flights the flight options ask for (:func:`mavplan.sim.simulate.flights_for`; ``options`` loses them)."""
    from ..sim.simulate import flights_for

    return flights_for(limits, turbulence=options.pop("turbulence"), seed=seed,
                       sweep_mps=options.pop("wind_sweep_mps"), directions=options.pop("directions"),
                       runs=options.pop("runs"))  # fmt: skip


def fly_before(items, dems, *, zones, limits, params, clearance_m, rally, flights, options: dict, check=None,
               dem_crs=None, dem_band=None, as_json: bool = False):  # fmt: skip
    """``check --simulate`` and ``plan --simulate``: fly the mission before it passes or is written; a flight
    that fails is refused like any check failure (CheckFailed, exit 1). Returns the report."""
    from ..errors import CheckFailed
    from ..sim.simulate import flight_params, simulate_mission

    aircraft = options.pop("aircraft")
    report = simulate_mission(
        items, list(dems), zones=zones, params=flight_params(params, limits), limits=limits,
        clearance_m=clearance_m, rally=rally, flights=flights, aircraft=str(aircraft) if aircraft else None,
        dem_crs=dem_crs, dem_band=dem_band, workers=options.pop("workers"), check=check,
    )  # fmt: skip
    say = (lambda *a, **k: None) if as_json else click.echo
    for line in verdict_lines(report):
        say(line)
    if not report.ok:
        worst = report.worst
        for problem in worst.verdict.problems:
            say(f"  - {problem}")
        raise CheckFailed(f"the simulated flight ({worst.conditions.text}) fails: {worst.verdict.problems[0]}",
                          report.check)  # fmt: skip
    return report


def flight_verdict_lines(v, what: str) -> list[str]:
    """One flight's verdict (:class:`~mavplan.sim.judge.FlightVerdict`) as ``simulate`` and ``fly`` print it."""
    t = v.track
    lines = [f"flown ({what}): {t.duration_s:.0f} s, {v.distance_m / 1000:.2f} km, {len(t)} samples, ended: {t.ending}"]
    if v.lowest is not None:
        lo = v.lowest
        lines.append(
            f"lowest: {lo.height_m:.1f} m above the DEM's pixels at {lo.lat_deg:.6f},{lo.lon_deg:.6f} "
            f"(t {lo.t_s:.0f} s, item {lo.seq}), needs {lo.needed_m:.0f} m: margin {lo.margin_m:+.1f} m"
        )
    if v.climb_out is not None:
        co = v.climb_out
        lines.append(f"climb-out: lowest margin {co.margin_m:+.1f} m over the take-off surface ({co.height_m:.1f} m "
                     f"above the pixels, {co.needed_m:.1f} m needed there)")  # fmt: skip
    for z in v.zones:
        lines.append(f"zone {z.name}: closest {z.closest_m:.0f} m from its edge (t {z.t_s:.0f} s, item {z.seq})")
    if v.deviation is not None:
        la, ve, be = v.deviation.lateral, v.deviation.vertical, v.deviation.below
        lines.append(f"from the model: lateral p50 {la[0]:.1f} / p95 {la[1]:.1f} / max {la[2]:.1f} m; vertical p50 "
                     f"{ve[0]:.1f} / p95 {ve[1]:.1f} / max {ve[2]:.1f} m, of it below the model p95 {be[1]:.1f} / "
                     f"max {be[2]:.1f} m")  # fmt: skip
    return lines + [f"note: {n}" for n in v.notes]


def verdict_lines(report) -> list[str]:
    """The flights' verdict as ``simulate`` prints it: the worst flight in full, then one line per flight."""
    w = report.worst
    lines = flight_verdict_lines(w.verdict, w.conditions.text)
    if len(report.flights) > 1:
        for f in report.flights:
            low = "-" if f.verdict.lowest is None else f"{f.verdict.lowest.margin_m:+.1f} m"
            lines.append(f"  {f.conditions.text}: {'ok' if f.verdict.ok else 'FAIL'}, margin {low}, {f.track.ending}")
    return lines


@main.command(short_help="Fly a mission in JSBSim (wind, turbulence) and judge the flight.")
@click.argument("mission", type=click.Path(path_type=Path))
@dem_option("DEM tile(s) the flight is judged over (required).", required=True)
@dem_crs_option
@dem_band_option
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones the flight must not enter.")
@clearance_option()
@rally_file_option
@vehicle_options
@flight_options
@click.option("--seed", type=int, default=0, help="Seed of the turbulence (every random draw) [default 0].")
@click.option("--out", "track_out", type=click.Path(path_type=Path), help="Write the worst flight's track: .csv, "
              ".geojson or .kml.")  # fmt: skip
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(path_type=Path),
    help="Draw the plan view and profile with the flown track over the planned path into this folder.",
)
@click.option("--json", "as_json", is_flag=True, default=False, help="Print the verdict as JSON on stdout.")
def simulate(mission, dems, dem_crs, dem_band, zones, clearance_m, rally_file, seed, track_out, plot_dir, as_json,
             **options) -> None:  # fmt: skip
    """Fly MISSION (QGC WPL 110 or .plan) from the launch to its end in JSBSim, under a simulated ArduPlane
    in AUTO, and judge the track by check's rules against the DEM's own pixels and the zones. Exit 1 if the
    flight breaks the clearance, enters a zone or crashes."""
    from ..errors import CheckFailed
    from ..fileio import OutputSet, check_folder
    from ..formats import mission_rally, read_mission
    from ..sim.simulate import flight_params, interrupted_track, simulate_mission
    from ..sim.track import track_format, write_track

    if track_out is not None:
        track_format(track_out)
        from ..fileio import check_writable

        check_writable(track_out)
    if plot_dir is not None:
        check_folder(plot_dir, "--plot folder")
    items = read_mission(mission, rally_ok=True)
    rally, _ = mission_rally(mission, rally_file)
    zone_list = zones_note(mission, zones)
    aircraft = options.pop("aircraft")
    workers = options.pop("workers")
    limits, params = pop_vehicle(options)
    flights = pop_flights(limits, options, seed)
    try:
        report = simulate_mission(
            items, list(dems), zones=zone_list, params=flight_params(params, limits), limits=limits,
            clearance_m=clearance_m, rally=rally, flights=flights, aircraft=str(aircraft) if aircraft else None,
            dem_crs=dem_crs, dem_band=dem_band, workers=workers,
        )  # fmt: skip
    except KeyboardInterrupt as exc:  # Ctrl-C: the track so far is written, then it ends as any interrupt (130)
        if track_out is not None:
            _write_so_far(interrupted_track(exc), track_out, Path(mission).stem)
        raise
    worst = report.worst
    with OutputSet() as staged:
        if track_out is not None:
            write_track(worst.track, track_out, outputs=staged, name=Path(mission).stem)
        if plot_dir is not None:
            from ..plots import mission_figures
            from ..zones import zones_to_local

            mission_figures(report.terrain, report.check, zones_to_local(zone_list, report.terrain.frame),
                            clearance_m, plot_dir, Path(mission).stem, outputs=staged,
                            zone_names=[z.name for z in zone_list], flown=worst)  # fmt: skip
        staged.commit()
    if as_json:
        click.echo(json.dumps(report.summary(), indent=2))
    else:
        for line in verdict_lines(report):
            click.echo(line)
    if not report.ok:
        if not as_json:
            for problem in worst.verdict.problems:
                click.echo(f"  - {problem}")
            click.echo(f"FAIL: the flight ({worst.conditions.text}) breaks the mission's rules")
        raise CheckFailed(f"the simulated flight fails ({len(worst.verdict.problems)} problems)", report.check)
    if not as_json:
        click.echo(f"PASS: {len(report.flights)} flight(s) clear the terrain by the clearance ({clearance_m:g} m) "
                   "past the take-off surface and enter no zone")  # fmt: skip


def _write_so_far(track, out: Path, name: str) -> None:
    """The interrupted flight's track so far (a sweep's flights fly in other processes, which keep none)."""
    from ..sim.track import write_track

    if track is None or len(track) == 0:
        click.echo(f"note: interrupted before a flight in this process recorded a sample: {out} is not written")
        return
    write_track(track, out, name=name)
    click.echo(f"wrote {out} (the track so far of the flight cut short: {len(track)} samples over "
               f"{track.duration_s:.1f} s)")  # fmt: skip
