"""Routes generated on the shipped DEMs, for the batch tests and scripts/bench_batch.py."""

from __future__ import annotations

import csv
import json
import math
import random
from pathlib import Path

from mavplan.scenario import load_scenario
from mavplan.zones import zones_to_geojson

ROOT = Path(__file__).resolve().parents[1]
#: (name, south, west, north, east) of each shipped DEM, inset by about 1 km
AREAS = {
    "daklak": (13.209, 108.005, 13.262, 108.104),
    "danang": (15.880, 108.090, 16.110, 108.310),
    "ngoanmuc": (11.782, 108.541, 11.908, 108.784),
}
#: the goal of missions/routes/goal_ringed.toml, shut in by its eight zones: no path
RINGED_GOAL = (13.24, 108.08)


def write_routes(folder: Path, n: int, *, unsolvable: int = 0, seed: int = 0, budget: tuple[int, int] = (10, 10),
                 ) -> Path:  # fmt: skip
    """``folder/routes.csv``: ``n`` routes of 3-12 km over the three DEMs (seeded), the last
    ``unsolvable`` of them to the ringed goal with its zones (``folder/ringed.geojson``).
    ``budget``: each route's swarm size and iterations."""
    rng = random.Random(seed)
    ringed = load_scenario(ROOT / "missions" / "routes" / "goal_ringed.toml")
    (folder / "ringed.geojson").write_text(json.dumps(zones_to_geojson(ringed.zones)))
    rows = []
    for i in range(n):
        if i >= n - unsolvable:
            start = (13.212 + 0.003 * (i % 4), 108.008 + 0.004 * (i % 3))
            rows.append([f"ringed-{i:03d}", *start, *RINGED_GOAL, "ringed.geojson", *budget, i])
            continue
        name = list(AREAS)[i % 3]
        s, w, nn, e = AREAS[name]
        while True:
            a = (rng.uniform(s, nn), rng.uniform(w, e))
            b = (rng.uniform(s, nn), rng.uniform(w, e))
            km = math.hypot((a[0] - b[0]) * 111.0, (a[1] - b[1]) * 111.0 * math.cos(math.radians(a[0])))
            if 3.0 <= km <= 12.0:
                break
        rows.append([f"{name}-{i:03d}", round(a[0], 5), round(a[1], 5), round(b[0], 5), round(b[1], 5), "",
                     *budget, i])  # fmt: skip
    path = folder / "routes.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "start_lat", "start_lon", "goal_lat", "goal_lon", "zones", "swarm_size", "iterations",
                    "seed"])  # fmt: skip
        w.writerows(rows)
    return path
