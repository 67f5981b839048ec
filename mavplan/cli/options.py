"""Options more than one command takes, and the small helpers that turn them into library arguments.

Choices come from the library's registries (:data:`~mavplan.optimisers.ALGORITHMS`,
:data:`~mavplan.formats.FORMATS`, :data:`~mavplan.mission.FRAMES`,
:data:`~mavplan.mission.END_ACTIONS`), so a new algorithm or format is offered without
touching the command line. Every choice is case-insensitive.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import click

from ..errors import InputError
from ..formats import FORMATS
from ..link.settings import DEADLINE_BASE_S, DEADLINE_PER_ITEM_S, LinkSettings
from ..mission import END_ACTIONS, FRAMES
from ..optimisers import ALGORITHMS
from ..request import DEFAULT_CLEARANCE_M
from ..vehicle import VehicleLimits


def choice(names) -> click.Choice:
    """A case-insensitive choice of a registry's names."""
    return click.Choice(list(names), case_sensitive=False)


ALGORITHM_CHOICE = choice(ALGORITHMS)
FRAME_CHOICE = choice(FRAMES)
END_CHOICE = choice(END_ACTIONS)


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


WAYPOINTS = _WaypointCount()


class _DemPath(click.ParamType):
    """A DEM's path: a GDAL virtual path (``/vsizip//abs/a.zip/x.tif``, ``/vsicurl/https://...``)
    exactly as given (a ``Path`` would collapse its ``//``), any other a ``Path``."""

    name = "path"

    def convert(self, value, param, ctx):
        text = str(value)
        return text if text.startswith("/vsi") else Path(text)


DEM_PATH = _DemPath()


def dem_option(help_text: str, required: bool = False):
    """``--dem`` (repeatable: tiles are mosaicked) as every command takes it."""
    return click.option("--dem", "dems", multiple=True, required=required, type=DEM_PATH, help=help_text)


def dem_crs_option(f):
    return click.option("--dem-crs", help="CRS for DEM tiles that carry none, e.g. EPSG:4326.")(f)


def scheduler_options(what: str):
    """``--scheduler`` and ``--scheduler-timeout``, as ``batch`` and ``experiment`` take them (``what`` they run)."""

    def apply(f):
        f = click.option(
            "--scheduler-timeout",
            "scheduler_timeout_s",
            default=10.0,
            type=float,
            help="Seconds a Dask scheduler at tcp:// or tls:// has to answer, at most 600 [default 10].",
        )(f)
        return click.option(
            "--scheduler",
            help=f"Where the {what} go: local:N (a Dask LocalCluster of N workers) or tcp://HOST:8786 (a running"
            " Dask scheduler; tls:// with Dask's TLS settings) [default the local process pool].",
        )(f)

    return apply


def dem_band_option(f):
    return click.option(
        "--dem-band",
        type=click.IntRange(1),
        help="DEM band to read, from 1 [default the band described as elevation or height, or the only one].",
    )(f)


format_option = click.option(
    "--format",
    "out_format",
    type=choice(FORMATS),
    help="Output format [default from the extension: .waypoints/.txt QGC WPL 110, .plan, .geojson, .kml].",
)

#: the aircraft's limits: the parameter file, then each one by itself (an option wins over the file)
VEHICLE_NAMES = ("params_file", "airspeed_mps", "roll_limit_deg", "climb_max_mps", "sink_max_mps", "wp_radius_m",
                 "wind", "climb_margin", "climb_lapse", "temperature_c", "isa_dev_k", "density_altitude_m")  # fmt: skip

_VEHICLE_OPTIONS = [
    click.option(
        "--params",
        "params_file",
        type=click.Path(path_type=Path),
        help="ArduPilot parameter file (NAME VALUE per line) for the aircraft's limits.",
    ),
    click.option(
        "--airspeed",
        "airspeed_mps",
        type=float,
        help=f"Cruise airspeed, m/s [AIRSPEED_CRUISE, {VehicleLimits.airspeed_mps:g}].",
    ),
    click.option(
        "--roll-limit",
        "roll_limit_deg",
        type=float,
        help=f"Bank limit, degrees [ROLL_LIMIT_DEG, {VehicleLimits.roll_limit_deg:g}].",
    ),
    click.option(
        "--climb-max",
        "climb_max_mps",
        type=float,
        help=f"Climb rate, m/s [TECS_CLMB_MAX, {VehicleLimits.climb_max_mps:g}].",
    ),
    click.option(
        "--sink-max",
        "sink_max_mps",
        type=float,
        help=f"Sink rate, m/s [TECS_SINK_MAX, {VehicleLimits.sink_max_mps:g}].",
    ),
    click.option(
        "--wp-radius", "wp_radius_m", type=float, help=f"Waypoint radius, m [WP_RADIUS, {VehicleLimits.wp_radius_m:g}]."
    ),
    click.option(
        "--wind",
        "wind",
        metavar="SPEED[@FROM_DEG]",
        help="A steady wind, m/s, blowing from FROM_DEG (true); SPEED alone: from any direction, the worst case "
        "[calm].",
    ),
    click.option(
        "--climb-margin",
        "climb_margin",
        type=float,
        help="Plan and check at this share of the climb performance, 0.1-1 "
        f"[MAVPLAN_CLMB_MARGIN, {VehicleLimits.climb_margin:g}].",
    ),
    click.option(
        "--climb-lapse",
        "climb_lapse",
        type=float,
        help="Climb rate at altitude: TECS_CLMB_MAX x density ratio ^ this "
        f"[MAVPLAN_CLMB_LAPSE, {VehicleLimits.climb_lapse:g}].",
    ),
    click.option("--temperature", "temperature_c", type=float, help="Air temperature at home, deg C [ISA]."),
    click.option("--isa-deviation", "isa_dev_k", type=float, help="ISA temperature deviation, K [0]."),
    click.option("--density-altitude", "density_altitude_m", type=float, help="Density altitude at home, m [ISA]."),
]


def vehicle_options(f):
    for option in reversed(_VEHICLE_OPTIONS):
        f = option(f)
    return f


def pop_limits(options: dict):
    """Take the vehicle options out of ``options``: the :class:`~mavplan.vehicle.VehicleLimits` they give."""
    from ..air import parse_wind
    from ..vehicle import limits_from_params, read_params

    given = {name: options.pop(name) for name in VEHICLE_NAMES}
    params_file = given.pop("params_file")
    wind = given.pop("wind")
    if wind is not None:
        given["wind_mps"], given["wind_from_deg"] = parse_wind(wind)
    return limits_from_params(read_params(params_file) if params_file else None, **given)


def pop_vehicle(options: dict) -> tuple:
    """:func:`pop_limits`, and the parameter file's values as read (a simulated autopilot reads them too)."""
    from ..vehicle import read_params

    params_file = options.get("params_file")
    params = read_params(params_file) if params_file else {}
    return pop_limits(options), params


def failsafe_options(f):
    """``--strict-failsafe`` and ``--failsafe-clearance``, as ``plan``, ``check`` and ``upload`` take them."""
    f = click.option(
        "--failsafe-clearance",
        "failsafe_clearance_m",
        type=float,
        metavar="M",
        help="Height above terrain a failsafe RTL must keep, metres [default half the clearance].",
    )(f)
    return click.option(
        "--strict-failsafe",
        "strict_failsafe",
        is_flag=True,
        default=None,
        help="Refuse a mission from some point of which a failsafe RTL (home, or the nearest rally point) is "
        "unsafe [else a warning].",
    )(f)


#: ``--rally FILE``, as ``check`` and ``upload`` take it
rally_file_option = click.option(
    "--rally",
    "rally_file",
    type=click.Path(path_type=Path),
    help="Rally points the failsafe RTL may go to: a .plan's rallyPoints or a rally .waypoints file (QGC WPL 110 of "
    "5100 items, MAVProxy's rally save) [default a .plan MISSION's own rallyPoints, else the NAME.rally.waypoints "
    "beside MISSION, if there is one].",
)


def clearance_option(help_text: str = "Required height above terrain, metres"):
    """``--clearance`` as the commands that judge a mission take it (``help_text``, then its default)."""
    return click.option(
        "--clearance",
        "clearance_m",
        default=DEFAULT_CLEARANCE_M,
        type=float,
        help=f"{help_text} [default {DEFAULT_CLEARANCE_M:g}].",
    )


_LINK_OPTIONS = [
    click.option(
        "--connect",
        required=True,
        metavar="CONNECT",
        help="pymavlink connection: udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT, /dev/ttyACM0.",
    ),
    click.option("--baud", default=LinkSettings.baud, help=f"Serial baud rate [default {LinkSettings.baud}]."),
    click.option(
        "--heartbeat-timeout",
        "heartbeat_timeout_s",
        default=LinkSettings.heartbeat_timeout_s,
        help=f"Seconds to wait for the vehicle's HEARTBEAT [default {LinkSettings.heartbeat_timeout_s:g}].",
    ),
    click.option("--target-system", type=int, help="Vehicle system id, 1-255 [default from its heartbeat]."),
    click.option("--target-component", type=int, help="Vehicle component id, 1-255 [default from its heartbeat]."),
    click.option(
        "--timeout",
        "deadline_s",
        type=float,
        help="Seconds each transfer (upload, download, read-back) may take in all "
        f"[default {DEADLINE_BASE_S:g} + {DEADLINE_PER_ITEM_S:g} per item].",
    ),
    click.option("--quiet", is_flag=True, default=False, help="No progress line on stderr."),
]


def link_options(f):
    for option in reversed(_LINK_OPTIONS):
        f = option(f)
    return f


def pop_link(connect: str, options: dict) -> LinkSettings:
    """Take the link options out of ``options``: the :class:`~mavplan.link.LinkSettings` they
    give with ``connect`` (refused here if bad, before anything is done)."""
    names = {f.name for f in dataclasses.fields(LinkSettings)}
    return LinkSettings(connect, **{k: options.pop(k) for k in list(options) if k in names})


def retries_text(stats) -> str:
    """A transfer's resends and restarts, as the link commands report them."""
    return f"{stats.resent} resends, {stats.restarts} restarts"


def upload_and_report(settings: LinkSettings, items, *, fence_zones=(), rally=(), verify: bool = True,
                      quiet: bool = False) -> None:  # fmt: skip
    """Upload ``items`` (and ``fence_zones`` as exclusion circles), then the ``rally`` list (none:
    an empty one), and read them back (:func:`~mavplan.link.send_mission`), printing what happened."""
    from ..link import MissionMismatch, send_mission

    try:
        report = send_mission(settings, items, fence_zones=fence_zones, rally=rally, verify=verify,
                              progress=item_progress("items", quiet),
                              connected=lambda link: click.echo(connected_line(link, settings)))  # fmt: skip
    except MissionMismatch as exc:
        for line in exc.differences:
            click.echo(f"  {line}", err=True)
        raise
    upload_lines(report, items, fence_zones, rally)


def connected_line(link, settings: LinkSettings) -> str:
    return f"vehicle {link.target_system}:{link.target_component} on {settings.connect}"


def upload_lines(report, items, fence_zones, rally) -> None:
    """Print what an upload did (:class:`~mavplan.link.UploadReport`): ``upload``, ``plan --upload``, ``fly``."""
    m = report.mission
    click.echo(f"uploaded {len(items)} items in {m.elapsed_s:.2f} s ({retries_text(m)})")
    if report.fence is not None:
        click.echo(
            f"uploaded {len(fence_zones)} fence circles in {report.fence.elapsed_s:.2f} s"
            f" ({report.fence.resent} resends)"
        )
    if rally and report.rally is not None:
        click.echo(f"uploaded {len(rally)} rally points in {report.rally.elapsed_s:.2f} s "
                   f"({retries_text(report.rally)})")  # fmt: skip
    if report.rally_refused is not None:
        click.echo(f"mavplan: warning: the vehicle keeps no rally points (it answers {report.rally_refused}): a "
                   "failsafe RTL goes home", err=True)  # fmt: skip
    if report.verify:
        held = ["mission"] + ["fence"] * bool(fence_zones)
        if report.rally is not None:
            held.append("rally points" if rally else "no rally points")
        what = held[0] if len(held) == 1 else f"{', '.join(held[:-1])} and {held[-1]}"
        click.echo(
            f"verified: the vehicle holds exactly this {what}"
            f" (read back in {report.verify.elapsed_s:.2f} s, {retries_text(report.verify)})"
        )


def vehicle_check_options(verb: str, sends: str):
    """What ``upload`` and ``fly`` take to check a mission before it goes to a vehicle (``verb``: "upload"
    or "fly"; ``sends``: the verb's help text, e.g. "Send")."""

    def apply(f):
        for option in reversed(
            [
                click.option(
                    "--no-verify",
                    is_flag=True,
                    default=False,
                    help="Do not read the mission (and rally points) back to compare them.",
                ),  # fmt: skip
                dem_option(
                    "DEM tile(s) to check the mission against before it is sent"
                    + " and to judge the flight over" * (verb == "fly")
                    + " (required unless --no-check)."
                ),
                dem_crs_option,
                dem_band_option,
                click.option(
                    "--zones",
                    type=click.Path(path_type=Path),
                    help="GeoJSON danger zones: checked against, and with --fence uploaded as exclusion circles.",
                ),  # fmt: skip
                click.option(
                    "--fence", is_flag=True, default=False, help="Also upload the --zones as exclusion circle fences."
                ),  # fmt: skip
                rally_file_option,
                clearance_option(),
                failsafe_options,
                vehicle_options,
                click.option(
                    "--no-check", is_flag=True, default=False, help=f"{sends} the mission without checking it first."
                ),  # fmt: skip
                click.option(
                    "--force", is_flag=True, default=False, help=f"{sends} a mission that fails the check all the same."
                ),  # fmt: skip
            ]
        ):
            f = option(f)
        return f

    return apply


def check_for_vehicle(verb: str, mission, items, options: dict, limits) -> tuple:
    """:func:`~mavplan.check_dem.check_before_upload` of ``items`` with the options :func:`vehicle_check_options`
    added (``options`` loses them), printing what it found. Returns ``(check, terrain, zones, fence_zones, rally,
    the options taken)``; the check and terrain are None with ``--no-check``."""
    from ..check import warning_lines
    from ..check_dem import check_before_upload
    from ..errors import CheckFailed
    from ..formats import mission_rally

    o = {k: options.pop(k) for k in ("dems", "dem_crs", "dem_band", "zones", "fence", "rally_file", "clearance_m",
                                     "strict_failsafe", "failsafe_clearance_m", "no_check", "force")}  # fmt: skip
    rally, rally_from = mission_rally(mission, o["rally_file"])
    if o["no_check"] and (o["dems"] or o["force"] or o["dem_band"] or o["strict_failsafe"]
                          or o["failsafe_clearance_m"] is not None):  # fmt: skip
        raise InputError(f"--no-check {'flies' if verb == 'fly' else 'sends'} the mission unchecked: drop --dem, "
                         "--dem-band, --force, --strict-failsafe and --failsafe-clearance, or --no-check")  # fmt: skip
    zone_list = zones_note(mission, o["zones"])
    if o["fence"] and not zone_list:
        raise InputError("--fence needs --zones (the danger zones to upload), or a .plan with a geofence")
    try:
        result, terrain = check_before_upload(
            items, list(o["dems"]), zones=zone_list, limits=limits, clearance_m=o["clearance_m"],
            dem_crs=o["dem_crs"], dem_band=o["dem_band"], skip=o["no_check"], force=o["force"], rally=rally,
            failsafe_clearance_m=o["failsafe_clearance_m"], strict_failsafe=bool(o["strict_failsafe"]), verb=verb,
            with_terrain=True,
        )  # fmt: skip
    except CheckFailed as exc:
        for problem in exc.result.problems:
            click.echo(f"  - {problem}", err=True)
        raise
    if result is None:
        click.echo(f"mavplan: warning: --no-check: the mission is {'flown' if verb == 'fly' else 'sent'} without a "
                   "check against the terrain", err=True)  # fmt: skip
    elif not result.ok:
        for problem in result.problems:
            click.echo(f"  - {problem}", err=True)
        click.echo(f"mavplan: warning: --force: {verb}ing a mission that fails the check ({len(result.problems)} "
                   "problems)", err=True)  # fmt: skip
    else:
        click.echo(
            f"checked: clears the terrain by {result.min_clearance_m:.1f} m (>= {o['clearance_m']:g}), enters no zone,"
            " every turn and climb within the aircraft's limits"
        )
    if result is not None and result.failsafe is not None and result.failsafe.ok:
        click.echo(f"note: {result.failsafe.line()}", err=True)
    for line in warning_lines(result) if result is not None else ():
        click.echo(f"mavplan: warning: {line}", err=True)
    if rally:
        click.echo(f"note: {len(rally)} rally point(s) ({rally_from}) are uploaded after the mission", err=True)
    fence_zones = zone_list if o["fence"] else []
    return result, terrain, zone_list, fence_zones, rally, o


def item_progress(label: str, quiet: bool = False):
    """An items-done/total line on stderr, redrawn in place on a terminal (none if ``quiet``)."""
    tty = sys.stderr.isatty() and not quiet

    def show(done: int, total: int) -> None:
        if tty:
            click.echo(f"\r{label} {done}/{total}", err=True, nl=done == total)

    return show


def zones_note(mission, zones) -> list:
    """The zones a mission is judged against (``--zones`` and its own .plan geofence), saying which."""
    from ..formats import mission_zones

    zone_list, zones_from = mission_zones(mission, zones)
    if "geofence" in zones_from:
        click.echo(f"note: judged against the {len(zone_list)} zones of {zones_from}", err=True)
    return zone_list


def climb_out_line(climb: dict) -> str:
    """The climb-out against the take-off surface, in one line (``climb``: the check's ``climb_out``)."""
    margin = climb["surface_margin_m"]
    return (
        f"climb-out: {climb['run_m']:.0f} m at {100 * climb['gradient']:.1f} %, "
        + (f"{margin:.1f} m over" if margin is not None and margin >= 0 else f"{-(margin or 0):.1f} m UNDER")
        + f" the take-off surface ({100 * climb['surface_gradient']:g} % of the distance from home); lowest "
        f"{climb['min_clearance_m']:.1f} m above the terrain, {climb['lowest_from_home_m']:.0f} m out"
    )


def flight_line(check: dict) -> str:
    """The aircraft's turn radius and climb gradient against the tightest turn and steepest leg."""
    parts = []
    if check["tightest_turn_m"] is not None:
        turn = check["tightest_turn_m"]
        parts.append(f"tightest turn needs {turn['needed']:.0f} m of {max(turn['room'] or 0, 0):.0f} m")
    if check["steepest"] is not None:
        steep = check["steepest"]
        gradient = f"{100 * steep['gradient']:+.1f} %" if steep["gradient"] is not None else "vertical"
        parts.append(f"steepest leg {gradient} (limit {100 * steep['limit']:.1f} %)")
    wind = check["wind"]
    air = "" if wind is None else (
        f" in a {wind['speed_mps']:g} m/s wind from "
        + ("any direction" if wind["from_deg"] is None else f"{wind['from_deg']:03.0f} deg")
    )  # fmt: skip
    return (
        f"aircraft at its highest, {check['highest_m']:.0f} m: TAS {check['tas_mps']:.1f} m/s, "
        f"R {check['turn_radius_m']:.0f} m, design climb {100 * check['climb_gradient']:.1f} %{air}; "
        + "; ".join(parts)
    )
