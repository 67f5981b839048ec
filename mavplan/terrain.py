"""Terrain: heights on a square grid in a local metric frame, and the ground between its cells.

A :class:`TerrainGrid` is what the planner and ``check`` fly over: heights in metres AMSL,
where the DEM knows them (walls elsewhere), in a :class:`~mavplan.geodesy.LocalFrame`.
:class:`Bounds` are rectangles in that frame, and :func:`dual_surface` is the ground between
cell centres that the flown path is judged against. Nothing here reads a file: the grid is
read from the DEM by :func:`mavplan.terrain_io.load_terrain`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geodesy import LocalFrame

#: Steps per leg within which the compiled walk's fixed-point Bresenham is exact: its rounding,
#: under ``steps / 2**32``, stays below ``1 / (2 steps)`` while ``steps**2 < 2**31``
#: (:func:`mavplan.kernel._minor_fixed_point`). The cost refuses a grid with a longer side.
MAX_WALK_STEPS = math.isqrt(2**31 - 1)  # 46,340
#: Largest grid side read from a DEM: a round figure under :data:`MAX_WALK_STEPS` (a leg within
#: the grid walks fewer steps than its side), so every grid read is one the walk is exact on.
MAX_GRID_CELLS = 40_000


@dataclass(frozen=True)
class Bounds:
    """An axis-aligned rectangle in the local frame, metres."""

    xmin_m: float
    ymin_m: float
    xmax_m: float
    ymax_m: float

    def contains(self, x_m: float, y_m: float) -> bool:
        return self.xmin_m <= x_m <= self.xmax_m and self.ymin_m <= y_m <= self.ymax_m

    def union(self, *others: Bounds) -> Bounds:
        """The smallest rectangle holding this one and ``others``."""
        every = (self, *others)
        return Bounds(
            min(b.xmin_m for b in every),
            min(b.ymin_m for b in every),
            max(b.xmax_m for b in every),
            max(b.ymax_m for b in every),
        )

    def intersect(self, other: Bounds) -> Bounds:
        return Bounds(
            max(self.xmin_m, other.xmin_m),
            max(self.ymin_m, other.ymin_m),
            min(self.xmax_m, other.xmax_m),
            min(self.ymax_m, other.ymax_m),
        )

    def expand(self, margin_m: float) -> Bounds:
        return Bounds(
            self.xmin_m - margin_m,
            self.ymin_m - margin_m,
            self.xmax_m + margin_m,
            self.ymax_m + margin_m,
        )

    @property
    def is_empty(self) -> bool:
        return self.xmax_m <= self.xmin_m or self.ymax_m <= self.ymin_m


@dataclass
class TerrainGrid:
    """Terrain heights on a square grid in a local frame.

    Row 0 is the northern edge, column 0 the western edge. Cell ``(r, c)`` has its centre
    at ``x = x0_m + (c + 0.5) * cell_m``, ``y = y0_m - (r + 0.5) * cell_m``.
    """

    heights_m: np.ndarray
    x0_m: float
    y0_m: float
    cell_m: float
    frame: LocalFrame
    #: True where the DEM gives the terrain (its data, or a small void filled); False: a wall.
    known: np.ndarray | None = None
    _dual: tuple | None = field(default=None, init=False, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_m.shape

    @property
    def centre_bounds(self) -> Bounds:
        """The rectangle spanned by the cell centres: where the planner may place points."""
        rows, cols = self.shape
        return Bounds(
            self.x0_m + 0.5 * self.cell_m,
            self.y0_m - (rows - 0.5) * self.cell_m,
            self.x0_m + (cols - 0.5) * self.cell_m,
            self.y0_m - 0.5 * self.cell_m,
        )

    @property
    def dual(self) -> tuple[np.ndarray, np.ndarray]:
        """The ground between cell centres and where it is known (:func:`dual_surface`)."""
        if self._dual is None:
            self._dual = dual_surface(self.heights_m, self.known)
        return self._dual

    @property
    def grid(self) -> np.ndarray:
        """``(x0, y0, cell)``, how the compiled geometry places the grid."""
        return np.array([self.x0_m, self.y0_m, self.cell_m])

    def fractional_index(self, x_m, y_m):
        """Return ``(col, row)`` as floats; integer values are cell centres."""
        col = (np.asarray(x_m, float) - self.x0_m) / self.cell_m - 0.5
        row = (self.y0_m - np.asarray(y_m, float)) / self.cell_m - 0.5
        return col, row

    def height_at(self, x_m, y_m) -> np.ndarray:
        """Bilinear height between cell centres (clamped at the edges)."""
        col, row = self.fractional_index(x_m, y_m)
        rows, cols = self.shape
        col = np.clip(col, 0.0, cols - 1.0)
        row = np.clip(row, 0.0, rows - 1.0)
        # grids are at least 2 x 2 (terrain_io.load_terrain), so the cell pair (c0, c0 + 1) always exists
        c0 = np.minimum(np.floor(col).astype(np.intp), cols - 2)
        r0 = np.minimum(np.floor(row).astype(np.intp), rows - 2)
        fc, fr = col - c0, row - r0
        h = self.heights_m
        top = h[r0, c0] * (1 - fc) + h[r0, c0 + 1] * fc
        bottom = h[r0 + 1, c0] * (1 - fc) + h[r0 + 1, c0 + 1] * fc
        return top * (1 - fr) + bottom * fr

    def amsl_at(self, lat_deg: float, lon_deg: float) -> float:
        """The terrain (bilinear) at a latitude and longitude, metres AMSL."""
        return float(self.height_at(*self.frame.to_local(lat_deg, lon_deg)))

    def highest_near(self, x_m, y_m) -> np.ndarray:
        """The highest of the four cells whose centres surround each point (clamped at the edges).

        Never lower than :meth:`height_at`; a point within a cell of a high cell sees it.
        """
        col, row = self.fractional_index(x_m, y_m)
        rows, cols = self.shape
        c0 = np.clip(np.floor(col).astype(np.intp), 0, cols - 1)
        r0 = np.clip(np.floor(row).astype(np.intp), 0, rows - 1)
        c1, r1 = np.minimum(c0 + 1, cols - 1), np.minimum(r0 + 1, rows - 1)
        h = self.heights_m
        return np.maximum(np.maximum(h[r0, c0], h[r0, c1]), np.maximum(h[r1, c0], h[r1, c1]))

    def _disc(self, x_m: float, y_m: float, radius_m: float):
        """Row and column indices of the cells whose centres lie within ``radius_m`` (at least one).

        Indices may fall outside the grid; callers decide what that means.
        """
        col, row = self.fractional_index(x_m, y_m)
        n = int(np.ceil(radius_m / self.cell_m)) + 1
        c, r = int(round(float(col))), int(round(float(row)))
        rr, cc = np.mgrid[r - n : r + n + 1, c - n : c + n + 1]
        near = np.hypot((cc - col) * self.cell_m, (rr - row) * self.cell_m) <= max(radius_m, 0.75 * self.cell_m)
        return rr[near], cc[near]

    def _in_grid(self, rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        rows, cols = self.shape
        return (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)

    def max_height_within(self, x_m: float, y_m: float, radius_m: float) -> float:
        """Highest known terrain within ``radius_m`` of a point (at least the point's own height)."""
        rr, cc = self._disc(x_m, y_m, radius_m)
        inside = self._in_grid(rr, cc)
        rr, cc = rr[inside], cc[inside]
        h = self.heights_m[rr, cc] if self.known is None else self.heights_m[rr, cc][self.known[rr, cc]]
        return float(max(h.max(initial=-np.inf), self.height_at(x_m, y_m)))

    def known_within(self, x_m: float, y_m: float, radius_m: float) -> bool:
        """True when every cell within ``radius_m`` of a point is in the grid and has DEM terrain."""
        rr, cc = self._disc(x_m, y_m, radius_m)
        inside = self._in_grid(rr, cc)
        if not inside.all():
            return False
        return self.known is None or bool(self.known[rr, cc].all())

    def latlon_text(self, row: int, col: int) -> str:
        """The centre of cell ``(row, col)`` as ``lat,lon`` (for messages)."""
        lat, lon = self.frame.to_geo(self.x0_m + (col + 0.5) * self.cell_m, self.y0_m - (row + 0.5) * self.cell_m)
        return f"{float(lat):.5f},{float(lon):.5f}"

    def known_range_m(self) -> tuple[float, float]:
        """Lowest and highest height the DEM gives in the grid (walls excluded)."""
        h = self.heights_m if self.known is None else self.heights_m[self.known]
        return float(h.min()), float(h.max())


def max_3x3(a: np.ndarray) -> np.ndarray:
    """Each cell's highest value over its 3 x 3 neighbourhood (edges repeated outward)."""
    p = np.pad(a, 1, mode="edge")
    rows, cols = a.shape
    out = p[1:-1, 1:-1].copy()
    for dr in range(3):
        for dc in range(3):
            np.maximum(out, p[dr : dr + rows, dc : dc + cols], out=out)
    return out


def dual_surface(heights: np.ndarray, known: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The ground between cell centres: square ``(i, j)`` spans rows ``[i-1, i)`` and columns
    ``[j-1, j)`` in cell-centre index units and holds the highest of its four cells (edges
    repeated outward); ``known`` squares have all four cells from the DEM."""
    h = np.pad(np.asarray(heights, np.float64), 1, mode="edge")
    m = np.maximum(np.maximum(h[:-1, :-1], h[1:, :-1]), np.maximum(h[:-1, 1:], h[1:, 1:]))
    k = np.ones(heights.shape, bool) if known is None else np.asarray(known, bool)
    kp = np.pad(k, 1, mode="edge")
    kk = kp[:-1, :-1] & kp[1:, :-1] & kp[:-1, 1:] & kp[1:, 1:]
    return np.ascontiguousarray(m, np.float32), np.ascontiguousarray(kk)
