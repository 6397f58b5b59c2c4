"""The ``pnpcam`` command line.  The only module that maps errors to exit codes.

Exit codes: 0 success · 1 unexpected pnpcam error · 2 usage error (click) · 3 unreadable or
bad input · 4 infeasible transformation · 5 planning / plan file · 6 machine profile or dialect
· 7 toolpath or timing · 8 verification failed · 9 streaming · 10 picture · 11 an output
file cannot be written (or is an input of the command; see :mod:`pnpcam.outputs`).
"""

from __future__ import annotations

import functools
import gc
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from pnpcam import __version__
from pnpcam.errors import (
    DialectError,
    FeasibilityError,
    InputError,
    OutputError,
    PlanError,
    PnpcamError,
    ProfileError,
    RenderError,
    StreamError,
    TimingError,
    ToolpathError,
    VerifyError,
    VoxelizeError,
)
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

EXIT_CODES: dict[type[PnpcamError], int] = {
    InputError: 3,
    VoxelizeError: 3,
    FeasibilityError: 4,
    PlanError: 5,
    ProfileError: 6,
    DialectError: 6,
    ToolpathError: 7,
    TimingError: 7,
    VerifyError: 8,
    StreamError: 9,
    RenderError: 10,
    OutputError: 11,
}

F = TypeVar("F", bound=Callable[..., Any])

#: the largest grid a cell-count option (--voxels, --max-cells) may ask for: 2⁴⁰ ≈ 1.1e12 cells
#: (terabytes of grids; the products of three axes and the cost sums stay far inside int64)
MAX_CELLS_OPTION = 2**40
#: the largest cell index a layer/row option (--z-max, --stock-gap, --stock-row, --stock-layers)
#: may give: int32, so Eq. 1's int64 costs (``2·z_max`` per move) hold for any scene under
#: :data:`MAX_CELLS_OPTION` cells (the scene checks the exact sum, :func:`pnpcam.plan.scene.make_scene`)
MAX_INDEX_OPTION = 2**31 - 1
#: the largest seed (numpy's generators take any non-negative int; the plan JSON keeps it as int64)
MAX_SEED_OPTION = 2**63 - 1


def exit_code(exc: PnpcamError) -> int:
    for cls in type(exc).__mro__:
        if cls in EXIT_CODES:
            return EXIT_CODES[cls]
    return 1


@contextmanager
def errors_to_exit() -> Iterator[None]:
    try:
        yield
    except PnpcamError as exc:
        click.echo(f"pnpcam: error: {exc}", err=True)
        sys.exit(exit_code(exc))


class Reporter:
    """Progress lines on stderr (suppressed by --quiet), with elapsed time."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            click.echo(f"[{time.perf_counter() - self.t0:7.2f} s] {msg}…", err=True)


@dataclass(frozen=True)
class StructureArgs:
    """The structure options of one command line, as given (see :func:`structure_options`)."""

    pitch_mm: float | None
    voxels: int | None
    voxels_each: bool
    scale: float | None
    units: str | None
    fit: str | None
    fill_overhangs: bool
    no_align: bool
    z_max: int | None
    stock_side: str | None
    stock_gap: int | None
    stock_row: int | None
    stock_layers: int | None
    max_cells: int | None
    quiet: bool


def structure_options(f: F) -> F:
    """Options shared by every command that reads two structures; the command receives them
    as one ``structure: StructureArgs`` keyword."""
    opts = [
        click.option("--pitch", "pitch_mm", type=float, default=None,
                     help="Rasterization pitch in mm (after --units/--scale). Default: the part size "
                          "(10 mm, plan's --part-mm, or the machine's), so meshes keep their size."),
        click.option("--voxels", type=click.IntRange(min=1, max=MAX_CELLS_OPTION), default=None,
                     help="Scale the meshes so the larger has about N parts (one pitch for the pair)."),
        click.option("--voxels-each", is_flag=True,
                     help="With --voxels: scale each mesh to N parts on its own (sizes no longer match)."),
        click.option("--scale", type=float, default=None, help="Multiply mesh coordinates by F first."),
        click.option("--units", type=click.Choice(["mm", "cm", "m", "in"]), default=None,
                     help="Units of the mesh files (default mm)."),
        click.option("--fit", metavar="MACHINE", default=None,
                     help="Scale the meshes as large as MACHINE's envelope and Z travel allow (says by how much)."),
        click.option("--fill-overhangs", is_flag=True,
                     help="Fill the cells under overhangs so both structures are buildable."),
        click.option("--no-align", is_flag=True, help="Keep the given positions (no alignment search)."),
        click.option("--z-max", type=click.IntRange(min=0, max=MAX_INDEX_OPTION), default=None,
                     help="Clearance layer of the cost (default: first free layer above all)."),
        click.option("--stock-side", type=click.Choice(["+x", "-x", "+y", "-y"]), default=None,
                     help="Side of the build area where the stock lies (default +y)."),
        click.option("--stock-gap", type=click.IntRange(min=0, max=MAX_INDEX_OPTION), default=None, help="Empty cells between build area and stock."),
        click.option("--stock-row", type=click.IntRange(min=1, max=MAX_INDEX_OPTION), default=None, help="Stock cells per row."),
        click.option("--stock-layers", type=click.IntRange(min=1, max=MAX_INDEX_OPTION), default=None, help="Stock layers (stack height)."),
        click.option("--max-cells", type=click.IntRange(min=1, max=MAX_CELLS_OPTION), default=None,
                     help=f"Memory guard on grids, alignment and scene (cells; default {MAX_CELLS_DEFAULT:,}); "
                          "the planner may use 25 bytes a cell (1 GB by default)."),
        click.option("--quiet", "-q", is_flag=True, help="No progress lines."),
    ]
    names = [fl.name for fl in fields(StructureArgs)]

    @functools.wraps(f)
    def inner(*args: Any, **kw: Any) -> Any:
        sa = StructureArgs(**{k: kw.pop(k) for k in names})
        return f(*args, structure=sa, **kw)

    for o in reversed(opts):
        inner = o(inner)
    return cast(F, inner)


def seed_option(f: F) -> F:
    """``--seed`` of every command that plans (rss's random generator)."""
    return click.option("--seed", type=click.IntRange(min=0, max=MAX_SEED_OPTION), default=0, show_default=True,
                        help="RNG seed for rss (≥ 0).")(f)


machines_dir_option = click.option(
    "--machines-dir", "machines_dirs", multiple=True, type=click.Path(file_okay=False, path_type=Path),
    help="Extra folder of machine profiles (searched before $PNPCAM_MACHINES_DIR and the bundled ones).")
dialects_dir_option = click.option(
    "--dialects-dir", "dialects_dirs", multiple=True, type=click.Path(file_okay=False, path_type=Path),
    help="Extra folder of post-processor dialects (before $PNPCAM_DIALECTS_DIR and the bundled ones).")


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


class _SubcommandsOnDemand(click.Group):
    """The group whose subcommands are registered by :mod:`pnpcam.cli_commands`,
    :mod:`pnpcam.cli_report` and :mod:`pnpcam.cli_stream` (they import the whole pipeline),
    imported when a subcommand is looked up or listed: ``pnpcam --version`` does not pay for them."""

    #: set by :func:`run` (the console command): freeze what the subcommands import (:func:`_batch_gc`)
    batch = False

    def _register(self) -> None:
        from pnpcam import cli_commands, cli_report, cli_stream  # noqa: F401  (register the subcommands)

        if _SubcommandsOnDemand.batch:
            _SubcommandsOnDemand.batch = False
            gc.freeze()  # the modules, classes and functions imported so far live until the end

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        self._register()
        return super().get_command(ctx, cmd_name)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._register()
        return super().list_commands(ctx)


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
