"""Plan every shipped scenario with default settings and report cost terms, clearance and time.

    python scripts/bench_plan.py [--repeat 5] [--seeds 0]

Times are the library's plan time (DEM read to mission items), median over --repeat runs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from mavplan.planner import PlanSettings, plan_mission
from mavplan.scenario import load_scenario

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=1, help="report seeds 0..N-1")
    args = ap.parse_args()
    print(
        f"{'scenario':10} {'seed':>4} {'cost':>7} {'length':>7} {'altitude':>8} {'collision':>9} {'danger':>7}"
        f" {'min clr m':>9} {'path km':>7} {'median s':>8}"
    )
    for path in sorted(MISSIONS.glob("*.toml")):
        sc = load_scenario(path)
        for seed in range(args.seeds):
            settings = PlanSettings().updated(**sc.settings).updated(seed=seed)
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
                times.append(time.perf_counter() - t0)
            t = plan.terms
            print(
                f"{path.stem:10} {seed:4d} {t['total']:7.4f} {t['length']:7.4f} {t['altitude']:8.4f}"
                f" {t['collision']:9.4f} {t['danger']:7.4f} {plan.check.min_clearance_m:9.1f}"
                f" {plan.length_m / 1000:7.2f} {statistics.median(times):8.2f}"
                + ("" if plan.feasible else "  INFEASIBLE")
            )


if __name__ == "__main__":
    main()
