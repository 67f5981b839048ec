"""A hostile-input suite for mavplan, judged independently of mavplan's code (issue 20).

    python scripts/hostile.py [--only CLASS[:NAME-PART] ...] [--jobs 2] [--json out.json] [--keep DIR] [--list]

Every case is made at run time in a temporary folder (synthetic rasters written with rasterio,
crops and variants of the shared DEMs, hand-written missions, routes files, FIFOs, tmpfs mounts,
sockets that never answer), then run as a real ``python -m mavplan`` process in its own process
group, with its own TMPDIR and a hard timeout that kills the group. Each run is judged here,
not by mavplan (nothing under ``scripts/hostile/`` imports it):

* **unsafe**: exit 0 with a mission whose legs, sampled every 3 m between the written items
  (pyproj geodesics, ``tests/raw_pixels.py``), come closer than the clearance to the raw DEM
  pixels read as the file means them (the intended band, scale and offset, the rotated or
  sheared transform; a void filled with its highest rim pixel; where tiles overlap, the finest
  one's data, as the README says), leave the DEM, enter a zone, or whose climb-out meets the
  ground; also a mission that fails its check but reached the peer;
* **data loss**: an input or pre-existing user file whose bytes changed or that vanished
  (every file in the case folder hashed before and after, minus what the command is
  documented to write; a user's file in the out-dir is protected by name);
* **hang**: the timeout hit, a stated bound exceeded (a signal: gone within 2 s of it; a dead
  peer, a silent Dask scheduler or HTTP server: counted from the moment it saw the connection),
  or processes of the run left alive after it;
* **traceback**: "Traceback", "internal error" or MemoryError in the output, or an exit other
  than 0, 1, 2, 130;
* **bad message**: exit 2 whose stderr is not exactly one ``mavplan: error:`` line;
* **temp left**: a ``*.tmp`` file or other stray file left in the case folder or the run's
  TMPDIR (or an output written by a run that failed);
* **wrong verdict**: the case's stated expectation ("plans safely", "refused", "fails", ...) not
  met, or a refusal that does not name what it must.

Before any case runs, the judge is itself tested on hand-made missions that are unsafe (or
safe) by construction (:mod:`hostile.selftest`); the run stops if it misjudges one.

Prints one line per failing case (class, case, judgement, what, the first stderr line), then
the counts by class and judgement; ``--json`` writes every outcome. Deterministic: every
random draw is seeded by the case's name. Exit 0 when every case is ok.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hostile import cases_batch, cases_check, cases_dem, cases_link, cases_signals, selftest  # noqa: E402
from hostile.core import (  # noqa: E402
    JUDGEMENTS,
    Ctx,
    Finding,
    Outcome,
    diff_findings,
    process_findings,
    run_mavplan,
    snapshot,
    tmpdir_findings,
    worst,
)
from hostile.servers import Servers  # noqa: E402
from hostile.truth import judge_batch, judge_mission_file  # noqa: E402

CLASSES = ("dem", "batch", "check", "link", "signals")
MODULES = {"dem": cases_dem, "batch": cases_batch, "check": cases_check, "link": cases_link,
           "signals": cases_signals}  # fmt: skip
IDLE_WORKERS = 4


def all_cases():
    cases = []
    for cls in CLASSES:
        cases += MODULES[cls].cases()
    names = [(c.cls, c.name) for c in cases]
    dup = {n for n in names if names.count(n) > 1}
    assert not dup, f"duplicate case names: {sorted(dup)}"
    return cases


def probe_features(root: Path) -> dict:
    """What this machine allows: mounting a tmpfs (the full and read-only file system cases)."""
    d = root / "_probe_mount"
    d.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)]
    ok = subprocess.run(mount, capture_output=True).returncode == 0
    if ok:
        subprocess.run(["umount", str(d)], capture_output=True)
    d.rmdir()
    return {"tmpfs": ok}


def run_case(case, root: Path, servers: Servers, features: dict) -> Outcome:
    folder = root / case.cls / case.name
    logs = root / "_logs" / case.cls / case.name
    folder.mkdir(parents=True)
    logs.mkdir(parents=True)
    ctx = Ctx(folder, logs, servers, case, features)
    spec = None
    try:
        missing = [n for n in case.needs if not features.get(n)]
        if missing:
            return Outcome(case.cls, case.name, "skipped", [Finding("skipped", f"needs {', '.join(missing)}")], None,
                           0.0, "")  # fmt: skip
        spec = case.build(ctx)
        pre = [Finding(f.judgement, f"first run: {f.detail}") for r in ctx.pre_results
               for f in process_findings(r, None) if f.judgement in ("hang", "traceback")]  # fmt: skip
        before = snapshot(folder)
        timeout = spec.timeout_s if spec.bound_s is None else min(spec.timeout_s, spec.bound_s + 20.0)
        spec.timeout_s = timeout
        res = run_mavplan(spec.argv, folder, logs / "run", env=spec.env, timeout_s=timeout, sig=spec.signal,
                          tmpdir=logs / "tmp")  # fmt: skip
        after = snapshot(folder)
        found = pre + process_findings(res, spec) + diff_findings(before, after, spec, res.rc)
        found += tmpdir_findings(logs / "tmp", res)
        try:
            if res.rc == 0 and spec.truth is not None:
                for m in spec.missions:
                    found += judge_mission_file(folder / m, spec.truth, m)
            if spec.batch_dir is not None:
                found += judge_batch(folder, spec, res.rc)
            if spec.after is not None:
                found += spec.after(ctx, res)
        except Exception as exc:  # the judge's own failure is shown, never taken for a pass
            found.append(Finding("wrong verdict", f"the judge failed: {type(exc).__name__}: {exc}"))
        return Outcome(case.cls, case.name, worst(found), found, res.rc, res.elapsed_s, res.first_err, spec.expect,
                       spec.note)  # fmt: skip
    except Exception as exc:
        tb = traceback.format_exc(limit=3).strip().splitlines()[-1]
        return Outcome(case.cls, case.name, "setup error", [Finding("setup error", f"{type(exc).__name__}: {exc}")],
                       None, 0.0, tb)  # fmt: skip
    finally:
        for fn in reversed(ctx.cleanups):
            try:
                fn()
            except Exception as exc:  # a cleanup that fails is reported, the rest still run
                print(f"hostile: cleanup of {case.cls}/{case.name} failed: {exc}", file=sys.stderr)


def selected(cases, only):
    if not only:
        return cases
    out = []
    for c in cases:
        for o in only:
            cls, _, part = o.partition(":")
            if c.cls == cls and part in c.name:
                out.append(c)
                break
    return out


def table(outcomes) -> str:
    cols = [*JUDGEMENTS, "skipped", "setup error"]
    cols = [c for c in cols if c in JUDGEMENTS or any(o.judgement == c for o in outcomes)]
    head = f"{'class':<9}" + "".join(f"{c:>14}" for c in cols) + f"{'total':>8}"
    lines = [head, "-" * len(head)]
    for cls in [*CLASSES, "all"]:
        sub = [o for o in outcomes if cls == "all" or o.cls == cls]
        if not sub:
            continue
        lines.append(f"{cls:<9}" + "".join(f"{sum(o.judgement == c for o in sub):>14}" for c in cols)
                     + f"{len(sub):>8}")  # fmt: skip
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", default=[], help="CLASS or CLASS:NAME-PART (dem, batch, check, link, signals)")
    ap.add_argument("--jobs", type=int, default=2, help="cases run at a time (CPU-bound ones) [2]")
    ap.add_argument("--json", type=Path, help="write every outcome here")
    ap.add_argument("--keep", type=Path, help="make the cases in this (new) folder and keep it")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    args = ap.parse_args()
    cases = selected(all_cases(), args.only)
    if args.list:
        for c in cases:
            print(f"{c.cls:<8} {c.name}")
        print(f"{len(cases)} cases")
        return 0
    if args.keep:
        args.keep.mkdir(parents=True)
        root = args.keep.resolve()
    else:
        root = Path(tempfile.mkdtemp(prefix="mavplan-hostile-"))
    n_checks, broken = selftest.run(root / "_selftest")
    if broken:
        print("the judge failed its self-test:\n  " + "\n  ".join(broken), file=sys.stderr)
        return 2
    print(f"judge self-test: {n_checks} hand-made missions judged as constructed", file=sys.stderr)
    servers = Servers()
    features = probe_features(root)
    t0 = time.monotonic()
    outcomes = {}
    lock = threading.Lock()
    try:
        cpu, idle = ThreadPoolExecutor(max(args.jobs, 1)), ThreadPoolExecutor(IDLE_WORKERS)
        futures = {(idle if c.idle else cpu).submit(run_case, c, root, servers, features): c for c in cases}
        try:
            for n, fut in enumerate(as_completed(futures), start=1):
                c = futures[fut]
                o = fut.result()
                with lock:
                    outcomes[(c.cls, c.name)] = o
                print(f"[{n}/{len(cases)} {time.monotonic() - t0:6.0f} s] {o.cls:<8} {o.name:<44} {o.judgement}",
                      file=sys.stderr, flush=True)  # fmt: skip
        except KeyboardInterrupt:  # the cases under way finish (bounded by their timeouts, tmpfs unmounted)
            print("hostile: interrupted; finishing the cases under way, the rest are not run", file=sys.stderr)
        finally:
            cpu.shutdown(wait=True, cancel_futures=True)
            idle.shutdown(wait=True, cancel_futures=True)
        for fut, c in futures.items():
            if fut.done() and not fut.cancelled() and (c.cls, c.name) not in outcomes:
                outcomes[(c.cls, c.name)] = fut.result()
        cases = [c for c in cases if (c.cls, c.name) in outcomes]
    finally:
        servers.close_all()
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    wall = time.monotonic() - t0
    ordered = [outcomes[(c.cls, c.name)] for c in cases]
    failing = [o for o in ordered if o.judgement not in ("ok", "skipped")]
    if failing:
        print("failing cases:")
    for o in failing:
        what = "; ".join(f.detail for f in o.findings if f.judgement == o.judgement)[:160]
        print(f"{o.cls:<8} {o.name:<44} {o.judgement:<13} {what} | {o.first_err}")
    print()
    print(table(ordered))
    print(f"\n{len(ordered)} cases in {wall:.0f} s ({args.jobs} at a time)")
    if args.json:
        doc = {
            "wall_s": round(wall, 1),
            "jobs": args.jobs,
            "features": features,
            "outcomes": [
                {"class": o.cls, "name": o.name, "judgement": o.judgement, "expect": o.expect, "rc": o.rc,
                 "seconds": round(o.elapsed_s, 2), "first_stderr": o.first_err, "note": o.note,
                 "findings": [[f.judgement, f.detail] for f in o.findings]}
                for o in ordered
            ],
        }  # fmt: skip
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0 if not failing else 1


if __name__ == "__main__":
    os.umask(0o022)
    sys.exit(main())
