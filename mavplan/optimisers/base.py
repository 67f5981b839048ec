"""The interface every optimiser implements: minimise a batch cost over the unit cube."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

#: A batch objective: positions ``(N, dim)`` in ``[0, 1]`` -> costs ``(N,)``.
BatchCost = Callable[[np.ndarray], np.ndarray]


@dataclass
class OptimiseResult:
    """What an optimiser found, and how it got there."""

    best_x: np.ndarray
    best_cost: float
    #: best cost after initialisation (index 0) and after each iteration
    history: np.ndarray
    evaluations: int
    iterations: int
    #: why it stopped: "iterations", "converged" or "stalled"
    stopped: str
    #: cost evaluations spent when each ``history`` entry was recorded
    history_evaluations: np.ndarray = field(default_factory=lambda: np.zeros(0, int))


def with_init(x: np.ndarray, init: np.ndarray | None) -> np.ndarray:
    """A random initial population ``x`` with its first rows replaced by ``init`` (clipped to the cube).

    The random draws are the same with or without ``init``, so an unseeded run is unchanged.
    """
    if init is None or not len(init):
        return x
    init = np.clip(np.atleast_2d(np.asarray(init, float)), 0.0, 1.0)
    if init.shape[1] != x.shape[1]:
        raise ValueError(f"initial positions have {init.shape[1]} coordinates, the problem {x.shape[1]}")
    x = x.copy()
    k = min(len(init), len(x))
    x[:k] = init[:k]
    return x


def iterations_for(budget: int, population: int) -> int:
    """Iterations after the initial population that fit in ``budget`` evaluations (>= 0)."""
    return max(budget // population - 1, 0)


class Optimiser(Protocol):
    """Anything with a name and ``minimise(cost, dim, seed, init)``.

    ``init``: positions ``(k, dim)`` to start from (the seed path and copies of it); the
    rest of the first population is drawn at random as without them.
    """

    name: str

    def minimise(self, cost: BatchCost, dim: int, seed: int, init: np.ndarray | None = None) -> OptimiseResult: ...
