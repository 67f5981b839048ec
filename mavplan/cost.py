"""The paper's cost function (eqs. 3-11), evaluated for a whole swarm in one call.

``F = F_length + F_altitude + F_collision + F_danger`` for a path of ``M`` points
``(x, y, z)`` in the local frame (start, intermediate waypoints, goal):

* ``F_length = 1 - L_P1P2 / L_traj`` (eq. 4): 3D straight-line distance start to goal over
  the 3D length of the polyline.
* ``F_altitude = (A_traj - Z_min) / (Z_max - Z_min)`` (eq. 6). The paper leaves open what
  ``A_traj`` averages over; here it is the mean altitude *along the path*, weighted by
  length (each leg contributes its length times the mean of its end altitudes), so that
  adding a waypoint on a straight leg does not change it. ``Z_min``/``Z_max`` are the
  problem's altitude band (:mod:`mavplan.problem`).
* ``F_danger = min(1, L_inside / sum(d_i))`` (eq. 8): ``L_inside`` is the 3D length of the
  path inside the (infinitely tall) cylinders; a leg inside two overlapping zones counts
  for both. No zones: 0.
* ``F_collision = P + L_under / L_traj`` if ``L_under > 0`` else 0 (eq. 10), ``P = 3``.
  Each leg is walked cell by cell with Bresenham's line algorithm between the cells
  holding its end points; every visited cell carries an equal share of the leg's 3D
  length. A cell counts as "under terrain" when the leg's altitude there is below the
  terrain plus ``clearance_m``. Which altitude and which terrain, which the paper leaves
  open, is set by ``corridor``:

  - ``corridor=True`` (default, safe): the lower of the leg's altitudes where it enters
    and leaves the cell's step, against the highest terrain of the cell's 3x3
    neighbourhood. A point on the leg lies within one cell of the cell Bresenham visits,
    so this is conservative for terrain between cells.
  - ``corridor=False`` (the paper's model): the leg's altitude at the cell's step, against
    that cell's height.

A cost above :data:`INFEASIBLE_COST` (3.5) means the path hits terrain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import Problem
from .zones import zone_fractions

#: The paper's collision penalty P.
PENALTY = 3.0
#: Costs above this are infeasible: they contain ``F_collision >= P`` (eq. 11).
INFEASIBLE_COST = 3.5
#: Bresenham cells walked per numpy batch (bounds memory: a few arrays of this many values).
CHUNK_CELLS = 1 << 20


@dataclass
class CostTerms:
    """The four terms of eq. 3, one value per path."""

    length: np.ndarray
    altitude: np.ndarray
    collision: np.ndarray
    danger: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.length + self.altitude + self.collision + self.danger

    def row(self, i: int) -> dict[str, float]:
        """The terms of path ``i`` as a dict (for printing and JSON)."""
        return {
            "length": float(self.length[i]),
            "altitude": float(self.altitude[i]),
            "collision": float(self.collision[i]),
            "danger": float(self.danger[i]),
            "total": float(self.total[i]),
        }


class PathCost:
    """The objective: call it with unit-cube positions ``(N, dim)`` to get ``(N,)`` costs."""

    def __init__(self, problem: Problem, *, penalty: float = PENALTY, corridor: bool = True):
        self.problem = problem
        self.penalty = float(penalty)
        self.corridor = bool(corridor)
        t = problem.terrain
        self._surface = t.ceiling_m if corridor else t.heights_m
        self._direct_m = float(np.linalg.norm(problem.goal_m - problem.start_m))
        self._zone_sum_m = float(problem.zones_m[:, 2].sum()) if len(problem.zones_m) else 0.0
        self.evaluations = 0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.terms(self.problem.decode(u)).total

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
        return CostTerms(f_length, f_altitude, f_collision, f_danger)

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
        za, dz = za[:, None], (zb - za)[:, None]
        if self.corridor:
            # altitude is linear along the leg: its lowest over the cell's step is at an end
            z_in = za + dz * np.clip((k - 0.5) / major, 0.0, 1.0)
            z_out = za + dz * np.clip((k + 0.5) / major, 0.0, 1.0)
            z = np.minimum(z_in, z_out)
        else:
            z = za + dz * np.minimum(k / major, 1.0)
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
