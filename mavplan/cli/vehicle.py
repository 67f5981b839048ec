"""Commands that talk to a vehicle: ``upload`` (checked first) and ``download``."""

from __future__ import annotations

from pathlib import Path

import click

from .app import main
from .options import (
    check_for_vehicle,
    format_option,
    item_progress,
    link_options,
    pop_limits,
    pop_link,
    retries_text,
    upload_and_report,
    vehicle_check_options,
)


@main.command(short_help="Check a mission, upload it to a vehicle and verify it.")
@click.argument("mission", type=click.Path(path_type=Path))
@link_options
@vehicle_check_options("upload", "Send")
def upload(mission, connect, no_verify, **options) -> None:
    """Check a MISSION (QGC WPL 110 or .plan) against the terrain, with a failsafe RTL from every
    point of it to home or its rally points, upload it to a vehicle and verify it by reading it
    back; then set the vehicle's rally list to its rally points (see --rally), or to none."""
    from ..formats import read_mission

    limits = pop_limits(options)
    items = read_mission(mission, rally_ok=True)
    link = pop_link(connect, options)
    _, _, _, fence_zones, rally, _ = check_for_vehicle("upload", mission, items, options, limits)
    upload_and_report(link, items, fence_zones=fence_zones, rally=rally, verify=not no_verify, **options)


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
