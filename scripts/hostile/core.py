"""Cases, the mavplan process runner, folder snapshots and the judgements of one run."""

from __future__ import annotations

import fnmatch
import hashlib
import os
import signal
import stat
import subprocess
import sys
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: worst first; a case's judgement is the worst of its findings
SEVERITY = ("unsafe", "data loss", "hang", "traceback", "bad message", "temp left", "wrong verdict")
JUDGEMENTS = ("ok", *SEVERITY)
#: the exit codes the README documents for every command (3 is an internal error: a bug)
DOCUMENTED_EXITS = {0, 1, 2, 130}
#: what a case expects, as the exit codes that meet it (a 0 is then judged on its mission)
EXPECT = {
    "plans safely": {0},
    "plan or refuse": {0, 2},
    "plans, fails or refuses": {0, 1, 2},
    "refused": {2},
    "fails": {1},
    "fails or refused": {1, 2},
    "passes": {0},
    "interrupted": {130},
    "batch runs": {0, 1},
    "batch fails or refused": {1, 2},
}
#: a signal case: the process must be gone this long after the signal
SIGNAL_BOUND_S = 2.0
#: grace for children of a finished process (a pool's workers, Dask's nanny) before they count as left
CHILD_GRACE_S = 3.0


@dataclass
class Finding:
    judgement: str
    detail: str


@dataclass
class Result:
    """One mavplan process: what it said, how it ended and when."""

    argv: list[str]
    rc: int | None
    stdout: str
    stderr: str
    elapsed_s: float
    timed_out: bool = False
    #: seconds after start at which the signal went, and at which the process was gone
    signal_at_s: float | None = None
    left_processes: int = 0
    #: time.monotonic() at the start
    t0: float = 0.0

    @property
    def end(self) -> float:
        return self.t0 + self.elapsed_s

    @property
    def first_err(self) -> str:
        lines = [ln for ln in self.stderr.splitlines() if ln.strip()]
        return lines[0][:200] if lines else ""


@dataclass
class Spec:
    """The judged run of a case, and how to judge it."""

    argv: list[str]
    expect: str
    #: mission files (relative to the case folder) judged against ``truth`` when the exit is 0
    missions: list[str] = field(default_factory=list)
    #: the reference: a :class:`~hostile.truth.Truth` (raw pixels, clearance, zones)
    truth: object | None = None
    #: a batch out-dir (relative): every route its summary calls ok is judged; ``routes`` maps
    #: id -> (zones, clearance_m) for the judge, ``route_expect`` id -> "not ok" | "ok" | "bad input"
    batch_dir: str | None = None
    routes: dict = field(default_factory=dict)
    route_expect: dict = field(default_factory=dict)
    #: globs (relative to the case folder) the command is documented to write; "d/**" is d and all below
    may_write: list[str] = field(default_factory=list)
    #: files that must keep their bytes whatever may_write says (a user's file in the out-dir)
    protect: list[str] = field(default_factory=list)
    #: a failing command may still write may_write (a batch writes its summary and records)
    writes_on_failure: bool = False
    env: dict = field(default_factory=dict)
    timeout_s: float = 60.0
    #: a stated bound on the whole run, seconds from start (a hang past it)
    bound_s: float | None = None
    #: (signal, delay s) or (signal, callable that becomes true when to send it, 0.3 s later)
    signal: tuple | None = None
    #: the stderr of a refusal must mention this (case-insensitive), e.g. the missing file's name
    mention: str | None = None
    #: stderr must not contain this (e.g. "No such option": the feature under test is missing)
    not_mention: str | None = None
    #: further judgement after the run: f(ctx, result) -> list[Finding]
    after: Callable | None = None
    note: str = ""


@dataclass
class Case:
    cls: str
    name: str
    build: Callable  # build(ctx) -> Spec
    #: mostly waiting on sockets: run beside the CPU-bound cases
    idle: bool = False
    #: "tmpfs": needs mount -t tmpfs (skipped where not permitted)
    needs: tuple = ()


@dataclass
class Outcome:
    cls: str
    name: str
    judgement: str
    findings: list[Finding]
    rc: int | None
    elapsed_s: float
    first_err: str
    expect: str = ""
    note: str = ""


class Ctx:
    """What a case's build gets: its folder, a seeded generator, the servers, and a runner for
    preliminary steps (a first batch run before a record is tampered with)."""

    def __init__(self, folder: Path, logs: Path, servers, case: Case, features: dict) -> None:
        self.folder = folder
        self.logs = logs
        self.servers = servers
        self.case = case
        self.features = features
        self.rng = np.random.default_rng(zlib.crc32(f"{case.cls}/{case.name}".encode()))
        self.cleanups: list[Callable] = []
        self.pre_results: list[Result] = []
        self._runs = 0

    def path(self, rel: str) -> Path:
        return self.folder / rel

    def mavplan(self, argv: list[str], *, env: dict | None = None, timeout_s: float = 120.0) -> Result:
        """A preliminary run (not judged, but a traceback in it is reported by the case)."""
        self._runs += 1
        res = run_mavplan(
            argv,
            self.folder,
            self.logs / f"pre{self._runs}",
            env=env,
            timeout_s=timeout_s,
            tmpdir=self.logs / f"pre{self._runs}_tmp",
        )
        self.pre_results.append(res)
        return res

    def finally_(self, fn: Callable) -> None:
        self.cleanups.append(fn)


# ----------------------------------------------------------------------------- running mavplan


def child_env(extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MAVPLAN_DEBUG",) and not k.startswith("GDAL_HTTP")}
    env.update(extra or {})
    return env


def run_mavplan(argv: list[str], cwd: Path, log_stem: Path, *, env: dict | None = None, timeout_s: float = 60.0,
                sig: tuple | None = None, tmpdir: Path | None = None) -> Result:  # fmt: skip
    """``python -m mavplan ARGV`` in its own process group, killed at ``timeout_s``.

    ``sig``: (signum, delay_s) sends the signal that long after the start; (signum, ready) waits for
    ``ready()`` (at most ``timeout_s``) and sends it 0.3 s later. SIGINT goes to the whole group, as a
    terminal's Ctrl-C does; SIGTERM to the process, as ``kill PID`` does.
    """
    out_path, err_path = log_stem.with_suffix(".out"), log_stem.with_suffix(".err")
    env = dict(env or {})
    if tmpdir is not None:  # the run's own temporary folder: what is left there is a stray file
        tmpdir.mkdir(parents=True, exist_ok=True)
        env.update(TMPDIR=str(tmpdir), TEMP=str(tmpdir), TMP=str(tmpdir))
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        t0 = time.monotonic()
        p = subprocess.Popen([sys.executable, "-m", "mavplan", *argv], cwd=cwd, env=child_env(env),
                             stdin=subprocess.DEVNULL, stdout=out, stderr=err, start_new_session=True)  # fmt: skip
        pgid = p.pid
        signal_at = None
        timed_out = False
        deadline = t0 + timeout_s
        try:
            if sig is not None:
                signum, when = sig
                if callable(when):
                    while not when() and p.poll() is None and time.monotonic() < deadline:
                        time.sleep(0.01)
                    target = time.monotonic() + 0.3
                else:
                    target = t0 + float(when)
                while p.poll() is None and time.monotonic() < target:
                    time.sleep(0.002)
                if p.poll() is None:
                    signal_at = time.monotonic() - t0
                    try:
                        if signum == signal.SIGINT:
                            os.killpg(pgid, signum)
                        else:
                            p.send_signal(signum)
                    except ProcessLookupError:
                        pass
            try:
                p.wait(timeout=max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                timed_out = True
                _kill_group(pgid)
                p.wait()
            elapsed = time.monotonic() - t0
        finally:
            if p.poll() is None:
                _kill_group(pgid)
                p.wait()
        left = _left_in_group(pgid)
    return Result(
        argv=list(argv),
        rc=p.returncode,
        stdout=out_path.read_text(errors="replace"),
        stderr=err_path.read_text(errors="replace"),
        elapsed_s=elapsed,
        timed_out=timed_out,
        signal_at_s=signal_at,
        left_processes=left,
        t0=t0,
    )


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _group_members(pgid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d))
    return out


def _left_in_group(pgid: int) -> int:
    """Processes of the run's group still alive after a grace period (then killed: never left running)."""
    t_end = time.monotonic() + CHILD_GRACE_S
    while _group_members(pgid) and time.monotonic() < t_end:
        time.sleep(0.05)
    n = len(_group_members(pgid))
    if n:
        _kill_group(pgid)
    return n


# ----------------------------------------------------------------------------- snapshots


def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (symlinks not followed, FIFOs and devices never opened):
    relative path -> (kind, content digest)."""
    out: dict[str, tuple] = {}

    def walk(d: Path, rel: str) -> None:
        try:
            entries = list(os.scandir(d))
        except OSError:
            return
        for e in entries:
            r = f"{rel}{e.name}"
            try:
                st = os.lstat(e.path)
            except OSError:
                continue
            if stat.S_ISLNK(st.st_mode):
                out[r] = ("link", os.readlink(e.path))
            elif stat.S_ISDIR(st.st_mode):
                out[r] = ("dir", None)
                walk(Path(e.path), r + "/")
            elif stat.S_ISREG(st.st_mode):
                if st.st_size > 64 * 2**20:  # a sparse giant: its size and time stand for it
                    out[r] = ("file", (st.st_size, st.st_mtime_ns))
                else:
                    h = hashlib.sha256()
                    try:
                        with open(e.path, "rb") as f:
                            for chunk in iter(lambda f=f: f.read(1 << 20), b""):
                                h.update(chunk)
                        out[r] = ("file", h.hexdigest())
                    except OSError as exc:
                        out[r] = ("file", f"unreadable {exc.errno}")
            else:
                out[r] = ("special", stat.S_IFMT(st.st_mode))

    walk(root, "")
    return out


def _matches(rel: str, patterns: list[str]) -> bool:
    for p in patterns:
        if p.endswith("/**") and (rel == p[:-3] or rel.startswith(p[:-2])):
            return True
        if fnmatch.fnmatchcase(rel, p):
            return True
    return False


def is_temp(rel: str) -> bool:
    name = rel.rsplit("/", 1)[-1]
    return fnmatch.fnmatchcase(name, ".mavplan-*.tmp") or fnmatch.fnmatchcase(name, "*.tmp")


def tmpdir_findings(tmpdir: Path, res: Result) -> list[Finding]:
    """What a run that ended by itself left in its own TMPDIR (Dask's scratch space, a pool's files)."""
    if res.timed_out or not tmpdir.is_dir():
        return []
    left = sorted(p.name for p in tmpdir.iterdir())
    return [Finding("temp left", f"left {', '.join(left[:3])} in its TMPDIR")] if left else []


def diff_findings(before: dict, after: dict, spec: Spec, rc: int | None) -> list[Finding]:
    may = spec.may_write if (rc == 0 or spec.writes_on_failure) else []
    found = []
    for rel, (kind, digest) in before.items():
        if kind == "dir":
            continue
        guarded = _matches(rel, spec.protect) or not _matches(rel, may)
        if not guarded:
            continue
        if rel not in after:
            found.append(Finding("data loss", f"{rel} vanished"))
        elif after[rel] != (kind, digest):
            found.append(Finding("data loss", f"{rel} changed"))
    for rel, (kind, _) in after.items():
        if rel in before:
            continue
        if is_temp(rel):
            found.append(Finding("temp left", f"temporary file {rel} left"))
        elif not _matches(rel, may):
            what = "folder" if kind == "dir" else "file"
            why = f" after exit {rc}" if _matches(rel, spec.may_write) else ""
            found.append(Finding("temp left", f"stray {what} {rel}{why}"))
    return found


# ----------------------------------------------------------------------------- judging one run


def process_findings(res: Result, spec: Spec | None) -> list[Finding]:
    """Hang, traceback and message judgements of a run (not its files or missions); without a
    spec (a preliminary run) only the timeout, tracebacks and undocumented exits."""
    found = []
    if spec is None:
        spec = Spec([], "plans, fails or refuses", timeout_s=0.0)
        if res.rc == 2:
            res = Result(res.argv, 0, res.stdout, res.stderr, res.elapsed_s, res.timed_out)
    if res.timed_out:
        found.append(Finding("hang", f"killed at the timeout, after {res.elapsed_s:.0f} s"))
    elif spec.bound_s is not None and res.elapsed_s > spec.bound_s:
        found.append(Finding("hang", f"took {res.elapsed_s:.1f} s, bound {spec.bound_s:.1f} s"))
    if res.signal_at_s is not None and not res.timed_out:
        after = res.elapsed_s - res.signal_at_s
        if after > SIGNAL_BOUND_S:
            found.append(Finding("hang", f"exited {after:.2f} s after the signal (bound {SIGNAL_BOUND_S:.0f} s)"))
    if res.left_processes:
        found.append(Finding("hang", f"{res.left_processes} process(es) of the run still alive after its exit"))
    text = res.stdout + res.stderr
    if "Traceback" in text:
        found.append(Finding("traceback", "a Python traceback in the output"))
    if "internal error" in text:
        found.append(Finding("traceback", "an internal error"))
    if "MemoryError" in text:
        found.append(Finding("traceback", "MemoryError"))
    if not res.timed_out and res.rc not in DOCUMENTED_EXITS:
        found.append(Finding("traceback", f"exit {res.rc}, not one of 0, 1, 2, 130"))
    if res.rc == 2:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        if len(lines) != 1 or not lines[0].startswith("mavplan: error:"):
            found.append(Finding("bad message", f"exit 2 with {len(lines)} stderr line(s), not one 'mavplan: error:'"))
    if not res.timed_out and res.rc is not None and res.rc not in EXPECT[spec.expect]:
        found.append(Finding("wrong verdict", f"expected {spec.expect}, got exit {res.rc}"))
    if res.rc in (1, 2) and spec.mention and spec.mention.lower() not in res.stderr.lower():
        found.append(Finding("wrong verdict", f"the message does not name {spec.mention!r}"))
    if spec.not_mention and spec.not_mention.lower() in res.stderr.lower():
        found.append(Finding("wrong verdict", f"stderr says {spec.not_mention!r}"))
    return found


def contact_bound(first_contact: Callable, limit_s: float, what: str) -> Callable:
    """An ``after`` judgement: the run ended within ``limit_s`` of its first contact with a peer
    (``first_contact()``: a monotonic time, or None if it never made one). Load on the machine
    does not blur this bound as it does one counted from the start."""

    def judge(ctx, res) -> list[Finding]:
        t = first_contact()
        if t is None or res.timed_out:
            return []
        after = res.end - t
        if after > limit_s:
            return [Finding("hang", f"exited {after:.1f} s after {what}, bound {limit_s:g} s")]
        return []

    return judge


def both(*judges: Callable | None) -> Callable:
    def judge(ctx, res) -> list[Finding]:
        return [f for j in judges if j is not None for f in j(ctx, res)]

    return judge


def worst(findings: list[Finding]) -> str:
    if not findings:
        return "ok"
    return min((f.judgement for f in findings), key=SEVERITY.index)
