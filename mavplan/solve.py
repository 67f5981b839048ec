"""One wiring: every optimisation (``plan``, ``experiment``, batches) runs through :func:`solve`.

``solve(problem, objective, optimiser, seed, init)`` minimises ``objective`` over the
problem's unit cube; :func:`seed_population` turns a seed path into the initial positions
(the seed itself, then copies of it moved a little). Both are pure: the same arguments give
the same result, in any process. :func:`traced` makes the objective from a cost and records
its :class:`Trace`: the best cost after each batch and whether that path is feasible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .optimisers import Optimiser, OptimiseResult
from .problem import Problem

if TYPE_CHECKING:
    from .cost import PathCost

#: copies of the seed put into the first population, and how far they are moved (unit cube)
SEED_COPIES = 9
SEED_SPREAD = 0.01


def seed_population(problem: Problem, waypoints_m: np.ndarray, seed: int) -> np.ndarray:
    """The seed's waypoints ``(n_waypoints, 3)`` encoded, then :data:`SEED_COPIES` copies moved by
    a Gaussian of :data:`SEED_SPREAD` (drawn from ``seed``, apart from the optimiser's draws)."""
    x0 = problem.encode(np.asarray(waypoints_m, float)[None])[0]
    rng = np.random.default_rng([int(seed), 2])
    copies = np.clip(x0 + rng.normal(0.0, SEED_SPREAD, (SEED_COPIES, x0.size)), 0.0, 1.0)
    return np.vstack([x0, copies])


def solve(
    problem: Problem,
    objective: Callable[[np.ndarray], np.ndarray],
    optimiser: Optimiser,
    seed: int,
    init: np.ndarray | None = None,
) -> OptimiseResult:
    """Minimise ``objective`` (unit-cube positions ``(N, dim)`` -> costs) over ``problem``'s search space.

    ``init``: positions to start from (:func:`seed_population`); the rest of the first
    population is the optimiser's own random draw from ``seed``.
    """
    return optimiser.minimise(objective, problem.dim, int(seed), init=init)


@dataclass
class Trace:
    """An optimisation as its objective saw it, one entry per batch of evaluations: the
    evaluations spent, the best cost so far, and whether that best path is feasible by the
    one rule (:attr:`~mavplan.cost.CostTerms.feasible` judged exactly as ``check`` does)."""

    evaluations: list[int] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    feasible: list[bool] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.evaluations, int), np.array(self.cost, float), np.array(self.feasible, bool)


def traced(
    problem: Problem,
    cost: PathCost,
    judge: PathCost,
    on_batch: Callable[[int, float, bool], None] | None = None,
) -> tuple[Callable[[np.ndarray], np.ndarray], Trace]:
    """The objective of ``cost`` over ``problem``'s unit cube, and the :class:`Trace` it fills.

    ``judge`` decides feasibility (the planner's ``cost`` asks a margin beyond ``check``, so
    its own verdict would be stricter than the rule); it is asked about a batch's best path
    only when that path is a new best. ``on_batch(evaluations, best cost, best is feasible)``
    is called after each batch. The costs returned are ``cost``'s alone, so tracing changes
    no result.
    """
    trace = Trace()

    def objective(u: np.ndarray) -> np.ndarray:
        paths = problem.decode(u)
        total = cost.terms(paths).total
        i = int(np.argmin(total))
        best, feasible = (trace.cost[-1], trace.feasible[-1]) if trace.cost else (np.inf, False)
        if total[i] < best:
            best, feasible = float(total[i]), bool(judge.terms(paths[i : i + 1]).feasible[0])
        trace.evaluations.append((trace.evaluations[-1] if trace.evaluations else 0) + len(total))
        trace.cost.append(best)
        trace.feasible.append(feasible)
        if on_batch is not None:
            on_batch(trace.evaluations[-1], best, feasible)
        return total

    return objective, trace
