"""Mission file formats, chosen by name or by the file's extension.

* ``wpl``: QGC WPL 110 (``.waypoints``, ``.txt``, ``.mission``), read and written;
* ``plan``: QGroundControl ``.plan`` JSON, read and written (zones as its geofence);
* ``geojson`` and ``kml``: written, for QGIS and Google Earth.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from .geo import write_geojson, write_kml
from .qgcplan import read_plan, write_plan
from .wpl import format_wpl, parse_wpl, read_wpl, write_wpl

__all__ = ["FORMATS", "format_of", "format_wpl", "parse_wpl", "read_mission", "read_wpl", "write_mission", "write_wpl"]

FORMATS = ("wpl", "plan", "geojson", "kml")
EXTENSIONS = {
    ".waypoints": "wpl",
    ".txt": "wpl",
    ".mission": "wpl",
    ".wpl": "wpl",
    ".plan": "plan",
    ".geojson": "geojson",
    ".json": "geojson",
    ".kml": "kml",
}


def format_of(path: str | Path, fmt: str | None = None) -> str:
    """The format named, or the one the extension implies (QGC WPL for an unknown one)."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise InputError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        return fmt
    return EXTENSIONS.get(Path(path).suffix.lower(), "wpl")


def read_mission(path: str | Path):
    """Read a mission from a QGC WPL 110 or a .plan file (chosen by the extension)."""
    p = Path(path)
    if format_of(p) == "plan":
        return read_plan(p)
    if format_of(p) in ("geojson", "kml"):
        raise InputError(f"{p.name}: {format_of(p)} files are written for viewing, not read as missions")
    return read_wpl(p)


def write_mission(
    items,
    path: str | Path,
    fmt: str | None = None,
    *,
    zones: Sequence = (),
    terrain_amsl=None,
    cruise_speed_mps: float = 22.0,
) -> str:
    """Write ``items`` in ``fmt`` (or by extension); returns the format used."""
    fmt = format_of(path, fmt)
    if fmt == "plan":
        write_plan(items, path, zones, cruise_speed_mps)
    elif fmt == "geojson":
        write_geojson(items, path, zones, terrain_amsl)
    elif fmt == "kml":
        write_kml(items, path, zones, terrain_amsl)
    else:
        write_wpl(items, path)
    return fmt
