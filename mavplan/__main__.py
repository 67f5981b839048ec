"""``python -m mavplan``: the same as the ``mavplan`` command."""

from .cli import run

run()
