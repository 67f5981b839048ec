"""The model against the flight: plan every route, fly the mission in JSBSim, and compare.

    python scripts/sim_routes.py [--only NAME ...] [--jobs 2] [--part calm|wind|calm-in-wind ...]

For the shipped scenarios (``missions/*.toml``) and the hard routes (``missions/routes/*.toml``,
those with a path), the default mission of seed 0 is planned (:func:`mavplan.planner.plan_mission`,
as ``mavplan plan``), then flown by :func:`mavplan.sim.simulate.simulate_mission`:

* ``calm``: once in calm air. Per route: the lowest height over the DEM's own pixels past the
  take-off surface (and its margin over the clearance), the climb-out's margin over the take-off
  surface, the closest zone, the lateral and vertical deviation from ``check``'s flown path (p50,
  p95, max), flight time, and the simulator's speed (x real time, one core);
* ``wind``: planned for ``--wind 10`` (any direction), flown in 10 m/s from 8 directions with light
  turbulence, 3 seeds each (24 flights): the lowest margin over the clearance (min, p5, median),
  zones entered;
* ``calm-in-wind``: the calm-air mission flown in the same 24 winds: what happens.

Prints one table per part.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROUTES = sorted((ROOT / "missions").glob("*.toml")) + sorted((ROOT / "missions" / "routes").glob("*.toml"))


def plan(path: Path, wind_mps: float = 0.0):
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario
    from mavplan.seed import NoPathError
    from mavplan.vehicle import VehicleLimits

    sc = load_scenario(path)
    limits = VehicleLimits(wind_mps=wind_mps)
    settings = PlanSettings().updated(**sc.settings).updated(seed=0)
    try:
        p = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings, limits)
    except NoPathError:
        return sc, None, limits, settings
    return sc, p, limits, settings


def one(job):
    path, part = job
    from mavplan.sim.simulate import Conditions, flight_params, flight_variants, simulate_mission

    sc, p, limits, settings = plan(path, 10.0 if part == "wind" else 0.0)
    if p is None:
        return dict(route=path.stem, part=part, no_path=True)
    if not p.feasible:
        return dict(route=path.stem, part=part, infeasible=True)
    if part == "calm":
        flights = [Conditions()]
    else:
        flights = flight_variants(Conditions(turbulence="light"), 10.0, 8, 3)
    t0 = time.perf_counter()
    report = simulate_mission(p.items, sc.dem_paths, zones=sc.zones, params=flight_params({}, limits), limits=limits,
                              clearance_m=settings.clearance_m, rally=p.rally, flights=flights, workers=1)  # fmt: skip
    wall = time.perf_counter() - t0
    row = dict(route=path.stem, part=part, km=p.length_m / 1000, wall_s=wall, clearance=settings.clearance_m)
    margins = [f.verdict.lowest.margin_m for f in report.flights if f.verdict.lowest is not None]
    row["margins"] = margins
    row["zones_entered"] = sum(any(z.closest_m < 0 for z in f.verdict.zones) for f in report.flights)
    row["closest_zone"] = min((z.closest_m for f in report.flights for z in f.verdict.zones), default=np.inf)
    row["crashed"] = sum(f.track.ending == "crashed" for f in report.flights)
    row["ok"] = sum(f.verdict.ok for f in report.flights)
    row["n"] = len(report.flights)
    f = report.flights[0]
    v = f.verdict
    row["flight_s"] = sum(x.track.duration_s for x in report.flights)
    row["climb_out"] = None if v.climb_out is None else v.climb_out.margin_m
    row["lowest"] = None if v.lowest is None else v.lowest.height_m
    if v.deviation is not None:
        row["lat"], row["ver"], row["below"] = v.deviation.lateral, v.deviation.vertical, v.deviation.below
        row["worst_lat_at"] = v.deviation.worst_lateral_at
    row["ending"] = f.track.ending
    row["problems"] = v.problems[:2]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--part", nargs="*", default=["calm"], choices=["calm", "wind", "calm-in-wind"])
    args = ap.parse_args()
    routes = [p for p in ROUTES if not args.only or p.stem in args.only]
    jobs = [(p, part) for part in args.part for p in routes]
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs, chunksize=1)
    for part in args.part:
        print(f"\n== {part}")
        if part == "calm":
            print(
                f"{'route':22} {'km':>5} {'ok':>3} {'lowest m':>8} {'margin':>7} {'c-out':>6} {'zone m':>7}"
                f" {'lat p50/p95/max m':>18} {'vert p50/p95/max m':>19} {'below p95/max':>13} {'flight s':>8}"
                f" {'x real':>6} ending"
            )
        else:
            print(f"{'route':22} {'ok':>6} {'crash':>5} {'zones in':>8} {'margin min':>10} {'p5':>6} {'median':>7}"
                  f" {'x real':>6}")  # fmt: skip
        for r in rows:
            if r["part"] != part:
                continue
            if r.get("no_path") or r.get("infeasible"):
                print(f"{r['route']:22} {'no path' if r.get('no_path') else 'no safe path found'}")
                continue
            speed = r["flight_s"] / r["wall_s"]
            if part == "calm":
                lat = "/".join(f"{x:.1f}" for x in r.get("lat", ()))
                ver = "/".join(f"{x:.1f}" for x in r.get("ver", ()))
                below = "/".join(f"{x:.1f}" for x in r.get("below", ())[1:])
                co = "-" if r["climb_out"] is None else f"{r['climb_out']:+.1f}"
                print(f"{r['route']:22} {r['km']:5.1f} {'yes' if r['ok'] else 'NO':>3} {r['lowest'] or 0:8.1f}"
                      f" {r['margins'][0] if r['margins'] else float('nan'):+7.1f} {co:>6} {r['closest_zone']:7.0f}"
                      f" {lat:>18} {ver:>19} {below:>13} {r['flight_s']:8.0f} {speed:6.0f} {r['ending']}"
                      + ("" if r["ok"] else f"  {r['problems']}"))  # fmt: skip
            else:
                m = np.array(r["margins"])
                print(f"{r['route']:22} {r['ok']:3d}/{r['n']:<2d} {r['crashed']:5d} {r['zones_entered']:8d}"
                      f" {m.min():+10.1f} {np.percentile(m, 5):+6.1f} {np.median(m):+7.1f} {speed:6.0f}")  # fmt: skip
    sys.stdout.flush()


if __name__ == "__main__":
    main()
