"""Speed benchmarks: the cost kernel against a bare Bresenham walk, plans, the experiment, memory.

    python scripts/bench.py [--quick]

Prints, measured in this run on this machine (medians; ratios against a baseline of the same run):
1. paths per second of the flight kernel (the planner's cost: the path as flown, what check
   judges), of the paper's Bresenham kernel and of a bare walk over the same legs, one core;
2. planning time at the defaults per shipped scenario and per hard route (missions/routes),
   one core, library (DEM read to checked mission items, the failsafe RTL judged), and with
   ``--rally auto`` (its rally points placed), with the ratio of the two;
3. `mavplan plan` per scenario: the library's plan time and the whole process (interpreter
   start and imports included), JIT cache warm, against two floors measured alongside (the
   core stack's imports; the same plus numba calling one cached function); and one cold
   run with an empty numba cache;
4. peak RSS of a plan;
5. a 4 x 4 mosaic (16 times the area) against the single tile, same start and goal;
6. how the cost of one path grows with waypoints and path length in cells;
7. the full Table 2 experiment (3 terrains x 6 algorithms x 10 runs), wall time.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
SCENARIOS = sorted(MISSIONS.glob("*.toml"))
ROUTES = sorted((MISSIONS / "routes").glob("*.toml"))


def median_of(repeats: int, f, args) -> float:
    """The median of ``repeats`` timings of ``f(*args)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def kernel_rates(repeats: int) -> None:
    from mavplan.cost import PathCost
    from mavplan.kernel import bare_walk
    from mavplan.problem import build_problem
    from mavplan.scenario import load_scenario

    print("1. cost kernels vs a bare Bresenham walk (one core, 3000 random paths per scenario)")
    print("   flight: the planner's cost, the path as flown (climb-out, legs, turns, loiter; what check judges)")
    print("   paper: eq. 10's Bresenham cells (--paper); walk: cells and height comparisons only")
    print(
        f"   {'scenario':10} {'cells':>10} {'flight paths/s':>15} {'paper paths/s':>14} {'walk paths/s':>13}"
        f" {'flight/walk':>12} {'paper/walk':>11}"
    )
    for path in SCENARIOS:
        sc = load_scenario(path)
        p = build_problem(sc.dem_paths, sc.start, sc.goal, sc.zones)
        flight, paper = PathCost(p), PathCost(p, corridor=False, flyable=False)
        paths = np.ascontiguousarray(p.decode(np.random.default_rng(0).random((3000, p.dim))))
        t = p.terrain
        args = (paths, paper._surface, t.x0_m, t.y0_m, t.cell_m, p.clearance_m)
        cells, _ = bare_walk(*args)
        flight.terms(paths), paper.terms(paths)  # compiled and warm
        t_flight = median_of(repeats, flight.terms, (paths,))
        t_paper = median_of(repeats, paper.terms, (paths,))
        t_walk = median_of(repeats, bare_walk, args)
        n = len(paths)
        print(
            f"   {path.stem:10} {cells:10d} {n / t_flight:15.0f} {n / t_paper:14.0f} {n / t_walk:13.0f}"
            f" {t_flight / t_walk:12.2f} {t_paper / t_walk:11.2f}"
        )


def planning(repeats: int) -> None:
    """Library plan time (DEM read to checked mission items) at the defaults, one core."""
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario
    from mavplan.seed import NoPathError

    print(f"\n2. planning at the defaults, one core (library, median of {repeats}; every scenario and route)")
    print(f"   {'scenario':22} {'direct km':>9} {'waypoints':>9} {'plan s':>7} {'terrain s':>9} {'seed+swarm s':>12}"
          f" {'rally auto s':>12} {'ratio':>6} {'rally':>5}")  # fmt: skip
    for path in SCENARIOS + ROUTES:
        sc = load_scenario(path)
        settings = PlanSettings().updated(**sc.settings)
        runs, reason = [], ""
        for _ in range(repeats):
            t0 = time.perf_counter()
            try:
                plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings)
            except NoPathError as e:
                reason = str(e)
                plan = None
            runs.append((time.perf_counter() - t0, plan))
        total = statistics.median(r[0] for r in runs)
        name = path.stem
        if runs[0][1] is None:
            print(f"   {name:22} {'':>9} {'no path':>9} {total:7.2f}   ({reason[:60]})")
            continue
        plan = runs[0][1]
        direct = float(np.linalg.norm(plan.problem.goal_m[:2] - plan.problem.start_m[:2])) / 1000
        terrain_s = statistics.median(r[1].timings_s["terrain"] for r in runs)
        opt_s = statistics.median(r[1].timings_s["optimise"] for r in runs)
        rally_runs = []
        for _ in range(repeats):  # the same plan placing its rally points
            t0 = time.perf_counter()
            with_rally = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, settings.updated(rally="auto"))
            rally_runs.append(time.perf_counter() - t0)
        rally_s = statistics.median(rally_runs)
        print(f"   {name:22} {direct:9.1f} {plan.problem.n_waypoints:9d} {total:7.2f} {terrain_s:9.2f} {opt_s:12.2f}"
              f" {rally_s:12.2f} {rally_s / total:6.2f} {len(with_rally.rally):5d}")  # fmt: skip


def run_plan(args: list[str], env: dict | None = None) -> tuple[float, float]:
    """(plan time reported by mavplan, whole process wall time) of one `mavplan plan`."""
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "mavplan", "plan", *args], capture_output=True, text=True, env=env, check=True
    ).stdout
    wall = time.perf_counter() - t0
    return float(re.search(r"plan time ([0-9.]+) s", out).group(1)), wall


#: the floors under a `mavplan plan` process, each a process of its own: the core stack's imports
#: (the import floor), and the same plus numba calling one cached function, ending as `mavplan`
#: does without the interpreter's teardown (what any numba kernel costs a process before work)
CORE = "import numpy, rasterio, pyproj, click, pymavlink"
NUMBA_FLOOR = CORE + "; import nbfloor, os; nbfloor.one(1.0); os._exit(0)"
NBFLOOR = "from numba import njit\n\n\n@njit(cache=True)\ndef one(x):\n    return x + 1.0\n"


def timed(code: str, env: dict | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - t0


def plans(repeats: int) -> None:
    print(f"\n3. mavplan plan, default settings (median of {repeats}; cold = empty numba cache)")
    print("   measured alongside, interleaved: core = a process importing numpy, rasterio, pyproj, click")
    print("   and pymavlink; numba = the same plus numba calling one cached function (any numba kernel's floor)")
    print(
        f"   {'scenario':10} {'plan s':>7} {'process s':>10} {'core s':>7} {'numba s':>8} {'process/core':>13}"
        f" {'process/numba':>14} {'cold plan s':>12} {'cold process s':>15}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "nbfloor.py").write_text(NBFLOOR)
        floor_env = {**os.environ, "PYTHONPATH": tmp}
        timed(NUMBA_FLOOR, floor_env)  # compile and cache it once
        for path in SCENARIOS:
            args = ["--scenario", str(path), "--out", f"{tmp}/m.waypoints"]
            cold = run_plan(args, env={**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/cache-{path.stem}"})
            warm, core, numba = [], [], []
            for _ in range(repeats):  # interleaved, so that all three see the same machine
                warm.append(run_plan(args))
                core.append(timed(CORE))
                numba.append(timed(NUMBA_FLOOR, floor_env))
            process = statistics.median(w[1] for w in warm)
            core_s, numba_s = statistics.median(core), statistics.median(numba)
            print(
                f"   {path.stem:10} {statistics.median(w[0] for w in warm):7.2f} {process:10.2f} {core_s:7.2f}"
                f" {numba_s:8.2f} {process / core_s:13.2f} {process / numba_s:14.2f} {cold[0]:12.2f} {cold[1]:15.2f}"
            )
    print("\n4. peak RSS of a whole `mavplan plan` process (warm cache)")
    code = (
        "import resource, sys; from mavplan.cli import main; sys.argv = ['mavplan', 'plan', '--scenario', {!r},"
        " '--out', {!r}]\ntry: main()\nexcept SystemExit: pass\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for path in SCENARIOS:
            r = subprocess.run(
                [sys.executable, "-c", code.format(str(path), f"{tmp}/m.waypoints")],
                capture_output=True,
                text=True,
                check=True,
            )
            print(f"   {path.stem:10} {int(r.stderr.strip().splitlines()[-1]) / 1024:.0f} MB")


def mosaic() -> None:
    import rasterio
    from rasterio.transform import Affine

    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.scenario import load_scenario

    sc = load_scenario(MISSIONS / "daklak.toml")
    print("\n5. the daklak scenario on daklak.tif alone and on a 4 x 4 mosaic of shifted copies (16 x the area)")
    with tempfile.TemporaryDirectory() as tmp, rasterio.open(sc.dem_paths[0]) as ds:
        data, prof = ds.read(1), ds.profile
        tiles = []
        for i in range(4):
            for j in range(4):
                t = ds.transform
                shifted = Affine(t.a, t.b, t.c + j * ds.width * t.a, t.d, t.e, t.f + i * ds.height * t.e)
                f = Path(tmp) / f"tile_{i}{j}.tif"
                with rasterio.open(f, "w", **dict(prof, transform=shifted)) as dst:
                    dst.write(data, 1)
                tiles.append(f)
        for name, dems in (("1 tile", sc.dem_paths), ("16 tiles", tiles)):
            runs = [plan_mission(dems, sc.start, sc.goal, sc.zones, PlanSettings()) for _ in range(5)]
            terrain = statistics.median(r.timings_s["terrain"] for r in runs)
            optimise = statistics.median(r.timings_s["optimise"] for r in runs)
            print(
                f"   {name:9} grid {runs[0].problem.terrain.shape}: terrain {terrain:.3f} s,"
                f" optimise {optimise:.3f} s, cost {runs[0].cost:.4f}"
            )


def growth() -> None:
    from mavplan.cost import PathCost
    from mavplan.kernel import bare_walk
    from mavplan.problem import build_problem
    from mavplan.scenario import load_scenario

    print("\n6. one path's cost against waypoints and cells walked (random swarms of 2000)")
    print(f"   {'scenario':10} {'waypoints':>9} {'cells/path':>11} {'us/path':>8} {'ns/cell':>8}")
    for path in SCENARIOS:
        sc = load_scenario(path)
        for n in (3, 5, 10, 20):
            p = build_problem(sc.dem_paths, sc.start, sc.goal, sc.zones, n_waypoints=n)
            cost = PathCost(p)
            paths = np.ascontiguousarray(p.decode(np.random.default_rng(1).random((2000, p.dim))))
            t = p.terrain
            cells, _ = bare_walk(paths, cost._surface, t.x0_m, t.y0_m, t.cell_m, p.clearance_m)
            cost.terms(paths)
            t0 = time.perf_counter()
            for _ in range(5):
                cost.terms(paths)
            per_path = (time.perf_counter() - t0) / 5 / len(paths)
            print(
                f"   {path.stem:10} {n:9d} {cells / len(paths):11.0f} {per_path * 1e6:8.1f}"
                f" {per_path / (cells / len(paths)) * 1e9:8.2f}"
            )


def experiment() -> None:
    print("\n7. mavplan experiment (3 terrains x 6 algorithms x 10 runs, every core)")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "mavplan", "experiment", "--out", tmp], cwd=ROOT, check=True, capture_output=True
        )
        print(f"   wall time {time.perf_counter() - t0:.1f} s on {os.cpu_count()} cores")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no experiment")
    args = ap.parse_args()
    kernel_rates(3 if args.quick else 7)
    planning(3 if args.quick else 5)
    plans(2 if args.quick else 5)
    mosaic()
    growth()
    if not args.quick:
        experiment()


if __name__ == "__main__":
    main()
