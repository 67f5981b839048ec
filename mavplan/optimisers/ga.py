"""A real-coded genetic algorithm, the paper's GA baseline.

One generation is a short loop over named operators:

* :func:`tournament_select`: binary tournament (the lower cost of two random members);
* :func:`blend_crossover`: BLX-alpha (Eshelman and Schaffer, 1993) with ``alpha = 0.5``,
  applied to a pair with probability ``crossover_rate`` (0.9);
* :func:`gaussian_mutation`: each gene with probability ``1 / dim`` moves by ``N(0, 0.1)``;
* elitism: the ``elite`` (2) best of the old population replace the worst children.

Genes are kept in ``[0, 1]`` by clipping.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import BatchCost, OptimiseResult, with_init


def tournament_select(f, n, rng):
    """Indices of ``n`` parents, each the better of two members drawn at random."""
    a = rng.integers(0, len(f), n)
    b = rng.integers(0, len(f), n)
    return np.where(f[a] <= f[b], a, b)


def blend_crossover(p1, p2, alpha, rate, rng):
    """BLX-alpha: children uniform in the parents' interval grown by ``alpha`` each side."""
    lo, hi = np.minimum(p1, p2), np.maximum(p1, p2)
    span = hi - lo
    c1 = rng.uniform(lo - alpha * span, hi + alpha * span)
    c2 = rng.uniform(lo - alpha * span, hi + alpha * span)
    cross = rng.random(len(p1)) < rate
    c1 = np.where(cross[:, None], c1, p1)
    c2 = np.where(cross[:, None], c2, p2)
    return np.clip(c1, 0, 1), np.clip(c2, 0, 1)


def gaussian_mutation(x, rate, sigma, rng):
    """Each gene with probability ``rate`` gets ``N(0, sigma)`` added."""
    hit = rng.random(x.shape) < rate
    return np.clip(x + hit * rng.normal(0.0, sigma, x.shape), 0.0, 1.0)


@dataclass
class GeneticAlgorithm:
    """Real-coded GA: tournament selection, BLX-0.5 crossover, Gaussian mutation, elitism."""

    population: int = 60
    generations: int = 150
    crossover_rate: float = 0.9
    alpha: float = 0.5
    sigma: float = 0.1
    elite: int = 2
    name: str = "ga"

    def minimise(self, cost: BatchCost, dim: int, seed: int, init: np.ndarray | None = None) -> OptimiseResult:
        rng = np.random.default_rng(seed)
        n = self.population
        x = with_init(rng.random((n, dim)), init)
        f = np.asarray(cost(x), float)
        history = [float(f.min())]
        for _ in range(self.generations):
            parents = tournament_select(f, 2 * ((n + 1) // 2), rng)
            c1, c2 = blend_crossover(x[parents[0::2]], x[parents[1::2]], self.alpha, self.crossover_rate, rng)
            children = gaussian_mutation(np.vstack([c1, c2])[:n], 1.0 / dim, self.sigma, rng)
            cf = np.asarray(cost(children), float)
            # elitism: the best of the old generation take the places of the worst children
            keep = np.argsort(f)[: self.elite]
            worst = np.argsort(cf)[::-1][: self.elite]
            children[worst], cf[worst] = x[keep], f[keep]
            x, f = children, cf
            history.append(float(f.min()))
        best = int(np.argmin(f))
        g = self.generations
        return OptimiseResult(
            x[best].copy(),
            float(f[best]),
            np.array(history),
            n * (g + 1),
            g,
            "iterations",
            history_evaluations=n * np.arange(1, g + 2),
        )
