"""How far the defaults are from the best path found with 100 times their budget.

    python scripts/gap.py [--seeds 10] [--factor 100] [--jobs 2]

For each shipped scenario (``missions/*.toml``): the mean cost of the defaults over seeds
0..N-1, then the best cost any of several methods finds with ``factor`` times the default
budget of evaluations (seeded mpso with the route's own waypoint count, seeded mpso and apso
with 8 waypoints, the paper's unseeded mpso with 5 and 8; three seeds each), every result
judged as ``check`` judges it (infeasible results do not count); and the defaults' mean gap
to that best, in per cent.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
from pathlib import Path

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
SCENARIOS = sorted(MISSIONS.glob("*.toml"))
#: name: settings changes (on top of the scenario's), with the budget set by --factor
METHODS = {
    "mpso seeded, auto wp": {},
    "mpso seeded, 8 wp": {"waypoints": 8},
    "apso seeded, 8 wp": {"waypoints": 8, "algorithm": "apso"},
    "mpso unseeded, 5 wp": {"waypoints": 5, "seeded": False},
    "mpso unseeded, 8 wp": {"waypoints": 8, "seeded": False},
}
BIG_SEEDS = 3


def one(job) -> tuple[str, str, int, float, bool]:
    path, method, seed, evaluations = job
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario

    sc = load_scenario(path)
    changes = {} if method == "defaults" else {**METHODS[method], "evaluations": evaluations}
    settings = PlanSettings().updated(**sc.settings).updated(seed=seed, **changes)
    plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
    return path.stem, method, seed, plan.cost, plan.feasible


def main() -> None:
    from mavplan.planner import PlanSettings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--factor", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    budget = PlanSettings().budget * args.factor
    jobs = [(p, "defaults", s, None) for p in SCENARIOS for s in range(args.seeds)]
    jobs += [(p, m, s, budget) for p in SCENARIOS for m in METHODS for s in range(BIG_SEEDS)]
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs, chunksize=1)
    print(f"defaults: seeds 0-{args.seeds - 1}; best of: {BIG_SEEDS} seeds x each method at {budget} evaluations")
    print(f"{'scenario':10} {'defaults mean':>13} {'feasible':>8} {'best (100x)':>11} {'by':24} {'gap %':>6}")
    for p in SCENARIOS:
        d = [r for r in rows if r[0] == p.stem and r[1] == "defaults"]
        big = [r for r in rows if r[0] == p.stem and r[1] != "defaults" and r[4]]
        mean = statistics.mean(r[3] for r in d)
        best = min(big, key=lambda r: r[3])
        print(
            f"{p.stem:10} {mean:13.4f} {sum(r[4] for r in d):4d}/{len(d):<3d} {best[3]:11.4f} {best[1]:24}"
            f" {100 * (mean - best[3]) / best[3]:6.2f}"
        )
        for m in METHODS:
            costs = [r[3] for r in rows if r[0] == p.stem and r[1] == m and r[4]]
            shown = f"{min(costs):.4f} (best), {statistics.mean(costs):.4f} (mean)" if costs else "none feasible"
            print(f"   {m:24} {shown}")


if __name__ == "__main__":
    main()
