"""The ``pnpcam`` command group: it registers the subcommands (the command modules never import
this one), stops quietly on a closed standard output, and tunes the console command.

A closed standard output (EPIPE, ``pnpcam build A B -o - | head -1``) ends a command without a
traceback or a message, with exit code :data:`EXIT_STDOUT_CLOSED` (141, what a shell reports for
a program killed by SIGPIPE): standard output is pointed at ``/dev/null`` first so that the
interpreter's last flush cannot fail (the Python documentation's recipe, "Note on SIGPIPE").
Outputs to files are put back as for any failed output (:mod:`pnpcam.outputs`).  Every other
exit code: :mod:`pnpcam.cli.common`.
"""

from __future__ import annotations

import contextlib
import errno
import gc
import os
import sys
from typing import Any

import click

from pnpcam import __version__
from pnpcam.errors import StdoutClosed

#: the exit code when standard output was closed under pnpcam (128 + SIGPIPE)
EXIT_STDOUT_CLOSED = 141
#: young objects (generation 0) a collection waits for in a command run (Python's default: 700)
GC_GEN0_THRESHOLD = 100_000


def _batch_gc() -> None:
    """Collect cycles rarely in a command run: one short batch job whose data (numpy arrays,
    tuples and lists of points) holds almost no reference cycles, while Python's default
    collects the young objects every 700 allocations and rescans all that was imported every
    few hundred collections; on wall -> pyramid that was ~0.25 s of the build
    (docs/benchmarks.md).  Young objects are collected every :data:`GC_GEN0_THRESHOLD`
    allocations (like mypy's ``gc.set_threshold``) and what the subcommands import is frozen
    (``gc.freeze``: kept out of every collection).  Only for the console command (:func:`run`):
    a program that imports pnpcam, or calls :data:`main` (the tests' CliRunner), keeps its own
    settings."""
    _, g1, g2 = gc.get_threshold()
    gc.set_threshold(GC_GEN0_THRESHOLD, g1, g2)
    _SubcommandsOnDemand.batch = True


def stdout_closed() -> None:
    """Stop quietly: standard output to ``/dev/null`` (the last flush then succeeds) and exit
    :data:`EXIT_STDOUT_CLOSED`."""
    with contextlib.suppress(OSError, ValueError, AttributeError):  # no descriptor (a test's capture)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    sys.exit(EXIT_STDOUT_CLOSED)


class _SubcommandsOnDemand(click.Group):
    """The group whose subcommands (:mod:`pnpcam.cli.build`, :mod:`pnpcam.cli.plan`,
    :mod:`pnpcam.cli.verify`, :mod:`pnpcam.cli.preview`, :mod:`pnpcam.cli.machines`,
    :mod:`pnpcam.cli.report`, :mod:`pnpcam.cli.stream`: they import the whole pipeline) are
    imported and added when a subcommand is looked up or listed: ``pnpcam --version`` does not
    pay for them."""

    #: set by :func:`run` (the console command): freeze what the subcommands import (:func:`_batch_gc`)
    batch = False

    def _register(self) -> None:
        if self.commands:
            return
        from pnpcam.cli import build, machines, plan, preview, report, stream, verify

        for cmd in (plan.plan_cmd, plan.compare_cmd, verify.verify_cmd, preview.preview_cmd, machines.machines_cmd,
                    build.build_cmd, report.report_cmd, stream.stream_cmd):
            self.add_command(cmd)
        if _SubcommandsOnDemand.batch:
            _SubcommandsOnDemand.batch = False
            gc.freeze()  # the modules, classes and functions imported so far live until the end

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        self._register()
        return super().get_command(ctx, cmd_name)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._register()
        return super().list_commands(ctx)

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except StdoutClosed:
            stdout_closed()
        except OSError as exc:
            if exc.errno != errno.EPIPE:
                raise
            stdout_closed()


@click.group(cls=_SubcommandsOnDemand, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", "-V", prog_name="pnpcam")
def main() -> None:
    """Pick-and-place CAM: turn one voxel structure into another on a gantry with a vacuum gripper."""


#: numpy submodules a command never uses that scipy's array-API layer imports anyway (its
#: ``from numpy import *`` reaches numpy's lazy attributes): ~55 ms of every command
DEFERRED_MODULES = ("numpy.testing", "numpy.f2py")


def _defer_unused_modules() -> None:
    """Make each of :data:`DEFERRED_MODULES` a lazy module (``importlib.util.LazyLoader``, the
    standard library's): bound where it is imported, executed on the first attribute anyone
    reads.  Only for the console command (:func:`run`)."""
    import importlib.util

    for name in DEFERRED_MODULES:
        parent, _, child = name.rpartition(".")
        if name in sys.modules or parent not in sys.modules:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        setattr(sys.modules[parent], child, module)  # as `import numpy.testing` leaves it


def run() -> None:
    """The ``pnpcam`` console command and ``python -m pnpcam`` (called by
    :func:`pnpcam.console.run`, which sets BLAS to one thread first): :data:`main` with the cycle
    collector set for one short batch job (:func:`_batch_gc`) and the numpy submodules no
    command uses left unexecuted until used (:func:`_defer_unused_modules`)."""
    _batch_gc()
    _defer_unused_modules()
    main()
