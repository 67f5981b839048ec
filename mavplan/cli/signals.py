"""Ctrl-C and SIGTERM: a run they reach ends with "mavplan: interrupted" and exit 130, never a traceback.

Standard library only: the console entry (the first lines of :mod:`mavplan.cli`, for ``mavplan`` and
``python -m mavplan``) installs these handlers for the process's whole life before it imports anything
slow (click, numpy, GDAL: about 0.3 s of every run). A signal before that, while the interpreter itself
starts (its ``site``), meets Python's defaults: that cannot be helped.

Where a signal lands decides what ends the run:

* outside a command (importing, or after it returned): nothing is staged, so the handler says so and
  exits 130 at once;
* inside a command (between :func:`enter_command` and :func:`leave_command`): the handler raises
  KeyboardInterrupt, which unwinds through the command's clean-up (staged outputs discarded, pool
  workers ended) to the one message;
* inside a command whose main thread is blocked in C (GDAL waiting on a server that never answers):
  Python runs handlers only between bytecodes, so the handler cannot run. The C-level handler still
  writes the signal's number to the wakeup fd; the watchdog thread reading it gives the main thread
  :data:`GRACE_S` to unwind (more while a Dask LocalCluster closes in order), then ends the worker
  processes and exits 130 itself. Staged outputs are anonymous ``O_TMPFILE`` files
  (:class:`~mavplan.fileio.OutputSet`), so even this exit leaves none.

A second signal while the first unwinds exits at once. In-process callers (tests calling ``main``,
CliRunner) get only the per-call handlers of :func:`enter_command`, restored by :func:`leave_command`.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

EXIT_INTERRUPTED = 130
MESSAGE = "mavplan: interrupted"
#: how long the main thread may take to unwind after a signal before the watchdog ends the process
#: (measured: 0.6 s for an experiment's pool, 1.05 s for a plan, whose handler waits for the numba
#: batch under way; the rest is margin on the promised 2 s), and how long at most while a Dask
#: LocalCluster closes in order (:func:`mavplan.executors.unwinding`)
GRACE_S, CLOSING_GRACE_S = 1.4, 10.0
_HANDLED = (signal.SIGINT, signal.SIGTERM)

#: signals received: a KeyboardInterrupt raised inside a C library's callback can be swallowed
#: there, so the commit point and the exit also look here
SIGNALLED: list[int] = []


class _State:
    owner_pid: int | None = None  # the process whose handlers are installed for its life (not a fork of it)
    commands = 0  # commands running in it: a signal then unwinds them
    raised = 0  # KeyboardInterrupts the process-wide handler has raised
    said = False  # the message is printed once, by whoever ends the run first
    wakeup_r = wakeup_w = -1
    watchdog: threading.Thread | None = None
    finishing = False  # the main thread is ending the process itself: the watchdog must not race it


_state = _State()
_exit_lock = threading.RLock()  # re-entrant: a signal handler may run inside hard_exit on the main thread


def interrupted() -> bool:
    """True once Ctrl-C or SIGTERM has arrived (even if its KeyboardInterrupt was lost)."""
    return bool(SIGNALLED)


def say_interrupted() -> None:
    """Print "mavplan: interrupted" once, whole: claimed and written under the exit lock, so that the
    watchdog's exit cannot fall between the claim and the write (a run once ended 130 with no line)."""
    with _exit_lock:
        if not claim_message():
            return
        if not process_wide():  # an in-process caller (CliRunner) reads sys.stderr; it has no watchdog
            sys.stderr.write(MESSAGE + "\n")
            sys.stderr.flush()
            return
        try:
            sys.stderr.flush()  # (what was said before comes first)
        except Exception:
            pass
        try:
            os.write(2, MESSAGE.encode() + b"\n")
        except OSError:
            pass


def claim_message() -> bool:
    """True for the first caller only: the one who prints "mavplan: interrupted" (never twice)."""
    with _exit_lock:
        first, _state.said = not _state.said, True
        return first


def is_console_entry() -> bool:
    """Whether this process is ``mavplan`` itself (its console script, or ``python -m mavplan``), not a
    program that imports :mod:`mavplan.cli` (tests, a notebook) and keeps its own signal handling."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name == "mavplan.__main__":
        return True
    return os.path.basename(getattr(main, "__file__", None) or "") == "mavplan"  # the script pip writes


def process_wide() -> bool:
    return _state.owner_pid == os.getpid()


def own_threads() -> int:
    """Threads of this module's (the watchdog): :func:`~mavplan.cli.app.run` does not count them."""
    return int(process_wide() and _state.watchdog is not None and _state.watchdog.is_alive())


def install_for_process() -> None:
    """The console entry's handlers, for the rest of the process's life (main thread only; once)."""
    if threading.current_thread() is not threading.main_thread() or process_wide():
        return
    for sig in _HANDLED:  # first: every instant before this meets Python's defaults
        signal.signal(sig, _on_signal)
    _state.owner_pid = os.getpid()
    sys.unraisablehook = _quiet_unraisable
    r, w = os.pipe()
    os.set_blocking(w, False)  # the C-level handler must never block on it
    _state.wakeup_r, _state.wakeup_w = r, w
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    os.register_at_fork(after_in_child=_after_fork_in_child)
    _state.watchdog = threading.Thread(target=_watch, args=(r,), name="mavplan-signal-watchdog", daemon=True)
    _state.watchdog.start()


def enter_command():
    """:meth:`~mavplan.cli.app._Group.main`'s start: a signal from now on unwinds the command.

    In a process without :func:`install_for_process` (an in-process caller), the handlers are
    installed for this call only, in the main thread only. Returns what :func:`leave_command` restores.
    """
    if process_wide():
        _state.commands += 1
        return "process"
    if threading.current_thread() is not threading.main_thread():
        return None
    SIGNALLED.clear()
    _state.said = False
    old = (signal.signal(signal.SIGTERM, _raise_interrupt), signal.signal(signal.SIGINT, _raise_interrupt))
    old += (sys.unraisablehook,)
    sys.unraisablehook = _quiet_unraisable
    return old


def leave_command(previous) -> None:
    if previous == "process":
        _state.commands -= 1
    elif previous is not None:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
        sys.unraisablehook = previous[2]


def finishing() -> None:
    """The main thread has unwound and is leaving (:func:`~mavplan.cli.app.run`'s exit): from now on the
    watchdog stands down. (Acting during the interpreter's own teardown crashed it: a daemon thread
    running Python while modules are unloaded.)"""
    with _exit_lock:
        _state.finishing = True


def hard_exit() -> None:
    """End the process now with exit 130: worker processes first (they would outlive it), then the message."""
    with _exit_lock:
        if _state.finishing and threading.current_thread() is not threading.main_thread():
            return  # (the main thread is exiting already, with its own code and message)
        executors = sys.modules.get("mavplan.executors")  # only if it was used; never imported here
        if executors is not None:
            try:
                executors.end_workers_now()
            except BaseException:  # nothing may stop this exit
                pass
        if claim_message():
            try:
                os.write(2, MESSAGE.encode() + b"\n")  # not sys.stderr: the main thread may hold its lock
            except OSError:
                pass
        os._exit(EXIT_INTERRUPTED)


def _raise_interrupt(signum, frame):
    """The per-call handler (and a fork's, until its worker initializer replaces it)."""
    SIGNALLED.append(signum)
    raise KeyboardInterrupt


def _on_signal(signum, frame):
    """The process-wide handler: unwind a running command once; otherwise (or again) exit now."""
    if not process_wide():  # a forked worker, before its initializer has set its own handlers
        _raise_interrupt(signum, frame)
    SIGNALLED.append(signum)
    if _state.commands > 0 and _state.raised == 0:
        _state.raised += 1
        raise KeyboardInterrupt
    if _state.commands == 0:
        try:  # a command that returned has its outputs committed: keep what it printed
            sys.stdout.flush()
        except Exception:  # a write this signal cut into, or a reader gone: the exit matters more
            pass
    hard_exit()


def _watch(fd: int) -> None:
    """The watchdog thread: blocked on the wakeup fd, which the C-level handler writes even while the
    main thread is inside C; after a signal, the main thread has GRACE_S to end the run itself."""
    wanted = {int(s) for s in _HANDLED}
    while True:
        try:
            data = os.read(fd, 64)
        except InterruptedError:
            continue
        except OSError:
            return
        if not data:
            return
        got = [b for b in data if b in wanted]  # other signals with Python handlers write here too
        if got:
            SIGNALLED.append(got[0])  # interrupted() is true even if the handler cannot run yet
            break
    start = time.monotonic()
    time.sleep(GRACE_S)
    if _state.finishing:
        return
    executors = sys.modules.get("mavplan.executors")
    while executors is not None and executors.unwinding() and time.monotonic() - start < CLOSING_GRACE_S:
        time.sleep(0.05)
    hard_exit()


def _after_fork_in_child() -> None:
    """A forked worker must neither write its own signals into the parent's watchdog nor keep its pipe,
    and a SIGTERM (its pool ending it) kills it quietly, even before its initializer has run. (It has no
    watchdog thread: a fork keeps only the forking thread.)"""
    if _state.wakeup_w < 0:
        return
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    except ValueError:  # forked from a thread other than the main one: the fd is silenced below anyway
        pass
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, _state.wakeup_w, inheritable=False)  # not closed: its number could be reused by any file
    os.close(null)
    os.close(_state.wakeup_r)
    _state.wakeup_r = -1


def _quiet_unraisable(unraisable) -> None:
    """A KeyboardInterrupt that a C callback could not pass on is not printed (it is in SIGNALLED)."""
    if not issubclass(unraisable.exc_type, KeyboardInterrupt):
        sys.__unraisablehook__(unraisable)
