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
    format_option,
    item_progress,
    link_options,
    pop_limits,
    pop_link,
    retries_text,
    upload_and_report,
    vehicle_options,
    zones_note,
)


@main.command(short_help="Check a mission, upload it to a vehicle and verify it.")
@click.argument("mission", type=click.Path(path_type=Path))
@link_options
@click.option("--no-verify", is_flag=True, default=False, help="Do not read the mission back to compare it.")
@dem_option("DEM tile(s) to check the mission against before it is sent (required unless --no-check).")
@dem_crs_option
@dem_band_option
@click.option(
    "--zones",
    type=click.Path(path_type=Path),
    help="GeoJSON danger zones: checked against, and with --fence uploaded as exclusion circles.",
)
@click.option("--fence", is_flag=True, default=False, help="Also upload the --zones as exclusion circle fences.")
@clearance_option()
@vehicle_options
@click.option("--no-check", is_flag=True, default=False, help="Send the mission without checking it first.")
@click.option("--force", is_flag=True, default=False, help="Send a mission that fails the check all the same.")
def upload(mission, connect, no_verify, dems, dem_crs, dem_band, zones, fence, clearance_m, no_check, force,
           **options) -> None:  # fmt: skip
    """Check a MISSION (QGC WPL 110 or .plan) against the terrain, upload it to a vehicle and
    verify it by reading it back."""
    from ..check import warning_lines
    from ..check_dem import check_before_upload
    from ..errors import CheckFailed
    from ..formats import read_mission

    limits = pop_limits(options)
    items = read_mission(mission)
    link = pop_link(connect, options)
    if no_check and (dems or force or dem_band):
        raise InputError("--no-check sends the mission unchecked: drop --dem, --dem-band and --force, or --no-check")
    zone_list = zones_note(mission, zones)
    if fence and not zone_list:
        raise InputError("--fence needs --zones (the danger zones to upload), or a .plan with a geofence")
    try:
        result = check_before_upload(
            items, list(dems), zones=zone_list, limits=limits, clearance_m=clearance_m, dem_crs=dem_crs,
            dem_band=dem_band, skip=no_check, force=force,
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
    for line in warning_lines(result) if result is not None else ():
        click.echo(f"mavplan: warning: {line}", err=True)
    upload_and_report(link, items, fence_zones=zone_list if fence else [], verify=not no_verify, **options)


@main.command(short_help="Read the mission on board a vehicle into a file.")
@link_options
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="File to write: QGC WPL 110, or .plan, .geojson, .kml by extension or --format.",
)
@format_option
def download(connect, out, out_format, quiet, **link_options) -> None:
    """Read the mission on board a vehicle into a mission file."""
    from ..fileio import check_writable
    from ..formats import format_of, write_mission
    from ..link import MissionLink

    check_writable(out)
    format_of(out, out_format)
    with MissionLink.connect(pop_link(connect, link_options), progress=item_progress("items", quiet)) as link:
        items, stats = link.download()
    write_mission(items, out, out_format)
    click.echo(f"downloaded {len(items)} items in {stats.elapsed_s:.2f} s ({retries_text(stats)}); wrote {out}")
