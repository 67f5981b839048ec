"""Signal cases: SIGINT (to the process group, as Ctrl-C) and SIGTERM (to the process) at
0.05-4 s after the start of plan, check and batch, and while GDAL is blocked reading a
/vsicurl/ DEM from a local server that accepts and never answers. Judged: exit 130 within 2 s
of the signal, no traceback, no output (a batch may keep the records of routes already done),
no temporary file."""

from __future__ import annotations

import signal
from functools import partial

from . import missions as M
from .cases_batch import Fleet
from .core import Case, Spec

SIGNALS = {"int": signal.SIGINT, "term": signal.SIGTERM}
DAKLAK_ROUTE = ["--start", "13.21,108.005", "--goal", "13.262,108.105"]
#: a plan that runs for minutes unless interrupted
LONG = ["--evaluations", "50000000", "--time-limit", "600", "--quiet"]


def plan(ctx, sig, delay_s) -> Spec:
    argv = ["plan", "--dem", M.DAKLAK, *DAKLAK_ROUTE, *LONG, "--out", "m.waypoints"]
    return Spec(argv, "interrupted", signal=(sig, delay_s), timeout_s=30.0)


def check(ctx, sig, delay_s) -> Spec:
    items = M.items_for([(13.22 + 0.004 * k, 108.01 + 0.009 * (k % 2)) for k in range(12)] + [(13.262, 108.105)],
                        M.SAFE_ALT_M)  # fmt: skip
    ctx.path("m.waypoints").write_text(M.wpl_text(items))
    return Spec(["check", "m.waypoints", "--dem", M.DAKLAK], "interrupted", signal=(sig, delay_s), timeout_s=30.0)


def batch(ctx, sig, delay_s) -> Spec:
    f = Fleet(ctx, ids=("r1", "r2", "r3"))
    f.write_routes()
    # a budget of 5 million evaluations a route: the batch is still planning when the signal comes
    lines = f.routes_path.read_text().splitlines()
    f.routes_path.write_text("\n".join([lines[0] + ",evaluations", *(ln + ",5000000" for ln in lines[1:])]) + "\n")
    return Spec(f.argv(), "interrupted", signal=(sig, delay_s), timeout_s=60.0, may_write=["fleet/**"],
                writes_on_failure=True)  # fmt: skip


def blocked_read(ctx, sig, command) -> Spec:
    srv = ctx.servers.silent_tcp()
    url = f"/vsicurl/http://127.0.0.1:{srv.port}/dem.tif"
    ready = lambda: bool(srv.accepted)  # noqa: E731  (GDAL has connected: it is blocked in its read)
    if command == "plan":
        argv = ["plan", "--dem", url, *DAKLAK_ROUTE, "--quiet", "--out", "m.waypoints"]
    elif command == "check":
        ctx.path("m.waypoints").write_text(M.wpl_text(M.items_for(M.GOOD_ROUTE, M.SAFE_ALT_M)))
        argv = ["check", "m.waypoints", "--dem", url]
    else:
        f = Fleet(ctx)
        argv = f.argv(dems=[url])
        return Spec(argv, "interrupted", signal=(sig, ready), timeout_s=60.0, may_write=["fleet/**"],
                    writes_on_failure=True)  # fmt: skip
    return Spec(argv, "interrupted", signal=(sig, ready), timeout_s=60.0)


def cases() -> list[Case]:
    out = []
    for name, sig in SIGNALS.items():
        for d in (0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 2.0, 4.0):
            out.append(Case("signals", f"plan_sig{name}_{d:g}s", partial(plan, sig=sig, delay_s=d)))
        for d in (0.1, 0.3, 0.6, 0.9):
            out.append(Case("signals", f"check_sig{name}_{d:g}s", partial(check, sig=sig, delay_s=d)))
        for d in (0.2, 0.5, 1.0, 3.0):
            out.append(Case("signals", f"batch_sig{name}_{d:g}s", partial(batch, sig=sig, delay_s=d)))
        for command in ("plan", "check", "batch"):
            out.append(Case("signals", f"vsicurl_blocked_{command}_sig{name}",
                            partial(blocked_read, sig=sig, command=command), idle=True))  # fmt: skip
    return out
