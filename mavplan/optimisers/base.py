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
    #: why it stopped: "iterations" or "converged"
    stopped: str
    #: cost evaluations spent when each ``history`` entry was recorded
    history_evaluations: np.ndarray = field(default_factory=lambda: np.zeros(0, int))


def iterations_for(budget: int, population: int) -> int:
    """Iterations after the initial population that fit in ``budget`` evaluations (>= 0)."""
    return max(budget // population - 1, 0)


class Optimiser(Protocol):
    """Anything with a name and ``minimise(cost, dim, seed)``."""

    name: str

    def minimise(self, cost: BatchCost, dim: int, seed: int) -> OptimiseResult: ...
