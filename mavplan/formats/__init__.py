"""Mission file formats, chosen by name or by the file's extension.

* ``wpl``: QGC WPL 110 (``.waypoints``, ``.txt``, ``.wpl``), read and written;
* ``plan``: QGroundControl ``.plan`` JSON, read and written (zones as its geofence);
* ``geojson`` and ``kml``: written, for QGIS and Google Earth.

Rally points (MAV_CMD_NAV_RALLY_POINT items, :mod:`mavplan.rally`) go into a .plan's
``rallyPoints``; QGC WPL 110, the other format a ground station uploads from, gets a sidecar
beside it, :func:`rally_sidecar` (``STEM.rally.waypoints``, QGC WPL 110 of the 5100 items, as
MAVProxy's ``rally save`` writes and ``rally load`` reads); GeoJSON and KML, written for
viewing, get none. A QGC WPL mission written without rally points removes a sidecar already
beside it (:func:`stale_rally_sidecar`), together with the write: an old sidecar never goes up
with a new mission. :func:`read_rally` reads either.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import OutputSet, read_text, shown
from ..mission import MissionItem, validate_rally
from ..vehicle import VehicleLimits
from .geo import geojson_text, kml_document
from .qgcplan import parse_plan_rally, plan_text, read_plan, read_plan_fence, read_plan_rally
from .wpl import format_wpl, parse_wpl, read_wpl

__all__ = [
    "FORMATS",
    "SIDECAR_FORMATS",
    "commit_removing",
    "format_of",
    "format_rally_wpl",
    "format_wpl",
    "mission_rally",
    "mission_text",
    "mission_zones",
    "parse_plan_rally",
    "parse_rally_wpl",
    "parse_wpl",
    "rally_sidecar",
    "read_mission",
    "read_rally",
    "read_wpl",
    "stage_rally",
    "stale_rally_sidecar",
    "validate_rally",
    "write_mission",
]

FORMATS = ("wpl", "plan", "geojson", "kml")
#: the formats whose rally points go beside them (:func:`rally_sidecar`): the one a ground
#: station uploads from that cannot carry them (a .plan holds its own; GeoJSON and KML are
#: for viewing)
SIDECAR_FORMATS = ("wpl",)
#: the formats a mission's rally points go out with: in the file, or beside it
RALLY_FORMATS = ("plan", *SIDECAR_FORMATS)


def check_rally_format(fmt: str) -> None:
    """Refuse, before any planning, rally points for a format that carries none (GeoJSON, KML):
    the mission would be judged with rally points its user never gets."""
    if fmt not in RALLY_FORMATS:
        raise InputError(
            f"--rally auto needs a format that carries rally points (.plan, or .waypoints with NAME.rally.waypoints "
            f"beside it), not {fmt}"
        )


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


def read_mission(path: str | Path, *, rally_ok: bool = False):
    """Read a mission from a .plan file, or QGC WPL 110 (by its header, whatever the extension).

    A .plan holding rally points is refused unless ``rally_ok`` (the caller reads them with
    :func:`read_rally` or :func:`mission_rally` and takes them into account)."""
    p = Path(path)
    implied = EXTENSIONS.get(p.suffix.lower())
    if implied == "plan":
        return read_plan(p, rally_ok=rally_ok)
    if implied in ("geojson", "kml"):
        raise InputError(f"{p.name}: {implied} files are written for viewing, not read as missions")
    return read_wpl(p)


# ----------------------------------------------------------------------------- rally points


def rally_sidecar(path: str | Path) -> Path:
    """Where the rally points of a QGC WPL mission file go: beside it, ``STEM.rally.waypoints``
    (``m.waypoints`` -> ``m.rally.waypoints``)."""
    p = Path(path)
    return p.with_name(f"{p.stem}.rally.waypoints")


def stale_rally_sidecar(path: str | Path, fmt: str | None = None, rally: Sequence[MissionItem] = ()) -> Path | None:
    """The sidecar a mission written to ``path`` (in ``fmt``, or by extension) with these
    ``rally`` points must remove: the :func:`rally_sidecar` already there when the format is one
    of :data:`SIDECAR_FORMATS` and there are no rally points (an upload would send it with the
    new mission), else None. A folder of that name is no sidecar (nothing reads it)."""
    if rally or format_of(path, fmt) not in SIDECAR_FORMATS:
        return None
    side = rally_sidecar(path)
    return side if side.is_symlink() or side.is_file() else None


def stage_rally(staged: OutputSet, path: str | Path, fmt: str | None, rally: Sequence[MissionItem]) -> Path | None:
    """Stage in ``staged`` what goes beside a mission written to ``path`` (in ``fmt``, or by
    extension): its rally sidecar (QGC WPL 110, :func:`format_rally_wpl`) when the format is
    one of :data:`SIDECAR_FORMATS` and there are ``rally`` points. Returns the stale sidecar
    to remove (:func:`stale_rally_sidecar`), for :func:`commit_removing`; None for none."""
    fmt = format_of(path, fmt)
    if fmt in SIDECAR_FORMATS and rally:
        staged.add_text(rally_sidecar(path), format_rally_wpl(rally))
    return stale_rally_sidecar(path, fmt, rally)


def commit_removing(staged: OutputSet, stale: str | Path | None) -> list[Path]:
    """:meth:`staged.commit() <mavplan.fileio.OutputSet.commit>`, and ``stale`` (a file, or None)
    removed with it: set aside first (a rename in its folder), put back if the commit fails,
    deleted once it succeeded. Returns the paths committed.

    Raises:
        InputError: ``stale`` cannot be set aside (nothing is committed), or the commit fails.
    """
    if stale is None:
        return staged.commit()
    stale = Path(stale)
    aside = stale.with_name(f".{stale.name}.{os.getpid()}.stale")
    try:
        os.replace(stale, aside)
    except FileNotFoundError:
        return staged.commit()
    except OSError as exc:
        raise InputError(f"cannot remove the stale rally sidecar {stale}: {exc.strerror or exc}") from None
    try:
        done = staged.commit()
    except BaseException:
        try:
            os.replace(aside, stale)
        except OSError:
            pass
        raise
    aside.unlink(missing_ok=True)
    return done


def format_rally_wpl(rally: Sequence[MissionItem]) -> str:
    """The QGC WPL 110 text of a rally list (:func:`validate_rally` first), as MAVProxy's
    ``rally save`` writes it and ``rally load`` reads it."""
    validate_rally(rally)
    return format_wpl(rally, "rally points")


def parse_rally_wpl(text: str, name: str = "rally") -> list[MissionItem]:
    """A rally list from QGC WPL 110 text whose items are all rally points (5100).

    Raises:
        InputError: not QGC WPL 110 (:func:`parse_wpl`), or an item that is not a rally point
            (a mission file given for a rally file, say).
    """
    items = parse_wpl(text, name)
    validate_rally(items, name)
    return items


def read_rally(path: str | Path) -> list[MissionItem]:
    """The rally points of a file: a .plan's ``rallyPoints`` (:func:`parse_plan_rally`), or a
    QGC WPL 110 file of 5100 items (:func:`parse_rally_wpl`; MAVProxy's ``rally save``).

    Raises:
        InputError: one line, naming the file.
    """
    p = Path(path)
    implied = EXTENSIONS.get(p.suffix.lower())
    if implied == "plan":
        return read_plan_rally(p)
    if implied in ("geojson", "kml"):
        raise InputError(f"{p.name}: {implied} files hold no rally points; give a .plan or a rally .waypoints file")
    return parse_rally_wpl(read_text(p, "rally file"), p.name)


def mission_rally(mission: str | Path, rally: str | Path | None = None) -> tuple[list[MissionItem], str]:
    """The rally points that go with a mission file, and where they came from ("" for none):
    ``rally`` (a .plan or a rally .waypoints file) if given, else the mission's own .plan
    ``rallyPoints``, else its :func:`rally_sidecar` if one is there."""
    if rally is not None:
        return read_rally(rally), str(rally)
    if EXTENSIONS.get(Path(mission).suffix.lower()) == "plan":
        found = read_plan_rally(mission)
        return found, f"the rallyPoints of {Path(mission).name}" if found else ""
    sidecar = rally_sidecar(mission)
    if sidecar.is_file():
        return read_rally(sidecar), str(sidecar)
    return [], ""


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
    rally: Sequence[MissionItem] = (),
) -> str:
    """The file text of ``items`` in ``fmt``; every format validates the items first.

    Only a .plan holds the ``rally`` points (a QGC WPL file's go beside it, :func:`stage_rally`;
    GeoJSON and KML hold none)."""
    if fmt == "plan":
        return plan_text(items, zones, cruise_speed_mps, rally)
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
    rally: Sequence[MissionItem] = (),
) -> str:
    """Write ``items`` in ``fmt`` (or by extension) atomically; returns the format used.

    ``rally`` points go into a .plan, and beside a QGC WPL file into its :func:`rally_sidecar`;
    GeoJSON and KML (for viewing) hold none. A QGC WPL file written without rally points
    removes a sidecar already beside it (:func:`stale_rally_sidecar`). What is written is
    staged in full and put in place together, the stale sidecar removed with it
    (:func:`stage_rally`, :func:`commit_removing`): a failure changes nothing.
    """
    fmt = format_of(path, fmt)
    validate_rally(rally)  # (whether or not the format holds them)
    text = mission_text(
        items, fmt, name=Path(path).stem, zones=zones, terrain_amsl=terrain_amsl, cruise_speed_mps=cruise_speed_mps,
        rally=rally,
    )  # fmt: skip
    with OutputSet() as out:
        out.add_text(path, text)
        commit_removing(out, stage_rally(out, path, fmt, rally))
    return fmt
