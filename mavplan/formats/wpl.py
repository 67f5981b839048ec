"""QGC WPL 110: the plain-text mission format of Mission Planner, QGroundControl and MAVProxy.

A header line ``QGC WPL 110``, then one line per item with twelve tab-separated columns:
``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``. Latitude and
longitude are written with 8 decimals (about 1 mm), as Mission Planner does; altitude
and params with 6.

Reading is strict: integers in the integer columns, decimal numbers elsewhere (``nan`` only
in P1-P4, MAVLink's "unset"; no ``inf``, no ``5_00``), then :func:`~mavplan.mission.validate_items`.
Writing refuses an unset (NaN) param: Mission Planner refuses such a line (pymavlink
issue 1096); a ``.plan`` carries it as ``null``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import parse_float, parse_int, read_text
from ..mission import MissionItem, validate_items

HEADER = "QGC WPL 110"


def format_wpl(items: Sequence[MissionItem], name: str = "mission") -> str:
    """The text of a QGC WPL 110 file holding ``items`` (validated first)."""
    validate_items(items, name)
    lines = [HEADER]
    for it in items:
        for k, p in enumerate(it.params, start=1):
            if math.isnan(p):
                raise InputError(
                    f"{name}: item {it.seq}: param{k} is unset (NaN), which Mission Planner cannot read in a "
                    "QGC WPL file; write a .plan instead"
                )
        lines.append(
            "\t".join(
                [
                    str(it.seq),
                    str(it.current),
                    str(it.frame),
                    str(it.command),
                    *(f"{p:.6f}" for p in it.params),
                    f"{it.lat_deg:.8f}",
                    f"{it.lon_deg:.8f}",
                    f"{it.alt_m:.6f}",
                    str(it.autocontinue),
                ]
            )
        )
    return "\n".join(lines) + "\n"


def parse_wpl(text: str, name: str = "mission") -> list[MissionItem]:
    """Parse the text of a QGC WPL 110 file (blank and ``#`` lines are skipped)."""
    # ASCII only: other tools split on tabs and spaces and read ASCII digits, so must we
    lines = [line.rstrip("\r") for line in text.split("\n")]
    if not lines or lines[0].strip(" \t") != HEADER:
        raise InputError(f"{name}: not a QGC WPL 110 file (first line must be {HEADER!r})")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip(" \t") or line.lstrip(" \t").startswith("#"):
            continue
        cols = [c for c in re.split(r"[ \t]+", line.strip(" \t"))]
        if len(cols) != 12:
            raise InputError(f"{name}: line {n} has {len(cols)} columns, expected 12")
        ints = [parse_int(c) for c in (*cols[:4], cols[11])]
        params = [parse_float(c, allow_nan=True) for c in cols[4:8]]
        position = [parse_float(c) for c in cols[8:11]]
        for label, values, tokens in (
            ("an integer", ints, (*cols[:4], cols[11])),
            ("a number", params, cols[4:8]),
            ("a finite number", position, cols[8:11]),
        ):
            for v, token in zip(values, tokens):
                if v is None:
                    raise InputError(f"{name}: line {n}: {token[:20]!r} is not {label}")
        seq, cur, frame, cmd, auto = ints
        items.append(MissionItem(seq, frame, cmd, *params, *position, cur, auto))
    validate_items(items, name)
    return items


def read_wpl(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 110 file."""
    p = Path(path)
    return parse_wpl(read_text(p, "mission file"), p.name)
