"""The ``mavplan`` command line: it parses options, calls the library and prints; no logic of its own.

:mod:`.app` holds the group and turns every outcome into one line and an exit code; each
command family has its module, importing which registers its commands.
"""

from . import batch, experiment, missions, plan, vehicle  # noqa: F401 (each registers its commands)
from .app import interrupted, main, run

__all__ = ["interrupted", "main", "run"]
