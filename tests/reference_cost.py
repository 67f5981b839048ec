"""The plain numpy implementation of the paper's cost (eqs. 3-11): the reference its compiled kernel must equal.

It is built from a :class:`~mavplan.problem.Problem`'s public fields alone (the terrain's heights
and grid, start and goal, the zones, the altitude band and the clearance), with none of
:mod:`mavplan.cost`: a mistake in the cost's set-up or its normalisations shows as a difference.
It pads every leg of the swarm to the longest one and evaluates the Bresenham cells of all
legs at once (in chunks, to bound memory). Slow (about 16 million cells per second) but
easy to read against the paper; see mavplan/cost.py for the definitions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHUNK_CELLS = 1 << 20
#: The paper's collision penalty P (eq. 10).
PAPER_PENALTY = 3.0


@dataclass
class ReferenceTerms:
    """The paper's four terms, one value per path (the flyability terms are 0: the paper has none)."""

    length: np.ndarray
    altitude: np.ndarray
    collision: np.ndarray
    danger: np.ndarray
    turn: np.ndarray
    climb: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """Eq. 3: the sum of the terms."""
        return self.length + self.altitude + self.collision + self.danger


class ReferenceCost:
    """The paper's model of ``problem`` (what ``PathCost(problem, corridor=False, flyable=False)`` computes)."""

    def __init__(self, problem, penalty: float = PAPER_PENALTY):
        self.problem = problem
        self.penalty = float(penalty)

    def terms(self, paths_m: np.ndarray) -> ReferenceTerms:
        """All four terms for paths ``(N, M, 3)`` in metres, start and goal included."""
        p = self.problem
        paths_m = np.asarray(paths_m, float)
        a, b = paths_m[:, :-1, :], paths_m[:, 1:, :]
        leg_m = np.linalg.norm(b - a, axis=2)
        traj_m = leg_m.sum(axis=1)
        safe_traj = np.where(traj_m > 0, traj_m, 1.0)

        # eq. 4: the 3D straight line from start to goal over the polyline's length
        direct_m = np.linalg.norm(np.asarray(p.goal_m, float) - np.asarray(p.start_m, float))
        f_length = np.maximum(0.0, 1.0 - direct_m / safe_traj)  # >= 0 despite rounding

        # eq. 6: the length-weighted mean altitude, in the problem's band
        mean_alt = (leg_m * (a[..., 2] + b[..., 2]) / 2).sum(axis=1) / safe_traj
        f_altitude = (mean_alt - p.z_min_m) / (p.z_max_m - p.z_min_m)

        # eq. 8: the length inside the cylinders over the sum of their diameters
        zones_m = np.asarray(p.zones_m, float).reshape(-1, 3)
        zone_sum_m = zones_m[:, 2].sum()
        if zone_sum_m > 0:
            inside = zone_fractions(a[..., :2], b[..., :2], zones_m)  # (N, legs, zones)
            inside_m = (inside.sum(axis=2) * leg_m).sum(axis=1)
            f_danger = np.minimum(1.0, inside_m / zone_sum_m)
        else:
            f_danger = np.zeros(len(paths_m))

        # eq. 10: the length below terrain + clearance, walked cell by cell
        under_m = self.under_terrain_m(a.reshape(-1, 3), b.reshape(-1, 3), leg_m.ravel())
        under_m = under_m.reshape(leg_m.shape).sum(axis=1)
        f_collision = np.where(under_m > 0, self.penalty + under_m / safe_traj, 0.0)
        no_term = np.zeros(len(paths_m))
        return ReferenceTerms(f_length, f_altitude, f_collision, f_danger, no_term, no_term.copy())

    def under_terrain_m(self, a_m: np.ndarray, b_m: np.ndarray, leg_m: np.ndarray) -> np.ndarray:
        """Length of each leg ``a -> b`` (``(L, 3)`` each) that is below terrain + clearance.

        Legs are walked in chunks padded to the chunk's longest leg, so memory stays bounded
        (about :data:`CHUNK_CELLS` cells) whatever the swarm size.
        """
        ca, ra = self.cell_of(a_m[:, 0], a_m[:, 1])
        cb, rb = self.cell_of(b_m[:, 0], b_m[:, 1])
        ends = [_round_half_up(v) for v in (ca, ra, cb, rb)]
        longest = int(np.maximum(np.abs(ends[2] - ends[0]), np.abs(ends[3] - ends[1])).max(initial=0)) + 1
        chunk = max(1, CHUNK_CELLS // longest)
        out = np.empty(len(a_m))
        for i in range(0, len(a_m), chunk):
            sl = slice(i, i + chunk)
            out[sl] = self._under_chunk(*(e[sl] for e in ends), a_m[sl, 2], b_m[sl, 2], leg_m[sl])
        return out

    def cell_of(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional ``(col, row)`` of local points on the terrain's grid: whole numbers at cell centres
        (the grid's top-left corner is ``(x0_m, y0_m)``, rows run south)."""
        t = self.problem.terrain
        return (np.asarray(x_m, float) - t.x0_m) / t.cell_m - 0.5, (t.y0_m - np.asarray(y_m, float)) / t.cell_m - 0.5

    def _under_chunk(self, c0, r0, c1, r1, za, zb, leg_m):
        cols, rows, steps, valid = bresenham_cells(c0, r0, c1, r1)
        heights = np.asarray(self.problem.terrain.heights_m)
        n_rows, n_cols = heights.shape
        # a leg leaving the grid is judged against its edge cells
        ground = heights[np.clip(rows, 0, n_rows - 1), np.clip(cols, 0, n_cols - 1)]
        major = np.maximum(steps, 1)[:, None].astype(float)
        k = np.arange(cols.shape[1])[None, :]
        za, zb = za[:, None], zb[:, None]
        dz = zb - za
        inv = 1.0 / major
        last = k == steps[:, None]
        # the leg's altitude at step k, in the same floating-point operations as the kernel, so
        # that exact ties agree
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


def zone_fractions(a_xy: np.ndarray, b_xy: np.ndarray, zones_m: np.ndarray) -> np.ndarray:
    """Fraction of each leg ``a -> b`` inside each circle; shape ``(..., zones)``.

    ``a_xy``, ``b_xy``: ``(..., 2)``; ``zones_m``: rows ``[x, y, diameter]``. A leg with no
    horizontal extent counts as wholly inside a circle that holds its end point.
    """
    centre = zones_m[:, :2]
    radius = zones_m[:, 2] / 2
    d = (b_xy - a_xy)[..., None, :]
    f = a_xy[..., None, :] - centre
    qa = (d * d).sum(-1)
    qb = 2 * (f * d).sum(-1)
    qc = (f * f).sum(-1) - radius**2
    disc = qb * qb - 4 * qa * qc
    moving = qa > 0
    root = np.sqrt(np.where(disc > 0, disc, 0.0))
    den = np.where(moving, 2 * qa, 1.0)
    t1 = np.clip((-qb - root) / den, 0.0, 1.0)
    t2 = np.clip((-qb + root) / den, 0.0, 1.0)
    crossing = np.where(disc > 0, t2 - t1, 0.0)
    return np.where(moving, crossing, (qc < 0).astype(float))
