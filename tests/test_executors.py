"""Where jobs run, bounded: a Dask scheduler that never answers, impossible ports and tls:// without
TLS settings are one line within ``--scheduler-timeout``; a LocalCluster leaves no files behind; a hard
exit ends every worker process."""

from __future__ import annotations

import math
import multiprocessing
import socket
import tempfile
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan import executors
from mavplan.errors import InputError
from mavplan.executors import Scheduler, map_jobs, parse_scheduler

from .conftest import DEMS, MISSIONS, invoke


def one_line(r, code: int, fragment: str) -> str:
    err = r.stderr.strip().splitlines()
    assert r.exit_code == code and "Traceback" not in r.output, (r.exit_code, r.output)
    assert len(err) == 1 and err[0].startswith("mavplan: error: ") and fragment in err[0], err
    return err[0]


@pytest.fixture
def silent_server():
    """A TCP server on 127.0.0.1 that accepts every connection and never sends a byte."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    held = []

    def accept() -> None:
        try:
            while len(held) < 16:
                held.append(server.accept()[0])
        except OSError:  # closed at the end of the test
            pass

    threading.Thread(target=accept, daemon=True).start()
    yield server.getsockname()[1], held
    server.close()
    for c in held:
        c.close()


@settings(deadline=None)  # (the first example imports Dask)
@given(port=st.integers(0, 10**6))
def test_a_port_is_accepted_exactly_when_it_can_exist(port):
    """Port 0 or 99999 took 12 s to be refused, by the connection; now the parser refuses them."""
    address = f"tcp://10.0.0.5:{port}"
    if 1 <= port <= 65535:
        assert parse_scheduler(address) == Scheduler("dask", address=address)
    else:
        with pytest.raises(InputError, match=r"the port must be from 1 to 65535"):
            parse_scheduler(address)


@settings(deadline=None)
@given(timeout_s=st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 10**4))
def test_a_scheduler_timeout_is_finite_positive_and_bounded(timeout_s):
    ok = math.isfinite(timeout_s) and 0 < timeout_s <= 600
    if ok:
        assert parse_scheduler("tcp://h:8786", timeout_s).timeout_s == timeout_s
    else:
        with pytest.raises(InputError, match="--scheduler-timeout must be seconds"):
            parse_scheduler("tcp://h:8786", timeout_s)


def test_tls_without_tls_settings_is_refused_in_one_line(tmp_path, silent_server):
    """It was an internal error (Dask's TypeError: no ssl_context)."""
    import dask
    import distributed  # noqa: F401 (its config defaults)

    port, held = silent_server
    (tmp_path / "r.csv").write_text("id,start_lat,start_lon,goal_lat,goal_lon\na,13.21,108.005,13.262,108.105\n")
    args = ("--scheduler", f"tls://127.0.0.1:{port}", "--scheduler-timeout", "1")
    none = {f"distributed.comm.tls.{k}": None for k in ("ca-file", "client.cert", "client.key")}
    with dask.config.set(none):
        r = invoke("batch", tmp_path / "r.csv", "--dem", DEMS / "daklak.tif", "--out-dir", tmp_path / "o", *args)
        one_line(r, 2, "needs Dask's TLS settings (distributed.comm.tls.ca-file")
        r = invoke("experiment", "--scenario", MISSIONS / "daklak.toml", "--runs", "1", "--out", tmp_path / "x", *args)
        one_line(r, 2, "needs Dask's TLS settings")
    assert held == []  # refused before any connection


def test_tls_with_dask_tls_settings_connects(tmp_path):
    """tls:// is not refused for itself: with the Dask config's CA and client certificate it connects
    (to a real TLS scheduler, its certificates made for the test by Dask)."""
    pytest.importorskip("cryptography")  # Security.temporary() makes its certificates with it
    import dask
    from distributed import LocalCluster
    from distributed.security import Security

    security = Security.temporary()
    files = {}
    for key, field in (("ca-file", "tls_ca_file"), ("client.cert", "tls_client_cert"),
                       ("client.key", "tls_client_key")):  # fmt: skip
        files[f"distributed.comm.tls.{key}"] = tmp_path / f"{field}.pem"
        files[f"distributed.comm.tls.{key}"].write_text(getattr(security, field))
    with LocalCluster(n_workers=0, processes=False, security=security, protocol="tls://", dashboard_address=None) as c:
        with dask.config.set({k: str(v) for k, v in files.items()}):
            client = executors.dask_client(parse_scheduler(c.scheduler_address, 5))
            try:
                assert client.scheduler_info()["address"] == c.scheduler_address
            finally:
                executors.close_client(client)


def test_a_scheduler_that_never_answers_is_one_line_within_its_timeout(tmp_path, silent_server):
    """It held batch and experiment for minutes: Dask bounds its connect, not the handshake after it."""
    import distributed  # noqa: F401 (its first import, a second, is not the connection's time)

    port, held = silent_server
    (tmp_path / "r.csv").write_text("id,start_lat,start_lon,goal_lat,goal_lon\na,13.21,108.005,13.262,108.105\n")
    args = ("--scheduler", f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "1")
    said = f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}: no answer within 1 s"
    t0 = time.monotonic()
    r = invoke("batch", tmp_path / "r.csv", "--dem", DEMS / "daklak.tif", "--out-dir", tmp_path / "o", *args)
    assert time.monotonic() - t0 < 1 + 2
    one_line(r, 2, said)
    t0 = time.monotonic()
    r = invoke("experiment", "--scenario", MISSIONS / "daklak.toml", "--algorithms", "ga", "--runs", "1", "--out",
            tmp_path / "x", *args)  # fmt: skip
    assert time.monotonic() - t0 < 1 + 2
    one_line(r, 2, said)
    assert len(held) >= 2  # each did connect: the wait was for an answer
    assert not (tmp_path / "x").exists()


def test_a_local_cluster_leaves_nothing_behind(tmp_path, monkeypatch):
    """Its scheduler and nanny kept dask-scratch-space/ (two lock files) in the temporary folder,
    which is the working folder for a user with TMPDIR=. (as here)."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("TMPDIR", str(cwd))  # the workers are spawned: they read it too
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    assert map_jobs(abs, [-1, -2, -3], scheduler=Scheduler("local", workers=1)) == [1, 2, 3]
    assert list(cwd.iterdir()) == [] and executors._SCRATCH == set()


def _sleep_long() -> None:
    time.sleep(60)


def test_a_hard_exit_ends_the_worker_processes_first():
    """The signal watchdog's exit (os._exit, the main thread stuck in C) must not orphan workers."""
    p = multiprocessing.get_context("fork").Process(target=_sleep_long, daemon=True)
    p.start()
    t0 = time.monotonic()
    executors.end_workers_now()
    p.join(1.0)
    assert not p.is_alive() and p.exitcode is not None and time.monotonic() - t0 < 1.0
