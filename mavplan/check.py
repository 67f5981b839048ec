"""Independent safety check of a path: dense terrain clearance and danger-zone incursion.

The optimiser's collision term walks a leg one Bresenham cell per step. This check does
not share that model: it samples every leg at a quarter of a cell and compares the
altitude with the terrain interpolated bilinearly between cell centres. A mission is
written or uploaded only when it passes (or with ``--force``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .terrain import TerrainGrid
from .zones import zone_fractions


@dataclass
class LegCheck:
    """Findings on one leg (from point ``index`` to ``index + 1``)."""

    index: int
    length_m: float
    min_clearance_m: float
    #: local (x, y) where the clearance is smallest
    lowest_at_m: tuple[float, float]
    zone_m: float


@dataclass
class PathCheck:
    """Findings on a whole path against the required clearance."""

    legs: list[LegCheck]
    clearance_m: float
    problems: list[str] = field(default_factory=list)

    @property
    def min_clearance_m(self) -> float:
        return min(leg.min_clearance_m for leg in self.legs)

    @property
    def zone_m(self) -> float:
        return sum(leg.zone_m for leg in self.legs)

    @property
    def ok(self) -> bool:
        return not self.problems


def check_path(
    terrain: TerrainGrid,
    path_m: np.ndarray,
    zones_m: np.ndarray,
    clearance_m: float,
    step_m: float | None = None,
) -> PathCheck:
    """Check a path ``(M, 3)`` in the terrain's frame. ``step_m`` defaults to a quarter cell."""
    path_m = np.asarray(path_m, float)
    step_m = terrain.cell_m / 4 if step_m is None else step_m
    legs = []
    problems = []
    for i, (a, b) in enumerate(zip(path_m[:-1], path_m[1:])):
        horizontal_m = float(np.hypot(*(b[:2] - a[:2])))
        n = max(int(np.ceil(horizontal_m / step_m)), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        pts = a + t[:, None] * (b - a)
        clearance = pts[:, 2] - terrain.height_at(pts[:, 0], pts[:, 1])
        j = int(np.argmin(clearance))
        zone_m = 0.0
        if len(zones_m):
            zone_m = float(zone_fractions(a[None, :2], b[None, :2], zones_m).sum() * np.linalg.norm(b - a))
        legs.append(
            LegCheck(i, float(np.linalg.norm(b - a)), float(clearance[j]), (float(pts[j, 0]), float(pts[j, 1])), zone_m)
        )
        if clearance[j] < clearance_m - 1e-6:
            problems.append(f"leg {i + 1} passes {clearance[j]:.1f} m above terrain (needs {clearance_m:g} m)")
        if zone_m > 0:
            problems.append(f"leg {i + 1} flies {zone_m:.0f} m inside danger zones")
    return PathCheck(legs, float(clearance_m), problems)
