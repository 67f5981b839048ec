"""Reading the DEM around a mission and checking the mission against it: the way in of
``mavplan check``, ``upload`` and ``convert`` (frame-10 altitudes), where only the mission is given.

The area read is the mission's flown positions and a margin, on the planner's local frame for
that mission (:func:`terrain_around`); :func:`check_against_dem` then runs
:func:`mavplan.check.check_mission` on it, and :func:`check_before_upload` is the rule for what
may be sent to a vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .air import SIZING_ALT_M
from .check import MissionCheck, check_mission
from .flight import DEFAULT_CLEARANCE_M, FlownPoint, resolve_mission
from .mission import MissionItem
from .terrain import TerrainGrid
from .vehicle import VehicleLimits

if TYPE_CHECKING:
    from .dem import DemMosaic


def terrain_around(
    points: Sequence[FlownPoint],
    dem: DemMosaic | Sequence,
    reach_m: float,
    dem_crs: str | None = None,
    *,
    dem_band: int | None = None,
) -> TerrainGrid:
    """The DEM on a local grid around the given flown points, ``reach_m`` beyond them.

    ``dem`` is an open :class:`~mavplan.dem.DemMosaic`, or the tiles' paths, then opened once
    here (with ``dem_crs`` and ``dem_band``) for both their coverage and their heights.

    Raises:
        DEMError: the DEM cannot be read or does not cover one of the points.
    """
    from .dem import mosaic_of
    from .errors import DEMError
    from .geodesy import mission_frame
    from .terrain import Bounds
    from .terrain_io import coverage as dem_coverage
    from .terrain_io import load_terrain

    lat = np.array([p.lat_deg for p in points])
    lon = np.array([p.lon_deg for p in points])
    # the planner's frame for a mission from home to its last position (the return home aside)
    last = next((p for p in reversed(points) if p.kind != "rtl"), points[0])
    frame = mission_frame(points[0].lat_deg, points[0].lon_deg, last.lat_deg, last.lon_deg)
    x, y = frame.to_local(lat, lon)
    with mosaic_of(dem, dem_crs, dem_band=dem_band) as mosaic:
        coverage = dem_coverage(mosaic, frame)
        for p, xi, yi in zip(points, x, y):
            if not coverage.contains(float(xi), float(yi)):
                raise DEMError(f"item {p.seq} at {p.lat_deg:.6f},{p.lon_deg:.6f} is outside the DEM")
        area = Bounds(float(x.min()), float(y.min()), float(x.max()), float(y.max())).expand(reach_m)
        return load_terrain(mosaic, frame, area.intersect(coverage))


def _positions(items: Sequence[MissionItem], limits: VehicleLimits) -> list[FlownPoint]:
    """Where the aircraft flies, before any terrain is read (frame-10 heights taken as 0 here).

    Raises:
        InputError: bad numbers or frames, or nothing to fly.
    """
    from .errors import InputError

    points = resolve_mission(items, lambda lat, lon: 0.0, limits).points
    if len(points) < 2:
        raise InputError("the mission has no leg to fly (it needs home and a position to fly to)")
    return points


def check_against_dem(
    items: Sequence[MissionItem],
    dem: DemMosaic | Sequence,
    *,
    zones: Sequence = (),
    limits: VehicleLimits | None = None,
    clearance_m: float = DEFAULT_CLEARANCE_M,
    margin_m: float = 1000.0,
    dem_crs: str | None = None,
    dem_band: int | None = None,
    rally: Sequence[MissionItem] = (),
    failsafe_clearance_m: float | None = None,
    strict_failsafe: bool = False,
) -> tuple[MissionCheck, TerrainGrid]:
    """Read the DEM around a mission (any tool's) and :func:`check_mission` it (with its rally
    points and failsafe rule).

    ``dem``: an open :class:`~mavplan.dem.DemMosaic`, or the tiles' paths, opened once
    (:func:`terrain_around`).

    Raises:
        DEMError: the DEM cannot be read or does not cover a point the aircraft flies to.
        InputError: the mission has nothing to fly, or bad numbers or frames.
    """
    from .zones import zones_to_local

    limits = limits or VehicleLimits()
    points = _positions(items, limits)  # refuses bad numbers and frames before any reading
    # (a bound before the terrain gives the altitudes: it only sizes the grid)
    reach = margin_m + max(p.limits.turn_radius_at(SIZING_ALT_M) for p in points) + max(p.radius_m for p in points)
    reach = max(reach, margin_m + limits.loiter_radius_m)
    terrain = terrain_around([p for p in points if p.kind != "takeoff"], dem, reach, dem_crs, dem_band=dem_band)
    result = check_mission(items, terrain, zones_to_local(zones, terrain.frame), limits, clearance_m, rally=rally,
                           failsafe_clearance_m=failsafe_clearance_m, strict_failsafe=strict_failsafe)  # fmt: skip
    return result, terrain


def check_before_upload(
    items: Sequence[MissionItem],
    dem: DemMosaic | Sequence,
    *,
    zones: Sequence = (),
    limits: VehicleLimits | None = None,
    clearance_m: float = DEFAULT_CLEARANCE_M,
    dem_crs: str | None = None,
    dem_band: int | None = None,
    skip: bool = False,
    force: bool = False,
    rally: Sequence[MissionItem] = (),
    failsafe_clearance_m: float | None = None,
    strict_failsafe: bool = False,
    verb: str = "upload",
    with_terrain: bool = False,
):
    """The one rule for what may be sent to a vehicle: a mission is checked against the DEM
    (and the zones and the aircraft's limits) first, and one that fails is not sent.

    ``skip`` sends it unchecked (returns None); ``force`` sends a failing one all the same
    (the check is returned, failing, for the caller to show). ``dem`` as :func:`check_against_dem`.
    ``verb`` names what is refused ("upload", "fly"); ``with_terrain`` returns ``(check, terrain)``
    (``(None, None)`` unchecked), for a judge of the flight over the same ground.

    Raises:
        InputError: no DEM to check against, and ``skip`` not given.
        CheckFailed: the mission fails the check and ``force`` is not given.
    """
    from .errors import CheckFailed, InputError

    if skip:
        return (None, None) if with_terrain else None
    if not dem:
        raise InputError(
            f"{verb} checks the mission against the terrain first: give --dem (and --zones and --params "
            "for the zones and the aircraft), or --no-check to send it unchecked"
        )
    result, terrain = check_against_dem(
        items, dem, zones=zones, limits=limits, clearance_m=clearance_m, dem_crs=dem_crs, dem_band=dem_band,
        rally=rally, failsafe_clearance_m=failsafe_clearance_m, strict_failsafe=strict_failsafe,
    )  # fmt: skip
    if not result.ok and not force:
        n = len(result.problems)
        done = {"upload": "uploaded", "fly": "flown"}.get(verb, verb)
        raise CheckFailed(
            f"not {done}: the mission fails the check ({n} problem{'s' * (n != 1)}); "
            f"fix it, or --force to {verb} it all the same",
            result,
        )
    return (result, terrain) if with_terrain else result


def terrain_lookup(
    items: Sequence[MissionItem], dem: DemMosaic | Sequence, margin_m: float = 500.0, dem_crs=None, *, dem_band=None
):
    """``f(lat, lon) -> terrain AMSL`` from the DEM around a mission's flown positions (``dem`` as
    :func:`terrain_around`)."""
    points = _positions(items, VehicleLimits())
    return terrain_around(points, dem, margin_m, dem_crs, dem_band=dem_band).amsl_at
