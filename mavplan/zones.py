"""Danger zones: the paper's vertical cylinders (eq. 2), read from GeoJSON or a scenario.

A zone is a circle on the ground, extended upward without limit: a path is inside it
wherever its horizontal position is, whatever its altitude.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ZoneError
from .fileio import as_number, load_json, read_text
from .geodesy import LocalFrame

#: Largest zone diameter accepted, metres: a zone larger than this is surely a unit mistake.
MAX_DIAMETER_M = 1_000_000.0
#: Most danger zones one mission may have (every leg is tested against every zone).
MAX_ZONES = 1000


@dataclass(frozen=True)
class DangerZone:
    """A cylinder centred at ``lat_deg``, ``lon_deg`` with diameter ``diameter_m``."""

    lat_deg: float
    lon_deg: float
    diameter_m: float
    name: str = ""

    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2


def zone_from_mapping(props: Mapping, lat_deg: float, lon_deg: float, where: str) -> DangerZone:
    """Build a zone from a ``radius_m`` or ``diameter_m`` entry; ``where`` names it in errors."""
    if "diameter_m" in props and "radius_m" in props:
        raise ZoneError(f"{where}: give radius_m or diameter_m, not both")
    if "diameter_m" in props:
        d = _number(props["diameter_m"], f"{where}: diameter_m")
    elif "radius_m" in props:
        d = 2 * _number(props["radius_m"], f"{where}: radius_m")
    else:
        raise ZoneError(f"{where}: needs a radius_m or diameter_m property")
    if not 0 < d <= MAX_DIAMETER_M:
        raise ZoneError(f"{where}: the diameter must be positive and at most {MAX_DIAMETER_M:g} m, got {d:g} m")
    if not (-90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
        raise ZoneError(f"{where}: latitude {lat_deg:g} / longitude {lon_deg:g} out of range")
    return DangerZone(lat_deg, lon_deg, d, str(props.get("name", "")))


def _number(value, what: str) -> float:
    return as_number(value, what, ZoneError)


def read_zones_geojson(path: str | Path) -> list[DangerZone]:
    """Read a GeoJSON FeatureCollection of Point features with ``radius_m`` or ``diameter_m``."""
    p = Path(path)
    return parse_zones_geojson(read_text(p, "zones file", ZoneError, max_bytes=16 * 2**20), str(p))


def parse_zones_geojson(text: str, name: str = "zones") -> list[DangerZone]:
    """The zones of GeoJSON text (see :func:`read_zones_geojson`); ``name`` labels errors."""
    doc = load_json(text, name, ZoneError)
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise ZoneError(f"{name}: expected a GeoJSON FeatureCollection")
    features = doc.get("features")
    if not isinstance(features, list):
        raise ZoneError(f"{name}: 'features' must be a list")
    if len(features) > MAX_ZONES:
        raise ZoneError(f"{name}: {len(features)} zones; at most {MAX_ZONES} are planned around")
    zones = []
    for i, f in enumerate(features):
        where = f"{Path(name).name}: feature {i}"
        geom = f.get("geometry") if isinstance(f, dict) else None
        if not isinstance(geom, dict) or geom.get("type") != "Point":
            raise ZoneError(f"{where}: expected a Point geometry")
        coords = geom.get("coordinates")
        if not (isinstance(coords, list) and len(coords) >= 2):
            raise ZoneError(f"{where}: Point coordinates must be [lon, lat]")
        lon = _number(coords[0], f"{where}: longitude")
        lat = _number(coords[1], f"{where}: latitude")
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            raise ZoneError(f"{where}: properties must be an object")
        zones.append(zone_from_mapping(props, lat, lon, where))
    return zones


def zones_to_local(zones: Iterable[DangerZone], frame: LocalFrame) -> np.ndarray:
    """Return the zones as the paper's matrix (eq. 2): rows ``[x_m, y_m, diameter_m]``."""
    zones = list(zones)
    if not zones:
        return np.zeros((0, 3))
    if len(zones) > MAX_ZONES:
        raise ZoneError(f"{len(zones)} danger zones; at most {MAX_ZONES} are planned around")
    lat = np.array([z.lat_deg for z in zones])
    lon = np.array([z.lon_deg for z in zones])
    x, y = frame.to_local(lat, lon)
    return np.column_stack([x, y, [z.diameter_m for z in zones]])


def zones_to_geojson(zones: Iterable[DangerZone]) -> dict:
    """The inverse of :func:`read_zones_geojson`."""
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [z.lon_deg, z.lat_deg]},
                "properties": {"diameter_m": z.diameter_m, **({"name": z.name} if z.name else {})},
            }
            for z in zones
        ],
    }
