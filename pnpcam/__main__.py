"""``python -m pnpcam``: the same as the ``pnpcam`` command."""

from pnpcam.console import run

run()
