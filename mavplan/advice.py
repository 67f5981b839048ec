"""Advice for a mission that fails: what would make RTL's straight way home pass.

The pilot warnings every command prints with a verdict (:func:`mavplan.check.warning_lines`)
are part of the verdict itself, and stay with it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .check import MissionCheck, check_mission
from .mission import MissionItem
from .terrain import TerrainGrid


def rtl_advice(
    items: Sequence[MissionItem],
    result: MissionCheck,
    terrain: TerrainGrid,
    zones_m: np.ndarray,
    clearance_m: float,
) -> str | None:
    """Where RTL's straight way home fails, in one line: the lowest point it passes, the
    RTL_ALTITUDE that would clear the terrain, and the zones, which no altitude clears (None:
    the RTL legs pass, or there are none)."""
    rtl = [leg for leg in result.legs if leg.kind == "rtl" and leg.flags]
    if not rtl:
        return None
    limits = result.limits
    parts = []
    low = [leg for leg in rtl if not leg.clearance_ok]
    if low:
        leg = min(low, key=lambda x: x.short_clearance_m)
        lat, lon = terrain.frame.to_geo(*leg.lowest_at_m)
        parts.append(
            f"RTL's straight line home passes {leg.min_clearance_m:.0f} m above the terrain at "
            f"{float(lat):.5f},{float(lon):.5f}"
        )

        def clears(alt_m: float) -> bool:
            lim = dataclasses.replace(limits, rtl_altitude_m=alt_m)
            legs = check_mission(items, terrain, zones_m, lim, clearance_m, failsafe=False).legs
            return all(x.clearance_ok for x in legs if x.kind == "rtl")

        if limits.rtl_at_current_altitude:
            parts.append("RTL_ALTITUDE is -1 (the current altitude): set one that clears it")
        elif not clears(top := min(limits.rtl_altitude_m + 3000.0, 32767.0)):  # (RTL_ALTITUDE's largest value)
            parts.append("no RTL_ALTITUDE up to 3000 m more clears it")
        else:
            lo, hi = limits.rtl_altitude_m, top
            while hi - lo > 1.0:  # the lowest whole metre that clears
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if clears(mid) else (mid, hi)
            parts.append(f"RTL_ALTITUDE {math.ceil(hi):.0f} m (now {limits.rtl_altitude_m:g} m) would clear it")
    inside = sum(leg.zone_m for leg in rtl)
    if inside > 0:
        parts.append(f"it flies {inside:.0f} m inside danger zones, which no altitude clears")
    return "; ".join(parts) + " (--end return plans a way home)"
