"""``mavplan sim-vehicle``: the embedded simulated ArduPlane, a MAVLink vehicle ``fly`` and ``upload`` can talk to."""

from __future__ import annotations

import math
from pathlib import Path

import click

from ..errors import InputError
from ..sim import TURBULENCE_LEVELS as TURBULENCE
from .app import main
from .options import choice, dem_band_option, dem_crs_option, dem_option


@main.command("sim-vehicle", short_help="Be a simulated ArduPlane on a MAVLink link (JSBSim).")
@click.option(
    "--listen",
    default="udpin:0.0.0.0:14550",
    metavar="CONN",
    help="pymavlink connection to serve on: udpin:HOST:PORT listens (ground stations send to it), "
    "udpout:HOST:PORT sends to one, tcpin:HOST:PORT, or a serial device [default udpin:0.0.0.0:14550].",
)
@dem_option("DEM tile(s) under the flight (the terrain the vehicle sits on and flies over).", required=True)
@dem_crs_option
@dem_band_option
@click.option(
    "--home",
    metavar="LAT,LON[,ALT]",
    help="Where the vehicle sits, its altitude the DEM's pixel there unless ALT (m AMSL) is given "
    "[default item 0 of the first mission uploaded].",
)
@click.option("--speedup", default=1.0, type=float, help="Sim time per wall second, 1-1000 [default 1].")
@click.option(
    "--params", "params_file", type=click.Path(path_type=Path), help="ArduPilot parameter file for the autopilot."
)
@click.option("--wind", metavar="SPEED@FROM_DEG", help="A steady wind, m/s, blowing from FROM_DEG (true) [calm].")
@click.option("--turbulence", type=choice(TURBULENCE), help="JSBSim's turbulence at this severity [none].")
@click.option("--seed", default=0, type=int, help="The turbulence's seed [default 0].")
@click.option("--aircraft", type=click.Path(path_type=Path), help="A JSBSim aircraft XML [the shipped UAV].")
@click.option("--duration", "duration_s", type=float, help="Stop after this many wall seconds [run until Ctrl-C].")
def sim_vehicle(listen, dems, dem_crs, dem_band, home, speedup, params_file, wind, turbulence, seed, aircraft,
                duration_s) -> None:  # fmt: skip
    """Serve a simulated ArduPlane (JSBSim flight dynamics under mavplan's ArduPlane autopilot) on a
    MAVLink link: HEARTBEAT, the mission protocol, arming and mode commands, telemetry at 10 Hz of
    sim time. It flies what is uploaded to it, as `mavplan simulate` flies it."""
    from ..air import parse_wind
    from ..link.settings import parse_connection
    from ..problem import GeoPoint
    from ..sim.simulate import Conditions
    from ..sim.vehicle_link import serve_vehicle
    from ..vehicle import read_params

    listen = parse_connection(listen)
    if not (math.isfinite(speedup) and 1 <= speedup <= 1000):
        raise InputError(f"--speedup must be 1-1000, got {speedup:g}")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {duration_s:g}")
    at = GeoPoint.parse(home, "--home") if home is not None else None
    wind_mps, wind_from = parse_wind(wind) if wind is not None else (0.0, 0.0)
    if wind_mps and not math.isfinite(wind_from):
        raise InputError("--wind needs its direction for a simulated flight: SPEED@FROM_DEG")
    air = Conditions(wind_mps, wind_from if math.isfinite(wind_from) else 0.0, turbulence, seed)
    params = read_params(params_file) if params_file is not None else {}
    from ..sim.params import sim_params

    sim_params(params)  # (refused now, not when the first mission arrives)
    if aircraft is not None and not aircraft.is_file():
        raise InputError(f"--aircraft {aircraft}: no such file")

    def ready(server) -> None:
        where = "item 0 of the first mission uploaded" if server.home is None else (
            f"{server.home[0]:.6f},{server.home[1]:.6f} at {server.home[2]:.1f} m AMSL"
        )  # fmt: skip
        click.echo(f"sim-vehicle: ArduPlane (system {server.source[0]}) on {listen}; home {where}; "
                   f"speedup {speedup:g}; {air.text}")  # fmt: skip

    serve_vehicle(
        listen, dem=list(dems), dem_crs=dem_crs, dem_band=dem_band,
        home=None if at is None else tuple(v for v in (at.lat_deg, at.lon_deg, at.alt_m) if v is not None),
        params=params, aircraft=None if aircraft is None else str(aircraft), wind=(air.wind_mps, air.wind_from_deg),
        turbulence=air.turbulence, seed=seed, speedup=speedup, duration_s=duration_s, ready=ready,
    )  # fmt: skip
