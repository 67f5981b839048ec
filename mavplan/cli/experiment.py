"""``mavplan experiment``: the paper's Table 2 and Figure 5, every algorithm on equal budgets."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from ..errors import InputError
from .app import main
from .options import scheduler_options


@main.command(short_help="Reproduce the paper's Table 2 and Figure 5.")
@click.option(
    "--scenario",
    "scenarios",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Scenario TOML (repeatable) [default missions/*.toml].",
)
@click.option(
    "--algorithms",
    default="ga,pso,apso,mpso,de,mpso+seed",
    help="Comma-separated algorithms, in the table's column order; NAME+seed starts from the grid search's path"
    " [default ga,pso,apso,mpso,de,mpso+seed].",
)
@click.option("--runs", default=10, type=click.IntRange(1), help="Seeded runs: seeds 0..runs-1 [default 10].")
@click.option(
    "--evaluations",
    default=9060,
    type=click.IntRange(1),
    help="Cost evaluations per run, the same for every algorithm [default 9060].",
)
@click.option("--swarm-size", default=60, type=click.IntRange(1), help="Particles, or GA/DE population [default 60].")
@click.option("--jobs", type=click.IntRange(1), help="Worker processes of the local pool [default every core].")
@scheduler_options("runs")
@click.option(
    "--out",
    "out_dir",
    default="results",
    type=click.Path(path_type=Path),
    help="Folder for table2.md, table2.csv, runs.csv and the figures [default results].",
)
def experiment(scenarios, algorithms, runs, evaluations, swarm_size, jobs, scheduler, scheduler_timeout_s,
               out_dir) -> None:  # fmt: skip
    """Reproduce the paper's Table 2 and Figure 5: every algorithm, seeded runs, equal budgets."""
    from ..executors import parse_scheduler
    from ..experiment import parse_algorithms, run_experiment, summarise, table_markdown, write_results
    from ..fileio import check_folder

    where = parse_scheduler(scheduler, scheduler_timeout_s)
    check_folder(out_dir, "--out folder")
    names = parse_algorithms(algorithms)
    paths = list(scenarios) or sorted(Path("missions").glob("*.toml"))
    if not paths:
        raise InputError("no scenarios: give --scenario or run where missions/*.toml exists")
    total = len(paths) * len(names) * runs
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            click.echo(f"\r{done}/{total} runs, {time.perf_counter() - t0:.0f} s", err=True, nl=done == total)

    records = run_experiment(
        paths, names, range(runs), evaluations=evaluations, population=swarm_size, jobs=jobs, progress=progress,
        scheduler=where,
    )  # fmt: skip
    click.echo(table_markdown(summarise(records)))
    written = write_results(records, out_dir)
    click.echo(f"{total} runs in {time.perf_counter() - t0:.1f} s; wrote {', '.join(str(p) for p in written)}")
