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

Beyond the paper (off with ``flyable=False``, the CLI's ``--paper``), two constraint terms
shaped like F_collision make the path one a fixed-wing aircraft can fly
(:mod:`mavplan.vehicle`):

* ``F_turn = P + overlap / room`` where some leg is too short for the turns at its ends:
  each turning waypoint needs ``max(R tan(theta/2), WP_RADIUS min(theta/90 deg, 1))`` of
  both its legs (the fillet of the minimum turn radius R, or ArduPlane's early turn),
  and the first leg also gives up the climb-out run from home to the start altitude;
  ``overlap`` sums what the legs lack, ``room`` what they were asked for.
* ``F_climb = P + excess / climbed`` where a leg climbs or sinks more steeply than the
  TECS rates allow at cruise airspeed; ``excess`` is the height beyond the gradient over
  the leg's run, ``climbed`` the total height changed.

A cost above :data:`INFEASIBLE_COST` (3.5) means the path hits terrain or cannot be flown.

The evaluation is the compiled kernel of :mod:`mavplan.kernel`; ``tests/reference_cost.py``
keeps a plain numpy implementation of the same definitions, and the tests hold the two
equal to 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernel import swarm_terms
from .problem import Problem

#: The paper's collision penalty P.
PENALTY = 3.0
#: The kernel's fixed-point Bresenham is exact below 46341 steps per leg.
MAX_STEPS = 46_340
#: Costs above this are infeasible: they contain ``F_collision >= P`` (eq. 11).
INFEASIBLE_COST = 3.5


@dataclass
class CostTerms:
    """The four terms of eq. 3 and the two flyability terms, one value per path."""

    length: np.ndarray
    altitude: np.ndarray
    collision: np.ndarray
    danger: np.ndarray
    turn: np.ndarray
    climb: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.length + self.altitude + self.collision + self.danger + self.turn + self.climb

    @property
    def penalised(self) -> np.ndarray:
        """True where a penalty term (collision, turn, climb) is set: the path cannot be flown."""
        return (self.collision > 0) | (self.turn > 0) | (self.climb > 0)

    def row(self, i: int) -> dict[str, float]:
        """The terms of path ``i`` as a dict (for printing and JSON)."""
        names = ("length", "altitude", "collision", "danger", "turn", "climb", "total")
        return {name: float(getattr(self, name)[i]) for name in names}


class PathCost:
    """The objective: call it with unit-cube positions ``(N, dim)`` to get ``(N,)`` costs."""

    def __init__(self, problem: Problem, *, penalty: float = PENALTY, corridor: bool = True, flyable: bool = True):
        self.problem = problem
        self.penalty = float(penalty)
        self.corridor = bool(corridor)
        self.flyable = bool(flyable)
        self._limits = problem.limits.as_array(problem.takeoff_run_m) if flyable else np.zeros(0)
        t = problem.terrain
        if max(t.shape) > MAX_STEPS:
            raise ValueError(f"a {t.shape} grid is larger than the kernel's exact walk allows ({MAX_STEPS} a side)")
        self._surface = t.ceiling_m if corridor else t.heights_m
        self._direct_m = float(np.linalg.norm(problem.goal_m - problem.start_m))
        self._zone_sum_m = float(problem.zones_m[:, 2].sum()) if len(problem.zones_m) else 0.0
        self._zones = np.ascontiguousarray(problem.zones_m, dtype=np.float64).reshape(-1, 3)
        # float32 holds DEM heights exactly (they are int16 or float32 in the files) and halves the
        # memory the walk reads
        self._surface = np.ascontiguousarray(self._surface, dtype=np.float32)
        self.evaluations = 0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.terms(self.problem.decode(u)).total

    def terms(self, paths_m: np.ndarray) -> CostTerms:
        """All four terms for paths ``(N, M, 3)`` in metres, start and goal included."""
        paths_m = np.ascontiguousarray(paths_m, dtype=np.float64)
        self.evaluations += len(paths_m)
        p, t = self.problem, self.problem.terrain
        out = swarm_terms(
            paths_m,
            self._surface,
            t.x0_m,
            t.y0_m,
            t.cell_m,
            p.clearance_m,
            self.corridor,
            self._zones,
            self._direct_m,
            self._zone_sum_m,
            p.z_min_m,
            p.z_max_m,
            self.penalty,
            self._limits,
        )
        return CostTerms(*(out[:, k] for k in range(6)))
