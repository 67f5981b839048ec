"""Upload + verify time against MAVSDK's vehicle-side mission server, through a faulty radio.

    python scripts/bench_link.py [--seeds 10] [--timeouts 0.5,1.5] [--faults all] [--code DIR]

A 9-item mission and 5 fence circles are uploaded and read back (``upload_mission``) through
a UDP relay (tests/peers.py) that loses, reorders, duplicates, delays or garbles datagrams,
once per relay seed, to a MAVSDK vehicle with each mission timeout. Prints, per fault and
vehicle timeout: runs that succeeded (and were verified), median and worst seconds, median
resends and restarts. ``--code DIR`` measures the mavplan found in DIR instead (a checkout
of an earlier commit, for a before/after in one run).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FAULTS = {
    "clean": {},
    "20% loss": {"loss": 0.2},
    "30% loss": {"loss": 0.3},
    "reorder (0-20 ms)": {"jitter_s": 0.02},
    "10% duplicate": {"duplicate": 0.1},
    "200 ms delay": {"delay_s": 0.2},
    "garbage (20%)": {"garbage": 0.2},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--timeouts", default="0.5,1.5", help="the vehicle's mission timeouts, seconds")
    ap.add_argument("--faults", default="all", help="comma-separated names from the table, or all")
    ap.add_argument("--code", type=Path, help="measure the mavplan package in this folder")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from tests.peers import Relay, Vehicle  # (this checkout's peers, whichever mavplan is measured)

    if args.code:  # forget this checkout's mavplan, and measure the other one
        for name in [m for m in sys.modules if m == "mavplan" or m.startswith("mavplan.")]:
            del sys.modules[name]
        sys.path.insert(0, str(args.code.resolve()))
    import mavplan
    from mavplan.link import MissionLink, upload_mission
    from mavplan.mission import MissionItem

    # (a checkout from before MissionLink.connect opened a connection with MissionLink itself)
    connect = getattr(MissionLink, "connect", MissionLink)

    items = [MissionItem(0, 0, 16, lat_deg=11.8, lon_deg=108.5, alt_m=1000.0)] + [
        MissionItem(i, 3, 16, lat_deg=11.8 + 0.001 * i, lon_deg=108.5 + 0.002 * i, alt_m=100.0 + i) for i in range(1, 9)
    ]
    fence = [MissionItem(i, 0, 5004, param1=400.0, lat_deg=11.81 + 0.01 * i, lon_deg=108.51) for i in range(5)]
    big = [items[0]] + [
        MissionItem(i, 3, 16, lat_deg=11.8 + 0.0005 * i, lon_deg=108.5, alt_m=100.0 + i) for i in range(1, 100)
    ]
    names = list(FAULTS) if args.faults == "all" else [f.strip() for f in args.faults.split(",")]
    print(f"mavplan from {Path(mavplan.__file__).parent}; {args.seeds} relay seeds; 9 items + 5 fence circles")
    print(f"{'fault':20} {'vehicle':>7} {'ok':>6} {'median s':>9} {'worst s':>8} {'resends':>8} {'restarts':>9}")
    for timeout_s in (float(t) for t in args.timeouts.split(",")):
        vehicle = Vehicle(timeout_s=timeout_s)
        try:
            for name in names:
                runs = []
                for seed in range(args.seeds):
                    relay = Relay(vehicle.port, seed=seed, **FAULTS[name])
                    t0 = time.perf_counter()
                    try:
                        with connect(f"udpout:127.0.0.1:{relay.port}", heartbeat_timeout_s=10) as link:
                            t0 = time.perf_counter()
                            r = upload_mission(link, items, fence=fence)
                        resent = r.mission.resent + r.fence.resent + r.verify.resent
                        restarts = r.mission.restarts + r.fence.restarts + r.verify.restarts
                        runs.append((time.perf_counter() - t0, resent, restarts))
                    except Exception as exc:  # a failed run is counted and shown, not hidden
                        runs.append((None, type(exc).__name__, str(exc)[:60]))
                    finally:
                        relay.close()
                ok = [r for r in runs if r[0] is not None]
                nan = float("nan")
                median, worst = (statistics.median(r[0] for r in ok), max(r[0] for r in ok)) if ok else (nan, nan)
                resends = statistics.median(r[1] for r in ok) if ok else nan
                restarts = statistics.median(r[2] for r in ok) if ok else nan
                print(f"{name:20} {timeout_s:6.1f}s {len(ok):>3}/{len(runs):<2} {median:9.2f} {worst:8.2f}"
                      f" {resends:8.0f} {restarts:9.0f}", flush=True)  # fmt: skip
                for r in runs:
                    if r[0] is None:
                        print(f"   failed: {r[1]}: {r[2]}")
            if timeout_s == 1.5:
                with connect(f"udpout:127.0.0.1:{vehicle.port}") as link:
                    times = []
                    for _ in range(5):
                        t0 = time.perf_counter()
                        upload_mission(link, big)
                        times.append(time.perf_counter() - t0)
                print(f"{'clean, 100 items':20} {timeout_s:6.1f}s {'5/5':>6} {statistics.median(times):9.3f}"
                      f" {max(times):8.3f}")  # fmt: skip
        finally:
            vehicle.close()


if __name__ == "__main__":
    main()
