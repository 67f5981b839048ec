"""Reliability on hard routes: plan every scenario for seeds 0-9, write, check and test each mission.

    python scripts/routes.py [--seeds 10] [--jobs 2] [--only NAME ...] [--save DIR]

For every scenario in ``missions/*.toml`` and ``missions/routes/*.toml``, and for each
configuration (the defaults, and ``--evaluations 30000 --waypoints 8``), plans with seeds
0..N-1 through the library (:func:`mavplan.planner.plan_mission`, as ``mavplan plan`` does),
writes the QGC WPL file, reads it back and

* checks it as ``mavplan check`` does (:func:`mavplan.check_dem.check_against_dem`: the DEM read
  afresh around the mission), and
* tests it against the raw DEM pixels, independently of mavplan's geometry
  (``tests/raw_pixels.py``): points every 5 m along the straight legs between the items'
  positions (after the climb-out) and around the loiter circles, each compared with the DEM
  pixel under it, and their geodesic distance to every zone's centre.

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
CONFIGS = {"defaults": {}, "30000 evals, 8 wp": {"evaluations": 30000, "waypoints": 8}}


def one(job):
    """Plan, write, read back, check and test one (route, configuration, seed)."""
    path, config, seed, save = job
    from mavplan.check_dem import check_against_dem
    from mavplan.formats import read_wpl, write_mission
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario
    from mavplan.seed import NoPathError

    sc = load_scenario(path)
    settings = PlanSettings().updated(**sc.settings).updated(seed=seed, **CONFIGS[config])
    t0 = time.perf_counter()
    try:
        plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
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
        check, _ = check_against_dem(items, sc.dem_paths, zones=sc.zones, clearance_m=settings.clearance_m)
        row["check"] = check.ok
        row["lowest_m"], row["zone_margin_m"] = raw_pixel_margins(items, sc.dem_paths[0], sc.zones)
        row["length_km"] = plan.length_m / 1000
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="route names (file stems)")
    ap.add_argument("--save", metavar="DIR", help="keep every written mission in DIR, to compare versions")
    args = ap.parse_args()
    routes = [p for p in ROUTES if not args.only or p.stem in args.only]
    if args.save:
        Path(args.save).mkdir(parents=True, exist_ok=True)
    jobs = [(p, c, s, args.save) for p in routes for c in CONFIGS for s in range(args.seeds)]
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(one, jobs, chunksize=1)
    print(
        f"{'route':22} {'configuration':18} {'written':>7} {'check':>6} {'>=50 m':>6} {'zones':>6} {'cost mean':>9}"
        f" {'min':>7} {'wp':>4} {'km':>5} {'lowest m':>8} {'plan s':>6} {'total s':>7}"
    )
    for p in routes:
        for c in CONFIGS:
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
                f" {statistics.mean(costs) if costs else float('nan'):9.4f} {min(costs, default=float('nan')):7.4f}"
                f" {statistics.median(r['waypoints'] for r in rs):4.0f}"
                f" {statistics.median(r.get('length_km', 0) for r in rs):5.1f}"
                f" {min((r['lowest_m'] for r in ok), default=float('nan')):8.1f}"
                f" {statistics.median(r['plan_s'] for r in rs):6.2f} {statistics.median(r['s'] for r in rs):7.2f}"
            )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
