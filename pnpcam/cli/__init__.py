"""The ``pnpcam`` command line: option parsing, printing and exit codes around the jobs of
:mod:`pnpcam.app`.  :data:`main` is the command group and :func:`run` the console command
(:mod:`pnpcam.cli.group`); one module per command (:mod:`pnpcam.cli.build`, …), what they share in
:mod:`pnpcam.cli.common` (exit codes, options)."""

from pnpcam.cli.group import main, run

__all__ = ["main", "run"]
