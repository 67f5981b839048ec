"""``python -m mavplan``: the same as the ``mavplan`` command."""

# importing mavplan.cli installs the signal handlers first (this module's __spec__ tells it that this
# process is the mavplan command), then loads the commands
from .cli import run

run()
