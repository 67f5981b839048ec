"""Where many jobs run: this machine's process pool, a Dask ``LocalCluster``, or a Dask cluster.

:func:`map_jobs` is the one way :mod:`~mavplan.batch` and :mod:`~mavplan.experiment` run their
jobs. A job function is a module-level function of one picklable argument whose result depends
on that argument alone (seeds travel in it), so where it ran never changes what it returns:
the pool and a cluster give the same results, in the jobs' order. Dask is an optional extra
(``pip install -e ".[dask]"``); it retries the tasks of a worker that died on another worker.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import re
import signal
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .errors import InputError

_ADDRESS = re.compile(r"^(tcp|tls)://[A-Za-z0-9.\-\[\]:]+:\d{1,5}$")


@dataclass(frozen=True)
class Scheduler:
    """``kind`` "pool" (this machine's processes), "local" (a Dask LocalCluster of ``workers``)
    or "dask" (the scheduler at ``address``)."""

    kind: str = "pool"
    workers: int | None = None
    address: str | None = None

    def describe(self) -> str:
        if self.kind == "pool":
            return "the local process pool"
        if self.kind == "local":
            return f"a Dask LocalCluster of {self.workers} workers"
        return f"the Dask scheduler at {self.address}"


def parse_scheduler(text: str | None) -> Scheduler:
    """``--scheduler``: absent (the process pool), ``local:N`` or ``tcp://HOST:PORT``.

    Raises:
        InputError: anything else, or Dask not installed when it is asked for.
    """
    if text is None or text.strip() == "":
        return Scheduler()
    t = text.strip()
    if t.lower().startswith("local:"):
        n = t[6:]
        if not re.fullmatch(r"[0-9]{1,4}", n) or not 1 <= int(n) <= 1024:
            raise InputError(f"--scheduler local:N needs N from 1 to 1024 workers, got {t!r}")
        sched = Scheduler("local", workers=int(n))
    elif _ADDRESS.match(t):
        sched = Scheduler("dask", address=t)
    else:
        raise InputError(f"--scheduler must be local:N or tcp://HOST:PORT (a Dask scheduler), got {t!r}")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError(
            f"--scheduler {t} needs Dask: pip install -e \".[dask]\" (or pip install 'dask[distributed]')"
        ) from None
    return sched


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
    :func:`close_client`, or a connection to a running scheduler)."""
    from distributed import Client, LocalCluster

    if scheduler.kind == "local":
        cluster = LocalCluster(
            n_workers=scheduler.workers,
            threads_per_worker=1,  # the kernel is single-threaded numba: one job per process
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
        client._mavplan_cluster = cluster
        return client
    try:
        return Client(scheduler.address, timeout="10s")
    except OSError as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler.address}: {exc}") from None


def close_client(client) -> None:
    """Close a :func:`dask_client` client, and its LocalCluster if it made one (even if the
    client's own close fails)."""
    cluster = getattr(client, "_mavplan_cluster", None)
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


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
