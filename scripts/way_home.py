"""The way home: ``--end return`` on the shipped scenarios, seeds 0-9.

    python scripts/way_home.py [--seeds 10]

For each scenario plans with ``end = "return"`` through the library (as ``mavplan plan
--end return`` does), writes the QGC WPL file, reads it back, checks it afresh
(:func:`mavplan.check_dem.check_against_dem`, with the zones) and tests it against the raw DEM
pixels (``tests/raw_pixels.py``). Prints, per scenario: missions written and passing, the
way home's length against the straight line, its lowest clearance as check judges it, the
raw pixels' lowest clearance over the whole mission, and the planning time (medians).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.raw_pixels import raw_pixel_margins  # noqa: E402  (the independent reference the tests use)


def main() -> None:
    from pyproj import Geod

    from mavplan.check_dem import check_against_dem
    from mavplan.formats import read_wpl, write_mission
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    print(f"{'scenario':10} {'written':>7} {'check+px':>8} {'home km':>8} {'direct km':>9} {'home min m':>10}"
          f" {'pixels m':>8} {'plan s':>6}")  # fmt: skip
    for path in sorted((ROOT / "missions").glob("*.toml")):
        sc = load_scenario(path)
        written = passed = 0
        home_km, low_m, px_m, secs = [], [], [], []
        for seed in range(args.seeds):
            s = PlanSettings().updated(**sc.settings).updated(end="return", seed=seed)
            t0 = time.perf_counter()
            plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, s)
            secs.append(time.perf_counter() - t0)
            if not plan.feasible:
                continue
            written += 1
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "m.waypoints"
                write_mission(plan.items, out)
                items = read_wpl(out)
            result, _ = check_against_dem(items, sc.dem_paths, zones=sc.zones)
            lowest, margin = raw_pixel_margins(items, sc.dem_paths[0], sc.zones)
            turn = next(k for k, it in enumerate(items) if k > 2 and it.command == 31)
            back = [leg for leg in result.legs if leg.start_seq >= turn]
            passed += result.ok and lowest >= 50.0 and margin > 0
            home_km.append(plan.way_home.length_m / 1000)
            low_m.append(min(leg.min_clearance_m for leg in back))
            px_m.append(lowest)
        _, _, direct = Geod(ellps="WGS84").inv(sc.goal.lon_deg, sc.goal.lat_deg, sc.start.lon_deg, sc.start.lat_deg)
        med = statistics.median
        print(f"{path.stem:10} {written:>4}/{args.seeds:<2} {passed:>5}/{args.seeds:<2} {med(home_km):8.2f}"
              f" {direct / 1000:9.2f} {min(low_m):10.1f} {min(px_m):8.1f} {med(secs):6.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
