"""Missions written by hand for the check, link and signal cases (no mavplan code involved)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import rasters as R
from .truth import Item, Raster, Truth, dense_points

DAKLAK = str(R.DEMS / "daklak.tif")
HOME = (13.21, 108.005)
#: a mission over Daklak that passes the check with hundreds of metres to spare
GOOD_ROUTE = [(13.235, 108.035), (13.262, 108.105)]
SAFE_ALT_M = 1000.0


def items_for(points, alt_m: float, frame: int = 0, home=HOME, home_alt_m: float = 401.0,
              end_cmd: int = 17) -> list[Item]:  # fmt: skip
    """Home, NAV_TAKEOFF to ``alt_m`` over home, a NAV_WAYPOINT at each point, the end item at the last."""
    items = [Item(0, 0, 16, home[0], home[1], home_alt_m, (0.0,) * 4)]
    items.append(Item(1, frame, 22, home[0], home[1], alt_m, (15.0, 0.0, 0.0, 0.0)))
    for la, lo in points:
        items.append(Item(len(items), frame, 16, la, lo, alt_m, (0.0,) * 4))
    la, lo = points[-1]
    items.append(Item(len(items), frame, end_cmd, la, lo, alt_m, (0.0,) * 4))
    return items


def wpl_text(items: list[Item]) -> str:
    lines = ["QGC WPL 110"]
    for it in items:
        p = "\t".join(_num(v) for v in it.params)
        lat, lon, alt = (_num(v) for v in (it.lat_deg, it.lon_deg, it.alt_m))
        lines.append(f"{it.seq}\t{int(it.seq == 0)}\t{it.frame}\t{it.command}\t{p}\t{lat}\t{lon}\t{alt}\t1")
    return "\n".join(lines) + "\n"


def _num(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    return f"{v:.8f}" if isinstance(v, float) else str(v)


def plan_doc(items: list[Item], fence_circles=(), polygons=(), rally=()) -> dict:
    """A QGroundControl .plan of ``items`` (item 0 is the planned home), with a geofence and rally points."""
    home = items[0]
    simple = []
    for it in items[1:]:
        params = [*it.params, it.lat_deg, it.lon_deg, it.alt_m]
        simple.append({"type": "SimpleItem", "autoContinue": True, "command": it.command, "doJumpId": it.seq,
                       "frame": it.frame, "params": [None if isinstance(v, float) and math.isnan(v) else v
                                                     for v in params]})  # fmt: skip
    circles = [{"circle": {"center": [la, lo], "radius": r}, "inclusion": inc, "version": 1}
               for la, lo, r, inc in fence_circles]  # fmt: skip
    polys = [{"inclusion": inc, "polygon": [list(p) for p in pts], "version": 1} for pts, inc in polygons]
    return {
        "fileType": "Plan",
        "groundStation": "hostile",
        "version": 1,
        "mission": {
            "cruiseSpeed": 22,
            "firmwareType": 3,
            "hoverSpeed": 5,
            "items": simple,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "vehicleType": 1,
            "version": 2,
        },  # fmt: skip
        "geoFence": {"circles": circles, "polygons": polys, "version": 2},
        "rallyPoints": {"points": [list(p) for p in rally], "version": 2},
    }


def write_plan(path: Path, items, **kw) -> Path:
    path.write_text(json.dumps(plan_doc(items, **kw), indent=1))
    return path


def highest_ground_along(items: list[Item], truth: Truth) -> float:
    """The highest raw pixel under the mission's legs (as the judge samples them)."""
    home_ground = float(truth.ground([items[0].lon_deg], [items[0].lat_deg])[0])
    pts = dense_points([it._replace(frame=0) for it in items], home_ground, step_m=3.0)
    return float(np.nanmax(truth.ground(pts[:, 1], pts[:, 0])))


def daklak_truth(**kw) -> Truth:
    return Truth([Raster(DAKLAK)], **kw)
