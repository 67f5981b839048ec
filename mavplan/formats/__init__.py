"""Mission file formats, chosen by name or by the file's extension.

* ``wpl``: QGC WPL 110 (``.waypoints``, ``.txt``, ``.wpl``), read and written;
* ``plan``: QGroundControl ``.plan`` JSON, read and written (zones as its geofence);
* ``geojson`` and ``kml``: written, for QGIS and Google Earth.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import shown, write_text_atomic
from ..vehicle import VehicleLimits
from .geo import geojson_text, kml_document
from .qgcplan import plan_text, read_plan, read_plan_fence
from .wpl import format_wpl, parse_wpl, read_wpl

__all__ = [
    "FORMATS",
    "format_of",
    "format_wpl",
    "mission_text",
    "mission_zones",
    "parse_wpl",
    "read_mission",
    "read_wpl",
    "write_mission",
]

FORMATS = ("wpl", "plan", "geojson", "kml")
#: what each extension holds; any other is refused for writing (QGC reads ``.mission`` as its
#: old JSON format, so WPL text there would not open)
EXTENSIONS = {
    ".waypoints": "wpl",
    ".txt": "wpl",
    ".wpl": "wpl",
    ".plan": "plan",
    ".geojson": "geojson",
    ".json": "geojson",
    ".kml": "kml",
}


def format_of(path: str | Path, fmt: str | None = None) -> str:
    """The format a file is written in: ``fmt`` if given, else the one its extension names.

    Raises:
        InputError: an unknown format, an extension that names none (without ``fmt``), or one
            that names another format than ``fmt`` (QGroundControl and Mission Planner pick
            the reader by the extension).
    """
    ext = Path(path).suffix.lower()
    implied = EXTENSIONS.get(ext)
    if fmt is not None:
        fmt = fmt.lower()
        if fmt not in FORMATS:
            raise InputError(f"--format must be one of {', '.join(FORMATS)}, got {shown(fmt)}")
        if implied is not None and implied != fmt:
            raise InputError(f"{Path(path).name}: a {ext} file holds {implied}, not {fmt}: name it for its format")
        return fmt
    if implied is None:
        raise InputError(
            f"{Path(path).name}: unknown extension {shown(ext or '(none)')}: name the file "
            f"{', '.join(e for e in EXTENSIONS if EXTENSIONS[e] == 'wpl')} (QGC WPL 110), .plan, .geojson or .kml, "
            "or give --format"
        )
    return implied


def read_mission(path: str | Path):
    """Read a mission from a .plan file, or QGC WPL 110 (by its header, whatever the extension)."""
    p = Path(path)
    implied = EXTENSIONS.get(p.suffix.lower())
    if implied == "plan":
        return read_plan(p)
    if implied in ("geojson", "kml"):
        raise InputError(f"{p.name}: {implied} files are written for viewing, not read as missions")
    return read_wpl(p)


def mission_zones(mission: str | Path, zones: str | Path | None = None) -> tuple[list, str]:
    """The danger zones a mission is judged against, and where they came from: ``zones`` (a
    GeoJSON file) and a .plan's own geofence circles, both (a fence the vehicle will hold is
    never dropped because other zones were given)."""
    from ..zones import read_zones_geojson

    found, sources = [], []
    if zones is not None:
        found += read_zones_geojson(zones)
        sources.append(str(zones))
    if EXTENSIONS.get(Path(mission).suffix.lower()) == "plan":
        fence = read_plan_fence(mission)
        if fence:
            found += fence
            sources.append(f"the geofence of {Path(mission).name}")
    return found, " and ".join(sources)


def mission_text(
    items,
    fmt: str,
    *,
    name: str = "mission",
    zones: Sequence = (),
    terrain_amsl=None,
    cruise_speed_mps: float = VehicleLimits.airspeed_mps,
) -> str:
    """The file text of ``items`` in ``fmt``; every format validates the items first."""
    if fmt == "plan":
        return plan_text(items, zones, cruise_speed_mps)
    if fmt == "geojson":
        return geojson_text(items, zones, terrain_amsl)
    if fmt == "kml":
        return kml_document(items, zones, terrain_amsl, name=name)
    return format_wpl(items, name)


def write_mission(
    items,
    path: str | Path,
    fmt: str | None = None,
    *,
    zones: Sequence = (),
    terrain_amsl=None,
    cruise_speed_mps: float = VehicleLimits.airspeed_mps,
) -> str:
    """Write ``items`` in ``fmt`` (or by extension) atomically; returns the format used."""
    fmt = format_of(path, fmt)
    text = mission_text(
        items, fmt, name=Path(path).stem, zones=zones, terrain_amsl=terrain_amsl, cruise_speed_mps=cruise_speed_mps
    )
    write_text_atomic(path, text)
    return fmt
