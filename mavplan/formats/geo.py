"""GeoJSON (RFC 7946, for QGIS) and KML (for Google Earth) views of a mission: path, waypoints, zones.

Both carry absolute altitudes (metres AMSL): the mission's frames are resolved with item 0
as home and, for terrain-relative items, the terrain heights given.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from xml.sax.saxutils import escape

from ..errors import InputError
from ..flight import resolve_mission
from ..mission import MissionItem
from ..vehicle import VehicleLimits


def flown_points(items: Sequence[MissionItem], terrain_amsl: Callable[[float, float], float] | None = None):
    """``[(seq, command, lat, lon, alt AMSL)]`` of home and each point flown (see ``flight.resolve_mission``).

    Without ``terrain_amsl`` home is item 0 as written, and terrain-relative items are refused.
    """
    try:
        flown = resolve_mission(items, terrain_amsl, VehicleLimits())
    except InputError as exc:
        if terrain_amsl is None and "need the terrain" in str(exc):
            raise InputError(f"{exc}: give --dem") from None
        raise
    return [(p.seq, int(items[p.seq].command), p.lat_deg, p.lon_deg, p.alt_m) for p in flown.points]


def _circle(lat: float, lon: float, radius_m: float, n: int = 64) -> list[list[float]]:
    """A closed ring of ``n`` points around a zone, counter-clockwise (RFC 7946's exterior rings)."""
    dlat = radius_m / 111_320.0
    dlon = radius_m / (111_320.0 * max(math.cos(math.radians(lat)), 1e-6))
    ring = [[lon + dlon * math.cos(2 * math.pi * k / n), lat + dlat * math.sin(2 * math.pi * k / n)] for k in range(n)]
    return ring + [ring[0]]


def geojson_document(items: Sequence[MissionItem], zones: Sequence = (), terrain_amsl=None) -> dict:
    """A FeatureCollection: the path as a LineString [lon, lat, alt], waypoints as Points, zones as Polygons."""
    pts = flown_points(items, terrain_amsl)
    features = [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [[lon, lat, alt] for _, _, lat, lon, alt in pts]},
            "properties": {"kind": "path", "altitude_reference": "AMSL (EGM96)"},
        }
    ]
    for seq, cmd, lat, lon, alt in pts:
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [lon, lat, alt]},
                "properties": {
                    "kind": "home" if seq == items[0].seq else "waypoint",
                    "seq": seq,
                    "command": cmd,
                    "alt_amsl_m": alt,
                },
            }
        )
    for z in zones:
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [_circle(z.lat_deg, z.lon_deg, z.radius_m)]},
                "properties": {"kind": "danger zone", "name": z.name, "diameter_m": z.diameter_m},
            }
        )
    return {"type": "FeatureCollection", "features": features}


def kml_document(items: Sequence[MissionItem], zones: Sequence = (), terrain_amsl=None, name: str = "mission") -> str:
    """A KML document: the path extruded to the ground at absolute altitudes, waypoints, zone outlines."""
    pts = flown_points(items, terrain_amsl)
    coords = " ".join(f"{lon:.8f},{lat:.8f},{alt:.2f}" for _, _, lat, lon, alt in pts)
    marks = [
        f"<Placemark><name>{seq}</name><Point><altitudeMode>absolute</altitudeMode>"
        f"<coordinates>{lon:.8f},{lat:.8f},{alt:.2f}</coordinates></Point></Placemark>"
        for seq, _, lat, lon, alt in pts
    ]
    for z in zones:
        ring = " ".join(f"{x:.8f},{y:.8f},0" for x, y in _circle(z.lat_deg, z.lon_deg, z.radius_m))
        marks.append(
            f"<Placemark><name>{escape(z.name or 'zone')}</name><styleUrl>#zone</styleUrl><Polygon>"
            f"<altitudeMode>clampToGround</altitudeMode><outerBoundaryIs><LinearRing><coordinates>{ring}"
            "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        f"<name>{escape(name)}</name>"
        '<Style id="path"><LineStyle><color>ff0000ff</color><width>3</width></LineStyle>'
        "<PolyStyle><color>400000ff</color></PolyStyle></Style>"
        '<Style id="zone"><LineStyle><color>ff00a5ff</color><width>2</width></LineStyle>'
        "<PolyStyle><color>4000a5ff</color></PolyStyle></Style>"
        "<Placemark><name>path</name><styleUrl>#path</styleUrl><LineString><extrude>1</extrude>"
        f"<altitudeMode>absolute</altitudeMode><coordinates>{coords}</coordinates></LineString></Placemark>"
        + "".join(marks)
        + "</Document></kml>\n"
    )


def geojson_text(items, zones: Sequence = (), terrain_amsl=None) -> str:
    return json.dumps(geojson_document(items, zones, terrain_amsl), indent=1, allow_nan=False) + "\n"
