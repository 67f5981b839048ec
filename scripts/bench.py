"""Speed benchmarks: the cost kernel against a bare Bresenham walk, plans, the experiment, memory.

    python scripts/bench.py [--quick]

Prints, measured in this run on this machine:
1. cells per second of the cost kernel (all four terms) and of a bare walk over the same
   legs (cells and height comparisons only), one core, and their ratio;
2. `mavplan plan` per scenario: the library's plan time (DEM read to file written) and the
   whole process (interpreter start and imports included), median of 5, JIT cache warm;
   and one cold run with an empty numba cache;
3. peak RSS of a plan;
4. a 4 x 4 mosaic (16 times the area) against the single tile, same start and goal;
5. how the cost of one path grows with waypoints and path length in cells;
6. the full Table 2 experiment (3 terrains x 5 algorithms x 10 runs), wall time.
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


def best_of(repeats: int, f, args) -> float:
    """The shortest of ``repeats`` timings of ``f(*args)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        times.append(time.perf_counter() - t0)
    return min(times)


def kernel_rates(repeats: int) -> None:
    from mavplan.cost import PathCost
    from mavplan.kernel import bare_walk, swarm_terms
    from mavplan.problem import build_problem
    from mavplan.scenario import load_scenario

    print("1. cost kernel vs bare Bresenham walk (one core, 3000 random paths per scenario)")
    print(f"   {'scenario':10} {'cells':>10} {'kernel Mcells/s':>16} {'walk Mcells/s':>14} {'ratio':>6}")
    for path in SCENARIOS:
        sc = load_scenario(path)
        p = build_problem(sc.dem_paths, sc.start, sc.goal, sc.zones)
        cost = PathCost(p)
        paths = np.ascontiguousarray(p.decode(np.random.default_rng(0).random((3000, p.dim))))
        t = p.terrain
        args = (paths, cost._surface, t.x0_m, t.y0_m, t.cell_m, p.clearance_m)
        cells, _ = bare_walk(*args)

        kernel_args = (
            *args,
            True,
            cost._zones,
            cost._direct_m,
            cost._zone_sum_m,
            p.z_min_m,
            p.z_max_m,
            cost.penalty,
            cost._limits,
        )
        t_kernel = best_of(repeats, swarm_terms, kernel_args)
        t_walk = best_of(repeats, bare_walk, args)
        print(
            f"   {path.stem:10} {cells:10d} {cells / t_kernel / 1e6:16.0f} {cells / t_walk / 1e6:14.0f}"
            f" {t_kernel / t_walk:6.2f}"
        )


def run_plan(args: list[str], env: dict | None = None) -> tuple[float, float]:
    """(plan time reported by mavplan, whole process wall time) of one `mavplan plan`."""
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "mavplan", "plan", *args], capture_output=True, text=True, env=env, check=True
    ).stdout
    wall = time.perf_counter() - t0
    return float(re.search(r"plan time ([0-9.]+) s", out).group(1)), wall


def plans(repeats: int) -> None:
    print(f"\n2. mavplan plan, default settings (median of {repeats}; cold = empty numba cache)")
    print(f"   {'scenario':10} {'plan s':>7} {'process s':>10} {'cold plan s':>12} {'cold process s':>15}")
    with tempfile.TemporaryDirectory() as tmp:
        for path in SCENARIOS:
            args = ["--scenario", str(path), "--out", f"{tmp}/m.waypoints"]
            cold = run_plan(args, env={**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/cache-{path.stem}"})
            warm = [run_plan(args) for _ in range(repeats)]
            print(
                f"   {path.stem:10} {statistics.median(w[0] for w in warm):7.2f}"
                f" {statistics.median(w[1] for w in warm):10.2f} {cold[0]:12.2f} {cold[1]:15.2f}"
            )
    print("\n3. peak RSS of a whole `mavplan plan` process (warm cache)")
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
    print("\n4. the daklak scenario on daklak.tif alone and on a 4 x 4 mosaic of shifted copies (16 x the area)")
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

    print("\n5. one path's cost against waypoints and cells walked (random swarms of 2000)")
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
    print("\n6. mavplan experiment (3 terrains x 5 algorithms x 10 runs, every core)")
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
    plans(2 if args.quick else 5)
    mosaic()
    growth()
    if not args.quick:
        experiment()


if __name__ == "__main__":
    main()
