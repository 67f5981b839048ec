"""One wiring: every optimisation (``plan``, ``experiment``, batches) runs through :func:`solve`.

``solve(problem, objective, optimiser, seed, init)`` minimises ``objective`` over the
problem's unit cube; :func:`seed_population` turns a seed path into the initial positions
(the seed itself, then copies of it moved a little). Both are pure: the same arguments give
the same result, in any process.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .optimisers import Optimiser, OptimiseResult
from .problem import Problem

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
