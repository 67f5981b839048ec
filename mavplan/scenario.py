"""Scenario files: DEM tiles, start, goal, zones and planner settings in one TOML file.

Example (paths are relative to the scenario file)::

    name = "Daklak"
    dem = ["../../shared/dems/daklak.tif"]
    start = [13.21, 108.005]          # lat, lon [, alt m AMSL]
    goal = [13.262, 108.105]
    zones_file = "daklak-zones.geojson"   # optional, or [[zones]] tables:

    [[zones]]
    name = "radar"
    lat = 13.235
    lon = 108.05
    diameter_m = 2000                  # or radius_m

    [planner]                          # any PlanSettings field
    clearance_m = 50
    seed = 0
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .dem import is_vsi
from .errors import ScenarioError
from .fileio import as_number, load_toml, read_text
from .problem import GeoPoint
from .zones import DangerZone, read_zones_geojson, zone_from_mapping

_KEYS = {"name", "description", "dem", "dem_crs", "dem_band", "start", "goal", "zones", "zones_file", "planner"}


@dataclass
class Scenario:
    """A mission to plan: where the terrain is and what to fly."""

    name: str
    #: DEM tiles; GDAL virtual paths (``/vsicurl/...``) are kept as strings
    dem_paths: list[str | Path]
    #: None only in a scenario read with ``partial=True`` (options give what it lacks)
    start: GeoPoint | None
    goal: GeoPoint | None
    zones: list[DangerZone] = field(default_factory=list)
    #: PlanSettings overrides, as TOML typed them (:meth:`~mavplan.request.PlanSettings.resolve` types and checks
    #: them through :func:`~mavplan.request.coerce`, as it does a routes file's cells and the options)
    settings: dict = field(default_factory=dict)
    description: str = ""


def load_scenario(path: str | Path, partial: bool = False) -> Scenario:
    """Read a scenario TOML file. Raises :class:`ScenarioError` on anything malformed.

    ``partial``: ``dem``, ``start`` and ``goal`` may be missing (the caller's options give them).
    """
    p = Path(path)
    return parse_scenario(read_text(p, "scenario file", ScenarioError, max_bytes=2**20), p, partial)


def parse_scenario(text: str, path: str | Path, partial: bool = False) -> Scenario:
    """A scenario from TOML text; ``path`` is where it stands (relative paths in it start there)."""
    p = Path(path)
    doc = load_toml(text, str(p), ScenarioError)
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise ScenarioError(f"{p}: unknown key(s) {', '.join(unknown)}")
    base = p.parent
    for key in ("dem", "start", "goal"):
        if key not in doc and not partial:
            raise ScenarioError(f"{p}: missing '{key}'")
    dems = doc.get("dem", [])
    dems = dems if isinstance(dems, list) else [dems]
    if (not dems and "dem" in doc) or not all(isinstance(d, str) for d in dems):
        raise ScenarioError(f"{p}: 'dem' must be a path or a list of paths")
    zones: list[DangerZone] = []
    if "zones_file" in doc:
        if not isinstance(doc["zones_file"], str):
            raise ScenarioError(f"{p}: 'zones_file' must be a path")
        zones += read_zones_geojson(base / doc["zones_file"])
    raw_zones = doc.get("zones", [])
    if not isinstance(raw_zones, list):
        raise ScenarioError(f"{p}: 'zones' must be an array of tables ([[zones]])")
    for i, z in enumerate(raw_zones):
        where = f"{p.name}: zone {i}"
        if not isinstance(z, dict) or not all(k in z for k in ("lat", "lon")):
            raise ScenarioError(f"{where}: needs lat, lon and radius_m or diameter_m")
        lat, lon = (as_number(z[k], f"{where}: {k}", ScenarioError) for k in ("lat", "lon"))
        zones.append(zone_from_mapping(z, lat, lon, where))
    planner = doc.get("planner", {})
    if not isinstance(planner, dict):
        raise ScenarioError(f"{p}: [planner] must be a table")
    settings = dict(planner)
    for key in ("dem_crs", "dem_band"):  # DEM keys at the top, like 'dem'; PlanSettings checks them
        if key in doc:
            settings[key] = doc[key]
    return Scenario(
        name=str(doc.get("name", p.stem)),
        dem_paths=[d if is_vsi(d) else base / d for d in dems],
        start=_point(doc["start"], f"{p.name}: start") if "start" in doc else None,
        goal=_point(doc["goal"], f"{p.name}: goal") if "goal" in doc else None,
        zones=zones,
        settings=settings,
        description=str(doc.get("description", "")),
    )


def _point(value, what: str) -> GeoPoint:
    if isinstance(value, str):
        return GeoPoint.parse(value, what)
    if not isinstance(value, list):
        raise ScenarioError(f"{what} must be [lat, lon] or [lat, lon, alt]")
    return GeoPoint.from_sequence(value, what)


def demo_scenario() -> Scenario:
    """The built-in scenario on matplotlib's sample DEM, for a fresh install with no DEM.

    The DEM is a real 3-arc-second grid of the Cumberland Mountains, Tennessee (around the
    Jacksboro fault), held in memory as a GeoTIFF (:func:`mavplan.dem.demo_dem_path`).
    """
    from .dem import demo_dem_path

    return Scenario(
        name="Jacksboro fault (matplotlib sample DEM)",
        dem_paths=[demo_dem_path()],
        start=GeoPoint(36.500, -84.330),
        goal=GeoPoint(36.660, -84.140),
        zones=[
            DangerZone(36.556, -84.265, 2000.0, "A"),
            DangerZone(36.604, -84.205, 1800.0, "B"),
            DangerZone(36.640, -84.250, 1500.0, "C"),
            DangerZone(36.530, -84.190, 1500.0, "D"),
        ],
    )
