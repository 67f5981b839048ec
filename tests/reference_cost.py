"""The plain numpy implementation of the paper's cost (eqs. 3-11): the reference its compiled kernel must equal.

It pads every leg of the swarm to the longest one and evaluates the Bresenham cells of all
legs at once (in chunks, to bound memory). Slow (about 16 million cells per second) but
easy to read against the paper; see mavplan/cost.py for the definitions.
"""

from __future__ import annotations

import numpy as np

from mavplan.cost import CostTerms, PathCost
from mavplan.zones import zone_fractions

CHUNK_CELLS = 1 << 20


class ReferenceCost(PathCost):
    """:class:`PathCost` of the paper's model (``corridor=False, flyable=False``), evaluated in numpy."""

    def __init__(self, problem, **kwargs):
        super().__init__(problem, corridor=False, flyable=False, **kwargs)

    def terms(self, paths_m: np.ndarray) -> CostTerms:
        """All four terms for paths ``(N, M, 3)`` in metres, start and goal included."""
        paths_m = np.asarray(paths_m, float)
        self.evaluations += len(paths_m)
        a, b = paths_m[:, :-1, :], paths_m[:, 1:, :]
        leg_m = np.linalg.norm(b - a, axis=2)
        traj_m = leg_m.sum(axis=1)
        safe_traj = np.where(traj_m > 0, traj_m, 1.0)

        f_length = np.maximum(0.0, 1.0 - self._direct_m / safe_traj)  # >= 0 despite rounding

        mean_alt = (leg_m * (a[..., 2] + b[..., 2]) / 2).sum(axis=1) / safe_traj
        p = self.problem
        f_altitude = (mean_alt - p.z_min_m) / (p.z_max_m - p.z_min_m)

        if self._zone_sum_m > 0:
            inside = zone_fractions(a[..., :2], b[..., :2], p.zones_m)  # (N, legs, zones)
            inside_m = (inside.sum(axis=2) * leg_m).sum(axis=1)
            f_danger = np.minimum(1.0, inside_m / self._zone_sum_m)
        else:
            f_danger = np.zeros(len(paths_m))

        under_m = self.under_terrain_m(a.reshape(-1, 3), b.reshape(-1, 3), leg_m.ravel())
        under_m = under_m.reshape(leg_m.shape).sum(axis=1)
        f_collision = np.where(under_m > 0, self.penalty + under_m / safe_traj, 0.0)
        f_turn = f_climb = np.zeros(len(paths_m))
        return CostTerms(f_length, f_altitude, f_collision, f_danger, f_turn, f_climb)

    def under_terrain_m(self, a_m: np.ndarray, b_m: np.ndarray, leg_m: np.ndarray) -> np.ndarray:
        """Length of each leg ``a -> b`` (``(L, 3)`` each) that is below terrain + clearance.

        Legs are walked in chunks padded to the chunk's longest leg, so memory stays bounded
        (about :data:`CHUNK_CELLS` cells) whatever the swarm size.
        """
        t = self.problem.terrain
        ca, ra = t.fractional_index(a_m[:, 0], a_m[:, 1])
        cb, rb = t.fractional_index(b_m[:, 0], b_m[:, 1])
        ends = [_round_half_up(v) for v in (ca, ra, cb, rb)]
        longest = int(np.maximum(np.abs(ends[2] - ends[0]), np.abs(ends[3] - ends[1])).max(initial=0)) + 1
        chunk = max(1, CHUNK_CELLS // longest)
        out = np.empty(len(a_m))
        for i in range(0, len(a_m), chunk):
            sl = slice(i, i + chunk)
            out[sl] = self._under_chunk(*(e[sl] for e in ends), a_m[sl, 2], b_m[sl, 2], leg_m[sl])
        return out

    def _under_chunk(self, c0, r0, c1, r1, za, zb, leg_m):
        cols, rows, steps, valid = bresenham_cells(c0, r0, c1, r1)
        n_rows, n_cols = self._surface.shape
        ground = self._surface[np.clip(rows, 0, n_rows - 1), np.clip(cols, 0, n_cols - 1)]
        major = np.maximum(steps, 1)[:, None].astype(float)
        k = np.arange(cols.shape[1])[None, :]
        za, zb = za[:, None], zb[:, None]
        dz = zb - za
        inv = 1.0 / major
        last = k == steps[:, None]
        # the same floating-point operations as the kernel, so that exact ties agree
        z = za + (dz * inv) * k
        z = np.where(last & (steps[:, None] > 0), zb, z)
        under = valid & (z < ground + self.problem.clearance_m)
        return under.sum(axis=1) * leg_m / (steps + 1)


def _round_half_up(v: np.ndarray) -> np.ndarray:
    return np.floor(np.asarray(v) + 0.5).astype(np.int64)


def bresenham_cells(c0, r0, c1, r1):
    """Cells of Bresenham's line from ``(c0, r0)`` to ``(c1, r1)`` for many lines at once.

    Integer cells; the line steps one cell along its major axis at each step and its minor
    coordinate is the exact one rounded half away from the start. Returns ``cols, rows``
    of shape ``(L, K)`` padded to the longest line, the number of steps ``(L,)`` (a line
    has ``steps + 1`` cells) and the mask of valid entries.
    """
    c0, r0, c1, r1 = (np.asarray(v, np.int64).ravel() for v in (c0, r0, c1, r1))
    dc, dr = c1 - c0, r1 - r0
    steps = np.maximum(np.abs(dc), np.abs(dr))
    k = np.arange(int(steps.max(initial=0)) + 1, dtype=np.int64)[None, :]
    major = np.maximum(steps, 1)[:, None]
    # round(k * d / major) with exact integer arithmetic, symmetric in the sign of d
    off_c = np.sign(dc)[:, None] * ((2 * k * np.abs(dc)[:, None] + major) // (2 * major))
    off_r = np.sign(dr)[:, None] * ((2 * k * np.abs(dr)[:, None] + major) // (2 * major))
    valid = k <= steps[:, None]
    return c0[:, None] + off_c, r0[:, None] + off_r, steps, valid
