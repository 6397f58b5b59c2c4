"""``python -m pnpcam``: the same as the ``pnpcam`` command."""

from pnpcam.cli import run

run()
