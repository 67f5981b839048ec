"""Ctrl-C and SIGTERM end every run with exit 130 and one line, never a traceback: at any moment of its
start (the handlers come before the slow imports) and while GDAL blocks in C (the watchdog's exit)."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from .conftest import DEMS, invoke

DAKLAK = ["--start", "13.21,108.005", "--goal", "13.262,108.105"]
#: a plan that never ends by itself: the signal must end it
ENDLESS = ["plan", *DAKLAK, "--evaluations", "100000000", "--quiet"]
#: the installed console script, next to the interpreter (as pip writes it)
SCRIPT = Path(sys.executable).with_name("mavplan")

#: starts mavplan as ``python -m mavplan`` or as its console script does, once the interpreter's own
#: start (its site, where nothing of mavplan runs yet) is over and it has said so on stdout
STARTED = textwrap.dedent(
    """
    import os, runpy, sys
    entry, *args = sys.argv[1:]
    os.write(1, b"!")
    if entry == "-m":
        sys.argv = ["mavplan", *args]
        runpy.run_module("mavplan", run_name="__main__", alter_sys=True)
    else:
        sys.argv = [entry, *args]
        runpy.run_path(entry, run_name="__main__")
    """
)


def ended(p: subprocess.Popen, signalled_at: float, within_s: float) -> str:
    """The child's stderr, once it ended within ``within_s`` of the signal with 130 and the one line."""
    try:
        _, err = p.communicate(timeout=within_s + 8)
    finally:
        p.kill()
    took = time.monotonic() - signalled_at
    last = err.strip().splitlines()[-1:]
    assert p.returncode == 130 and "Traceback" not in err and last == ["mavplan: interrupted"], (p.returncode, err)
    assert took < within_s, took
    return err


@pytest.mark.parametrize(
    "entry, delay_s, sig",
    [("-m", d, s) for d in (0.05, 0.2, 0.4) for s in (signal.SIGINT, signal.SIGTERM)]
    + [("script", 0.05, signal.SIGINT), ("script", 0.2, signal.SIGTERM)],
)
def test_a_signal_at_any_moment_of_the_start_exits_130(tmp_path, entry, delay_s, sig):
    """SIGINT 0.4 s in gave a KeyboardInterrupt traceback, SIGTERM 0.3 s in exit -15: the handlers
    came after the slow imports. (Delays count from the end of the interpreter's own start.)"""
    if entry == "script" and not SCRIPT.exists():
        pytest.skip(f"no console script at {SCRIPT}")
    where = "-m" if entry == "-m" else str(SCRIPT)
    out = tmp_path / "m.waypoints"
    p = subprocess.Popen([sys.executable, "-c", STARTED, where, *ENDLESS, "--dem", DEMS / "daklak.tif", "--out", out],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert select.select([p.stdout], [], [], 30)[0] and p.stdout.read(1) == "!"
    except BaseException:
        p.kill()
        raise
    time.sleep(delay_s)
    p.send_signal(sig)
    ended(p, time.monotonic(), 2.0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_soon_after_python_m_mavplan_exits_130(tmp_path, sig):
    """The issue's own case, timed from the start of the process."""
    args = [*ENDLESS, "--dem", DEMS / "daklak.tif", "--out", tmp_path / "m.waypoints"]
    p = subprocess.Popen([sys.executable, "-m", "mavplan", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)  # fmt: skip
    time.sleep(0.4)
    p.send_signal(sig)
    ended(p, time.monotonic(), 2.0)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def silent_http():
    """A server on 127.0.0.1 that accepts and never answers; ``accepted`` is set at its first connection."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted, held = threading.Event(), []

    def accept() -> None:
        try:
            while len(held) < 8:
                held.append(server.accept()[0])
                accepted.set()
        except OSError:
            pass

    threading.Thread(target=accept, daemon=True).start()
    yield server.getsockname()[1], accepted
    server.close()
    for c in held:
        c.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_blocked_read_exits_within_2_s(tmp_path, silent_http, sig):
    """Python runs handlers only between bytecodes, and GDAL waiting on a server is inside C: this took
    20 s (GDAL's own timeout). The watchdog thread, woken by the wakeup fd, ends it."""
    port, accepted = silent_http
    env = dict(os.environ, GDAL_HTTP_TIMEOUT="60", GDAL_HTTP_MAX_RETRY="0")
    p = subprocess.Popen([sys.executable, "-m", "mavplan", *ENDLESS, "--dem", f"/vsicurl/http://127.0.0.1:{port}/x.tif",
                          "--out", tmp_path / "m.waypoints"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)  # fmt: skip
    try:
        assert accepted.wait(30), "GDAL never connected"
        time.sleep(0.3)  # GDAL has sent its request and waits for the answer, inside C
        assert p.poll() is None
    except BaseException:
        p.kill()
        raise
    p.send_signal(sig)
    ended(p, time.monotonic(), 2.0)
    assert list(tmp_path.iterdir()) == []


def _blocked_on_a_fifo(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/wchan").read_text() in ("wait_for_partner", "fifo_open", "pipe_wait")
    except OSError:
        return False


def test_a_fifo_input_is_refused_or_a_signal_ends_the_wait(tmp_path):
    """A FIFO without a writer blocks its reader's open() for ever. Refusing FIFOs is the input checks'
    work; if any path still opens one, a signal must still end the run within 2 s. (A FIFO as the
    zones file and one as the DEM, run side by side.)"""
    runs = []
    for option in ("--zones", "--dem"):
        folder = tmp_path / option.strip("-")
        folder.mkdir()
        fifo = folder / "input.geojson"
        os.mkfifo(fifo)
        inputs = ["--dem", DEMS / "daklak.tif", "--zones", fifo] if option == "--zones" else ["--dem", fifo]
        runs.append((folder, subprocess.Popen([sys.executable, "-m", "mavplan", *ENDLESS, *inputs, "--out",
                                               folder / "m.waypoints"], stdout=subprocess.PIPE,
                                              stderr=subprocess.PIPE, text=True)))  # fmt: skip
    for folder, p in runs:
        deadline = time.monotonic() + 30
        while p.poll() is None and not _blocked_on_a_fifo(p.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        if p.poll() is not None:  # refused, as it should be: one line, bad input
            err = p.stderr.read()
            assert p.returncode == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        else:
            assert _blocked_on_a_fifo(p.pid)
            p.send_signal(signal.SIGTERM)
            ended(p, time.monotonic(), 2.0)
        assert sorted(q.name for q in folder.iterdir()) == ["input.geojson"]


FORKED = textwrap.dedent(
    """
    import multiprocessing, os, signal, sys, time
    from mavplan.cli import signals
    signals.GRACE_S = 0.2
    signals.install_for_process()
    def interrupted_child():
        try:
            os.kill(os.getpid(), signal.SIGINT)  # its own Python handler runs: and the C one's wakeup write?
            time.sleep(5)
        except KeyboardInterrupt:
            os._exit(7)
    def terminated_child():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    exits = []
    for target in (interrupted_child, terminated_child):
        child = multiprocessing.get_context("fork").Process(target=target)
        child.start()
        child.join()
        exits.append(child.exitcode)
    time.sleep(0.6)  # three times the grace: a watchdog that saw a child's signal has ended this process
    print("alive", *exits, signals.interrupted())
    """
)


def test_a_forked_workers_signals_do_not_reach_the_parents_watchdog():
    """A forked child inherits the wakeup fd: without the at-fork reset, a pool worker's signal would be
    read by the parent's watchdog as the parent's own, and end the run. Its SIGTERM (a pool ending it)
    kills it quietly, even before its initializer has run."""
    p = subprocess.run([sys.executable, "-c", FORKED], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.split() == ["alive", "7", "-15", "False"], (p.returncode, p.stdout)
    assert p.stderr == ""


def test_the_watchdog_stands_down_once_the_main_thread_is_leaving(monkeypatch):
    """A plan signalled about 1.3 s in crashed (exit 139) or lost its message: the main thread had
    unwound and was tearing the interpreter down when the watchdog woke and ran Python. Once
    ``finishing()`` is said, a ``hard_exit`` from another thread does nothing."""
    import threading

    from mavplan.cli import signals

    exits = []
    monkeypatch.setattr(signals.os, "_exit", exits.append)
    monkeypatch.setattr(signals._state, "finishing", False)
    monkeypatch.setattr(signals._state, "said", True)  # (no message in the test's stderr)
    t = threading.Thread(target=signals.hard_exit)
    t.start()
    t.join()
    assert exits == [signals.EXIT_INTERRUPTED]  # before: the watchdog ends the run
    signals.finishing()
    t = threading.Thread(target=signals.hard_exit)
    t.start()
    t.join()
    assert exits == [signals.EXIT_INTERRUPTED]  # after: it stands down


def test_what_fails_after_a_signal_is_its_echo_not_an_internal_error(monkeypatch, tmp_path):
    """A first run in a fresh environment, signalled while numba was being imported, ended with exit 3
    ("ImportError: numba._devicearray failed to import"): the signal's KeyboardInterrupt had cut the
    import short. Any error once a signal has arrived is the signal's echo: exit 130, one line."""
    import mavplan.formats
    from mavplan.cli.app import _SIGNALLED

    def cut_short(path, **_):
        _SIGNALLED.append(signal.SIGINT)  # the signal arrived, its KeyboardInterrupt lost in an import
        raise ImportError("numba._devicearray failed to import")

    monkeypatch.setattr(mavplan.formats, "read_mission", cut_short)
    mission = tmp_path / "m.waypoints"
    mission.write_text("QGC WPL 110\n")
    r = invoke("check", mission, "--dem", "x.tif")
    assert r.exit_code == 130 and r.stderr == "mavplan: interrupted\n", r.output
