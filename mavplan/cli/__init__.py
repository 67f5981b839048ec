"""The ``mavplan`` command line: it parses options, calls the library and prints; no logic of its own.

:mod:`.app` holds the group and turns every outcome into one line and an exit code; each
command family has its module, importing which registers its commands.
"""

# First, before the slow imports below (click, numpy, GDAL: about 0.3 s): when this process is
# the ``mavplan`` command, Ctrl-C or SIGTERM from here on ends it with exit 130 and one line, never
# a traceback. (One that arrives earlier, while the interpreter itself starts, meets Python's own
# defaults: nothing of ours runs yet.) A program that imports mavplan.cli keeps its own handlers.
from . import signals as _signals

if _signals.is_console_entry():
    _signals.install_for_process()

from . import batch, experiment, fly, missions, plan, sim, simvehicle, vehicle  # noqa: E402, F401 (each registers its commands)
from .app import interrupted, main, run  # noqa: E402

__all__ = ["interrupted", "main", "run"]
