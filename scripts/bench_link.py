"""Upload + verify time on loopback against MAVSDK's vehicle-side mission server, clean and at 20 % loss.

    python scripts/bench_link.py [--seeds 5]

Plans each shipped scenario (default settings), then uploads and reads back its mission,
first directly and then through a relay that drops 20 % of datagrams each way (seeds 0..N-1).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.link import MissionLink, upload_mission  # noqa: E402
from mavplan.planner import PlanSettings, plan_mission  # noqa: E402
from mavplan.scenario import load_scenario  # noqa: E402
from tests.peers import Relay, Vehicle  # noqa: E402


def once(port: int, items) -> tuple[float, int, int]:
    with MissionLink(f"udpout:127.0.0.1:{port}") as link:
        t1 = time.perf_counter()
        r = upload_mission(link, items)
    return time.perf_counter() - t1, r.mission.resent + r.verify.resent, r.mission.restarts + r.verify.restarts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    vehicle = Vehicle()
    try:
        print(
            f"{'scenario':10} {'items':>5} {'clean s':>8} {'20% loss s (median, max)':>26}"
            f" {'resends':>10} {'restarts':>9}"
        )
        for path in sorted((ROOT / "missions").glob("*.toml")):
            sc = load_scenario(path)
            plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, PlanSettings().updated(**sc.settings))
            clean = [once(vehicle.port, plan.items)[0] for _ in range(5)]
            lossy = []
            for seed in range(args.seeds):
                relay = Relay(vehicle.port, loss=0.2, seed=seed)
                try:
                    lossy.append(once(relay.port, plan.items))
                finally:
                    relay.close()
            times = [t for t, _, _ in lossy]
            print(
                f"{path.stem:10} {len(plan.items):5d} {statistics.median(clean):8.3f} "
                f"{statistics.median(times):15.1f}, {max(times):8.1f} "
                f"{'/'.join(str(r) for _, r, _ in lossy):>10} {'/'.join(str(r) for _, _, r in lossy):>9}"
            )
    finally:
        vehicle.close()


if __name__ == "__main__":
    main()
