"""``mavplan fly``: upload a mission (checked, as ``upload`` does), fly it in AUTO and judge the flight live."""

from __future__ import annotations

import math
from pathlib import Path

import click

from ..errors import InputError
from .app import main
from .options import (
    check_for_vehicle,
    connected_line,
    item_progress,
    link_options,
    pop_limits,
    pop_link,
    upload_lines,
    vehicle_check_options,
)


def _flight_link_options(f):
    """The link's options without ``--timeout``, which for ``upload`` bounds each transfer: here it
    bounds the flight (a transfer keeps its default deadline)."""
    f = link_options(f)
    f.__click_params__ = [p for p in f.__click_params__ if p.name != "deadline_s"]
    return f


@main.command(short_help="Upload a mission, fly it in AUTO and judge the flight live.")
@click.argument("mission", type=click.Path(path_type=Path))
@_flight_link_options
@click.option("--arm", is_flag=True, default=False, help="Arm the vehicle [default none: the pilot arms it].")
@click.option(
    "--timeout",
    "timeout_s",
    type=float,
    help="Seconds the whole flight may take, from the upload's end (the track so far is written, exit 1) "
    "[default none].",
)
@click.option(
    "--linger",
    "linger_s",
    type=float,
    help="Seconds of flight after the last item is reached before the recording ends "
    "[default two circles of WP_LOITER_RAD at AIRSPEED_CRUISE].",
)
@click.option(
    "--tolerance",
    "tolerance_m",
    type=float,
    default=None,
    help="Metres the aircraft may stray from the planned path before a warning [default 30].",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    help="The flown track: .csv (every sample), .geojson or .kml (the 3D line and its events).",
)
@vehicle_check_options("fly", "Fly")
def fly(mission, connect, arm, timeout_s, linger_s, tolerance_m, out, no_verify, quiet, **options) -> None:
    """Check a MISSION (QGC WPL 110 or .plan) against the terrain as ``upload`` does, upload it and
    verify it, switch the vehicle to AUTO, arm it (--arm) or wait for the pilot to, and record
    GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD and MISSION_CURRENT at 10 Hz. A ``warning:`` line comes
    the moment the aircraft is lower than the clearance over the DEM, enters a zone or strays from
    the planned path by more than --tolerance. The flight ends at the mission's end (the last item
    reached and --linger more seconds, the mission complete, or the vehicle disarmed), on
    --timeout, on a lost link or on Ctrl-C; the track is written (--out) in every case.

    Exit 0: flown and judged clean; 1: a warning came, the timeout, a lost link or a refusal;
    130: interrupted. Works with ArduPlane SITL, a real ArduPlane, and ``mavplan sim-vehicle``.
    """
    from ..errors import CheckFailed
    from ..fileio import check_writable
    from ..formats import read_mission
    from ..link.fly import fly_mission, partial_flight
    from ..link.settings import check_range
    from ..sim.track import track_format

    limits = pop_limits(options)
    link = pop_link(connect, options)
    if timeout_s is not None:
        check_range("--timeout", timeout_s, 0.01, 7 * 86400)
    if linger_s is not None:
        check_range("--linger", linger_s, 0, 86400)
    if tolerance_m is not None:
        check_range("--tolerance", tolerance_m, 1, 10000)
    if out is not None:
        track_format(out)
        check_writable(out)
    items = read_mission(mission, rally_ok=True)
    if options["no_check"] and tolerance_m is not None:
        raise InputError("--tolerance needs the check's model of the flight: drop --tolerance or --no-check")
    result, terrain, zone_list, fence_zones, rally, o = check_for_vehicle("fly", mission, items, options, limits)
    judge = pixels = None
    if result is not None and result.flight is not None:
        judge, pixels = _judge(items, result, terrain, zone_list, o, tolerance_m)
    if linger_s is None:
        from ..sim.simulate import END_CIRCLES  # recorded as simulate flies it

        linger_s = END_CIRCLES * 2 * math.pi * limits.loiter_radius_m / limits.airspeed_mps

    def connected(link_) -> None:
        click.echo(connected_line(link_, link))

    def uploaded(report) -> None:
        upload_lines(report, items, fence_zones, rally)

    try:
        flight = fly_mission(
            link, items, rally=rally, fence_zones=fence_zones, arm=arm, timeout_s=timeout_s,
            linger_s=linger_s, judge=judge, on_line=click.echo, verify=not no_verify,
            arrive_m=limits.wp_radius_m + limits.loiter_radius_m, progress=item_progress("items", quiet),
            connected=connected, uploaded=uploaded,
        )  # fmt: skip
    except (Exception, KeyboardInterrupt) as exc:  # the track so far is written, then the error is the app's
        so_far = partial_flight(exc)
        if so_far is not None and out is not None:
            _write(so_far.track, out)
        raise
    if out is not None:
        _write(flight.track, out)
    track = flight.track
    click.echo(f"flown: {len(track)} samples over {track.duration_s:.1f} s; {len(flight.gaps)} gap(s) in the "
               f"positions; ended: {flight.ending}")  # fmt: skip
    problems = []
    if judge is not None and len(track):  # the whole track, judged as `simulate` judges its flights
        from ..sim.judge import judge_track
        from .sim import flight_verdict_lines

        verdict = judge_track(track, result, terrain, pixels, zone_list, landing=judge.landing)
        problems = verdict.problems
        for line in flight_verdict_lines(verdict, "the recorded track"):
            click.echo(line)
        for problem in problems:
            click.echo(f"  - {problem}")
    if flight.warnings or problems:
        n = len(flight.warnings) + len(problems)
        raise CheckFailed(f"the flight broke the mission's rules ({len(flight.warnings)} live warning(s), "
                          f"{len(problems)} problem(s) in the whole track; {n} in all)")  # fmt: skip
    if flight.ending == "timeout":
        from ..link import LinkTimeout

        raise LinkTimeout(f"--timeout: the mission did not end within {timeout_s:g} s")


def _judge(items, result, terrain, zone_list, o: dict, tolerance_m):
    """The live judge of the flight over the terrain and model the check used, and the DEM's own pixels
    (returned too, for the whole track's verdict at the end)."""
    from ..dem import mosaic_of
    from ..sim.judge import TOLERANCE_M, LiveJudge, landing_of
    from ..sim.simulate import TERRAIN_MARGIN_M
    from ..terrain_io import RawPixels

    lat, lon = terrain.frame.to_geo(result.flight.pts[:, 0], result.flight.pts[:, 1])
    with mosaic_of(list(o["dems"]), o["dem_crs"], dem_band=o["dem_band"]) as mosaic:
        pixels = RawPixels(mosaic, lat, lon, TERRAIN_MARGIN_M)
    tolerance_m = tolerance_m if tolerance_m is not None else TOLERANCE_M
    return LiveJudge(result, terrain, pixels, zone_list, tolerance_m, landing_of(items, pixels)), pixels


def _write(track, out: Path) -> None:
    from ..sim.track import write_track

    if len(track) == 0:
        click.echo(f"note: no sample was recorded: {out} is not written")
        return
    write_track(track, out, name=out.stem)
    click.echo(f"wrote {out} ({len(track)} samples)")
