"""What every command module of the CLI shares: the exit codes and the one place errors become
them (:func:`errors_to_exit`), progress lines, the shared options, and how times are printed.
The command modules import this one, never the group (:mod:`pnpcam.cli.group`).

Exit codes: 0 success · 1 unexpected pnpcam error · 2 usage error (click) · 3 unreadable or
bad input · 4 infeasible transformation · 5 planning / plan file · 6 machine profile or dialect
· 7 toolpath or timing · 8 verification failed · 9 streaming · 10 picture · 11 an output
file cannot be written (or is an input of the command; see :mod:`pnpcam.outputs`) · 141 (only
the console command) standard output closed early, e.g. by ``| head`` (:func:`pnpcam.cli.group.run`).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from pnpcam.app.structures import StructureOptions
from pnpcam.errors import (
    DialectError,
    FeasibilityError,
    InputError,
    OutputError,
    PlanError,
    PnpcamError,
    ProfileError,
    RenderError,
    StdoutClosed,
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
#: violations a command prints (``verify`` unless --all-violations)
MAX_SHOWN = 50


def exit_code(exc: PnpcamError) -> int:
    """The exit code of ``exc``: that of its nearest class in :data:`EXIT_CODES`, else 1."""
    for cls in type(exc).__mro__:
        if cls in EXIT_CODES:
            return EXIT_CODES[cls]
    return 1


@contextmanager
def errors_to_exit() -> Iterator[None]:
    """A PnpcamError in the block: ``pnpcam: error: …`` on stderr and its exit code (a closed
    standard output goes on to the group, which stops quietly: :mod:`pnpcam.cli.group`)."""
    try:
        yield
    except StdoutClosed:
        raise
    except PnpcamError as exc:
        click.echo(f"pnpcam: error: {exc}", err=True)
        sys.exit(exit_code(exc))


def hms(s: float) -> str:
    """``s`` seconds as ``H:MM:SS (s.s s)``."""
    h, r = divmod(round(s), 3600)
    m, sec = divmod(r, 60)
    return f"{h}:{m:02d}:{sec:02d} ({s:.1f} s)"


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
    """The structure options of one command line, as given (see :func:`structure_options`):
    the job's (:class:`pnpcam.app.structures.StructureOptions`) and ``--quiet``."""

    options: StructureOptions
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
    names = [fl.name for fl in fields(StructureOptions)]

    @functools.wraps(f)
    def inner(*args: Any, **kw: Any) -> Any:
        sa = StructureArgs(StructureOptions(**{k: kw.pop(k) for k in names}), kw.pop("quiet"))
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
max_seconds_option = click.option(
    "--max-seconds", type=click.FloatRange(min=0, min_open=True), default=None,
    help="Stop planning with an error after this many seconds (default: no limit).")


def say_violations(violations: tuple[object, ...], prefix: str = "", err: bool = False) -> None:
    """The first :data:`MAX_SHOWN` of ``violations``, one a line after ``prefix``."""
    for v in violations[:MAX_SHOWN]:
        click.echo(f"{prefix}{v}", err=err)
