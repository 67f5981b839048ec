"""Reliability on hard routes: plan every scenario for seeds 0-9, write, check and test each mission.

    python scripts/routes.py [--seeds 10] [--jobs 2] [--only NAME ...] [--configs NAME ...] [--save DIR]

For every scenario in ``missions/*.toml`` and ``missions/routes/*.toml``, and for each
configuration (the defaults, and ``--evaluations 30000 --waypoints 8``), plans with seeds
0..N-1 through the library (:func:`mavplan.planner.plan_mission`, as ``mavplan plan`` does),
writes the QGC WPL file, reads it back and

* checks it as ``mavplan check`` does (:func:`mavplan.check_dem.check_against_dem`: the DEM read
  afresh around the mission), and
* tests it against the raw DEM pixels, independently of mavplan's geometry
  (``tests/raw_pixels.py``): points every 5 m along the straight legs between the items'
  positions (after the climb-out) and around the loiter circles, each compared with the DEM
  pixel under it, and their geodesic distance to every zone's centre; and the climb-out
  against the take-off surface (column ``c-out``: at least 10 % of its distance from home, up
  to the clearance, above the highest of the 2 x 2 pixels around each point), all in the
  configuration's air (its wind's turn radius and climb gradients);
* checks it again at 80 % of the default climb with no margin (``check --climb-max 4.0
  --climb-margin 1``: column ``80 %``), and records whether the failsafe RTL is safe from
  every point of the route (column ``RTL ok``: to home, or to the rally points ``--rally
  auto`` placed).

The configurations (``--configs``): ``defaults``; ``30000 evals, 8 wp``; ``wind 10`` (from
any direction) and ``wind 12@270`` (from the west), planned and checked in that wind;
``rally auto``. By default the first two.

With ``--save DIR`` every written mission is also kept as ``DIR/ROUTE.CONFIG.SEED.waypoints``,
so two versions of the code can be compared byte for byte (``diff -r``).

A route whose description says "no path" must exit with :class:`~mavplan.seed.NoPathError`
and its reason, within 5 s. Prints one line per route and configuration.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.raw_pixels import raw_pixel_margins  # noqa: E402  (the independent reference the tests use)

ROUTES = sorted((ROOT / "missions").glob("*.toml")) + sorted((ROOT / "missions" / "routes").glob("*.toml"))
#: each configuration: its plan settings, and the aircraft's limits (the air) it plans and checks with
CONFIGS = {
    "defaults": ({}, {}),
    "30000 evals, 8 wp": ({"evaluations": 30000, "waypoints": 8}, {}),
    "wind 10": ({}, {"wind_mps": 10.0}),
    "wind 12@270": ({}, {"wind_mps": 12.0, "wind_from_deg": 270.0}),
    "rally auto": ({"rally": "auto"}, {}),
}
DEFAULT_CONFIGS = ("defaults", "30000 evals, 8 wp")


def one(job):
    """Plan, write, read back, check and test one (route, configuration, seed)."""
    path, config, seed, save = job
    from mavplan.check_dem import check_against_dem
    from mavplan.formats import read_wpl, write_mission
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario
    from mavplan.seed import NoPathError
    from mavplan.vehicle import VehicleLimits

    sc = load_scenario(path)
    changes, air = CONFIGS[config]
    limits = VehicleLimits(**air)
    settings = PlanSettings().updated(**sc.settings).updated(seed=seed, **changes)
    t0 = time.perf_counter()
    try:
        plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings, limits)
    except NoPathError as exc:
        return dict(route=path.stem, config=config, seed=seed, no_path=str(exc), s=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    row = dict(route=path.stem, config=config, seed=seed, s=seconds, plan_s=plan.timings_s["optimise"])
    row.update(cost=plan.cost, waypoints=plan.problem.n_waypoints, written=plan.feasible, runs=plan.runs)
    if plan.feasible:
        with tempfile.TemporaryDirectory() as tmp:
            f = Path(tmp) / "m.waypoints"
            write_mission(plan.items, f)
            items = read_wpl(f)
            if save:
                tag = config.replace(" ", "_").replace(",", "")
                (Path(save) / f"{path.stem}.{tag}.{seed}.waypoints").write_bytes(f.read_bytes())
        check, _ = check_against_dem(items, sc.dem_paths, zones=sc.zones, limits=limits,
                                     clearance_m=settings.clearance_m, rally=plan.rally)  # fmt: skip
        row["check"] = check.ok
        row["rtl_ok"] = check.failsafe.ok
        row["rally"] = len(plan.rally)
        weak = limits.updated(climb_max_mps=4.0, climb_margin=1.0)  # 80 % of the climb, judged without margin
        row["check_80"] = check_against_dem(items, sc.dem_paths, zones=sc.zones, limits=weak,
                                            clearance_m=settings.clearance_m)[0].ok  # fmt: skip
        m = raw_pixel_margins(items, sc.dem_paths[0], sc.zones, clearance_m=settings.clearance_m,
                              wind_mps=limits.wind_mps, wind_from_deg=air.get("wind_from_deg"))  # fmt: skip
        row["lowest_m"], row["zone_margin_m"], row["climb_out_m"] = m.lowest_m, m.zone_margin_m, m.climb_out_margin_m
        row["length_km"] = plan.length_m / 1000
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="route names (file stems)")
    ap.add_argument("--save", metavar="DIR", help="keep every written mission in DIR, to compare versions")
    ap.add_argument("--configs", nargs="*", choices=list(CONFIGS), default=list(DEFAULT_CONFIGS))
    args = ap.parse_args()
    routes = [p for p in ROUTES if not args.only or p.stem in args.only]
    if args.save:
        Path(args.save).mkdir(parents=True, exist_ok=True)
    jobs = [(p, c, s, args.save) for p in routes for c in args.configs for s in range(args.seeds)]
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs, chunksize=1)
    print(
        f"{'route':22} {'configuration':18} {'written':>7} {'check':>6} {'>=50 m':>6} {'zones':>6} {'c-out':>6}"
        f" {'80 %':>6} {'RTL ok':>6} {'rally':>5} {'cost mean':>9} {'min':>7} {'wp':>4} {'km':>5} {'lowest m':>8}"
        f" {'plan s':>6} {'total s':>7}"
    )
    for p in routes:
        for c in args.configs:
            rs = [r for r in rows if r["route"] == p.stem and r["config"] == c]
            if any("no_path" in r for r in rs):
                worst = max(r["s"] for r in rs)
                print(f"{p.stem:22} {c:18} no path in {sum('no_path' in r for r in rs)}/{len(rs)}, "
                      f"at most {worst:.2f} s: {rs[0].get('no_path', '')}")  # fmt: skip
                continue
            ok = [r for r in rs if r["written"]]
            costs = [r["cost"] for r in ok]
            print(
                f"{p.stem:22} {c:18} {len(ok):3d}/{len(rs):<3d} {sum(r['check'] for r in ok):3d}/{len(rs):<2d}"
                f" {sum(r['lowest_m'] >= 50.0 - 1e-6 for r in ok):3d}/{len(rs):<2d}"
                f" {sum(r['zone_margin_m'] > 0 for r in ok):3d}/{len(rs):<2d}"
                f" {sum(r['climb_out_m'] >= 0 for r in ok):3d}/{len(rs):<2d}"
                f" {sum(r['check_80'] for r in ok):3d}/{len(rs):<2d}"
                f" {sum(r['rtl_ok'] for r in ok):3d}/{len(rs):<2d}"
                f" {statistics.median(r['rally'] for r in ok) if ok else 0:5.0f}"
                f" {statistics.mean(costs) if costs else float('nan'):9.4f} {min(costs, default=float('nan')):7.4f}"
                f" {statistics.median(r['waypoints'] for r in rs):4.0f}"
                f" {statistics.median(r.get('length_km', 0) for r in rs):5.1f}"
                f" {min((r['lowest_m'] for r in ok), default=float('nan')):8.1f}"
                f" {statistics.median(r['plan_s'] for r in rs):6.2f} {statistics.median(r['s'] for r in rs):7.2f}"
            )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
