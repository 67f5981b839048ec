"""Terrain read: DEM tiles resampled onto a local metric grid, with their voids and walls.

The planner never looks at the source rasters directly. :func:`load_terrain` reads the tiles
of a :class:`~mavplan.dem.DemMosaic` (one or more, in any CRS rasterio knows: GeoTIFF, SRTM
``.hgt``, ...), mosaics them, crops them to the mission area and reprojects them onto a square
grid in a :class:`LocalFrame` at about the source's own resolution. The result is a
:class:`~mavplan.terrain.TerrainGrid`.

Choices that matter for safety:

* The grid's cell is the true size of the pixel (its shorter edge, whatever the geotransform's
  rotation or shear) of the finest tile at the mission's place, and a grid that would not fit
  :data:`MAX_GRID_BYTES` is refused before anything is allocated.
* A grid cell holds the highest height of every source pixel whose footprint overlaps it
  (GDAL's ``max`` warp, then each cell raised to every pixel whose footprint's box in the
  frame overlaps it: GDAL's window misses slivers, and whole pixels of rotated rasters), so
  the grid never under-states the terrain. Where tiles overlap, the finest one's data is the
  terrain; tiles of one resolution give the higher value.
* One rule for voids, for the planner and ``check`` alike: a void inside a tile's data is
  filled with the highest height around it, as known terrain, when it is at most
  :data:`MAX_FILL_M` across, and is a wall otherwise (both with a warning).
* Cells outside every tile's coverage are unknown terrain. They are set to a wall above
  any altitude the planner may choose, so no path is ever planned over them.

Heights come from :mod:`mavplan.dem` in metres, scale, offset and units applied.
SRTM-class DEMs are orthometric (EGM96), which is what MAVLink's GLOBAL frame and
ArduPilot call AMSL; no datum conversion is made, and ellipsoidal heights are refused.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from rasterio.enums import Resampling
from rasterio.transform import from_origin
from rasterio.warp import reproject
from rasterio.windows import Window

from .dem import DemMosaic, DemSource, PixelScale, gdal_errors
from .errors import DEMError, MavplanWarning
from .geodesy import LocalFrame
from .terrain import MAX_GRID_CELLS, Bounds, TerrainGrid

#: A void (a connected nodata region inside a tile's data) at most this wide along either of
#: the raster's axes is filled with the highest height around it, as known terrain: 50 pixels
#: of 1" SRTM, where its voids (radar shadow, steep slopes) are mostly far smaller. A wider
#: one is a wall: unknown terrain the planner keeps out of and ``check`` refuses to fly over.
MAX_FILL_M = 1500.0
#: Memory bound for the per-cell arrays of one plan, and for one tile's pixels read (bytes).
MAX_GRID_BYTES = 2_000_000_000
#: What a plan holds per grid cell at its peak, bytes: heights 8, known 1, the seed's 3x3 ceiling 8,
#: the dual surface 4 + 1 and their padded copies 10, the seed's zone labels 2 x 8, its weights
#: 3 x 8 and masks 4, A*'s costs, parents, closed flags and heap 33, temporaries while the grid
#: is read (a tile's heights and codes, per-level heights) 26.
GRID_BYTES_PER_CELL = 166
#: What reading a tile holds per source pixel, bytes: the raw band and its mask (up to 9), the
#: heights in float64 and the scale/offset temporaries 24, masks 3; with voids, their labels 8,
#: codes 1 and the fill and width maps 16.
SRC_BYTES_PER_PIXEL = 64
#: Tiles whose pixels are within this ratio of each other are one resolution (their overlaps
#: are combined by the higher value); a tile coarser than that only fills what finer ones lack.
PEER_RATIO = 1.1
#: Source pixel corners are taken to the frame exactly every ANCHOR_PIXELS pixels and
#: interpolated between (pyproj's azimuthal equidistant costs about 0.8 us a point), with the
#: interpolation's error bound added; a block whose bound exceeds EXACT_ABOVE_CELLS of a cell
#: (near a pole, far from the frame) has every corner transformed.
ANCHOR_PIXELS = 8
EXACT_ABOVE_CELLS = 0.01
#: Overlaps thinner than this fraction of a cell do not count (two squares that only abut).
TOUCH_CELLS = 1e-6


def pixel_under_m(mosaic: DemMosaic, lat_deg: float, lon_deg: float) -> float | None:
    """The DEM's own pixel under a point, metres (the finest tile with data there; None: none).

    The grid holds the highest pixel under each cell, which over-states the ground; the
    aircraft takes off from the real ground, whose best estimate is the pixel itself.
    """
    h = RawPixels(mosaic, [lat_deg], [lon_deg], 0.0).at(lat_deg, lon_deg)
    return h if math.isfinite(h) else None


def coverage(mosaic: DemMosaic, frame: LocalFrame) -> Bounds:
    """The bounding box in ``frame`` of the union of the tiles' footprints."""
    first, *rest = (Bounds(*box) for box in mosaic.bounds_in(frame.crs))
    return first.union(*rest)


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


@dataclass
class _Tile:
    """A tile of the mosaic, its footprint's box in the frame and its pixel at the mission's place."""

    src: DemSource
    box: tuple[float, float, float, float]
    scale: PixelScale


@dataclass
class _TileGrid:
    """One tile on the grid."""

    #: the highest height of the tile's data (voids filled) overlapping each cell, NaN: none
    heights_m: np.ndarray
    #: what the tile is at each cell's centre: 0 outside it, 1 nodata at its edge, 2 data,
    #: 3 a filled void, 4 a void too large to fill (any cell one overlaps)
    code: np.ndarray
    #: cells part of which lies off the tile's data (only when a coarser tile may fill them)
    missing: np.ndarray | None
    #: the highest filled cell ``(height_m, row, col)`` and the widest void wall's ``(width_m, row, col)``
    top_fill: tuple | None = None
    top_wall: tuple | None = None


def _levels(tiles: Sequence[_Tile]) -> list[list[int]]:
    """The tiles' indices by resolution, finest first; tiles within :data:`PEER_RATIO` are one level."""
    levels: list[list[int]] = []
    base = 0.0
    for i in sorted(range(len(tiles)), key=lambda i: (tiles[i].scale.size_m, i)):
        size = tiles[i].scale.size_m
        if not levels or size > base * PEER_RATIO:
            levels.append([])
            base = size
        levels[-1].append(i)
    return levels


def _overlaps(box, bounds, margin_m: float) -> bool:
    west, south, east, north = box
    return (
        west < bounds[2] + margin_m
        and east > bounds[0] - margin_m
        and south < bounds[3] + margin_m
        and (north > bounds[1] - margin_m)
    )


def load_terrain(
    mosaic: DemMosaic,
    frame: LocalFrame,
    area: Bounds,
    *,
    cell_m: float | None = None,
    max_fill_m: float = MAX_FILL_M,
    wall_m: float | None = None,
    max_bytes: float = MAX_GRID_BYTES,
) -> TerrainGrid:
    """Read, mosaic, crop and reproject the open DEM tiles onto a local grid covering ``area``.

    Args:
        mosaic: the tiles, opened once for the plan or the check. Where they overlap, the
            finest tile's data is the terrain and a coarser one fills only what it lacks;
            tiles of one resolution (:data:`PEER_RATIO`) give the higher value. The order
            does not matter.
        frame: the local frame of the grid.
        area: the rectangle to cover, in ``frame`` metres.
        cell_m: grid spacing; default: the true size (the shorter edge) of the pixel of the
            finest tile that holds the frame's origin, the mission's place (with none there,
            of the tile nearest it), measured there. It depends on the frame and the tiles
            only, so the planner's grid and ``check``'s agree cell for cell.
        max_fill_m: voids at most this wide are filled with the highest height around them;
            wider ones are walls.
        wall_m: height given to unknown cells; default: 1 km above the highest terrain.
        max_bytes: the memory bound for the grid's per-cell arrays and for one tile's read.

    Raises:
        DEMError: unreadable data, a tile that cannot be placed on ``frame``, no coverage of
            ``area``, or a grid or a read larger than ``max_bytes`` allows.
    """
    if area.is_empty:
        raise DEMError("the mission area does not overlap the DEM")
    boxes, scales = mosaic.bounds_in(frame.crs), mosaic.pixel_scales(frame.crs)
    tiles = [_Tile(src, box, scale) for src, box, scale in zip(mosaic.sources, boxes, scales)]
    if cell_m is None:
        here = [t.scale.size_m for t in tiles if t.scale.distance_m == 0.0]
        nearest = min(tiles, key=lambda t: (t.scale.distance_m, t.scale.size_m))
        cell_m = min(here) if here else nearest.scale.size_m
    x0 = np.floor(area.xmin_m / cell_m) * cell_m
    y0 = np.ceil(area.ymax_m / cell_m) * cell_m
    cols = max(int(np.ceil((area.xmax_m - x0) / cell_m)), 2)
    rows = max(int(np.ceil((y0 - area.ymin_m) / cell_m)), 2)
    if max(rows, cols) > MAX_GRID_CELLS:
        raise DEMError(f"the mission area is {cols} x {rows} cells of {cell_m:.3g} m; at most {MAX_GRID_CELLS} a side")
    if rows * cols * GRID_BYTES_PER_CELL > max_bytes:
        raise DEMError(
            f"the mission area is {cols} x {rows} cells of {cell_m:.3g} m ({rows * cols / 1e6:.0f} million), "
            f"about {rows * cols * GRID_BYTES_PER_CELL / 1e9:.1f} GB for the planner, more than its "
            f"{max_bytes / 1e9:g} GB bound; plan a smaller area or use a coarser DEM"
        )

    # the source is read under the whole blocks the grid touches, so that each block is warped
    # from the same pixels whatever the grid's extent
    lattice = (round(x0 / cell_m), round(-y0 / cell_m), rows, cols, cell_m, frame.crs)
    block_m = BLOCK_CELLS * cell_m
    by_col, by_row = _blocks(lattice[0], cols), _blocks(lattice[1], rows)
    grid_bounds = (by_col.start * block_m, -by_row.stop * block_m, by_col.stop * block_m, -by_row.start * block_m)
    heights = np.full((rows, cols), np.nan, dtype=np.float64)
    full = np.zeros((rows, cols), dtype=bool)  # cells a finer tile's data covers whole
    in_bounds = np.zeros((rows, cols), dtype=bool)
    covered = np.zeros((rows, cols), dtype=bool)
    void_wall = np.zeros((rows, cols), dtype=bool)
    filled = np.zeros((rows, cols), dtype=bool)
    top_fill = top_wall = None
    levels = _levels(tiles)
    for k, level in enumerate(levels):
        finer = k < len(levels) - 1  # a coarser level may fill what this one lacks
        level_h = heights if k == 0 else np.full((rows, cols), np.nan, dtype=np.float64)
        level_full = np.zeros((rows, cols), dtype=bool) if finer else None
        for i in level:
            if not _overlaps(tiles[i].box, grid_bounds, 2 * cell_m):
                continue
            t = _read_tile(mosaic, tiles[i], frame, lattice, grid_bounds, max_fill_m, max_bytes, finer)
            if t is None:
                continue
            data = (t.code == 2) | (t.code == 3)
            in_bounds |= t.code >= 1
            covered |= data
            void_wall |= t.code == 4
            filled |= (t.code == 3) & ~full
            np.fmax(level_h, t.heights_m, out=level_h)  # fmax ignores NaN: peers give the higher value
            if level_full is not None:  # (a filled void is no finer knowledge: a coarser tile's heights count there)
                level_full |= (t.code == 2) & ~t.missing & np.isfinite(t.heights_m)
            top_fill = max(filter(None, (top_fill, t.top_fill)), default=None)
            top_wall = max(filter(None, (top_wall, t.top_wall)), default=None)
        if k > 0:
            heights = np.where(full, heights, np.fmax(heights, level_h))
        if level_full is not None:
            full |= level_full

    if not in_bounds.any():
        raise DEMError("the DEM does not cover the mission area")
    if not covered.any():
        raise DEMError("the DEM has no data in the mission area")
    known = covered & np.isfinite(heights)
    edge_gap = in_bounds & ~covered & ~void_wall
    if edge_gap.any():
        warnings.warn(
            f"{100 * edge_gap.sum() / in_bounds.sum():.1f} % of the mission area inside the DEM has no "
            "data (nodata reaching the DEM's edge); the planner keeps out of it",
            MavplanWarning,
            stacklevel=2,
        )
    grid = TerrainGrid(heights, float(x0), float(y0), float(cell_m), frame, known)
    n_wall = int((void_wall & ~covered).sum())
    if n_wall:
        where = f" (the widest at least {top_wall[0]:.0f} m, at {grid.latlon_text(*top_wall[1:])})" if top_wall else ""
        warnings.warn(
            f"{n_wall} cells of the mission area lie in DEM voids wider than {max_fill_m:g} m{where}: "
            "too large to fill, they are walls the planner keeps out of and check refuses to fly over",
            MavplanWarning,
            stacklevel=2,
        )
    n_fill = int((filled & known).sum())
    if n_fill:
        where = f" (the highest {top_fill[0]:.1f} m, at {grid.latlon_text(*top_fill[1:])})" if top_fill else ""
        warnings.warn(
            f"filled {n_fill} cells without data (DEM voids at most {max_fill_m:g} m wide) with the highest "
            f"height around each void{where}; they are flown as terrain",
            MavplanWarning,
            stacklevel=2,
        )
    if not known.any():
        raise DEMError("the DEM has no data in the mission area")
    if wall_m is None:
        wall_m = float(heights[known].max()) + 1000.0
    grid.heights_m = np.where(known, heights, wall_m)
    return grid


def _check_read(dem: DemSource, win: Window, max_bytes: float) -> None:
    pixels = int(win.width) * int(win.height)
    if pixels * SRC_BYTES_PER_PIXEL > max_bytes:
        raise DEMError(
            f"DEM {dem.name}: the part under the mission area is {win.width} x {win.height} pixels, about "
            f"{pixels * SRC_BYTES_PER_PIXEL / 1e9:.1f} GB to read, more than the {max_bytes / 1e9:g} GB bound; "
            "plan a smaller area or use a coarser DEM"
        )


def _read_tile(
    mosaic: DemMosaic, tile: _Tile, frame, lattice, grid_bounds, max_fill_m, max_bytes, finer
) -> _TileGrid | None:
    """One tile on the grid ``lattice``: its heights, its codes, and where part of a cell lies off it."""
    dem = tile.src
    # read only the part of the tile under the grid: the cost follows the mission, not the map
    win = dem.window_over(frame.crs, grid_bounds)
    if win is None:
        return None
    _check_read(dem, win, max_bytes)
    src = dem.read_metres(win)
    kinds = fill_of = wide_of = None
    if np.isnan(src).any():
        src, kinds, fill_of, wide_of = _voids(dem, win, src, tile.scale, max_fill_m, max_bytes)
    to_local = mosaic.transformers(dem, frame.crs)[0]
    src_transform, ds_transform, src_crs = dem.ds.window_transform(win), dem.ds.transform, dem.crs
    at_edge = (win.row_off == 0, win.row_off + win.height == dem.ds.height)
    at_edge += (win.col_off == 0, win.col_off + win.width == dem.ds.width)
    name = dem.name

    def warp(a, nodata, how):
        return _warp_blocks(a, src_transform, src_crs, nodata, lattice, how)

    def raise_to(out, values, row_off=win.row_off, col_off=win.col_off):
        _raise_to_pixels(out, values, row_off, col_off, ds_transform, to_local, lattice, name)
        return out

    with gdal_errors(f"cannot resample DEM {dem.path} onto the mission's grid"):
        heights = raise_to(warp(src, np.nan, Resampling.max), src)
        if kinds is None:
            code = warp(np.full(src.shape, 2, np.uint8), 0, Resampling.nearest)
        else:
            code = warp(kinds, 0, Resampling.nearest)
    top_fill = top_wall = None
    if kinds is not None:
        wall = kinds == 4
        if wall.any():  # every cell a void wall overlaps is unknown, not only those it holds the centre of
            code[raise_to(np.zeros(code.shape), np.where(wall, 1.0, np.nan)) > 0] = 4
            top_wall = _top(warp(wide_of, np.nan, Resampling.nearest), code == 4)
        if (kinds == 3).any():
            top_fill = _top(warp(fill_of, np.nan, Resampling.nearest), code == 3)
    missing = None
    if finer:
        # a ring of nodata beyond the tile's own border: cells reaching past it are not whole
        off = np.full((src.shape[0] + 2, src.shape[1] + 2), np.nan)
        off[1:-1, 1:-1] = np.where(np.isnan(src), 1.0, np.nan)
        for side, is_edge in zip(((0, slice(None)), (-1, slice(None)), (slice(None), 0), (slice(None), -1)), at_edge):
            if is_edge:
                off[side] = 1.0
        missing = raise_to(np.zeros(code.shape), off, win.row_off - 1, win.col_off - 1) > 0
    return _TileGrid(heights, code, missing, top_fill, top_wall)


def _top(values: np.ndarray, where: np.ndarray) -> tuple | None:
    """``(value, row, col)`` of the highest finite value where ``where`` holds (None: none)."""
    v = np.where(where & np.isfinite(values), values, -np.inf)
    r, c = np.unravel_index(int(np.argmax(v)), v.shape)
    return (float(v[r, c]), int(r), int(c)) if np.isfinite(v[r, c]) else None


def _voids(dem: DemSource, win: Window, src: np.ndarray, scale: PixelScale, max_fill_m: float, max_bytes: float):
    """The one rule for voids, applied to the source pixels of ``win`` (``src``, NaN: nodata).

    A void is a connected nodata region not reaching the tile's own border (that is its edge).
    One at most ``max_fill_m`` wide along the raster's axes takes the highest height among the
    pixels bordering it; a wider one stays nodata, a wall. The window is grown by that width
    first, so every void reaching into it is seen whole or is known to be too wide: the rule
    gives each void one answer whatever the window, the planner's or ``check``'s.

    Returns:
        ``(heights, kinds, fill_of, wide_of)`` over ``win``: the heights with small voids
        filled; 1 nodata at the edge, 2 data, 3 filled, 4 too wide; each filled pixel's fill;
        each wall pixel's void's width (NaN elsewhere).
    """
    from scipy.ndimage import label

    ds = dem.ds
    grow_c, grow_r = math.ceil(max_fill_m / scale.col_m) + 1, math.ceil(max_fill_m / scale.row_m) + 1
    c0, r0 = max(int(win.col_off) - grow_c, 0), max(int(win.row_off) - grow_r, 0)
    c1 = min(int(win.col_off + win.width) + grow_c, ds.width)
    r1 = min(int(win.row_off + win.height) + grow_r, ds.height)
    big = Window(c0, r0, c1 - c0, r1 - r0)
    _check_read(dem, big, max_bytes)
    a = dem.read_metres(big)
    nodata = np.isnan(a)
    edges = (r0 == 0, r1 == ds.height, c0 == 0, c1 == ds.width)
    kinds = np.where(nodata, 1, 2).astype(np.uint8)
    fill_of = np.full(a.shape, np.nan)
    wide_of = np.full(a.shape, np.nan)
    labels, n = label(nodata & (_inside_mask(nodata, edges) == 1), structure=np.ones((3, 3), bool))
    if n:
        rows, cols = a.shape
        rr, cc = np.nonzero(labels)
        lab = labels[rr, cc]
        r_lo, c_lo = np.full(n + 1, rows), np.full(n + 1, cols)
        r_hi, c_hi = np.full(n + 1, -1), np.full(n + 1, -1)
        np.minimum.at(r_lo, lab, rr)
        np.minimum.at(c_lo, lab, cc)
        np.maximum.at(r_hi, lab, rr)
        np.maximum.at(c_hi, lab, cc)
        wide_m = np.maximum((c_hi - c_lo + 1) * scale.col_m, (r_hi - r_lo + 1) * scale.row_m)
        # reaching a cut of the grown window: wider than max_fill_m, but not seen whole
        cut = ((r_lo == 0) & ~edges[0]) | ((r_hi == rows - 1) & ~edges[1])
        cut |= ((c_lo == 0) & ~edges[2]) | ((c_hi == cols - 1) & ~edges[3])
        # the highest valid pixel among each void's eight-neighbours
        around = np.full(n + 1, -np.inf)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr or dc:
                    here = (slice(max(-dr, 0), rows - max(dr, 0)), slice(max(-dc, 0), cols - max(dc, 0)))
                    there = (slice(max(dr, 0), rows - max(-dr, 0)), slice(max(dc, 0), cols - max(-dc, 0)))
                    lab_there, ok = labels[there], ~nodata[here]
                    ok &= lab_there > 0
                    np.maximum.at(around, lab_there[ok], a[here][ok])
        fill = (wide_m <= max_fill_m) & ~cut & np.isfinite(around)
        fills = fill[lab]
        kinds[rr, cc] = np.where(fills, 3, 4)
        a[rr, cc] = np.where(fills, around[lab], np.nan)
        fill_of[rr, cc] = np.where(fills, around[lab], np.nan)
        wide_of[rr, cc] = np.where(fills, np.nan, wide_m[lab])
    inner = (slice(int(win.row_off) - r0, int(win.row_off) - r0 + int(win.height)),)
    inner += (slice(int(win.col_off) - c0, int(win.col_off) - c0 + int(win.width)),)
    return a[inner], kinds[inner], fill_of[inner], wide_of[inner]


def _raise_to_pixels(out, values, row_off, col_off, transform, to_local, lattice, name) -> None:
    """Raise each cell of ``out`` (the grid ``lattice``) to every finite value of ``values``
    (the source pixels from ``(row_off, col_off)`` on, in the tile's ``transform``) whose
    footprint overlaps it by more than :data:`TOUCH_CELLS`.

    A pixel's footprint is its four corners taken to the frame; the box around them, grown by
    the bound on the corners' interpolation error, is a superset of it. Corners are taken to
    the frame exactly on a lattice of :data:`ANCHOR_PIXELS` anchored on the tile's own pixel
    indices, and interpolated between: each pixel's box depends on its place only, so grids
    of other extents (the planner's, ``check``'s) agree cell for cell.

    Raises:
        DEMError: pixels whose corners cannot be placed in the frame.
    """
    col0, row0, _, _, cell_m, _ = lattice
    s = ANCHOR_PIXELS
    rows, cols = values.shape
    # anchors on block corners, a ring more each side for the second differences
    br0, bc0 = row_off // s - 1, col_off // s - 1
    ar = np.arange(br0, (row_off + rows - 1) // s + 3) * s
    ac = np.arange(bc0, (col_off + cols - 1) // s + 3) * s
    acc, arr = np.meshgrid(ac.astype(float), ar.astype(float))
    with gdal_errors(f"cannot place DEM {name} on the mission's frame"):
        ax, ay = (np.asarray(v, float) for v in to_local.transform(*(transform * (acc, arr))))
    # bilinear interpolation over a block errs by about 1/8 of the second differences across it;
    # twice that bounds it where the map is smooth, and a block where it is not is done exactly
    est = np.zeros((len(ar) - 1, len(ac) - 1))
    for a in (ax, ay):
        d2r = np.abs(a[:-2] - 2 * a[1:-1] + a[2:])
        d2r = np.maximum(d2r[:-1], d2r[1:])
        d2c = np.abs(a[:, :-2] - 2 * a[:, 1:-1] + a[:, 2:])
        d2c = np.maximum(d2c[:, :-1], d2c[:, 1:])
        e = np.maximum(d2r[:, :-1], d2r[:, 1:])[:, 1:-1] + np.maximum(d2c[:-1], d2c[1:])[1:-1]
        est[1:-1, 1:-1] = np.maximum(est[1:-1, 1:-1], np.where(np.isfinite(e), e, np.inf) / 8)
    pad = 2 * est + 1e-6
    exact = ~(pad <= EXACT_ABOVE_CELLS * cell_m)
    exact[0], exact[-1], exact[:, 0], exact[:, -1] = False, False, False, False  # the ring: no pixels
    exact_id = np.full(pad.shape, -1, np.int64)
    bi, bj = np.nonzero(exact)
    exact_id[bi, bj] = np.arange(len(bi))
    k = np.arange(s + 1)
    er = ((bi + br0) * s)[:, None, None] + k[None, :, None] + 0 * k[None, None, :]
    ec = ((bj + bc0) * s)[:, None, None] + 0 * k[None, :, None] + k[None, None, :]
    if len(bi):
        with gdal_errors(f"cannot place DEM {name} on the mission's frame"):
            ex, ey = (
                np.asarray(v, float) for v in to_local.transform(*(transform * (ec.astype(float), er.astype(float))))
            )
        pad[bi, bj] = 1e-6
    else:
        ex = ey = np.zeros((0, s + 1, s + 1))
    values = np.ascontiguousarray(values, float)
    bad, doubts = _raise_kernel(
        out, values, row_off, col_off, s, br0, bc0, ax, ay, pad, exact_id,
        np.ascontiguousarray(ex), np.ascontiguousarray(ey), cell_m, row0, col0, TOUCH_CELLS,
    )  # fmt: skip
    di, dj = np.nonzero(doubts)
    if len(di):
        # a cell within the interpolation's error of a pixel: that pixel's corners exactly
        r = (di + row_off)[:, None] + np.array([0, 0, 1, 1])
        c = (dj + col_off)[:, None] + np.array([0, 1, 1, 0])
        with gdal_errors(f"cannot place DEM {name} on the mission's frame"):
            qx, qy = (
                np.asarray(v, float) for v in to_local.transform(*(transform * (c.astype(float), r.astype(float))))
            )
        v = values[di, dj]
        bad += _raise_exact(out, v, qx, qy, 1e-6, cell_m, row0, col0, TOUCH_CELLS)
    if bad:
        raise DEMError(f"cannot place {bad} pixels of DEM {name} on the mission's frame")


@njit(cache=True, nogil=True)
def _edge_axis(xa, ya, xb, yb, x0, y0, x1, y1, x2, y2, x3, y3):
    """The unit normal of edge a-b, the quadrilateral's extent along it, and the factor that
    gives a square's half-extent along it from its half-side."""
    dx, dy = xb - xa, yb - ya
    n = np.sqrt(dx * dx + dy * dy)
    nx, ny = (-dy / n, dx / n) if n > 0 else (0.0, 0.0)
    d0, d1, d2, d3 = x0 * nx + y0 * ny, x1 * nx + y1 * ny, x2 * nx + y2 * ny, x3 * nx + y3 * ny
    return nx, ny, min(min(d0, d1), min(d2, d3)), max(max(d0, d1), max(d2, d3)), abs(nx) + abs(ny)


@njit(cache=True, nogil=True)
def _apart(axis, xc, yc, half, p) -> bool:
    """Whether ``axis`` separates the quadrilateral (grown by ``p``) from the square at ``(xc, yc)``."""
    nx, ny, lo, hi, k = axis
    d = xc * nx + yc * ny
    return lo - p >= d + half * k or hi + p <= d - half * k


@njit(cache=True, nogil=True)
def _raise_quad(out, v, x0, y0, x1, y1, x2, y2, x3, y3, p, cell, row0, col0, touch) -> bool:
    """Raise to ``v`` each cell of ``out`` that the quadrilateral of corners ``(x0, y0) ..
    (x3, y3)`` (in order round it), off by up to ``p``, surely meets by more than ``touch``
    cells; True if a cell is in doubt (it meets the quadrilateral grown by ``p``, not shrunk).

    The separating axis test: the square's axes and the quadrilateral's edge normals (the box
    alone for a quadrilateral that is not convex, a superset).
    """
    rows, cols = out.shape
    xmin, xmax = min(min(x0, x1), min(x2, x3)), max(max(x0, x1), max(x2, x3))
    ymin, ymax = min(min(y0, y1), min(y2, y3)), max(max(y0, y1), max(y2, y3))
    half = (0.5 - touch) * cell
    g = abs(p)
    c_lo = max(int(np.floor((xmin - g) / cell + touch)) - col0, 0)
    c_hi = min(int(np.ceil((xmax + g) / cell - touch)) - 1 - col0, cols - 1)
    r_lo = max(int(np.floor(-(ymax + g) / cell + touch)) - row0, 0)
    r_hi = min(int(np.ceil(-(ymin - g) / cell - touch)) - 1 - row0, rows - 1)
    lower = False  # most cells the warp already holds at the pixel's height: nothing to test
    for r in range(r_lo, r_hi + 1):
        for c in range(c_lo, c_hi + 1):
            lower |= not out[r, c] >= v
    if not lower:
        return False
    c0 = (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1)
    c1 = (x2 - x1) * (y3 - y2) - (y2 - y1) * (x3 - x2)
    c2 = (x3 - x2) * (y0 - y3) - (y3 - y2) * (x0 - x3)
    c3 = (x0 - x3) * (y1 - y0) - (y0 - y3) * (x1 - x0)
    convex = (c0 >= 0 and c1 >= 0 and c2 >= 0 and c3 >= 0) or (c0 <= 0 and c1 <= 0 and c2 <= 0 and c3 <= 0)
    e0 = _edge_axis(x0, y0, x1, y1, x0, y0, x1, y1, x2, y2, x3, y3)
    e1 = _edge_axis(x1, y1, x2, y2, x0, y0, x1, y1, x2, y2, x3, y3)
    e2 = _edge_axis(x2, y2, x3, y3, x0, y0, x1, y1, x2, y2, x3, y3)
    e3 = _edge_axis(x3, y3, x0, y0, x0, y0, x1, y1, x2, y2, x3, y3)
    doubt = False
    for r in range(r_lo, r_hi + 1):
        yc = -(r + row0 + 0.5) * cell
        for c in range(c_lo, c_hi + 1):
            if out[r, c] >= v:
                continue
            xc = (c + col0 + 0.5) * cell
            for q in (-p, p):  # shrunk: it surely meets; grown: it may
                if xmin - q >= xc + half or xmax + q <= xc - half or ymin - q >= yc + half or ymax + q <= yc - half:
                    continue
                if convex and (
                    _apart(e0, xc, yc, half, q)
                    or _apart(e1, xc, yc, half, q)
                    or _apart(e2, xc, yc, half, q)
                    or _apart(e3, xc, yc, half, q)
                ):
                    continue
                if q == -p:
                    out[r, c] = v
                else:
                    doubt = True
                break
    return doubt


@njit(cache=True, nogil=True)
def _raise_kernel(out, values, row_off, col_off, s, br0, bc0, ax, ay, pad, exact_id, ex, ey, cell, row0, col0, touch):
    """:func:`_raise_to_pixels`'s pass over the pixels, their corners interpolated: returns the
    count of pixels that cannot be placed and where a pixel is in doubt about a cell."""
    lim = 1e15
    bad = 0
    doubts = np.zeros(values.shape, np.bool_)
    px, py = np.empty(4), np.empty(4)
    for i in range(values.shape[0]):
        rr = row_off + i - br0 * s
        bi = rr // s
        t0 = rr - bi * s
        for j in range(values.shape[1]):
            v = values[i, j]
            if v != v:
                continue
            cc = col_off + j - bc0 * s
            bj = cc // s
            u0 = cc - bj * s
            e = exact_id[bi, bj]
            for q in range(4):  # the corners in order round the pixel
                dt = 1 if q >= 2 else 0
                du = 1 if q == 1 or q == 2 else 0
                if e >= 0:
                    px[q] = ex[e, t0 + dt, u0 + du]
                    py[q] = ey[e, t0 + dt, u0 + du]
                else:
                    ft, fu = (t0 + dt) / s, (u0 + du) / s
                    px[q] = (1 - ft) * ((1 - fu) * ax[bi, bj] + fu * ax[bi, bj + 1])
                    px[q] += ft * ((1 - fu) * ax[bi + 1, bj] + fu * ax[bi + 1, bj + 1])
                    py[q] = (1 - ft) * ((1 - fu) * ay[bi, bj] + fu * ay[bi, bj + 1])
                    py[q] += ft * ((1 - fu) * ay[bi + 1, bj] + fu * ay[bi + 1, bj + 1])
            placed = True
            for q in range(4):
                placed &= abs(px[q]) < lim and abs(py[q]) < lim  # False for NaN
            if not placed:
                bad += 1
                continue
            p = pad[bi, bj]
            if _raise_quad(out, v, px[0], py[0], px[1], py[1], px[2], py[2], px[3], py[3], p, cell, row0, col0, touch):
                doubts[i, j] = True
    return bad, doubts


@njit(cache=True, nogil=True)
def _raise_exact(out, values, qx, qy, p, cell, row0, col0, touch):
    """The pixels in doubt again, their corners ``(n, 4)`` transformed exactly: what may meet counts."""
    bad = 0
    for k in range(values.size):
        placed = True
        for q in range(4):
            placed &= abs(qx[k, q]) < 1e15 and abs(qy[k, q]) < 1e15
        if not placed:
            bad += 1
            continue
        x, y = qx[k], qy[k]
        _raise_quad(out, values[k], x[0], y[0], x[1], y[1], x[2], y[2], x[3], y[3], -p, cell, row0, col0, touch)
    return bad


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


class RawPixels:
    """The DEM's own pixels around an area, held in memory for lookups at simulation rates.

    ``at(lat, lon)`` is :func:`pixel_under_m` (the finest tile with data there; NaN: none) without
    a read per call: each tile's window over the area is read once. It pickles (the windows and
    the tiles' CRS as WKT), so a worker process flies over the same ground.
    """

    def __init__(self, mosaic: DemMosaic, lat_deg: Sequence[float], lon_deg: Sequence[float], margin_m: float):
        from pyproj import CRS, Transformer

        lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
        pad_lat = margin_m / 111_000.0
        pad_lon = margin_m / (111_000.0 * max(math.cos(math.radians(float(np.abs(lat).max()))), 0.01))
        box_lat = np.array([lat.min() - pad_lat, lat.max() + pad_lat])
        box_lon = np.array([lon.min() - pad_lon, lon.max() + pad_lon])
        self._tiles = []  # (size, crs wkt or None for geographic, inverse affine, heights)
        for src in sorted(mosaic.sources, key=lambda s: abs(s.ds.transform.a * s.ds.transform.e)):
            with gdal_errors(f"cannot place DEM {src.name} on the mission's frame"):
                gx, gy = np.meshgrid(np.linspace(*box_lon, 9), np.linspace(*box_lat, 9))
                x, y = Transformer.from_crs("EPSG:4326", src.crs, always_xy=True).transform(gx.ravel(), gy.ravel())
            col, row = ~src.ds.transform * (np.asarray(x), np.asarray(y))
            c0, c1 = max(int(np.floor(col.min())) - 1, 0), min(int(np.ceil(col.max())) + 1, src.ds.width)
            r0, r1 = max(int(np.floor(row.min())) - 1, 0), min(int(np.ceil(row.max())) + 1, src.ds.height)
            if c1 <= c0 or r1 <= r0:
                continue
            h = src.read_metres(Window(c0, r0, c1 - c0, r1 - r0))
            inverse = tuple(~src.ds.transform)[:6]
            crs = CRS.from_user_input(src.crs)
            geographic = crs.equals(CRS.from_epsg(4326), ignore_axis_order=True)  # lon/lat already: no transform
            self._tiles.append((None if geographic else crs.to_wkt(), inverse, c0, r0, np.ascontiguousarray(h)))
        self._transformers: dict = {}

    def __getstate__(self) -> dict:
        return {"_tiles": self._tiles, "_transformers": {}}

    def _to_tile(self, wkt: str | None, lat, lon):
        if wkt is None:
            return lon, lat
        if wkt not in self._transformers:
            from pyproj import Transformer

            self._transformers[wkt] = Transformer.from_crs("EPSG:4326", wkt, always_xy=True)
        return self._transformers[wkt].transform(lon, lat)

    def many(self, lat_deg, lon_deg) -> np.ndarray:
        """The pixel under each point (NaN where no tile has data)."""
        lat, lon = np.atleast_1d(np.asarray(lat_deg, float)), np.atleast_1d(np.asarray(lon_deg, float))
        out = np.full(lat.shape, np.nan)
        for wkt, (a, b, c, d, e, f), c0, r0, h in self._tiles:
            todo = np.isnan(out)
            if not todo.any():
                break
            x, y = self._to_tile(wkt, lat[todo], lon[todo])
            col = np.floor(a * np.asarray(x) + b * np.asarray(y) + c).astype(np.int64) - c0
            row = np.floor(d * np.asarray(x) + e * np.asarray(y) + f).astype(np.int64) - r0
            inside = (col >= 0) & (col < h.shape[1]) & (row >= 0) & (row < h.shape[0])
            vals = np.full(col.shape, np.nan)
            vals[inside] = h[row[inside], col[inside]]
            out[np.flatnonzero(todo)] = vals
        return out

    def at(self, lat_deg: float, lon_deg: float) -> float:
        """The pixel under one point, metres (NaN: none)."""
        for wkt, (a, b, c, d, e, f), c0, r0, h in self._tiles:
            x, y = self._to_tile(wkt, lat_deg, lon_deg)
            col, row = math.floor(a * x + b * y + c) - c0, math.floor(d * x + e * y + f) - r0
            if 0 <= col < h.shape[1] and 0 <= row < h.shape[0]:
                v = float(h[row, col])
                if math.isfinite(v):
                    return v
        return math.nan

    __call__ = at
