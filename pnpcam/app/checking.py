"""``verify``: dry-run a program on the voxel world of its plan, or of the structures rebuilt
(:func:`verify`).  Prints and writes nothing."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from pnpcam.app.files import plan_path_for, read_plan
from pnpcam.app.structures import StructureOptions, load_structures
from pnpcam.errors import InputError
from pnpcam.machine.profile import MachineProfile
from pnpcam.pipeline import Progress
from pnpcam.verify.simulate import Report, Worlds


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class VerifyRequest:
    """The program file ``program`` (its ``text`` already read) on machine ``profile``, against
    the worlds of the plan at ``plan_path`` (default: the program's NAME.plan.json) or, with
    ``source`` and ``dest``, of the structures rebuilt with ``structure`` (as the build had
    them).  InputError when only one of ``source``/``dest`` is given, or both and ``plan_path``."""

    program: Path
    text: str
    profile: MachineProfile
    plan_path: Path | None = None
    source: str | None = None
    dest: str | None = None
    structure: StructureOptions = field(default_factory=StructureOptions)
    machines_dirs: tuple[Path, ...] = ()
    dialects_dirs: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        if (self.source is None) != (self.dest is None):
            raise InputError("give both --source and --dest to rebuild the worlds, or neither")
        if self.source is not None and self.plan_path is not None:
            raise InputError("give either --plan or --source/--dest, not both")


@dataclass(frozen=True)
class VerifyResult:
    """The dry run's report (``ok``, ``violations``…), its time (s, this computer) and, when the
    worlds were rebuilt, the loading notes."""

    report: Report
    verify_s: float
    notes: tuple[str, ...] = ()


def verify(req: VerifyRequest, progress: Progress = _quiet) -> VerifyResult:
    """Dry-run ``req.program`` (``pnpcam verify``)."""
    from pnpcam.verify.simulate import verify_program

    prof = req.profile
    worlds: Worlds
    notes: tuple[str, ...] = ()
    if req.source is not None and req.dest is not None:
        loaded, worlds = load_structures(req.structure, req.source, req.dest, prof.stock, prof.part_mm, progress,
                                         req.machines_dirs, req.dialects_dirs)
        notes = loaded.notes
    else:
        worlds = read_plan(req.plan_path or plan_path_for(req.program), "give --plan, or --source and --dest", prof)
    t0 = time.perf_counter()
    rep = verify_program(req.text, prof, worlds)
    return VerifyResult(rep, time.perf_counter() - t0, notes)
