"""A batch's routes file: its rows (CSV or GeoJSON) read and typed, each a :class:`Route` or,
with its reason, a :class:`BadRoute` (:func:`read_routes`)."""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..dem import is_vsi
from ..errors import InputError
from ..fileio import load_json, read_text, shown
from ..problem import GeoPoint
from ..request import PlanSettings, cell_number, coerce

#: the columns (CSV) or properties (GeoJSON) every route has
REQUIRED = ("id", "start_lat", "start_lon", "goal_lat", "goal_lon")
OPTIONAL = ("start_alt", "goal_alt", "zones")
SETTINGS = tuple(f.name for f in fields(PlanSettings))
#: a route id is a file name: letters, digits, '.', '_' and '-', not starting with '.'
_ID = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,99}$")
MAX_ROUTES = 100_000
#: ids whose mission file would be the summary's
RESERVED_IDS = ("summary",)


@dataclass
class Route:
    """One route of a routes file: its id, where it starts and ends, and what it changes."""

    id: str
    start: GeoPoint
    goal: GeoPoint
    #: a zones GeoJSON, resolved against the routes file's folder
    zones: str | None = None
    #: planner settings by scenario-file name, as typed values
    settings: dict = field(default_factory=dict)


@dataclass
class BadRoute:
    """A route whose inputs were refused: recorded, never planned."""

    id: str
    reason: str


def read_routes(path: str | Path) -> list[Route | BadRoute]:
    """The routes of a CSV or GeoJSON file, in file order; a row with bad values is a
    :class:`BadRoute` (with its reason), not an error of the whole file.

    Raises:
        InputError: a file that is not a routes file at all (no header, missing required
            columns, not a FeatureCollection of LineStrings, too many routes).
    """
    p = Path(path)
    text = read_text(p, "routes file").removeprefix("\ufeff")  # (a spreadsheet's byte-order mark)
    if p.suffix.lower() in (".geojson", ".json"):
        rows = _geojson_rows(text, p.name)
    else:
        rows = _csv_rows(text, p.name)
    if len(rows) > MAX_ROUTES:
        raise InputError(f"{p.name}: {len(rows)} routes; at most {MAX_ROUTES} in one batch")
    routes: list[Route | BadRoute] = []
    seen: set[str] = set()
    for where, row in rows:
        rid = _id_of(row.get("id")) or ""
        try:
            # (a bad row's id counts too: ids name the files, and some file systems ignore case)
            if rid and rid.casefold() in seen:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is used twice (ignoring case)")
            seen.add(rid.casefold())
            if rid.casefold() in RESERVED_IDS:
                raise InputError(f"{p.name}: {where}: route id {rid!r} is the name of the batch's summary")
            routes.append(_route(row, p.parent, f"{p.name}: {where}"))
        except InputError as exc:
            routes.append(BadRoute(rid or f"({where})", str(exc)))
    return routes


def _id_of(value) -> str | None:
    """A route's id as text: a string (stripped) or an integer, as a GeoJSON may type it; None
    for any other kind (a boolean is not an id: ``true`` would name a file "True")."""
    if isinstance(value, str):
        return value.strip()
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) < 10**100:
        return str(value)
    return None


def _csv_rows(text: str, name: str) -> list[tuple[str, dict]]:
    reader = csv.DictReader(io.StringIO(text, newline=""), strict=True)
    try:
        header = reader.fieldnames or []
        twice = sorted({c for c in header if header.count(c) > 1})
        if twice:  # (csv would keep the last and drop the others without a word)
            raise InputError(f"{name}: the header names column(s) {', '.join(map(repr, twice[:5]))} more than once")
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise InputError(f"{name}: the header lacks {', '.join(missing)} (needs {','.join(REQUIRED)})")
        unknown = [c for c in header if c not in (*REQUIRED, *OPTIONAL, *SETTINGS)]
        if unknown:
            raise InputError(f"{name}: unknown column(s) {', '.join(map(repr, unknown[:5]))}; the planner settings"
                             f" are {', '.join(SETTINGS)}")  # fmt: skip
        rows = []
        for row in reader:
            cells = [v for k, v in row.items() if k is not None] + list(row.get(None) or [])
            if not any(v.strip(" \t") for v in cells if isinstance(v, str)):
                continue  # a blank line, or one of spaces, tabs and commas only
            if None in row or any(v is None for v in row.values()):
                rows.append((f"line {reader.line_num}", {"id": row.get("id"), "_bad": "the wrong number of columns"}))
                continue
            rows.append((f"line {reader.line_num}", row))
    except csv.Error as exc:
        raise InputError(f"{name}: line {reader.line_num}: {exc}") from None
    return rows


def _geojson_rows(text: str, name: str) -> list[tuple[str, dict]]:
    doc = load_json(text, name)
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" or not isinstance(doc.get("features"), list):
        raise InputError(f"{name}: a routes GeoJSON must be a FeatureCollection of LineString features")
    rows = []
    for i, f in enumerate(doc["features"]):
        where = f"feature {i}"
        props = f.get("properties") if isinstance(f, dict) else None
        geom = f.get("geometry") if isinstance(f, dict) else None
        row = dict(props) if isinstance(props, dict) else {}
        coords = geom.get("coordinates") if isinstance(geom, dict) and geom.get("type") == "LineString" else None
        if (
            not isinstance(coords, list)
            or len(coords) < 2
            or not all(isinstance(c, list) and len(c) >= 2 for c in (coords[0], coords[-1]))
        ):
            rows.append((where, {"id": row.get("id"), "_bad": "needs a LineString geometry of two or more points"}))
            continue
        (row["start_lon"], row["start_lat"]), (row["goal_lon"], row["goal_lat"]) = coords[0][:2], coords[-1][:2]
        unknown = [k for k in row if k not in (*REQUIRED, *OPTIONAL, *SETTINGS)]
        if unknown:
            row["_bad"] = f"unknown propert{'y' if len(unknown) == 1 else 'ies'} {', '.join(map(repr, unknown[:5]))}"
        rows.append((where, row))
    return rows


def _route(row: dict, base: Path, where: str) -> Route:
    if "_bad" in row:
        raise InputError(f"{where}: {row['_bad']}")
    rid = _id_of(row.get("id"))
    if rid is None:
        raise InputError(f"{where}: id must be text or an integer (it names a file), got {shown(row.get('id'))}")
    if not _ID.match(rid):
        raise InputError(f"{where}: id {rid[:40]!r} must be 1-100 letters, digits, '.', '_' or '-' (it names a file)")

    def value(key: str):
        v = row.get(key)
        return None if v is None or (isinstance(v, str) and not v.strip()) else v

    def point(prefix: str) -> GeoPoint:
        names = [f"{prefix}_{k}" for k in ("lat", "lon", "alt")]
        vals = [value(n) for n in names]
        if vals[0] is None or vals[1] is None:
            raise InputError(f"{where}: {prefix}_lat and {prefix}_lon are required")
        nums = [cell_number(v, f"{where}: {n}") for n, v in zip(names, vals) if v is not None]
        return GeoPoint.from_sequence(nums, f"{where}: {prefix}")

    start, goal = point("start"), point("goal")
    zones = value("zones")
    if zones is not None:
        z = str(zones).strip()
        zones = z if is_vsi(z) else os.path.abspath(base / z)  # (workers elsewhere get the whole path)
    settings = {k: coerce(k, row[k], where, cell=True) for k in SETTINGS if value(k) is not None}
    try:
        PlanSettings().updated(**settings)  # refuse a bad value here, with the route's name
    except (TypeError, ValueError, OverflowError) as exc:  # a value of a kind no check expects
        raise InputError(f"{where}: a planner setting has a value of the wrong kind ({exc})") from None
    return Route(rid, start, goal, zones, settings)
