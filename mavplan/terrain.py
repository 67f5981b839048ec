"""Terrain: DEM tiles read with rasterio and resampled onto a local metric grid.

The planner never looks at the source rasters directly. :func:`load_terrain` reads one or
more tiles in any CRS rasterio knows (GeoTIFF, SRTM ``.hgt``, ...), mosaics them, crops
them to the mission area and reprojects them onto a square grid in a :class:`LocalFrame`
at about the source's own resolution. The result is a :class:`TerrainGrid`.

Choices that matter for safety:

* Resampling is ``max``: a grid cell holds the highest source sample it overlaps, so the
  grid never under-states the terrain.
* Voids inside the DEM's coverage are filled from their neighbours (with a warning) when
  they are small, and refused when they are large.
* Cells outside every tile's coverage are unknown terrain. They are set to a wall above
  any altitude the planner may choose, so no path is ever planned over them.

Heights come from :mod:`mavplan.dem` in metres, scale, offset and units applied.
SRTM-class DEMs are orthometric (EGM96), which is what MAVLink's GLOBAL frame and
ArduPilot call AMSL; no datum conversion is made, and ellipsoidal heights are refused.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rasterio.enums import Resampling
from rasterio.transform import from_origin
from rasterio.warp import reproject

from .dem import gdal_errors, open_dem, pixel_size_m, union_bounds
from .errors import DEMError, MavplanWarning
from .geodesy import LocalFrame

#: Voids larger than this fraction of the mission area are refused rather than filled.
MAX_FILL_FRACTION = 0.02
#: Largest grid side: the kernel's exact fixed-point Bresenham holds below 46341 steps.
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

    def contains_disc(self, x_m: float, y_m: float, radius_m: float) -> bool:
        """True when the whole disc of ``radius_m`` around a point lies inside."""
        return self.expand(-radius_m).contains(x_m, y_m)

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
    #: True where the height came from the DEM (not filled, not a wall).
    known: np.ndarray | None = None
    _ceiling_m: np.ndarray | None = field(default=None, init=False, repr=False)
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
    def ceiling_m(self) -> np.ndarray:
        """Each cell raised to the highest of its 3x3 neighbourhood.

        A straight leg that Bresenham walks through cell ``b`` also crosses cells next to
        ``b``; comparing against this ceiling makes the one-cell-per-step walk conservative
        for the terrain between its cells.
        """
        if self._ceiling_m is None:
            self._ceiling_m = max_3x3(self.heights_m)
        return self._ceiling_m

    @property
    def dual(self) -> tuple[np.ndarray, np.ndarray]:
        """The ground between cell centres and where it is known (:func:`mavplan.flightpath.dual_surface`)."""
        if self._dual is None:
            from .flightpath import dual_surface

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
        # grids are at least 2 x 2 (load_terrain), so the cell pair (c0, c0 + 1) always exists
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

    def known_range_m(self) -> tuple[float, float]:
        """Lowest and highest height the DEM gives in the grid (walls excluded)."""
        h = self.heights_m if self.known is None else self.heights_m[self.known]
        return float(h.min()), float(h.max())


# ----------------------------------------------------------------------------- reading


def dem_bounds_local(paths: Sequence[str | Path], frame: LocalFrame, dem_crs: str | None = None) -> Bounds:
    """Bounding box in ``frame`` of the union of the tiles' footprints."""
    return Bounds(*union_bounds(paths, frame.crs, dem_crs))


#: the grid is resampled in blocks of this many cells a side, anchored on the frame's origin
#: (each warp costs a few ms of set-up: 384 reads three shipped scenarios' grids in 0.10-0.17 s,
#: 128 took 0.12-0.39 s)
BLOCK_CELLS = 384


def _blocks(first: int, count: int) -> range:
    """The blocks (indices on the frame's lattice) that cells ``first .. first + count - 1`` fall in."""
    return range(first // BLOCK_CELLS, (first + count - 1) // BLOCK_CELLS + 1)


def _warp_blocks(src: np.ndarray, src_transform, src_crs, nodata, lattice, resampling) -> np.ndarray:
    """``src`` resampled onto the grid ``lattice = (col0, row0, rows, cols, cell_m, crs)`` (its
    first cell is the frame's cell ``(row0, col0)``), one :data:`BLOCK_CELLS` block at a time.

    GDAL's warper approximates the transformation and sizes the resampling window per chunk
    of the destination, so the same cell can come out differently in grids of other extents.
    Warping fixed blocks of the frame's lattice makes a cell's value depend on its place only:
    any two grids in one frame (the planner's, ``check``'s) agree cell for cell.
    """
    col0, row0, rows, cols, cell_m, crs = lattice
    out = np.full((rows, cols), nodata, dtype=src.dtype)
    b = BLOCK_CELLS
    for br in _blocks(row0, rows):
        for bc in _blocks(col0, cols):
            block = np.full((b, b), nodata, dtype=src.dtype)
            reproject(
                src,
                block,
                src_transform=src_transform,
                src_crs=src_crs,
                src_nodata=nodata,
                dst_transform=from_origin(bc * b * cell_m, -br * b * cell_m, cell_m, cell_m),
                dst_crs=crs,
                dst_nodata=nodata,
                resampling=resampling,
            )
            r, c = br * b - row0, bc * b - col0
            r0, c0, r1, c1 = max(r, 0), max(c, 0), min(r + b, rows), min(c + b, cols)
            out[r0:r1, c0:c1] = block[r0 - r : r1 - r, c0 - c : c1 - c]
    return out


def load_terrain(
    paths: Sequence[str | Path],
    frame: LocalFrame,
    area: Bounds,
    *,
    dem_crs: str | None = None,
    cell_m: float | None = None,
    max_fill_fraction: float = MAX_FILL_FRACTION,
    wall_m: float | None = None,
) -> TerrainGrid:
    """Read, mosaic, crop and reproject DEM tiles onto a local grid covering ``area``.

    Args:
        paths: one or more rasters; overlapping tiles are combined by taking the higher value.
        frame: the local frame of the grid.
        area: the rectangle to cover, in ``frame`` metres.
        dem_crs: CRS to assume for tiles that have none (e.g. ``"EPSG:4326"``).
        cell_m: grid spacing; default: the first tile's own resolution.
        max_fill_fraction: voids up to this fraction of the grid are filled, larger refused.
        wall_m: height given to cells outside every tile; default: 1 km above the highest terrain.

    Raises:
        DEMError: unreadable tile, missing CRS, no coverage of ``area``, or large voids.
    """

    if not paths:
        raise DEMError("no DEM given")
    if area.is_empty:
        raise DEMError("the mission area does not overlap the DEM")
    if cell_m is None:
        cell_m = pixel_size_m(paths[0], frame.crs, dem_crs)
    x0 = np.floor(area.xmin_m / cell_m) * cell_m
    y0 = np.ceil(area.ymax_m / cell_m) * cell_m
    cols = max(int(np.ceil((area.xmax_m - x0) / cell_m)), 2)
    rows = max(int(np.ceil((y0 - area.ymin_m) / cell_m)), 2)
    if max(rows, cols) > MAX_GRID_CELLS:
        raise DEMError(f"the mission area is {cols} x {rows} cells of {cell_m:.0f} m; at most {MAX_GRID_CELLS} a side")

    heights = np.full((rows, cols), np.nan, dtype=np.float64)
    covered = np.zeros((rows, cols), dtype=bool)
    in_bounds = np.zeros((rows, cols), dtype=bool)
    # the source is read under the whole blocks the grid touches, so that each block is warped
    # from the same pixels whatever the grid's extent
    lattice = (round(x0 / cell_m), round(-y0 / cell_m), rows, cols, cell_m, frame.crs)
    block_m = BLOCK_CELLS * cell_m
    by_col, by_row = _blocks(lattice[0], cols), _blocks(lattice[1], rows)
    grid_bounds = (by_col.start * block_m, -by_row.stop * block_m, by_col.stop * block_m, -by_row.start * block_m)
    for p in paths:
        with open_dem(p, dem_crs) as dem:
            src_crs = dem.crs
            # read only the part of the tile under the grid: the cost follows the mission, not the map
            win = dem.window_over(frame.crs, grid_bounds)
            if win is None:
                continue
            src = dem.read_metres(win)
            src_transform = dem.ds.window_transform(win)
            ds = dem.ds
            edges = (
                win.row_off == 0,
                win.row_off + win.height == ds.height,
                win.col_off == 0,
                win.col_off + win.width == ds.width,
            )
        with gdal_errors(f"cannot resample DEM {p} onto the mission's grid"):
            tile = _warp_blocks(src, src_transform, src_crs, np.nan, lattice, Resampling.max)
            # Footprint: the cells this tile has data for, its interior voids included (they are
            # holes to fill); nodata reaching the tile's own border (e.g. the corners of a
            # reprojected raster) is outside it. ``bounds`` is the tile's whole rectangle. One
            # warp carries both: 0 outside the tile, 1 inside its rectangle, 2 in its footprint.
            code = _inside_mask(np.isnan(src), edges).astype(np.uint8) + 1
            code = _warp_blocks(code, src_transform, src_crs, 0, lattice, Resampling.nearest)
        in_bounds |= code >= 1
        covered |= code == 2
        heights = np.fmax(heights, tile)  # fmax ignores NaN: overlapping tiles give the higher value

    if not in_bounds.any():
        raise DEMError("the DEM does not cover the mission area")
    if not covered.any():
        raise DEMError("the DEM has no data in the mission area")
    edge_gap = in_bounds & ~covered
    if edge_gap.any():
        warnings.warn(
            f"{100 * edge_gap.sum() / in_bounds.sum():.1f} % of the mission area inside the DEM has no "
            "data (nodata reaching the DEM's edge); the planner keeps out of it",
            MavplanWarning,
            stacklevel=2,
        )
    voids = np.isnan(heights) & covered
    n_void = int(voids.sum())
    if n_void:
        fraction = n_void / covered.sum()
        if fraction > max_fill_fraction:
            raise DEMError(
                f"the DEM has no data for {100 * fraction:.1f} % of the mission area "
                f"(at most {100 * max_fill_fraction:.0f} % is filled); use a DEM without voids"
            )
        heights = _fill_from_neighbours(heights, ~np.isnan(heights))
        warnings.warn(
            f"filled {n_void} DEM cells without data ({100 * fraction:.2f} % of the area) from their neighbours",
            MavplanWarning,
            stacklevel=2,
        )
    known = covered & ~voids
    if not known.any():
        raise DEMError("the DEM has no data in the mission area")
    if wall_m is None:
        wall_m = float(np.nanmax(heights[covered])) + 1000.0
    heights = np.where(covered, heights, wall_m)
    return TerrainGrid(heights, float(x0), float(y0), float(cell_m), frame, known)


def max_3x3(a: np.ndarray) -> np.ndarray:
    """Each cell's highest value over its 3 x 3 neighbourhood (edges repeated outward)."""
    p = np.pad(a, 1, mode="edge")
    rows, cols = a.shape
    out = p[1:-1, 1:-1].copy()
    for dr in range(3):
        for dc in range(3):
            np.maximum(out, p[dr : dr + rows, dc : dc + cols], out=out)
    return out


def _inside_mask(nodata: np.ndarray, edges=(True, True, True, True)) -> np.ndarray:
    """1 where a tile has data or a void enclosed by data, 0 where nodata touches the tile's border.

    ``edges`` (top, bottom, left, right) says which sides of the array are the tile's own
    border; the others are cuts of a window, where a void simply continues.
    """
    if not nodata.any():
        return np.ones(nodata.shape, dtype=np.uint8)
    from scipy.ndimage import label  # only rasters with nodata get here

    labels, _ = label(nodata)
    sides = [labels[0], labels[-1], labels[:, 0], labels[:, -1]]
    on_border = [side for side, is_edge in zip(sides, edges) if is_edge]
    edge = np.unique(np.concatenate(on_border)) if on_border else np.zeros(0, int)
    outside = np.isin(labels, edge[edge > 0])
    return (~outside).astype(np.uint8)


def _fill_from_neighbours(heights: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Give every invalid cell the value of the nearest valid cell."""
    from scipy.ndimage import distance_transform_edt

    _, (ri, ci) = distance_transform_edt(~valid, return_indices=True)
    return heights[ri, ci]
