"""scipy's differential evolution on the same cost and budget: the baseline a user tries first.

``scipy.optimize.differential_evolution`` with its defaults (``best1bin``, mutation 0.5-1
dithered, recombination 0.7, Latin hypercube start), vectorised (the whole population in
one cost call), no final polish (it would spend evaluations outside the budget) and no
early stop on its own tolerance, so it spends exactly the budget it is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import BatchCost, OptimiseResult, with_init


@dataclass
class DifferentialEvolution:
    """Population ``popsize * dim`` (about ``population``), ``generations`` after the first."""

    population: int = 60
    generations: int = 150
    name: str = "de"

    def minimise(self, cost: BatchCost, dim: int, seed: int, init: np.ndarray | None = None) -> OptimiseResult:
        from scipy.optimize import differential_evolution

        popsize = max(1, self.population // dim)
        pop = popsize * dim
        rng = np.random.default_rng(seed)
        # scipy's own Latin hypercube, unless the run starts from given positions
        start = "latinhypercube"
        if init is not None:
            start = with_init(np.random.default_rng([seed, 7]).random((pop, dim)), init)
        history: list[float] = []
        initial: list[float] = []

        def batch(xt: np.ndarray) -> np.ndarray:  # scipy passes (dim, S)
            f = np.asarray(cost(np.atleast_2d(xt.T)), float)
            if not initial:  # the first call is the initial population
                initial.append(float(f.min()))
            return f

        def record(intermediate_result) -> None:
            history.append(float(intermediate_result.fun))

        res = differential_evolution(
            batch,
            [(0.0, 1.0)] * dim,
            popsize=popsize,
            maxiter=self.generations,
            tol=0.0,
            atol=0.0,
            polish=False,
            vectorized=True,
            updating="deferred",
            rng=rng,
            callback=record,
            init=start,
        )
        generations = len(history)
        # the callback runs after each generation; the initial population's best comes from its call
        history = [initial[0] if initial else float(res.fun), *history]
        return OptimiseResult(
            # (scipy's nfev counts vectorised calls, not evaluations)
            np.asarray(res.x, float),
            float(res.fun),
            np.array(history),
            pop * (generations + 1),
            generations,
            "iterations",
            history_evaluations=pop * np.arange(1, generations + 2),
        )
