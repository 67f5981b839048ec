"""Commands over mission files: ``check``, ``convert`` and ``plot``."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import InputError
from .app import main
from .options import (
    clearance_option,
    climb_out_line,
    dem_band_option,
    dem_crs_option,
    dem_option,
    failsafe_options,
    flight_line,
    format_option,
    pop_limits,
    pop_vehicle,
    rally_file_option,
    vehicle_options,
    zones_note,
)
from .sim import flight_options, fly_before, pop_flights, refuse_unflown


@main.command(short_help="Check any mission against terrain, zones and the aircraft.")
@click.argument("mission", type=click.Path(path_type=Path))
@dem_option("DEM tile(s) under the mission; repeat to mosaic.", required=True)
@dem_crs_option
@dem_band_option
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones the mission must avoid.")
@clearance_option()
@rally_file_option
@failsafe_options
@vehicle_options
@click.option("--simulate", is_flag=True, default=False,
              help="Also fly it in JSBSim (see `mavplan simulate`); a flight that fails fails the check.")  # fmt: skip
@flight_options
def check(mission, dems, dem_crs, dem_band, zones, clearance_m, rally_file, strict_failsafe, failsafe_clearance_m,
          simulate, **vehicle) -> None:  # fmt: skip
    """Check any MISSION (QGC WPL 110 or .plan): terrain clearance, zones, turns, climbs, and a failsafe RTL from
    every point of it (to home or its rally points, see --rally). Exit 1 if it fails. With --simulate, fly it
    too (seed 0) and judge the flight by the same rules."""
    from ..advice import rtl_advice
    from ..check import warning_lines
    from ..check_dem import check_against_dem
    from ..errors import CheckFailed
    from ..formats import mission_rally, read_mission
    from ..zones import zones_to_local

    items = read_mission(mission, rally_ok=True)
    rally, rally_from = mission_rally(mission, rally_file)
    zone_list = zones_note(mission, zones)
    if rally:
        click.echo(f"note: the failsafe RTL may go to {len(rally)} rally point(s) ({rally_from})")
    limits, params = pop_vehicle(vehicle)
    if not simulate:
        refuse_unflown(vehicle)
    flights = pop_flights(limits, vehicle) if simulate else None
    result, terrain = check_against_dem(
        items, list(dems), zones=zone_list, limits=limits, clearance_m=clearance_m, dem_crs=dem_crs,
        rally=rally, failsafe_clearance_m=failsafe_clearance_m, strict_failsafe=bool(strict_failsafe),
        dem_band=dem_band,
    )  # fmt: skip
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
    summary = result.summary()
    if summary["climb_out"]:
        click.echo(climb_out_line(summary["climb_out"]))
    click.echo(flight_line(summary))
    for line in warning_lines(result):
        click.echo(f"warning: {line}")
    if result.ok:
        if flights is not None:
            fly_before(items, dems, zones=zone_list, limits=limits, params=params, clearance_m=clearance_m,
                       rally=rally, flights=flights, options=vehicle, check=(result, terrain), dem_crs=dem_crs,
                       dem_band=dem_band)  # fmt: skip
        click.echo(
            f"PASS: clears the terrain by {result.min_clearance_m:.1f} m (>= {clearance_m:g}), enters no zone,"
            " every turn and climb is within the aircraft's limits" + (", and so does the flight" if flights else "")
        )
        return
    for problem in result.problems:
        click.echo(f"  - {problem}")
    advice = rtl_advice(items, result, terrain, zones_to_local(zone_list, terrain.frame), clearance_m)
    if advice:
        click.echo(f"  {advice}")
    click.echo(f"FAIL: {len(result.problems)} problem(s)")
    raise CheckFailed(f"the mission fails the check ({len(result.problems)} problems)", result)


@main.command(short_help="Convert a mission between WPL, .plan, GeoJSON and KML.")
@click.argument("source", type=click.Path(path_type=Path))
@click.argument("target", type=click.Path(path_type=Path))
@format_option
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones to include (.plan fence, maps).")
@dem_option("DEM, for absolute altitudes of terrain-relative items in GeoJSON and KML.")
@dem_crs_option
@dem_band_option
def convert(source, target, out_format, zones, dems, dem_crs, dem_band) -> None:
    """Convert a mission between QGC WPL 110 and .plan, or draw it as GeoJSON or KML."""
    from ..fileio import check_writable
    from ..formats import format_of, read_mission, write_mission
    from ..zones import read_zones_geojson

    check_writable(target)
    fmt = format_of(target, out_format)
    items = read_mission(source)
    terrain_amsl = None
    if dems:
        from ..check_dem import terrain_lookup

        terrain_amsl = terrain_lookup(items, list(dems), dem_crs=dem_crs, dem_band=dem_band)
    write_mission(items, target, fmt, zones=read_zones_geojson(zones) if zones else [], terrain_amsl=terrain_amsl)
    click.echo(f"wrote {target} ({fmt}, {len(items)} items)")


@main.command(short_help="Draw a mission over its terrain, failures in red.")
@click.argument("mission", type=click.Path(path_type=Path))
@dem_option("DEM tile(s).", required=True)
@dem_crs_option
@dem_band_option
@click.option("--zones", type=click.Path(path_type=Path), help="GeoJSON danger zones.")
@clearance_option("Clearance band, metres")
@click.option(
    "--out-dir",
    default="figures",
    type=click.Path(path_type=Path),
    help="Folder the figures are written into, made if missing [default figures].",
)
@click.option("--svg", is_flag=True, default=False, help="Also write SVG (slower) beside each PNG.")
@vehicle_options
def plot(mission, dems, dem_crs, dem_band, zones, clearance_m, out_dir, svg, **vehicle) -> None:
    """Draw a MISSION over its terrain as check judges it: plan view, elevation profile and 3D
    view (PNG; --svg also SVG), what fails in red. Exit 1 if it fails the check (after drawing)."""
    from ..check_dem import check_against_dem
    from ..errors import CheckFailed
    from ..fileio import check_folder
    from ..formats import read_mission
    from ..plots import mission_figures
    from ..zones import zones_to_local

    check_folder(out_dir, "--out-dir folder")
    items = read_mission(mission)
    zone_list = zones_note(mission, zones)
    result, terrain = check_against_dem(
        items, list(dems), zones=zone_list, limits=pop_limits(vehicle), clearance_m=clearance_m, dem_crs=dem_crs,
        dem_band=dem_band,
    )  # fmt: skip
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
