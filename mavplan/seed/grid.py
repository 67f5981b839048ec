"""The seed's grid search: the cells it may not cross, the A* line through the others, and why there is none.

Cells outside the DEM's data, and cells within a danger zone grown by the room a turn takes,
are closed (:func:`closed_cells`). A* over the open cells (8 neighbours, each step weighted by
the terrain under it) finds the line, which is then straightened where a straight line is clear
and costs little more (:func:`_route`). Where A* finds no way, :func:`_enclosure` says which end
is shut in, and by what.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..problem import Problem
from .errors import NoPathError

#: a straight shortcut may cost this much more than the cells it replaces
SHORTCUT_SLACK = 0.03


@njit(cache=True, nogil=True)
def _astar(weight, start, goal, cell):
    """A* over an 8-connected grid; ``weight`` per cell (inf: closed). Returns the parent of each cell (-2: unseen)."""
    rows, cols = weight.shape
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -2, np.int64)
    closed = np.zeros(n, np.bool_)
    heap_k = np.empty(n + 16)
    heap_v = np.empty(n + 16, np.int64)
    size = 0
    gr, gc = goal // cols, goal % cols
    g[start] = 0.0
    parent[start] = -1
    heap_k[0], heap_v[0] = 0.0, start
    size = 1
    dr = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    dc = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    sq2 = np.sqrt(2.0)
    while size:
        v = heap_v[0]  # pop the smallest
        size -= 1
        if size:
            last_k, last_v = heap_k[size], heap_v[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and heap_k[c + 1] < heap_k[c]:
                    c += 1
                if heap_k[c] >= last_k:
                    break
                heap_k[i], heap_v[i] = heap_k[c], heap_v[c]
                i = c
            heap_k[i], heap_v[i] = last_k, last_v
        if closed[v]:
            continue
        closed[v] = True
        if v == goal:
            break
        r, c0 = v // cols, v % cols
        for q in range(8):
            rr, cc = r + dr[q], c0 + dc[q]
            if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
                continue
            u = rr * cols + cc
            if closed[u] or not np.isfinite(weight[rr, cc]):
                continue
            step = (sq2 if dr[q] != 0 and dc[q] != 0 else 1.0) * cell * 0.5 * (weight[r, c0] + weight[rr, cc])
            cand = g[v] + step
            if cand < g[u]:
                g[u] = cand
                parent[u] = v
                h = cell * max(abs(rr - gr), abs(cc - gc)) + (sq2 - 1.0) * cell * min(abs(rr - gr), abs(cc - gc))
                if size == heap_k.shape[0]:  # grow the heap (cells are pushed again when improved)
                    bigger_k = np.empty(2 * size)
                    bigger_v = np.empty(2 * size, np.int64)
                    bigger_k[:size], bigger_v[:size] = heap_k, heap_v
                    heap_k, heap_v = bigger_k, bigger_v
                i = size  # push
                size += 1
                k = cand + h
                while i > 0:
                    p = (i - 1) // 2
                    if heap_k[p] <= k:
                        break
                    heap_k[i], heap_v[i] = heap_k[p], heap_v[p]
                    i = p
                heap_k[i], heap_v[i] = k, u
    return parent, g


@njit(cache=True, nogil=True)
def _line_cost(weight, c0, r0, c1, r1, cell):
    """Weighted cost of the straight line between two cell centres (inf if it touches a closed cell)."""
    dc, dr = c1 - c0, r1 - r0
    length = np.sqrt(dc * dc + dr * dr) * cell
    n = max(int(np.ceil(max(abs(dc), abs(dr)) * 4)), 1)
    total = 0.0
    for s in range(n + 1):
        f = s / n
        c, r = c0 + dc * f, r0 + dr * f
        # a line between cell centres passes through the cells around each point: all must be open
        for cc in (int(np.floor(c)), int(np.ceil(c))):
            for rr in (int(np.floor(r)), int(np.ceil(r))):
                if not np.isfinite(weight[rr, cc]):
                    return np.inf
        total += weight[int(round(r)), int(round(c))]
    return total / (n + 1) * length


@njit(cache=True, nogil=True)
def _straighten(weight, cells, g, cell):
    """String-pulling: from each kept cell, the farthest later cell a straight line reaches if it costs no
    more than :data:`SHORTCUT_SLACK` above the cells it replaces. Returns the kept indices."""
    n = cells.shape[0]
    keep = [0]
    i = 0
    while i < n - 1:
        best = i + 1
        for j in range(n - 1, i + 1, -1):
            line = _line_cost(
                weight, float(cells[i, 1]), float(cells[i, 0]), float(cells[j, 1]), float(cells[j, 0]), cell
            )
            if line <= (g[j] - g[i]) * (1.0 + SHORTCUT_SLACK):
                best = j
                break
        keep.append(best)
        i = best
    return np.array(keep)


def closed_cells(problem: Problem, margin_m: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Cells the seed may not cross, the zone each closed cell is closed by (-1: no DEM data), and the growth.

    Zones are grown by ``margin_m`` (default: the room a turn takes, the larger of the turn
    radius and WP_RADIUS, plus a cell).
    """
    t = problem.terrain
    lim = problem.limits
    grow = max(problem.turn_radius_m, lim.wp_radius_m) + t.cell_m if margin_m is None else margin_m
    rows, cols = t.shape
    xs = t.x0_m + (np.arange(cols) + 0.5) * t.cell_m
    ys = t.y0_m - (np.arange(rows) + 0.5) * t.cell_m
    by = np.full((rows, cols), -2, np.int64)
    if t.known is not None:
        by[~t.known] = -1

    def window(x: float, y: float, reach: float) -> tuple[slice, slice]:
        """The rows and columns whose cell centres may lie within ``reach`` of (x, y)."""
        c0, c1 = np.searchsorted(xs, [x - reach, x + reach])
        r0, r1 = np.searchsorted(-ys, [-(y + reach), -(y - reach)])
        return slice(r0, r1 + 1), slice(c0, c1 + 1)

    open_near = np.zeros((rows, cols), bool)
    for x, y in (problem.start_m[:2], problem.goal_m[:2]):
        r, c = window(x, y, grow + t.cell_m)
        open_near[r, c] |= np.hypot(xs[None, c] - x, ys[r, None] - y) <= grow + t.cell_m
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        r, c = window(zx, zy, d / 2 + grow)  # only the cells near the zone: the rest stay open
        dist = np.hypot(xs[None, c] - zx, ys[r, None] - zy)
        inside = dist < d / 2 + grow
        inside &= ~open_near[r, c] | (dist < d / 2 + t.cell_m)  # near start and goal only the zone itself
        sub = by[r, c]
        sub[inside & (sub == -2)] = q
    return by != -2, by, grow


def _route(problem: Problem, weight, line_weight, a_m, b_m, closed, by, grow) -> np.ndarray:
    """The straightened A* line ``(K, 2)`` from ``a_m`` to ``b_m`` (exact ends), in metres."""

    t = problem.terrain
    col, row = t.fractional_index(np.array([a_m[0], b_m[0]]), np.array([a_m[1], b_m[1]]))
    rows, cols = t.shape
    ends = [(int(np.clip(round(r), 0, rows - 1)), int(np.clip(round(c), 0, cols - 1))) for c, r in zip(col, row)]
    for (r, c), name in zip(ends, ("start", "goal")):
        if by[r, c] == -1:
            raise NoPathError(f"no path: the {name} is in a cell the DEM has no data for")
        if not np.isfinite(weight[r, c]):  # beside a zone (the ends lie outside every zone): leave from it
            weight, line_weight = weight.copy(), line_weight.copy()
            weight[r, c] = line_weight[r, c] = 1.0
    start, goal = ends[0][0] * cols + ends[0][1], ends[1][0] * cols + ends[1][1]
    parent, g = _astar(weight, start, goal, t.cell_m)
    if parent[goal] == -2:
        raise NoPathError(_enclosure(problem, closed, by, grow, parent, ends))
    cells = [goal]
    while cells[-1] != start:
        cells.append(int(parent[cells[-1]]))
    cells = np.array([(v // cols, v % cols) for v in cells[::-1]])
    g_path = g[cells[:, 0] * cols + cells[:, 1]]
    corners = cells[_straighten(line_weight, cells.astype(np.int64), g_path, t.cell_m)]
    xy = np.column_stack([t.x0_m + (corners[:, 1] + 0.5) * t.cell_m, t.y0_m - (corners[:, 0] + 0.5) * t.cell_m])
    xy[0], xy[-1] = a_m, b_m
    return xy


def _enclosure(problem: Problem, closed, by, grow, parent, ends) -> str:
    """Why A* found no way: which end is shut in, and by which zones (or missing data)."""
    # the end whose region is closed off: the start's, unless the goal's is the smaller
    from scipy.ndimage import binary_dilation, label

    free = ~closed
    labels, _ = label(free, structure=np.ones((3, 3)))
    regions = [labels[r, c] for r, c in ends]
    sizes = [int((labels == reg).sum()) for reg in regions]
    which = 0 if sizes[0] <= sizes[1] else 1
    region = labels == regions[which]
    rim = binary_dilation(region, structure=np.ones((3, 3))) & ~region
    causes = set(by[rim].tolist())
    names = [_zone_name(problem, q) for q in sorted(c for c in causes if c >= 0)]
    end = ("start", "goal")[which]
    parts = []
    if names:
        parts.append(f"danger zone{'s' if len(names) > 1 else ''} {', '.join(names)}")
    if -1 in causes:
        parts.append("missing DEM data")
    if not parts:
        parts.append("the edge of the mission area")
    return (
        f"no path: the {end} is shut in by {' and '.join(parts)} (zones kept {grow:.0f} m clear, the room a turn takes)"
    )


def _zone_name(problem: Problem, q: int) -> str:
    z = problem.zones[q] if q < len(problem.zones) else None
    return z.name if z is not None and z.name else f"#{q + 1}"
