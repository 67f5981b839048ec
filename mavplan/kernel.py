"""The compiled cost kernel: every cost term for a whole swarm in one pass.

numba (``@njit(cache=True)``) compiles each function at its first call and caches the machine
code beside this file, so later processes load only the functions they call (the paper's
model is not loaded by a default plan). :class:`mavplan.cost.PathCost` passes every argument
with one fixed type (float64 and float32 arrays, floats, bools), so each has one compiled
version.

Two models of collision (:mod:`mavplan.cost` has the definitions):

* :func:`flight_terms`, the default: each particle's path is laid out as the mission
  ArduPlane flies (:func:`mavplan.flown.lay_out`: climb-out, legs, turns, the loiter or return
  at the end) and judged by :func:`mavplan.flightpath.evaluate_flight`, the very function
  ``check`` uses;
* :func:`swarm_terms`, the paper's: each leg walked cell by cell with an exact fixed-point
  Bresenham loop; ``tests/reference_cost.py`` is the numpy reference it must equal.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import flightpath as fp
from . import flown
from .flightpath import zone_fraction as _zone_fraction


@njit(cache=True, nogil=True)
def _floor_half_up(v: float) -> int:
    return int(np.floor(v + 0.5))


@njit(cache=True, nogil=True, inline="always")
def _leg_cells(cols, rows, x0, y0, cell, ax, ay, bx, by):
    """Integer Bresenham set-up of a leg: start cell, steps, unit moves along the major and minor axes."""
    c0 = _floor_half_up((ax - x0) / cell - 0.5)
    r0 = _floor_half_up((y0 - ay) / cell - 0.5)
    c1 = _floor_half_up((bx - x0) / cell - 0.5)
    r1 = _floor_half_up((y0 - by) / cell - 0.5)
    dc, dr = c1 - c0, r1 - r0
    sc = 1 if dc > 0 else (-1 if dc < 0 else 0)
    sr = 1 if dr > 0 else (-1 if dr < 0 else 0)
    if abs(dc) >= abs(dr):
        steps, minor, mc, mr, nc, nr = abs(dc), abs(dr), sc, 0, 0, sr
    else:
        steps, minor, mc, mr, nc, nr = abs(dr), abs(dc), 0, sr, sc, 0
    inside = min(c0, c1) >= 0 and max(c0, c1) < cols and min(r0, r1) >= 0 and max(r0, r1) < rows
    return c0, r0, c1, r1, steps, minor, mc, mr, nc, nr, inside


@njit(cache=True, nogil=True, inline="always")
def _minor_fixed_point(steps, minor):
    """Start and increment, in 32.32 fixed point, of the minor offset ``round(k * minor / steps)``.

    ``(pos + k * inc) >> 32`` equals ``floor((2 k minor + steps) / (2 steps))`` exactly for
    steps < 46341: rounding the increment up overshoots by less than ``steps / 2**32``, less
    than the smallest distance ``1 / (2 steps)`` of a non-integer offset from the next integer.
    It keeps the walk free of a loop-carried remainder, so iterations overlap.
    """
    return np.int64(1) << 31, ((np.int64(minor) << 32) + steps - 1) // steps


@njit(cache=True, nogil=True, inline="always")
def _clamped(surface, r, c):
    rows, cols = surface.shape
    return surface[min(max(r, 0), rows - 1), min(max(c, 0), cols - 1)]


@njit(cache=True, nogil=True)
def _under_cells(surface, x0, y0, cell, clearance, ax, ay, az, bx, by, bz):
    """Cells of the Bresenham walk from a to b below terrain + clearance, and the number of cells.

    Step k's minor coordinate is ``round(k * minor / steps)`` (halves away from the start),
    exact in fixed point (:func:`_minor_fixed_point`); the cell index moves by strides, with
    no branch on the axis. A cell is compared with the leg's altitude at its step (eq. 10).
    """
    rows, cols = surface.shape
    c, r, c1, r1, steps, minor, mc, mr, nc, nr, inside = _leg_cells(cols, rows, x0, y0, cell, ax, ay, bx, by)
    if steps == 0:
        return int(az < _clamped(surface, r, c) + clearance), 1
    dzs = (bz - az) * (1.0 / steps)  # as the reference computes it: exact ties agree
    under = int(az < _clamped(surface, r, c) + clearance) + int(bz < _clamped(surface, r1, c1) + clearance)
    pos, inc = _minor_fixed_point(steps, minor)
    if inside:
        flat = surface.ravel()
        start = r * cols + c
        major_stride, minor_stride = mr * cols + mc, nr * cols + nc
        for k in range(1, steps):
            idx = start + k * major_stride + ((pos + k * inc) >> 32) * minor_stride
            under += az + dzs * k < flat[idx] + clearance
    else:  # a leg leaving the grid: its cells are clamped to the edge
        for k in range(1, steps):
            off = (pos + k * inc) >> 32
            under += az + dzs * k < _clamped(surface, r + k * mr + off * nr, c + k * mc + off * nc) + clearance
    return under, steps + 1


@njit(cache=True, nogil=True)
def swarm_terms(paths, surface, x0, y0, cell, clearance, zones, direct_m, zone_sum_m, z_min, z_max, penalty):
    """The paper's cost terms ``(N, 6)`` of paths ``(N, M, 3)``: eq. 3's length, altitude,
    collision (eq. 10, the Bresenham cells) and danger (eq. 8); no turn or climb terms."""
    n, m, _ = paths.shape
    out = np.zeros((n, 6))
    n_zones = zones.shape[0]
    for i in range(n):
        traj = 0.0
        alt = 0.0
        inside_m = 0.0
        under_m = 0.0
        for j in range(m - 1):
            ax, ay, az = paths[i, j, 0], paths[i, j, 1], paths[i, j, 2]
            bx, by, bz = paths[i, j + 1, 0], paths[i, j + 1, 1], paths[i, j + 1, 2]
            leg = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
            traj += leg
            alt += leg * (az + bz) / 2.0
            for q in range(n_zones):
                inside_m += _zone_fraction(ax, ay, bx, by, zones[q, 0], zones[q, 1], zones[q, 2] / 2.0) * leg
            under, cells = _under_cells(surface, x0, y0, cell, clearance, ax, ay, az, bx, by, bz)
            under_m += under * leg / cells
        safe = traj if traj > 0.0 else 1.0
        out[i, 0] = max(0.0, 1.0 - direct_m / safe)
        out[i, 1] = (alt / safe - z_min) / (z_max - z_min)
        out[i, 2] = penalty + under_m / safe if under_m > 0.0 else 0.0
        out[i, 3] = min(1.0, inside_m / zone_sum_m) if zone_sum_m > 0.0 else 0.0
    return out


@njit(cache=True, nogil=True)
def bare_walk(paths, surface, x0, y0, cell, clearance):
    """The floor every evaluation pays: walk each leg's Bresenham cells and compare the leg's
    altitude with the terrain, nothing else (no zones, no corridor, no clamping: legs must
    stay on the grid). Returns the cells walked and how many were under terrain + clearance.
    """
    n, m, _ = paths.shape
    rows, cols = surface.shape
    flat = surface.ravel()
    total = 0
    hits = 0
    for i in range(n):
        for j in range(m - 1):
            ax, ay, az = paths[i, j, 0], paths[i, j, 1], paths[i, j, 2]
            bx, by, bz = paths[i, j + 1, 0], paths[i, j + 1, 1], paths[i, j + 1, 2]
            c, r, _, _, steps, minor, mc, mr, nc, nr, _ = _leg_cells(cols, rows, x0, y0, cell, ax, ay, bx, by)
            s = max(steps, 1)
            dz = (bz - az) / s
            start = r * cols + c
            major_stride, minor_stride = mr * cols + mc, nr * cols + nc
            pos, inc = _minor_fixed_point(s, minor)
            for k in range(steps + 1):
                idx = start + k * major_stride + ((pos + k * inc) >> 32) * minor_stride
                hits += az + dz * k < flat[idx] + clearance
            total += steps + 1
    return total, hits


@njit(cache=True, nogil=True)
def flight_terms(paths, ground, clearance, zones, direct_m, zone_sum_m, z_min, z_max, penalty, cfg, flyable, spare):
    """The cost terms ``(N, 6)`` of paths ``(N, M, 3)`` judged as flown (:func:`mavplan.flown.lay_out`,
    then :func:`mavplan.flightpath.evaluate_flight`): eq. 3's length and altitude over the path, then
    collision, danger, turn and climb, each ``penalty`` plus a normalised violation when violated.

    ``spare`` (clearance m, zone m, turn m, gradient share) asks that much more of each limit
    than ``check`` does, without changing the geometry: zeros judge exactly as ``check``."""
    n, mm, _ = paths.shape
    clearance = clearance + spare[0]
    zones = zones.copy()
    zones[:, 2] += 2.0 * spare[1]
    room = flown.new_flight(cfg, mm + 1)
    legs = np.zeros((mm, fp.N_FIELDS))
    out = np.zeros((n, 6))
    for i in range(n):
        path = paths[i]
        flight = flown.lay_out(path, cfg, room)
        pts = flight.pts
        f = pts.shape[0]
        table = legs[: f - 1]
        climb_out = fp.evaluate_flight(flight, ground, clearance, zones, table)
        traj = 0.0
        alt = 0.0
        for j in range(mm - 1):
            leg = np.sqrt(
                (path[j + 1, 0] - path[j, 0]) ** 2
                + (path[j + 1, 1] - path[j, 1]) ** 2
                + (path[j + 1, 2] - path[j, 2]) ** 2
            )
            traj += leg
            alt += leg * (path[j, 2] + path[j + 1, 2]) / 2.0
        safe = traj if traj > 0.0 else 1.0
        under, inside, need_sum, overlap, dz_sum, excess = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        under += climb_out[fp.UNDER]
        bad = not fp.climb_out_ok(-climb_out[fp.SHORTFALL]) or climb_out[fp.OFF_DEM] > 0.0
        for j in range(f - 1):
            row = table[j]
            under += row[fp.UNDER]
            inside += row[fp.ZONE]
            bad = bad or not fp.clearance_ok(row[fp.SHORTFALL]) or row[fp.OFF_DEM] > 0.0
            need = row[fp.RUN] - row[fp.TURN_ROOM] + row[fp.TURN_NEEDED] + spare[2]
            need_sum += need
            if not fp.turn_ok(row[fp.TURN_NEEDED], row[fp.TURN_ROOM], spare[2]):
                overlap += min(row[fp.TURN_NEEDED] + spare[2] - row[fp.TURN_ROOM], need)
            dz = abs(pts[j + 1, 2] - pts[j, 3])
            dz_sum += dz
            g = abs(row[fp.GRADIENT])
            if not fp.gradient_ok(g, row[fp.GRADIENT_LIMIT], spare[3]):
                limit = row[fp.GRADIENT_LIMIT] * (1.0 - spare[3])
                flown_m = dz / g if g < 1e299 else 0.0
                excess += dz - limit * flown_m
        out[i, 0] = max(0.0, 1.0 - direct_m / safe)
        out[i, 1] = (alt / safe - z_min) / (z_max - z_min)
        if bad:
            out[i, 2] = penalty + max(under, 1e-3 * safe) / safe
        if inside > 0.0:
            out[i, 3] = penalty + (min(1.0, inside / zone_sum_m) if zone_sum_m > 0.0 else 1.0)
        if flyable:
            if overlap > 0.0:
                out[i, 4] = penalty + overlap / need_sum if need_sum > 0.0 else penalty + 1.0
            if excess > 0.0:
                out[i, 5] = penalty + (excess / dz_sum if dz_sum > 0.0 else 1.0)
    return out
