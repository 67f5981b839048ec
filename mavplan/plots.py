"""Figures (matplotlib, imported only here): convergence curves like the paper's Figure 5."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .cost import INFEASIBLE_COST
from .fileio import replace_atomically

#: colours fixed per algorithm so figures of different terrains read alike
COLOURS = {"mpso": "tab:red", "apso": "tab:blue", "pso": "tab:green", "ga": "tab:orange", "de": "tab:purple"}


def best_so_far(history_evaluations: np.ndarray, history_cost: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The best cost known after each number of evaluations in ``grid`` (NaN before the first)."""
    idx = np.searchsorted(history_evaluations, grid, side="right") - 1
    best = np.minimum.accumulate(history_cost)
    return np.where(idx >= 0, best[np.clip(idx, 0, None)], np.nan)


def convergence_figure(records: Sequence, path: str | Path, title: str = "") -> None:
    """Best cost against evaluations: mean over the runs of each algorithm, band from best to worst run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = max(int(r.history_evaluations[-1]) for r in records)
    grid = np.linspace(0, top, 300)
    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    for algorithm in dict.fromkeys(r.algorithm for r in records):
        runs = [r for r in records if r.algorithm == algorithm]
        curves = np.array([best_so_far(r.history_evaluations, r.history_cost, grid) for r in runs])
        ok = ~np.isnan(curves).any(axis=0)
        colour = COLOURS.get(algorithm)
        ax.plot(grid[ok], curves[:, ok].mean(axis=0), color=colour, lw=1.8, label=f"{algorithm} (mean of {len(runs)})")
        ax.fill_between(grid[ok], curves[:, ok].min(axis=0), curves[:, ok].max(axis=0), color=colour, alpha=0.15, lw=0)
    ax.axhline(INFEASIBLE_COST, color="0.3", ls="--", lw=0.8)
    ax.text(grid[0], INFEASIBLE_COST, "infeasible above 3.5", va="bottom", ha="left", fontsize=8, color="0.3")
    ax.set_yscale("log")
    ax.set_xlabel("cost evaluations")
    ax.set_ylabel("best cost F (log scale)")
    ax.set_title(f"{title}: best cost against evaluations (band: best to worst run)" if title else "Convergence")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8, loc="upper right")
    suffix = Path(path).suffix.lstrip(".") or "png"
    replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=120, format=suffix))
    plt.close(fig)
