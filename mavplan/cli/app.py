"""The ``mavplan`` group: how every outcome becomes one line on stderr and an exit code.

The commands live beside it, one module per family (:mod:`.plan`, :mod:`.experiment`,
:mod:`.missions`, :mod:`.vehicle`); their shared options are in :mod:`.options`.
"""

from __future__ import annotations

import os
import sys
import threading
import traceback
import warnings

import click

from .. import __version__
from ..errors import MavplanError, MavplanWarning
from .signals import (
    EXIT_INTERRUPTED,
    enter_command,
    finishing,
    install_for_process,
    interrupted,
    say_interrupted,
)
from .signals import SIGNALLED as _SIGNALLED  # noqa: F401 (tests and plan.py's guard look at it here)
from .signals import leave_command as _restore_signals
from .signals import own_threads as _own_threads


class _Group(click.Group):
    """The one place where outcomes become exit codes; every message is one line on stderr.

    0 done; 1 no safe path, a failed check or a failed link; 2 bad input (including a
    malformed option); 3 an internal error (a bug: ``--debug`` shows its trace); 130
    interrupted (Ctrl-C or SIGTERM). Output files are written at one commit point, so an
    exit other than 0 or 1 leaves none behind.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        # GDAL's own error printer would add lines to ours; its errors reach us as exceptions
        os.environ.setdefault("CPL_LOG", os.devnull)
        previous = enter_command()
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _NO_ARGS_IS_HELP as exc:
            exc.show()
            code = 0
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "mavplan"
            click.echo(f"mavplan: error: {_one_line(exc.format_message())} (see '{where} --help')", err=True)
            code = exc.exit_code
        except click.ClickException as exc:
            click.echo(f"mavplan: error: {_one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except (click.exceptions.Abort, KeyboardInterrupt):
            _say_interrupted()
            code = EXIT_INTERRUPTED
        finally:
            _restore_signals(previous)
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: click.Context):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("ignore")  # third-party deprecation noise is not the user's business
            warnings.simplefilter("always", MavplanWarning)
            try:
                result = super().invoke(ctx)
                if not interrupted():
                    return result
            except MavplanError as exc:
                if not interrupted():  # after a signal an error is its echo (a read cut short): say interrupted
                    _flush_warnings(caught)
                    click.echo(f"mavplan: error: {_one_line(str(exc))}", err=True)
                    ctx.exit(exc.exit_code)
            except KeyboardInterrupt:
                pass
            except BrokenPipeError:  # the reader went away (mavplan ... | head): stop quietly, as Unix tools do
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (nothing more is written, and exit flushes it)
                ctx.exit(EXIT_BROKEN_PIPE)
            except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
                raise
            except Exception as exc:  # a bug: say so in one line, never a bare traceback
                if interrupted():  # (a signal cut into an import or a C call: what fails after it is its echo)
                    _say_interrupted()
                    ctx.exit(EXIT_INTERRUPTED)
                _flush_warnings(caught)
                if ctx.params.get("debug") or os.environ.get("MAVPLAN_DEBUG"):
                    traceback.print_exc()
                    hint = "please report it with the trace above"
                else:
                    hint = "run 'mavplan --debug ...' for the trace, and please report it"
                click.echo(f"mavplan: internal error: {type(exc).__name__}: {_one_line(str(exc))} ({hint})", err=True)
                ctx.exit(EXIT_INTERNAL)
            finally:
                _flush_warnings(caught)
            # Ctrl-C or SIGTERM, even one whose KeyboardInterrupt a library swallowed
            _say_interrupted()
            ctx.exit(EXIT_INTERRUPTED)


EXIT_INTERNAL, EXIT_BROKEN_PIPE = 3, 141
#: click >= 8.2 raises this for a bare ``mavplan``; older versions print the help themselves
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return "; ".join(lines)[:500] or "(no message)"


def _say_interrupted() -> None:
    say_interrupted()  # (once, even if the signal watchdog (.signals) is ending the process too)


def _flush_warnings(caught: list) -> None:
    for w in caught:
        click.echo(f"mavplan: warning: {_one_line(str(w.message))}", err=True)
    caught.clear()


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mavplan")
@click.option("--debug", is_flag=True, default=False, help="Show the Python trace of an internal error.")
def main(debug: bool) -> None:
    """Plan terrain-safe fixed-wing missions from DEM tiles and danger zones."""


def run() -> None:
    """The ``mavplan`` console entry point: :func:`main`, then a quick exit.

    Unloading numba, LLVM and GDAL at interpreter exit takes about 0.2 s of a 1.3 s plan.
    By the time :func:`main` returns, every output is committed and closed, so when no
    child process or thread is left (no ``multiprocessing`` was used, whose resource tracker
    expects a proper exit) the process ends without that teardown. Tests call :func:`main`.
    """
    install_for_process()  # (done already by importing mavplan.cli from the console entry: idempotent)
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:  # a signal in main's own last instants, outside its handlers
        _say_interrupted()
        code = EXIT_INTERRUPTED
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (BrokenPipeError, OSError):
        code = code or EXIT_BROKEN_PIPE
    finishing()
    if "multiprocessing" in sys.modules or threading.active_count() - _own_threads() > 1:
        sys.exit(code)
    os._exit(code)
