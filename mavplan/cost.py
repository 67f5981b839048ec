"""The cost of a path: the paper's eqs. 3-11, with its penalties judged on the path as flown.

``F = F_length + F_altitude + F_collision + F_danger (+ F_turn + F_climb)`` for a path of
``M`` points ``(x, y, z)`` in the local frame (start, intermediate waypoints, goal):

* ``F_length = 1 - L_P1P2 / L_traj`` (eq. 4): 3D straight-line distance start to goal over
  the 3D length of the polyline.
* ``F_altitude = (A_traj - Z_min) / (Z_max - Z_min)`` (eq. 6). The paper leaves open what
  ``A_traj`` averages over; here it is the mean altitude *along the path*, weighted by
  length (each leg contributes its length times the mean of its end altitudes), so that
  adding a waypoint on a straight leg does not change it. ``Z_min``/``Z_max`` are the
  problem's altitude band (:mod:`mavplan.problem`).

The penalties come in two models, ``corridor`` choosing between them:

* ``corridor=True`` (default): the path is laid out as the mission ArduPlane flies
  (climb-out from home, legs, turns, the loiter or return at the end) and judged by
  :func:`mavplan.flightpath.evaluate_flight`, the very geometry ``mavplan check`` judges.
  ``F_collision = P + L_under / L_traj`` where any of it falls short of the clearance
  (``L_under``: the length that does); ``F_danger = P + min(1, L_inside / sum(d_i))``
  where any of it enters a zone, so that a path entering a zone never beats one that does
  not; ``F_turn = P + overlap / room`` where a leg is too short for the turns (fillet or
  early turn) and climb-out at its ends; ``F_climb = P + excess / climbed`` where a leg
  climbs or sinks beyond the TECS gradients. ``P = 3``. A path is *feasible*
  (:attr:`CostTerms.feasible`) when all four are 0, and then ``check`` passes its mission.
  With ``flyable=False`` the turn and climb terms are left out (collision and zones stay).
* ``corridor=False`` (the paper's model, ``--paper``): ``F_collision`` (eq. 10) walks each
  leg's Bresenham cells and compares the leg's altitude there with the cell's height;
  ``F_danger = min(1, L_inside / sum(d_i))`` (eq. 8), the 3D length inside the cylinders.
  It knows nothing of turns or climbs (``flyable`` must be False).

The evaluation is the compiled kernel of :mod:`mavplan.kernel`; ``tests/reference_cost.py``
keeps a plain numpy implementation of the paper's model that the kernel must equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import flown
from .kernel import flight_terms, swarm_terms
from .problem import Problem
from .terrain import MAX_WALK_STEPS

#: The paper's collision penalty P.
PENALTY = 3.0
#: What the planner asks beyond ``check`` (clearance m, zone m, turn room m, share of the
#: gradients): the mission file's rounding (1e-7 degree, about 1 cm; centimetres up) moves
#: a path by less, so a path planned with it still passes ``check`` as written. Altitudes are
#: rounded up, so the clearance needs none (a square the rounding newly touches is lifted over
#: by :func:`~mavplan.solve.repair`).
SPARE = (0.0, 0.5, 0.5, 1e-3)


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
    def feasible(self) -> np.ndarray:
        """The one definition: no collision, turn or climb penalty and no incursion into a zone.

        In the default (flight) model this is exactly what ``check`` asks of the mission
        flown (the same geometry, :mod:`mavplan.flightpath`).
        """
        return (self.collision == 0) & (self.turn == 0) & (self.climb == 0) & (self.danger == 0)

    def row(self, i: int) -> dict[str, float]:
        """The terms of path ``i`` as a dict (for printing and JSON)."""
        names = ("length", "altitude", "collision", "danger", "turn", "climb", "total")
        return {name: float(getattr(self, name)[i]) for name in names}


class PathCost:
    """The objective: call it with unit-cube positions ``(N, dim)`` to get ``(N,)`` costs."""

    def __init__(
        self,
        problem: Problem,
        *,
        penalty: float = PENALTY,
        corridor: bool = True,
        flyable: bool = True,
        spare: bool = False,
    ):
        """``spare``: ask :data:`SPARE` more of each limit (the planner's objective); False judges
        exactly as ``check`` does."""
        self.problem = problem
        self._spare = np.array(SPARE if spare else (0.0, 0.0, 0.0, 0.0), float)
        self.penalty = float(penalty)
        self.corridor = bool(corridor)
        self.flyable = bool(flyable)
        if flyable and not corridor:
            raise ValueError("the paper's model (corridor=False) has no turn or climb terms (flyable=True)")
        t = problem.terrain
        if max(t.shape) > MAX_WALK_STEPS:
            raise ValueError(
                f"a {t.shape} grid is larger than the kernel's exact walk allows ({MAX_WALK_STEPS} a side)"
            )
        self._direct_m = float(np.linalg.norm(problem.goal_m - problem.start_m))
        self._zone_sum_m = float(problem.zones_m[:, 2].sum()) if len(problem.zones_m) else 0.0
        self._zones = np.ascontiguousarray(problem.zones_m, dtype=np.float64).reshape(-1, 3)
        # float32 holds DEM heights exactly (they are int16 or float32 in the files) and halves the
        # memory the walk reads
        self._surface = np.ascontiguousarray(t.heights_m, dtype=np.float32)
        self._cfg = flown.flight_config(problem)
        self._ground: flown.Ground | None = None
        self.evaluations = 0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.terms(self.problem.decode(u)).total

    def terms(self, paths_m: np.ndarray) -> CostTerms:
        """All six terms for paths ``(N, M, 3)`` in metres, start and goal included."""
        paths_m = np.ascontiguousarray(paths_m, dtype=np.float64)
        self.evaluations += len(paths_m)
        p, t = self.problem, self.problem.terrain
        # eq. 3's normalisations and the zones, the same for both models
        # (the kernel is compiled for exactly these types: a Python int would compile another version)
        shared = (self._zones, self._direct_m, self._zone_sum_m, float(p.z_min_m), float(p.z_max_m), self.penalty)
        clearance_m = float(p.clearance_m)
        if self.corridor:
            out = flight_terms(paths_m, self.ground, clearance_m, *shared, self._cfg, self.flyable, self._spare)
        else:
            out = swarm_terms(
                paths_m, self._surface, float(t.x0_m), float(t.y0_m), float(t.cell_m), clearance_m, *shared
            )
        return CostTerms(*(out[:, k] for k in range(6)))

    @property
    def ground(self) -> flown.Ground:
        """The terrain as the flown-path geometry reads it (made at the first use: the paper's model has none)."""
        if self._ground is None:
            self._ground = flown.ground_of(self.problem.terrain)
        return self._ground

    def flight_table(self, path_m: np.ndarray) -> np.ndarray:
        """The per-leg table (:data:`mavplan.flightpath.LEG_FIELDS`) of one path ``(M, 3)`` as flown,
        with this cost's clearance (and spare): what :func:`~mavplan.solve.repair` lifts by."""
        zones = self._zones.copy()
        zones[:, 2] += 2.0 * self._spare[1]
        flight = flown.of_planned(path_m, self._cfg)
        table, _ = flown.judge(flight, self.ground, float(self.problem.clearance_m + self._spare[0]), zones)
        return table
