"""The simulator's speed: one mission flown at x real time, a wind sweep of 8 on the pool, and what
``plan --simulate`` adds to a plan.

    python scripts/bench_sim.py [--scenario missions/dakrong.toml] [--repeats 3]

1. one calm flight of the scenario's default mission (seed 0) on one core: wall time and x real
   time (flight time over wall time), median and range of ``--repeats``; with, as the same run's
   baseline, the bare JSBSim airframe stepped for the same flight time with fixed controls (so the
   ratio is what the autopilot and the judge cost on top of the flight dynamics);
2. a wind sweep of 8 directions (10 m/s, light turbulence) on the process pool (2 workers): wall time;
3. ``plan --simulate``: the plan, then the calm flight with the plan's own check (what the option
   adds), each timed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def stats(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.2f} (range {min(xs):.2f}-{max(xs):.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "missions" / "dakrong.toml"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario
    from mavplan.sim.airframe import Airframe
    from mavplan.sim.simulate import Conditions, flight_params, flight_variants, simulate_mission
    from mavplan.vehicle import VehicleLimits

    sc = load_scenario(args.scenario)
    limits = VehicleLimits()
    settings = PlanSettings().updated(**sc.settings).updated(seed=0)
    plan_s, fly_s = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings, limits)
        t1 = time.perf_counter()
        report = simulate_mission(plan.items, sc.dem_paths, zones=sc.zones, params=flight_params({}, limits),
                                  limits=limits, clearance_m=settings.clearance_m, rally=plan.rally,
                                  check=(plan.check, plan.problem.terrain), workers=1)  # fmt: skip
        t2 = time.perf_counter()
        plan_s.append(t1 - t0)
        fly_s.append(t2 - t1)
    flight = report.flights[0].track.duration_s
    print(f"{Path(args.scenario).stem}: {plan.length_m / 1000:.1f} km, {flight:.0f} s of flight "
          f"({report.flights[0].track.ending})")  # fmt: skip
    bare = []
    for _ in range(args.repeats):
        af = Airframe()
        af.start(13.0, 108.0, 1000.0, 0.0, 22.0, ground_m=0.0)
        controls = af.trimmed.controls
        n = int(flight / af.dt_s)
        t0 = time.perf_counter()
        for _ in range(n):
            af.step(controls)
        bare.append(time.perf_counter() - t0)
    speed = [flight / s for s in fly_s]
    print(f"1. one flight (plan --simulate's flight and judge), one core: wall {stats(fly_s)} s; "
          f"x real time {stats(speed)}")  # fmt: skip
    print(f"   baseline, the bare airframe for the same flight time: {stats(bare)} s; flight / baseline "
          f"{statistics.median(fly_s) / statistics.median(bare):.2f}")  # fmt: skip
    sweep = flight_variants(Conditions(turbulence="light"), 10.0, 8, 1)
    t0 = time.perf_counter()
    swept = simulate_mission(plan.items, sc.dem_paths, zones=sc.zones, params=flight_params({}, limits), limits=limits,
                             clearance_m=settings.clearance_m, rally=plan.rally, flights=sweep,
                             check=(plan.check, plan.problem.terrain), workers=2)  # fmt: skip
    wall = time.perf_counter() - t0
    total = sum(f.track.duration_s for f in swept.flights)
    worst = min(f.verdict.lowest.margin_m for f in swept.flights if f.verdict.lowest)
    print(f"2. wind sweep of 8 (10 m/s, light turbulence), 2 workers: {wall:.1f} s wall for {total:.0f} s of flight; "
          f"worst margin {worst:+.1f} m")  # fmt: skip
    print(f"3. plan {stats(plan_s)} s; plan --simulate adds {stats(fly_s)} s")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
