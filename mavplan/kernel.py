"""The compiled cost kernel: every cost term for a whole swarm in one pass.

numba (``@njit(cache=True)``) compiles it the first time this module is imported and caches
the machine code beside this file, so later processes load it in a fraction of a second.
Each leg is walked cell by cell with an exact fixed-point Bresenham loop (no arrays per
leg), so the work is the cells the legs cross, whatever the size of the map. The
definitions are in :mod:`mavplan.cost`'s docstring; ``tests/reference_cost.py`` is the
numpy reference the tests hold it equal to.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
def _under_cells(surface, x0, y0, cell, clearance, corridor, ax, ay, az, bx, by, bz):
    """Cells of the Bresenham walk from a to b below terrain + clearance, and the number of cells.

    Step k's minor coordinate is ``round(k * minor / steps)`` (halves away from the start),
    exact in fixed point (:func:`_minor_fixed_point`); the cell index moves by strides, with
    no branch on the axis. A cell is compared at the leg's lowest altitude across its step (corridor) or at
    its altitude there (the paper's model). The two end cells, whose steps the leg's ends
    cut, are done apart from the loop.
    """
    rows, cols = surface.shape
    c, r, c1, r1, steps, minor, mc, mr, nc, nr, inside = _leg_cells(cols, rows, x0, y0, cell, ax, ay, bx, by)
    dz = bz - az
    if steps == 0:
        z = min(az, az + 0.5 * dz) if corridor else az
        return int(z < _clamped(surface, r, c) + clearance), 1
    inv_s = 1.0 / steps
    half = 0.5 * abs(dz) * inv_s if corridor else 0.0  # a step's lowest point: half a step down
    z_first = min(az, az + 0.5 * dz * inv_s) if corridor else az
    z_last = min(az + dz * ((steps - 0.5) * inv_s), bz) if corridor else bz
    under = int(z_first < _clamped(surface, r, c) + clearance) + int(z_last < _clamped(surface, r1, c1) + clearance)
    base = az - half
    dzs = dz * inv_s
    pos, inc = _minor_fixed_point(steps, minor)
    if inside:
        flat = surface.ravel()
        start = r * cols + c
        major_stride, minor_stride = mr * cols + mc, nr * cols + nc
        for k in range(1, steps):
            idx = start + k * major_stride + ((pos + k * inc) >> 32) * minor_stride
            under += base + dzs * k < flat[idx] + clearance
    else:  # a leg leaving the grid: its cells are clamped to the edge
        for k in range(1, steps):
            off = (pos + k * inc) >> 32
            under += base + dzs * k < _clamped(surface, r + k * mr + off * nr, c + k * mc + off * nc) + clearance
    return under, steps + 1


@njit(cache=True, nogil=True)
def _zone_fraction(ax, ay, bx, by, zx, zy, radius):
    """Fraction of the horizontal segment a-b inside the circle (1 or 0 for a leg on the spot)."""
    dx, dy = bx - ax, by - ay
    fx, fy = ax - zx, ay - zy
    qa = dx * dx + dy * dy
    qc = fx * fx + fy * fy - radius * radius
    if qa <= 0.0:
        return 1.0 if qc < 0.0 else 0.0
    qb = 2.0 * (fx * dx + fy * dy)
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return 0.0
    root = np.sqrt(disc)
    t1 = min(max((-qb - root) / (2.0 * qa), 0.0), 1.0)
    t2 = min(max((-qb + root) / (2.0 * qa), 0.0), 1.0)
    return t2 - t1


@njit(cache=True, nogil=True)
def turn_room(ux, uy, vx, vy, radius, wp_radius):
    """Distance before a waypoint at which the aircraft leaves the polyline to turn from
    direction u to direction v (unit vectors): the fillet ``R tan(theta / 2)``, or ArduPlane's
    early turn ``WP_RADIUS * min(theta / 90 deg, 1)`` (AP_L1_Control::turn_distance) if larger."""
    cross = ux * vy - uy * vx
    dot = ux * vx + uy * vy
    theta = np.arctan2(abs(cross), dot)
    tan_half = abs(cross) / (1.0 + dot) if dot > -1.0 + 1e-12 else 1e7  # a hairpin: no room is enough
    return max(radius * tan_half, wp_radius * min(theta / (0.5 * np.pi), 1.0))


@njit(cache=True, nogil=True, inline="always")
def _climb_out_end(ax, ay, bx, by, run_m):
    """Where the climb-out of ``run_m`` from a towards b ends (at b if the leg is shorter)."""
    dx, dy = bx - ax, by - ay
    d = np.sqrt(dx * dx + dy * dy)
    f = min(run_m / d, 1.0) if d > 0.0 else 0.0
    return ax + dx * f, ay + dy * f


@njit(cache=True, nogil=True)
def _flyability(path, limits):
    """Normalised violations (turn, climb) of one path; 0 where the aircraft can fly it.

    ``limits``: turn radius, WP_RADIUS, climb and sink gradients, and the climb-out run
    from home that the first leg must give up before it starts. A leg must hold the turn
    room of both its ends; the turn violation is the overlap summed over legs over the
    room asked for. A leg must not climb or sink more steeply than the gradients over the
    run it has; the climb violation is the excess height over the height changed.
    """
    radius, wp_radius, climb, sink, takeoff = limits[0], limits[1], limits[2], limits[3], limits[4]
    m = path.shape[0]
    need_sum = 0.0
    overlap = 0.0
    dz_sum = 0.0
    excess = 0.0
    e_start = takeoff  # room used at the start of the current leg
    for j in range(m - 1):
        dx, dy = path[j + 1, 0] - path[j, 0], path[j + 1, 1] - path[j, 1]
        run = np.sqrt(dx * dx + dy * dy)
        e_end = 0.0
        if j + 2 < m and run > 0.0:
            nx, ny = path[j + 2, 0] - path[j + 1, 0], path[j + 2, 1] - path[j + 1, 1]
            nrun = np.sqrt(nx * nx + ny * ny)
            if nrun > 0.0:
                e_end = turn_room(dx / run, dy / run, nx / nrun, ny / nrun, radius, wp_radius)
        need = e_start + e_end
        need_sum += need
        overlap += max(0.0, min(need - run, need))
        dz = path[j + 1, 2] - path[j, 2]
        flown = max(run - (takeoff if j == 0 else 0.0), 0.0)
        dz_sum += abs(dz)
        excess += max(0.0, abs(dz) - (climb if dz > 0.0 else sink) * flown)
        e_start = e_end
    v_turn = overlap / need_sum if need_sum > 0.0 and overlap > 0.0 else 0.0
    v_climb = excess / dz_sum if dz_sum > 0.0 and excess > 0.0 else 0.0
    return v_turn, v_climb


# Explicit signatures: compiled (or loaded from numba's cache) when this module is imported,
# not at the first evaluation inside a timed plan.
@njit(
    "float64[:, ::1](float64[:, :, ::1], float32[:, ::1], float64, float64, float64, float64, boolean, "
    "float64[:, ::1], float64, float64, float64, float64, float64, float64[::1])",
    cache=True,
    nogil=True,
)
def swarm_terms(
    paths, surface, x0, y0, cell, clearance, corridor, zones, direct_m, zone_sum_m, z_min, z_max, penalty, limits
):
    """The cost terms ``(N, 6)`` of paths ``(N, M, 3)``: eq. 3's length, altitude, collision and
    danger, then the turn and climb terms (0 when ``limits`` is empty: the paper's model)."""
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
            if j == 0 and limits.shape[0] and limits[4] > 0.0:
                # the first leg is flown from the end of the climb-out, at the start altitude
                ax, ay = _climb_out_end(ax, ay, bx, by, limits[4])
            under, cells = _under_cells(surface, x0, y0, cell, clearance, corridor, ax, ay, az, bx, by, bz)
            under_m += under * leg / cells
        safe = traj if traj > 0.0 else 1.0
        out[i, 0] = max(0.0, 1.0 - direct_m / safe)
        out[i, 1] = (alt / safe - z_min) / (z_max - z_min)
        out[i, 2] = penalty + under_m / safe if under_m > 0.0 else 0.0
        out[i, 3] = min(1.0, inside_m / zone_sum_m) if zone_sum_m > 0.0 else 0.0
        if limits.shape[0]:
            v_turn, v_climb = _flyability(paths[i], limits)
            out[i, 4] = penalty + v_turn if v_turn > 0.0 else 0.0
            out[i, 5] = penalty + v_climb if v_climb > 0.0 else 0.0
    return out


@njit(
    "UniTuple(int64, 2)(float64[:, :, ::1], float32[:, ::1], float64, float64, float64, float64)",
    cache=True,
    nogil=True,
)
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
