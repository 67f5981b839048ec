"""QGC WPL 110: the plain-text mission format of Mission Planner, QGroundControl and MAVProxy.

A header line ``QGC WPL 110``, then one line per item with twelve tab-separated columns:
``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``. Latitude and
longitude are written with 8 decimals (about 1 mm), as Mission Planner does; altitude
and params with 6.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fileio import read_text, write_text_atomic
from ..mission import MissionItem

HEADER = "QGC WPL 110"


def format_wpl(items: Sequence[MissionItem]) -> str:
    """The text of a QGC WPL 110 file holding ``items``."""
    lines = [HEADER]
    for it in items:
        lines.append(
            "\t".join(
                [
                    str(it.seq),
                    str(int(it.current)),
                    str(int(it.frame)),
                    str(int(it.command)),
                    *(f"{p:.6f}" for p in it.params),
                    f"{it.lat_deg:.8f}",
                    f"{it.lon_deg:.8f}",
                    f"{it.alt_m:.6f}",
                    str(int(it.autocontinue)),
                ]
            )
        )
    return "\n".join(lines) + "\n"


def write_wpl(items: Sequence[MissionItem], path: str | Path) -> None:
    """Write ``items`` to ``path`` atomically."""
    write_text_atomic(path, format_wpl(items))


def parse_wpl(text: str, name: str = "mission") -> list[MissionItem]:
    """Parse the text of a QGC WPL 110 file (blank and ``#`` lines are skipped)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        raise InputError(f"{name}: not a QGC WPL 110 file (first line must be {HEADER!r})")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cols = line.split()
        if len(cols) != 12:
            raise InputError(f"{name}: line {n} has {len(cols)} columns, expected 12")
        try:
            seq, cur, frame, cmd = (int(c) for c in cols[:4])
            p1, p2, p3, p4, lat, lon, alt = (float(c) for c in cols[4:11])
            auto = int(cols[11])
        except ValueError:
            raise InputError(f"{name}: line {n} has a value that is not a number") from None
        items.append(MissionItem(seq, frame, cmd, p1, p2, p3, p4, lat, lon, alt, cur, auto))
    return items


def read_wpl(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 110 file."""
    p = Path(path)
    return parse_wpl(read_text(p, "mission file"), p.name)
