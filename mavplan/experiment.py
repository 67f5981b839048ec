"""The paper's experiment (Table 2, Figure 5): every algorithm, seeded runs, equal budgets.

:func:`run_experiment` plans each scenario with each algorithm for each seed on a process
pool (every core), :func:`summarise` reduces the runs to the paper's statistics, and
:func:`write_results` writes ``table2.md``, ``table2.csv``, ``runs.csv`` and one
convergence figure per terrain.

Every run is the planner's own (:func:`mavplan.solve.prepare` and :func:`mavplan.solve.run_once`):
the same objective, seed, flyability and judge as ``plan``, with ArduPlane's default aircraft.
The paper's algorithms run unseeded, as the paper ran them, on
:data:`~mavplan.request.DEFAULT_WAYPOINTS` waypoints; an algorithm named ``NAME+seed``
(``mpso+seed``) starts from the grid search's path with the route's own waypoint count, as
``plan`` does by default.

A run's *cost* is the optimiser's best (what it minimised). It is *feasible* when its best
path, as a mission would carry it (quantised to the file's 1e-7 degree and centimetres, and
lifted where that rounding left it short, as ``plan`` does), is
(:attr:`mavplan.cost.CostTerms.feasible`: no collision, zone, turn or climb penalty); the two
can disagree where that lift rescues a path whose cost carries a penalty. The paper's rule,
cost <= 3.5, can miss a collision when the other terms are small (P + a short under-terrain
fraction can stay below 3.5).
Its wall time is the optimiser's (and the seed search's, for a seeded run); reading the
terrain is done once per worker and scenario, and is not counted.
"""

from __future__ import annotations

import csv
import io
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .executors import Scheduler, map_jobs
from .optimisers import ALGORITHMS
from .planner import read_problem
from .problem import Problem
from .request import DEFAULT_WAYPOINTS, PlanSettings
from .scenario import load_scenario
from .solve import RunOutcome, Setup, optimiser_for, prepare, run_once

#: The paper's Table 2 (cost mean, standard deviation), for the results' README.
PAPER_TABLE2 = {
    "Daklak": {"ga": (0.3381, 0.0007), "pso": (0.3562, 0.0012), "apso": (0.3363, 0.0001), "mpso": (0.3366, 0.0001)},
    "Dakrong": {"ga": (1.5707, 3.4002), "pso": (1.3245, 2.2532), "apso": (0.7547, 1.1049), "mpso": (0.4527, 1.0193)},
    "Lang Co": {"ga": (0.3856, 0.0015), "pso": (0.3964, 0.0021), "apso": (0.3548, 0.0002), "mpso": (0.3546, 0.0002)},
}


@dataclass
class RunRecord:
    """One seeded run of one algorithm on one scenario."""

    scenario: str
    algorithm: str
    seed: int
    cost: float
    evaluations: int
    wall_s: float
    #: the run as its objective saw it (:class:`~mavplan.solve.Trace`): evaluations spent, best
    #: cost so far, and whether that best path was feasible, after each batch
    history_evaluations: np.ndarray
    history_cost: np.ndarray
    history_feasible: np.ndarray
    #: the best path is feasible (:attr:`mavplan.cost.CostTerms.feasible`, as ``check`` judges)
    feasible: bool = True


@dataclass
class Summary:
    """Table 2's statistics for one terrain and algorithm."""

    scenario: str
    algorithm: str
    runs: int
    mean: float
    std: float
    best: float
    worst: float
    feasible: int
    median_wall_s: float


#: the suffix of a seeded algorithm's name
SEEDED = "+seed"


def parse_algorithms(text: str) -> list[str]:
    """``"ga,pso,MPSO+seed"`` as the experiment's column names (lower case), refusing an unknown one."""
    names = [a.strip().lower() for a in text.split(",") if a.strip()]
    unknown = [a for a in names if a.removesuffix(SEEDED) not in ALGORITHMS]
    if unknown or not names:
        raise InputError(
            f"unknown algorithm(s) {', '.join(unknown) or '(none given)'} in --algorithms; choose from "
            f"{', '.join(ALGORITHMS)} (NAME{SEEDED} starts from the grid search's path)"
        )
    return names


_PROBLEMS: dict[str, tuple[str, Problem, PlanSettings]] = {}


def _problem(path: str) -> tuple[str, Problem, PlanSettings]:
    """The scenario's problem, built once per worker process."""
    if path not in _PROBLEMS:
        sc = load_scenario(path)
        settings = PlanSettings().updated(**sc.settings)
        problem = read_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
        _PROBLEMS[path] = (sc.name, problem, settings)
    return _PROBLEMS[path]


def _settings(base: PlanSettings, algorithm: str, population: int, seed: int) -> PlanSettings:
    """A run's settings: the scenario's, with the algorithm (seeded or not), population and seed."""
    seeded = algorithm.endswith(SEEDED)
    name = algorithm[: -len(SEEDED)] if seeded else algorithm
    return base.updated(algorithm=name, swarm_size=population, seed=seed, seeded=seeded)


def _run(job: tuple[str, str, int, int, int]) -> RunRecord:
    return _run_and_setup(job)[0]


def _run_and_setup(job: tuple[str, str, int, int, int]) -> tuple[RunRecord, Setup, RunOutcome]:
    """One run, with what it was set up and ended with (the mission it would carry is
    ``mission_for(setup.problem, outcome.path_m)``)."""
    scenario, algorithm, seed, evaluations, population = job
    name, problem, base = _problem(scenario)
    settings = _settings(base, algorithm, population, seed)
    t0 = time.perf_counter()
    # the planner's one run: its best path judged as a mission would carry it (no fallback to the
    # seed: the experiment measures the algorithm)
    setup = prepare(problem, settings, evaluations)
    run = run_once(setup, seed, repair_short=settings.flyable)
    wall = time.perf_counter() - t0
    r = run.result
    record = RunRecord(name, algorithm, seed, r.best_cost, r.evaluations, wall, *run.trace.arrays(), run.feasible)
    return record, setup, run


def run_experiment(
    scenarios: Sequence[str | Path],
    algorithms: Sequence[str],
    seeds: Sequence[int] = range(10),
    *,
    evaluations: int = 9060,
    population: int = 60,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    scheduler: Scheduler | None = None,
) -> list[RunRecord]:
    """Run every (scenario, algorithm, seed) with the same budget; results in a fixed order.

    ``scheduler``: where the runs go (:func:`~mavplan.executors.map_jobs`; default a pool of
    ``jobs`` processes). Each run is seeded, so every scheduler gives the same records but
    their wall times."""
    jobs_list = [
        (str(s), a, int(seed), evaluations, population) for s in scenarios for a in algorithms for seed in seeds
    ]
    for s in scenarios:  # fail fast, in this process, on a bad scenario, algorithm or budget
        base = PlanSettings().updated(**load_scenario(s).settings)
        for a in algorithms:
            settings = _settings(base, a, population, 0)
            optimiser_for(settings, 3 * (settings.waypoint_count or DEFAULT_WAYPOINTS), evaluations)
    return map_jobs(_run, jobs_list, scheduler=scheduler, workers=jobs, progress=progress)


def summarise(records: Sequence[RunRecord]) -> list[Summary]:
    """Mean, standard deviation (population, as over the paper's ten runs), best, worst, feasible count."""
    out = []
    keys = list(dict.fromkeys((r.scenario, r.algorithm) for r in records))
    for scenario, algorithm in keys:
        rs = [r for r in records if r.scenario == scenario and r.algorithm == algorithm]
        costs = np.array([r.cost for r in rs])
        out.append(
            Summary(
                scenario,
                algorithm,
                len(rs),
                float(costs.mean()),
                float(costs.std()),
                float(costs.min()),
                float(costs.max()),
                sum(r.feasible for r in rs),
                statistics.median(r.wall_s for r in rs),
            )
        )
    return out


def table_markdown(summaries: Sequence[Summary]) -> str:
    """Table 2's layout (terrains as rows, algorithms as columns), then the details per cell."""
    scenarios = list(dict.fromkeys(s.scenario for s in summaries))
    algorithms = list(dict.fromkeys(s.algorithm for s in summaries))
    cell = {(s.scenario, s.algorithm): s for s in summaries}
    lines = ["| terrain | " + " | ".join(algorithms) + " |", "|---|" + "---|" * len(algorithms)]
    for sc in scenarios:
        row = [cell[sc, a] for a in algorithms]
        best = min(r.mean for r in row)
        lines.append(
            f"| {sc} | "
            + " | ".join(
                (f"**{r.mean:.4f} ± {r.std:.4f}**" if r.mean == best else f"{r.mean:.4f} ± {r.std:.4f}") for r in row
            )
            + " |"
        )
    lines += [
        "",
        "| terrain | algorithm | runs | mean | std | best | worst | feasible | median s/run |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lines.append(
            f"| {s.scenario} | {s.algorithm} | {s.runs} | {s.mean:.4f} | {s.std:.4f} | {s.best:.4f} | "
            f"{s.worst:.4f} | {s.feasible}/{s.runs} | {s.median_wall_s:.2f} |"
        )
    return "\n".join(lines) + "\n"


def table_csv(summaries: Sequence[Summary]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["terrain", "algorithm", "runs", "mean", "std", "best", "worst", "feasible", "median_wall_s"])
    for s in summaries:
        w.writerow(
            [
                s.scenario,
                s.algorithm,
                s.runs,
                f"{s.mean:.6f}",
                f"{s.std:.6f}",
                f"{s.best:.6f}",
                f"{s.worst:.6f}",
                s.feasible,
                f"{s.median_wall_s:.4f}",
            ]
        )
    return buf.getvalue()


def runs_csv(records: Sequence[RunRecord]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["terrain", "algorithm", "seed", "cost", "feasible", "evaluations", "wall_s"])
    for r in records:
        w.writerow(
            [r.scenario, r.algorithm, r.seed, f"{r.cost:.6f}", int(r.feasible), r.evaluations, f"{r.wall_s:.4f}"]
        )
    return buf.getvalue()


def write_results(records: Sequence[RunRecord], out_dir: str | Path) -> list[Path]:
    """Write the tables and one Figure 5 style PNG per terrain into ``out_dir`` (all of them, or none)."""
    from .fileio import OutputSet, check_folder
    from .plots import convergence_figure

    out = check_folder(out_dir, "--out folder")
    summaries = summarise(records)
    with OutputSet() as files:
        for name, text in (
            ("table2.md", table_markdown(summaries)),
            ("table2.csv", table_csv(summaries)),
            ("runs.csv", runs_csv(records)),
        ):
            files.add_text(out / name, text)
        for scenario in dict.fromkeys(r.scenario for r in records):
            path = out / f"fig5_{scenario.lower().replace(' ', '')}.png"
            convergence_figure([r for r in records if r.scenario == scenario], path, title=scenario, outputs=files)
        return files.commit()
