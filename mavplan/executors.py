"""Where many jobs run: this machine's process pool, a Dask ``LocalCluster``, or a Dask cluster.

:func:`map_jobs` is the one way :mod:`~mavplan.batch` and :mod:`~mavplan.experiment` run their
jobs. A job function is a module-level function of one picklable argument whose result depends
on that argument alone (seeds travel in it), so where it ran never changes what it returns:
the pool and a cluster give the same results, in the jobs' order. Dask is an optional extra
(``pip install -e ".[dask]"``); it retries the tasks of a worker that died on another worker.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import re
import shutil
import signal
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .errors import InputError

_ADDRESS = re.compile(r"^(?P<scheme>tcp|tls)://[A-Za-z0-9.\-\[\]:]+:(?P<port>\d+)$")
#: ``--scheduler-timeout``: the default and the longest wait for a Dask scheduler to answer, seconds
SCHEDULER_TIMEOUT_S, MAX_SCHEDULER_TIMEOUT_S = 10.0, 600.0
#: the scratch folders of the LocalClusters running now (a hard exit removes them: :func:`end_workers_now`)
_SCRATCH: set[str] = set()
#: the LocalClusters being closed now (:func:`unwinding`)
_CLOSING: list = []


@dataclass(frozen=True)
class Scheduler:
    """``kind`` "pool" (this machine's processes), "local" (a Dask LocalCluster of ``workers``)
    or "dask" (the scheduler at ``address``, which must answer within ``timeout_s``)."""

    kind: str = "pool"
    workers: int | None = None
    address: str | None = None
    timeout_s: float = SCHEDULER_TIMEOUT_S

    def describe(self) -> str:
        if self.kind == "pool":
            return "the local process pool"
        if self.kind == "local":
            return f"a Dask LocalCluster of {self.workers} workers"
        return f"the Dask scheduler at {self.address}"


def parse_scheduler(text: str | None, timeout_s: float = SCHEDULER_TIMEOUT_S) -> Scheduler:
    """``--scheduler``: absent (the process pool), ``local:N``, or ``tcp://HOST:PORT`` (``tls://``
    with the Dask config's TLS settings); ``timeout_s`` is ``--scheduler-timeout``, how long a
    scheduler at an address has to answer.

    Raises:
        InputError: anything else (a port outside 1-65535, ``tls://`` without TLS settings, a
            timeout that is not a number of seconds from 0 to 600), or Dask not installed when it
            is asked for.
    """
    if not isinstance(timeout_s, int | float) or not (
        math.isfinite(timeout_s) and 0 < timeout_s <= MAX_SCHEDULER_TIMEOUT_S
    ):
        raise InputError(f"--scheduler-timeout must be seconds, more than 0 and at most 600, got {timeout_s!r}")
    if text is None or text.strip() == "":
        return Scheduler()
    t = text.strip()
    address = _ADDRESS.match(t)
    if t.lower().startswith("local:"):
        n = t[6:]
        if not re.fullmatch(r"[0-9]{1,4}", n) or not 1 <= int(n) <= 1024:
            raise InputError(f"--scheduler local:N needs N from 1 to 1024 workers, got {t!r}")
        sched = Scheduler("local", workers=int(n))
    elif address:
        if not 1 <= int(address["port"]) <= 65535:  # (0 or 99999 would only fail after the whole timeout)
            raise InputError(f"--scheduler {t}: the port must be from 1 to 65535")
        sched = Scheduler("dask", address=t, timeout_s=float(timeout_s))
    else:
        raise InputError(f"--scheduler must be local:N or tcp://HOST:PORT (a Dask scheduler), got {t!r}")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError(
            f"--scheduler {t} needs Dask: pip install -e \".[dask]\" (or pip install 'dask[distributed]')"
        ) from None
    if address and address["scheme"] == "tls":
        _client_security(t)  # refused now, not at the first connection
    return sched


def _client_security(address: str):
    """The Dask config's TLS settings for a client (``distributed.comm.tls.*``), which a ``tls://``
    address needs: without a CA and a client certificate Dask could not even try."""
    from distributed.security import Security

    try:
        security = Security()
        context = security.get_connection_args("client").get("ssl_context")
    except (OSError, ValueError) as exc:  # a certificate file missing or malformed
        raise InputError(f"--scheduler {address}: the Dask config's TLS settings cannot be used: {exc}") from None
    if address.startswith("tls://") and context is None:
        raise InputError(
            f"--scheduler {address} needs Dask's TLS settings (distributed.comm.tls.ca-file, .client.cert and"
            " .client.key in the Dask config, or DASK_DISTRIBUTED__COMM__TLS__* variables), and none are set"
        )
    return security


def map_jobs(
    fn: Callable,
    jobs: Sequence,
    *,
    scheduler: Scheduler | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_result: Callable[[int, object], None] | None = None,
    on_error: Callable[[int, BaseException], object] | None = None,
) -> list:
    """``[fn(job) for job in jobs]``, run by ``scheduler`` (default: a pool of ``workers``
    processes, every core if None; one job or one worker runs in this process).

    ``on_result(index, result)`` is called in this process as each result arrives (in any
    order), then ``progress(done, total)``. ``on_error(index, exc)``: a job that could not
    run (its worker died under it and every retry too, or a pool process was lost) gives
    this result instead of ending the map; without it the error is raised.
    """
    scheduler = scheduler or Scheduler()
    results: list = [None] * len(jobs)

    def arrived(i: int, result, done: int) -> None:
        results[i] = result
        if on_result:
            on_result(i, result)
        if progress:
            progress(done, len(jobs))

    if not jobs:
        return results
    if scheduler.kind == "pool":
        _pool(fn, jobs, workers, arrived, on_error)
    else:
        _dask(fn, jobs, scheduler, arrived, on_error)
    return results


def _pool(fn: Callable, jobs: Sequence, workers: int | None, arrived, on_error) -> None:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    n = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    if n == 1:
        for i, job in enumerate(jobs):
            arrived(i, fn(job), i + 1)
        return
    # workers are forked with Ctrl-C blocked, so that none can catch it before its initializer
    # has told it to leave Ctrl-C to us; on an interrupt or an error they are ended. A worker
    # that dies (out of memory, a crash) breaks the pool: its jobs and those after it then
    # fail with BrokenProcessPool instead of hanging, as multiprocessing.Pool would
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork"), initializer=_worker_signals)
        pending = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    done = 0
    try:
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                i = pending.pop(future)
                try:
                    result = future.result()
                except BrokenProcessPool as exc:
                    if on_error is None:
                        raise
                    result = on_error(i, exc)
                done += 1
                arrived(i, result, done)
    except BaseException:
        for p in list(getattr(pool, "_processes", {}).values()):  # end the workers now, not after their jobs
            p.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _worker_signals() -> None:
    """Workers leave Ctrl-C to the parent (which cancels them) and die quietly on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def dask_client(scheduler: Scheduler):
    """A Dask ``Client`` for ``scheduler`` (a new LocalCluster, closed with the client by
    :func:`close_client`, or a connection to a running scheduler).

    Raises:
        InputError: the scheduler cannot be reached, or does not answer within its ``timeout_s``.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler.kind == "local":
        # its scheduler, nannies and workers keep lock files and spill space in a folder of their own
        # (by default dask-scratch-space/ in the temporary folder, left behind): this one goes with it
        scratch = tempfile.mkdtemp(prefix="mavplan-dask-")
        _SCRATCH.add(scratch)
        cluster = None
        try:
            with dask.config.set({"temporary-directory": scratch}):
                cluster = LocalCluster(
                    n_workers=scheduler.workers,
                    threads_per_worker=1,  # the kernel is single-threaded numba: one job per process
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    local_directory=scratch,
                )
                client = Client(cluster)
        except BaseException:
            try:
                if cluster is not None:
                    cluster.close()
            finally:
                _remove_scratch(scratch)
            raise
        client._mavplan_cluster, client._mavplan_scratch = cluster, scratch
        return client
    address, timeout_s = scheduler.address, scheduler.timeout_s
    security = _client_security(address)
    # Dask bounds its connect only up to the TCP connection: a server that accepts and never answers
    # its handshake holds Client() for ever (minutes measured). A probe bounded as a whole goes first,
    # and Dask's own connect timeout is the same for the connections the client makes meanwhile.
    with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout_s}s"}):
        _probe(address, timeout_s, security.get_connection_args("client"))
        try:
            return Client(address, timeout=f"{timeout_s}s", security=security)
        except (OSError, ValueError) as exc:  # (TimeoutError is an OSError)
            raise InputError(f"cannot reach the Dask scheduler at {address}: {_dask_reason(exc, timeout_s)}") from None


def _probe(address: str, timeout_s: float, connection_args: dict) -> None:
    """Connect to ``address`` and complete Dask's handshake within ``timeout_s``, or raise InputError."""
    import asyncio

    from distributed.comm import connect

    failed: list[BaseException] = []

    async def handshake() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout_s, **connection_args), timeout_s)
        await comm.close()

    def run() -> None:  # its own thread and event loop, whatever loop the caller may be running
        try:
            asyncio.run(handshake())
        except BaseException as exc:
            failed.append(exc)

    worker = threading.Thread(target=run, name="mavplan-dask-probe", daemon=True)
    worker.start()
    worker.join(timeout_s + 2.0)
    if worker.is_alive():
        failed.append(TimeoutError())
    if failed:
        reason = _dask_reason(failed[0], timeout_s)
        raise InputError(f"cannot reach the Dask scheduler at {address}: {reason} (--scheduler-timeout)")


def _dask_reason(exc: BaseException, timeout_s: float) -> str:
    if isinstance(exc, TimeoutError) and not str(exc):
        return f"no answer within {timeout_s:g} s"
    return str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__


def close_client(client) -> None:
    """Close a :func:`dask_client` client, and its LocalCluster and scratch folder if it made
    them (even if the client's own close fails)."""
    cluster = getattr(client, "_mavplan_cluster", None)
    if cluster is not None:
        _CLOSING.append(cluster)
    try:
        client.close()
    finally:
        try:
            if cluster is not None:
                cluster.close()
        finally:
            scratch = getattr(client, "_mavplan_scratch", None)
            if scratch is not None:
                _remove_scratch(scratch)
            if cluster is not None:
                _CLOSING.remove(cluster)


def unwinding() -> bool:
    """True while a LocalCluster closes. Its orderly close takes seconds (4.5 s measured after a
    Ctrl-C) and leaves nothing; ending the process meanwhile would leave its workers' semaphores to
    the resource tracker, which warns about them on stderr. The CLI's signal watchdog waits for it."""
    return bool(_CLOSING)


def _remove_scratch(folder: str) -> None:
    shutil.rmtree(folder, ignore_errors=True)
    _SCRATCH.discard(folder)


def end_workers_now() -> None:
    """For an exit that cannot wait for the clean-up on its way (the CLI's signal watchdog, when the
    main thread is stuck in C): end every worker process this process started (the pool's, a
    LocalCluster's) within a third of a second, and remove the LocalClusters' scratch folders."""
    children = multiprocessing.active_children()
    for p in children:
        p.terminate()  # pool workers die at once on SIGTERM (_worker_signals)
    deadline = time.monotonic() + 0.3
    for p in children:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in children:
        if p.is_alive():
            p.kill()
    for folder in list(_SCRATCH):
        _remove_scratch(folder)


def _dask(fn: Callable, jobs: Sequence, scheduler: Scheduler, arrived, on_error) -> None:
    from distributed import as_completed

    client = dask_client(scheduler)
    try:
        # pure=False: each job runs, even two equal ones; keys carry the index for the order
        batch = uuid.uuid4().hex[:12]  # (a shared cluster may run other batches)
        futures = client.map(fn, list(jobs), pure=False, key=[f"mavplan-{batch}-{i}" for i in range(len(jobs))])
        index = {f.key: i for i, f in enumerate(futures)}
        for done, future in enumerate(as_completed(futures), start=1):
            i = index[future.key]
            try:
                result = future.result()
            except Exception as exc:  # KilledWorker: its workers died under it every time it ran
                if on_error is None:
                    raise
                result = on_error(i, exc)
            arrived(i, result, done)
    finally:
        close_client(client)
