"""Commands that talk to a vehicle: ``upload`` (checked first) and ``download``."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import InputError
from .app import main
from .options import (
    clearance_option,
    dem_band_option,
    dem_crs_option,
    dem_option,
    failsafe_options,
    format_option,
    item_progress,
    link_options,
    pop_limits,
    pop_link,
    rally_file_option,
    retries_text,
    upload_and_report,
    vehicle_options,
    zones_note,
)


@main.command(short_help="Check a mission, upload it to a vehicle and verify it.")
@click.argument("mission", type=click.Path(path_type=Path))
@link_options
@click.option(
    "--no-verify", is_flag=True, default=False, help="Do not read the mission (and rally points) back to compare them."
)
@dem_option("DEM tile(s) to check the mission against before it is sent (required unless --no-check).")
@dem_crs_option
@dem_band_option
@click.option(
    "--zones",
    type=click.Path(path_type=Path),
    help="GeoJSON danger zones: checked against, and with --fence uploaded as exclusion circles.",
)
@click.option("--fence", is_flag=True, default=False, help="Also upload the --zones as exclusion circle fences.")
@rally_file_option
@clearance_option()
@failsafe_options
@vehicle_options
@click.option("--no-check", is_flag=True, default=False, help="Send the mission without checking it first.")
@click.option("--force", is_flag=True, default=False, help="Send a mission that fails the check all the same.")
def upload(mission, connect, no_verify, dems, dem_crs, dem_band, zones, fence, rally_file, clearance_m,
           strict_failsafe, failsafe_clearance_m, no_check, force, **options) -> None:  # fmt: skip
    """Check a MISSION (QGC WPL 110 or .plan) against the terrain, with a failsafe RTL from every
    point of it to home or its rally points, upload it to a vehicle and verify it by reading it
    back; then set the vehicle's rally list to its rally points (see --rally), or to none."""
    from ..check import warning_lines
    from ..check_dem import check_before_upload
    from ..errors import CheckFailed
    from ..formats import mission_rally, read_mission

    limits = pop_limits(options)
    items = read_mission(mission, rally_ok=True)
    rally, rally_from = mission_rally(mission, rally_file)
    link = pop_link(connect, options)
    if no_check and (dems or force or dem_band or strict_failsafe or failsafe_clearance_m is not None):
        raise InputError("--no-check sends the mission unchecked: drop --dem, --dem-band, --force, --strict-failsafe "
                         "and --failsafe-clearance, or --no-check")  # fmt: skip
    zone_list = zones_note(mission, zones)
    if fence and not zone_list:
        raise InputError("--fence needs --zones (the danger zones to upload), or a .plan with a geofence")
    try:
        result = check_before_upload(
            items, list(dems), zones=zone_list, limits=limits, clearance_m=clearance_m, dem_crs=dem_crs,
            dem_band=dem_band, skip=no_check, force=force, rally=rally, failsafe_clearance_m=failsafe_clearance_m,
            strict_failsafe=bool(strict_failsafe),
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
    if result is not None and result.failsafe is not None and result.failsafe.ok:
        click.echo(f"note: {result.failsafe.line()}", err=True)
    for line in warning_lines(result) if result is not None else ():
        click.echo(f"mavplan: warning: {line}", err=True)
    if rally:
        click.echo(f"note: {len(rally)} rally point(s) ({rally_from}) are uploaded after the mission", err=True)
    upload_and_report(link, items, fence_zones=zone_list if fence else [], rally=rally, verify=not no_verify,
                      **options)  # fmt: skip


@main.command(short_help="Read the mission on board a vehicle into a file.")
@link_options
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="File to write: QGC WPL 110, or .plan, .geojson, .kml by extension or --format (the vehicle's rally points"
    " go into a .plan, or beside a QGC WPL file as NAME.rally.waypoints; GeoJSON and KML hold none).",
)
@format_option
def download(connect, out, out_format, quiet, **link_options) -> None:
    """Read the mission and rally points on board a vehicle into a mission file."""
    from ..fileio import check_writable
    from ..formats import SIDECAR_FORMATS, format_of, rally_sidecar, stale_rally_sidecar, write_mission
    from ..link import fetch_mission

    check_writable(out)
    fmt = format_of(out, out_format)
    got = fetch_mission(pop_link(connect, link_options), progress=item_progress("items", quiet))
    if got.rally_refused is not None:
        click.echo(f"note: the vehicle keeps no rally points (it answers {got.rally_refused})", err=True)
    stale = stale_rally_sidecar(out, fmt, got.rally)
    write_mission(got.items, out, fmt, rally=got.rally)
    beside = got.rally and fmt in SIDECAR_FORMATS
    points = f" and {len(got.rally)} rally points" if got.rally else ""
    click.echo(f"downloaded {len(got.items)} items{points} in {got.stats.elapsed_s:.2f} s ({retries_text(got.stats)});"
               f" wrote {out}" + (f" and {rally_sidecar(out)}" if beside else ""))  # fmt: skip
    if got.rally and not beside and fmt != "plan":
        click.echo(f"mavplan: warning: {fmt} holds no rally points: the vehicle's {len(got.rally)} are not written",
                   err=True)  # fmt: skip
    if stale is not None:
        click.echo(f"note: removed {stale}: the vehicle holds no rally points", err=True)
