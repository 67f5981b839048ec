"""Optimisers over the unit cube, each behind :class:`~mavplan.optimisers.base.Optimiser`."""

from .base import BatchCost, Optimiser, OptimiseResult
from .mpso import MutationPSO

__all__ = ["BatchCost", "MutationPSO", "OptimiseResult", "Optimiser", "make_optimiser"]


def make_optimiser(name: str = "mpso", **settings) -> Optimiser:
    """Build an optimiser by its CLI name with the given settings."""
    if name == "mpso":
        return MutationPSO(mutation=True, **settings)
    if name == "pso":
        return MutationPSO(mutation=False, **settings)
    raise ValueError(f"unknown optimiser {name!r}")
