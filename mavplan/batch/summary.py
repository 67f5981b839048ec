"""A batch's summaries, written last from every route's result: ``summary.csv`` (one row per
route, :data:`SUMMARY_FIELDS`) and ``summary.geojson`` (each route's planned path)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from .records import RouteResult, _BatchFolder

#: what summary.csv holds for each route, in order
SUMMARY_FIELDS = (
    "id", "status", "written", "mission", "reason", "cost", "length", "altitude", "collision", "danger",
    "turn", "climb", "length_km", "min_clearance_m", "seconds", "key",
)  # fmt: skip
#: the batch's summary files (the whole batch's outputs: a conflict with one refuses the batch)
SUMMARIES = ("summary.csv", "summary.geojson")


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def summary_csv_text(results: Sequence[RouteResult], ext: str) -> str:
    """summary.csv: one row per route (:data:`SUMMARY_FIELDS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_FIELDS)
    for r in results:
        terms = r.terms or {}
        w.writerow([
            r.id, r.status, "yes" if r.written else "no", f"{r.id}{ext}" if r.written else "", r.reason,
            _fmt(terms.get("total")), *(_fmt(terms.get(k)) for k in ("length", "altitude", "collision", "danger",
                                                                      "turn", "climb")),
            _fmt(r.length_km), _fmt(r.min_clearance_m), f"{r.seconds:.3f}", r.key,
        ])  # fmt: skip
    return buf.getvalue()


def summary_geojson_doc(results: Sequence[RouteResult], ext: str) -> dict:
    """summary.geojson: each route's planned path (a LineString; a straight start-goal line
    for a route with no mission is not drawn: its geometry is null), with the summary's fields."""
    features = []
    for r in results:
        props = {
            "id": r.id, "status": r.status, "written": r.written, "mission": f"{r.id}{ext}" if r.written else None,
            "reason": r.reason or None, "cost": (r.terms or {}).get("total"), "length_km": r.length_km,
            "min_clearance_m": r.min_clearance_m, "seconds": round(r.seconds, 3), "key": r.key,
        }  # fmt: skip
        geom = {"type": "LineString", "coordinates": [[round(c, 7) for c in p[:2]] + [round(p[2], 1)]
                                                      for p in r.path]} if r.path else None  # fmt: skip
        features.append({"type": "Feature", "geometry": geom, "properties": props})
    return {"type": "FeatureCollection", "features": features}


def write_summaries(folder: _BatchFolder, results: Sequence[RouteResult], ext: str) -> list[Path]:
    """Write :data:`SUMMARIES` into the out-dir from every route's result; returns the paths
    written. One that cannot be written is in ``folder.errors``, and no earlier run's is left in its place."""
    written = []
    texts = (summary_csv_text(results, ext), json.dumps(summary_geojson_doc(results, ext), indent=1) + "\n")
    for name, text in zip(SUMMARIES, texts):
        try:
            folder.put(name, text.encode())
            written.append(folder.out / name)
        except InputError as exc:
            folder.errors.append(f"summary: {exc}")
            folder.forget(name)  # not a summary of an earlier run in its place
    return written
