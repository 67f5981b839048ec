"""The Table 2 experiment on a small budget: deterministic, parallel-safe, and its files."""

from __future__ import annotations

import csv

import numpy as np

from mavplan.experiment import run_experiment, summarise, table_markdown
from mavplan.plots import best_so_far

from .conftest import MISSIONS, invoke

SMALL = dict(evaluations=300, population=20)


def test_parallel_runs_equal_sequential_runs_and_summaries_add_up(dems):
    scen = [MISSIONS / "daklak.toml"]
    par = run_experiment(scen, ["mpso", "ga"], range(3), jobs=2, **SMALL)
    seq = run_experiment(scen, ["mpso", "ga"], range(3), jobs=1, **SMALL)
    assert [(r.algorithm, r.seed, r.cost) for r in par] == [(r.algorithm, r.seed, r.cost) for r in seq]
    assert all(r.evaluations <= 300 for r in par)
    rows = summarise(par)
    assert [(s.algorithm, s.runs) for s in rows] == [("mpso", 3), ("ga", 3)]
    mpso = [r.cost for r in par if r.algorithm == "mpso"]
    assert rows[0].mean == np.mean(mpso) and rows[0].std == np.std(mpso)
    assert rows[0].best == min(mpso) and rows[0].worst == max(mpso)
    md = table_markdown(rows)
    assert md.splitlines()[0] == "| terrain | mpso | ga |"
    assert f"{rows[0].mean:.4f} ± {rows[0].std:.4f}" in md


def test_experiment_command_writes_tables_and_figures(tmp_path, dems):
    out = tmp_path / "res"
    r = invoke(
        "experiment",
        "--scenario",
        MISSIONS / "langco.toml",
        "--algorithms",
        "pso,de",
        "--runs",
        "2",
        "--evaluations",
        "200",
        "--swarm-size",
        "20",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader((out / "table2.csv").open()))
    assert [(row["terrain"], row["algorithm"], row["runs"]) for row in rows] == [
        ("Lang Co", "pso", "2"),
        ("Lang Co", "de", "2"),
    ]
    runs = list(csv.DictReader((out / "runs.csv").open()))
    assert len(runs) == 4 and all(int(x["evaluations"]) <= 200 for x in runs)
    png = (out / "fig5_langco.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    import matplotlib.image

    h, w = matplotlib.image.imread(out / "fig5_langco.png").shape[:2]
    assert (w, h) == (900, 540)


def test_unknown_algorithm_is_refused(tmp_path):
    r = invoke("experiment", "--algorithms", "mpso,sa", "--out", tmp_path)
    assert r.exit_code == 2 and "unknown algorithm(s) sa" in r.output


def test_best_so_far_steps():
    got = best_so_far(np.array([10, 20, 30]), np.array([5.0, 3.0, 4.0]), np.array([0, 10, 25, 30, 99]))
    assert np.isnan(got[0]) and list(got[1:]) == [5.0, 3.0, 3.0, 3.0]


def test_a_run_is_feasible_when_the_mission_it_would_write_passes_check(dems):
    """The experiment's verdict is the planner's: its run's best path is judged as a mission
    carries it (quantised, lifted where the rounding left it short), and that mission is what
    ``check`` passes or fails: both happen here. Daklak GA seed 1's best path passes as written
    (no penalty; since the descents are planned as steep as the aircraft follows them, issue 23);
    Dakrong GA seeds 0 and 1 fail either way: (since the take-off surface) their unseeded first legs
    climb out of home under it."""
    from mavplan.check import check_mission
    from mavplan.experiment import _run_and_setup
    from mavplan.planner import mission_for

    verdicts = {}
    for scenario, seed in (("daklak", 1), ("dakrong", 0), ("dakrong", 1)):
        record, setup, run = _run_and_setup((str(MISSIONS / f"{scenario}.toml"), "ga", seed, 200, 20))
        p = setup.problem  # (seeded: the problem rebuilt around the seed)
        items = mission_for(p, run.path_m, "amsl")
        check = check_mission(items, p.terrain, p.zones_m, p.limits, p.clearance_m)
        assert record.feasible == check.ok, (scenario, seed, check.problems)
        if scenario == "dakrong":
            assert check.climb_out is not None and not check.climb_out.ok, check.problems
        verdicts[scenario, seed] = (record.feasible, record.cost > 3.0)
    # a feasible run and two infeasible ones, whose optimiser's paths carry a penalty: the verdicts agree
    assert verdicts == {("daklak", 1): (True, False), ("dakrong", 0): (False, True), ("dakrong", 1): (False, True)}
