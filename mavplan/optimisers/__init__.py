"""Optimisers over the unit cube, each behind :class:`~mavplan.optimisers.base.Optimiser`.

:func:`make_optimiser` builds one by its command-line name for a budget of cost
evaluations, so that every algorithm gets the same budget.
"""

from .base import BatchCost, Optimiser, OptimiseResult, iterations_for
from .de import DifferentialEvolution
from .ga import GeneticAlgorithm
from .pso import ParticleSwarm

#: command-line names, the paper's four first
ALGORITHMS = ("mpso", "apso", "pso", "ga", "de")

__all__ = [
    "ALGORITHMS",
    "BatchCost",
    "DifferentialEvolution",
    "GeneticAlgorithm",
    "OptimiseResult",
    "Optimiser",
    "ParticleSwarm",
    "make_optimiser",
]


def make_optimiser(
    name: str,
    population: int,
    evaluations: int,
    w: float = ParticleSwarm.w,
    a1: float = ParticleSwarm.a1,
    a2: float = ParticleSwarm.a2,
    dim: int | None = None,
    patience: int = 0,
) -> Optimiser:
    """The optimiser ``name`` with ``population`` members and at most ``evaluations`` cost evaluations.

    ``dim`` is needed for ``de``, whose population is a multiple of the dimension. ``patience``:
    the swarms stop after that many iterations without a better best (0: never).
    """
    if population < 1 or evaluations < 1:
        raise ValueError("population and evaluations must be positive")
    population = min(population, evaluations)  # the initial population alone must fit the budget
    if name in ("mpso", "pso", "apso"):
        return ParticleSwarm(
            swarm_size=population,
            iterations=iterations_for(evaluations, population),
            w=w,
            a1=a1,
            a2=a2,
            mutation=name == "mpso",
            schedule="tvac" if name == "apso" else "constant",
            patience=patience,
        )
    if name == "ga":
        return GeneticAlgorithm(population=population, generations=iterations_for(evaluations, population))
    if name == "de":
        if dim is None:
            raise ValueError("de needs the problem's dimension")
        if evaluations < dim:
            raise ValueError(f"de needs a budget of at least {dim} evaluations (its population is a multiple of {dim})")
        pop = max(1, population // dim) * dim  # scipy's population is popsize x dim: round down
        return DifferentialEvolution(population=pop, generations=iterations_for(evaluations, pop))
    raise ValueError(f"unknown optimiser {name!r}; one of {', '.join(ALGORITHMS)}")
