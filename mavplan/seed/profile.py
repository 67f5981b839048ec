"""The seed's altitude profile: the ground it must clear along its line, the lowest profile
over that within the climb and sink gradients, and the fewest breakpoints close above it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..flightpath import CATCH_UP_LAGS, deficit_after, turn_room
from ..problem import Problem
from ..terrain import max_3x3  # (scipy's maximum_filter is the same, but its import costs 0.2 s a plan)


@njit(cache=True, nogil=True)
def profile(need, ds, climb, sink, z_start, z_goal):
    """The lowest altitudes ``>= need`` whose climbs and sinks between samples ``ds`` apart stay
    within the gradients, starting no lower than ``z_start`` and ending no lower than ``z_goal``."""
    n = need.shape[0]
    b = need.copy()
    b[0] = max(b[0], z_start)
    b[n - 1] = max(b[n - 1], z_goal)
    for i in range(n - 2, -1, -1):  # backward: to be at b[i+1] later, be no lower than climbing allows
        b[i] = max(b[i], b[i + 1] - climb * ds[i])
    p = b.copy()
    for i in range(1, n):  # forward: from p[i-1] the aircraft cannot sink faster
        p[i] = max(b[i], p[i - 1] - sink * ds[i - 1])
    return p


def lagged_profile(need, s, ds, climb, sink, z_start, z_goal, lag_m, rounds: int = 4):
    """:func:`profile`, for an aircraft that flies its climbs ``lag_m`` behind their line
    (TECS_HDEM_TCONST, :func:`mavplan.air.climb_lag_m`): wherever the profile climbs, and for
    :data:`~mavplan.flightpath.CATCH_UP_LAGS` lags after, it needs ``climb * lag_m`` more (the most
    a climb at the design gradient falls behind). Repeated until the climbing stretches settle
    (raising the need can start a climb earlier)."""
    p = profile(need, ds, climb, sink, z_start, z_goal)
    extra = climb * lag_m
    if extra <= 0.0:
        return p
    rising = np.zeros(len(p), bool)
    for _ in range(rounds):
        up = np.zeros(len(p), bool)
        up[1:] = np.diff(p) > 1e-6
        ends = s[up]  # each climbing sample, and the catch-up after it
        behind = up.copy()
        if len(ends):
            k = np.searchsorted(ends, s, side="right") - 1
            behind |= (k >= 0) & (s - ends[np.maximum(k, 0)] <= CATCH_UP_LAGS * lag_m)
        if np.array_equal(behind, rising):
            break
        rising = behind
        p = profile(np.where(rising, need + extra, need), ds, climb, sink, z_start, z_goal)
    return p


def climb_lags(x, s, keep, alts, lag_m: float) -> np.ndarray:
    """How far below the seed's polyline (breakpoints ``keep`` at ``alts``) the aircraft flies at each
    sample: as :func:`mavplan.flightpath.climb_deficits` judges the flown path, each climb is flown behind
    its line (settling to ``gradient * lag_m``) and made up on level legs and descents."""
    out = np.zeros(len(s))
    c = 0.0
    for i in range(len(keep) - 1):
        a, b = keep[i], keep[i + 1]
        dz, dx = alts[i + 1] - alts[i], x[b] - x[a]
        target = min(dz / dx * lag_m, dz) if dz > 0.0 and dx > 0.0 else 0.0
        pos = x[a : b + 1] - x[a]
        here = np.array([deficit_after(c, target, lag_m, d) for d in pos])
        # the kernel judges in pieces at the larger end's deficit: half a lag further on counts here too
        ahead = np.array([deficit_after(c, target, lag_m, d) for d in np.minimum(pos + 0.5 * lag_m, max(dx, 0.0))])
        out[a : b + 1] = np.maximum(out[a : b + 1], np.maximum(here, ahead))
        c = float(here[-1])
    return out


@njit(cache=True, nogil=True)
def _simplify(x, p, breaks, allowed, z0, climb, sink, tol):
    """Breakpoints of the lowest polyline over ``p`` (samples at ``x``) that overshoots it by at most ``tol``.

    From each breakpoint the line takes the least slope that keeps it at or above ``p``
    (within the gradients); it runs on while it stays within ``tol`` of ``p``, and must end
    at each index in ``breaks`` (the route's corners). A breakpoint is only put where
    ``allowed`` (not within a corner's turn). ``z0`` is the altitude at the start. Returns
    the indices and the polyline's altitudes there.
    """
    n = x.shape[0]
    is_break = np.zeros(n, np.bool_)
    for b in breaks:
        is_break[b] = True
    is_break[n - 1] = True  # the goal ends the line wherever the last corner's turn leaves it
    idx = [0]
    alt = [z0]
    a, za = 0, z0
    while a < n - 1:
        slope = -sink
        b_ok, z_ok = a + 1, max(za + slope * (x[a + 1] - x[a]), p[a + 1])
        found = False
        for b in range(a + 1, n):
            dx = x[b] - x[a]
            if dx <= 0.0:  # no distance (the climb-out): the line cannot change height there
                if p[b] > za:
                    break
                continue
            need_slope = (p[b] - za) / dx
            if need_slope > slope:
                slope = need_slope
            if slope > climb * (1.0 + 1e-9) + 1e-12:  # (a profile rising at the climb itself, to rounding)
                break
            # does the line with this slope overshoot the profile by more than tol anywhere since a?
            over = False
            for q in range(a + 1, b + 1):
                if za + slope * (x[q] - x[a]) - p[q] > tol:
                    over = True
                    break
            if over:
                break
            if allowed[b] or is_break[b]:
                b_ok, z_ok = b, za + slope * (x[b] - x[a])
                found = True
            if is_break[b]:
                break
        if not found:
            # no breakpoint may go anywhere the line stays within tol (a climb out of a corner's turn): on to
            # the first place one may, overshooting, on the least slope above the profile (a leg inside the
            # turn would be too short to fly)
            b = a + 1
            while b < n - 1 and not (allowed[b] or is_break[b]):
                b += 1
            slope = -sink
            for q in range(a + 1, b + 1):
                dx = x[q] - x[a]
                if dx > 0.0 and (p[q] - za) / dx > slope:
                    slope = (p[q] - za) / dx
            if slope <= climb * (1.0 + 1e-9) + 1e-12 and x[b] > x[a]:
                b_ok, z_ok = b, za + slope * (x[b] - x[a])
        idx.append(b_ok)
        alt.append(max(z_ok, p[b_ok]))
        a, za = b_ok, max(z_ok, p[b_ok])
    return np.array(idx), np.array(alt)


def _ground_near(problem: Problem, pts: np.ndarray, route: np.ndarray) -> np.ndarray:
    """The ground the seed must clear at each sample: the highest square within a cell of it, and,
    near a corner of the route, within the reach of the turn there (the fillet and the cut corner)."""
    t = problem.terrain
    m, _ = t.dual
    near = max_3x3(m)
    col, row = t.fractional_index(pts[:, 0], pts[:, 1])
    si = np.clip(np.floor(row).astype(int) + 1, 0, m.shape[0] - 1)
    sj = np.clip(np.floor(col).astype(int) + 1, 0, m.shape[1] - 1)
    ground = near[si, sj].astype(float)
    lim = problem.limits
    reach = max(problem.turn_radius_m, lim.wp_radius_m) + t.cell_m
    span = int(math.ceil(reach / t.cell_m))
    for cx, cy in route[1:-1]:
        close = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) <= 2 * reach
        if not close.any():
            continue
        ccol, crow = t.fractional_index(cx, cy)
        i0, j0 = int(np.floor(crow)) + 1, int(np.floor(ccol)) + 1
        block = m[max(i0 - span, 0) : i0 + span + 1, max(j0 - span, 0) : j0 + span + 1]
        ground[close] = np.maximum(ground[close], float(block.max()) if block.size else 0.0)
    return ground


def _need_at(problem: Problem, route, pts, s, d: float) -> float:
    """The altitude the seed needs ``d`` along its samples ``pts`` (distances ``s``): as :func:`_ground_near`."""
    x, y = np.interp(d, s, pts[:, 0]), np.interp(d, s, pts[:, 1])
    return float(_ground_near(problem, np.array([[x, y]]), route)[0]) + problem.clearance_m


def _away_from_turns(problem: Problem, route: np.ndarray, s: np.ndarray, corner_idx: list[int]) -> np.ndarray:
    """Samples where a (straight-through) breakpoint may go: not within the room a corner's turn takes."""
    lim = problem.limits
    allowed = np.ones(len(s), bool)
    for k in range(1, len(route) - 1):
        u, v = route[k] - route[k - 1], route[k + 1] - route[k]
        nu, nv = np.hypot(*u), np.hypot(*v)
        if nu == 0 or nv == 0:
            continue
        room = turn_room(u[0] / nu, u[1] / nu, v[0] / nv, v[1] / nv, problem.turn_radius_m, lim.wp_radius_m)
        c = s[corner_idx[k]]
        allowed[np.abs(s - c) <= room + problem.terrain.cell_m] = False
    return allowed
