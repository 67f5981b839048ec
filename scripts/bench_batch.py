"""Routes per second of ``mavplan batch`` under each scheduler, and Dask's per-task overhead.

    python scripts/bench_batch.py [--routes 200] [--repeats 1] [--budget 20,30]

Generates ``--routes`` routes over the three shipped DEMs (tests/route_sets.py; 3-12 km each,
a few to a goal shut in by zones), then plans all of them, into fresh folders, with one
process (the baseline), the process pool of every core, and a Dask ``LocalCluster`` with one
worker per core; the schedulers alternate over ``--repeats`` rounds and the median is
printed. Checks that every scheduler wrote identical missions. Then the per-task overhead:
an empty job mapped 400 times by the pool and by the cluster (the cluster already up).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _nothing(x: int) -> int:
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--routes", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--budget", default="20,30", help="each route's swarm size and iterations")
    args = ap.parse_args()
    from mavplan.batch import run_batch
    from mavplan.executors import Scheduler, close_client, dask_client, map_jobs
    from tests.route_sets import write_routes

    dems = Path(os.environ.get("MAVPLAN_DEMS", ROOT.parent / "shared" / "dems"))
    cores = os.cpu_count() or 1
    budget = tuple(int(v) for v in args.budget.split(","))
    work = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    routes = write_routes(work, args.routes, unsolvable=max(1, args.routes // 50), budget=budget)
    schedulers = {
        "one process": (Scheduler(), 1),
        f"process pool ({cores})": (Scheduler(), cores),
        f"LocalCluster({cores})": (Scheduler("local", workers=cores), None),
    }
    print(f"{args.routes} routes, swarm {budget[0]} x {budget[1]} iterations, {cores} cores, {args.repeats} round(s)")
    times: dict[str, list[float]] = {k: [] for k in schedulers}
    missions: dict[str, dict[str, bytes]] = {}
    for r in range(args.repeats):
        for name, (sched, workers) in schedulers.items():
            out = work / f"out-{r}-{name.split()[0]}"
            t0 = time.perf_counter()
            report = run_batch(routes, [dems], out, scheduler=sched, workers=workers)
            times[name].append(time.perf_counter() - t0)
            missions[name] = {p.name: p.read_bytes() for p in out.glob("*.waypoints")}
            counts = report.counts()
    base = statistics.median(times["one process"])
    print(f"{'scheduler':24} {'median s':>9} {'routes/s':>9} {'speed-up':>9}   (outcomes: {counts})")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"{name:24} {m:9.1f} {args.routes / m:9.2f} {base / m:9.2f}")
    same = all(v == missions["one process"] for v in missions.values())
    print(f"identical missions under every scheduler: {'yes' if same else 'NO'}")

    n = 400
    t0 = time.perf_counter()
    map_jobs(_nothing, list(range(n)), workers=cores)
    pool_ms = (time.perf_counter() - t0) / n * 1e3
    client = dask_client(Scheduler("local", workers=cores))
    try:
        client.map(_nothing, [0], pure=False)[0].result()  # (workers warm)
        from distributed import wait

        t0 = time.perf_counter()
        wait(client.map(_nothing, list(range(n)), pure=False))
        dask_ms = (time.perf_counter() - t0) / n * 1e3
    finally:
        close_client(client)
    print(f"per-task overhead, empty job x {n}: process pool {pool_ms:.2f} ms (pool start included), "
          f"Dask LocalCluster {dask_ms:.2f} ms (cluster up)")  # fmt: skip


if __name__ == "__main__":
    main()
