"""``build``: two structures to a verified G-code program for a machine, with its plan and,
on request, its report page (:func:`build`).  Prints and writes nothing: the result carries the
texts to write and what a summary needs."""

from __future__ import annotations

import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pnpcam.app.files import dump_json, inputs_doc, plan_doc
from pnpcam.app.structures import (
    DEFAULT_MACHINE,
    StructureOptions,
    fits_size,
    load_structures,
    max_plan_bytes,
    scene_options,
)
from pnpcam.errors import InputError, JobTooLarge, ToolpathError, UnsafeProgram
from pnpcam.machine.profile import MachineProfile
from pnpcam.pipeline import Loaded, Progress, check_plan_size
from pnpcam.plan.model import Budget
from pnpcam.plan.planner import Plan
from pnpcam.plan.scene import Scene

if TYPE_CHECKING:
    from pnpcam.job import Job
    from pnpcam.order.jobchoice import JobChoice
    from pnpcam.verify.simulate import Report


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class BuildRequest:
    """What a build takes.

    Attributes:
        source, dest: the two structures: mesh or voxel files, or bundled sample names.
        machine: machine profile name or .toml path.
        profile: ``machine`` already loaded (else it is loaded from ``machines_dirs`` and
            ``dialects_dirs``, then the bundled profiles).
        structure: how the structures are read, scaled and placed.
        strategy: build this strategy only (None: LOS and OPT, the fastest kept; with
            ``objective="cost"``: LOS).
        align: ``"time"`` (of the best-overlap shifts, the one the machine runs fastest) or
            ``"overlap"`` (the paper's choice).
        rotate: let the destination turn by quarter turns about Z when that is faster.
        seed: rss's random seed.
        objective: ``"time"`` (the fastest of the candidate sequences) or ``"cost"`` (Eq. 1).
        verify: dry-run the program (an :class:`~pnpcam.errors.UnsafeProgram` if it fails).
        report_title: also make the report page, headed by this title (None: no report).
        plan_json: also make the plan JSON text.
    """

    source: str
    dest: str
    machine: str = DEFAULT_MACHINE
    profile: MachineProfile | None = None
    structure: StructureOptions = field(default_factory=StructureOptions)
    strategy: str | None = None
    align: str = "time"
    rotate: bool = False
    seed: int = 0
    objective: str = "time"
    verify: bool = True
    report_title: str | None = None
    plan_json: bool = True
    machines_dirs: tuple[Path, ...] = ()
    dialects_dirs: tuple[Path, ...] = ()


@dataclass(frozen=True)
class BuildResult:
    """What a build yields.

    Attributes:
        profile: the machine profile built for.
        loaded: the two grids and what loading did (``notes``, ``inputs``).
        scene: the kept placement's scene.
        plan: the kept plan.
        choice: how placement, orientation and strategy were chosen (``choice.why``,
            ``strategy_line()``, ``turn_line()``, ``choice.choice``: the objective's candidates).
        job: toolpath, timing, machine-time bound and program.
        report: the dry run's report (None when not verified).
        plan_text: the plan JSON (None when not asked for).
        report_html: the report page (None when not asked for).
        compute_s: seconds from the loaded scene to the chosen plan (this computer).
    """

    profile: MachineProfile
    loaded: Loaded
    scene: Scene
    plan: Plan
    choice: JobChoice
    job: Job
    report: Report | None
    plan_text: str | None
    report_html: str | None
    compute_s: float

    @property
    def program_text(self) -> str:
        """The G-code program."""
        return self.job.program.text


def choose(req: BuildRequest, loaded: Loaded, scene: Scene, prof: MachineProfile,
           progress: Progress = _quiet) -> JobChoice:
    """``build``'s job: placement, orientation and strategy (:func:`pnpcam.order.jobchoice.choose_job`);
    the strategies whose dense matrices are over the limit are left out of the default pair."""
    from pnpcam.order.jobchoice import choose_job
    from pnpcam.toolpath.generate import check_grid_fits

    structure = req.structure
    if req.strategy is not None:
        check_plan_size(scene, req.strategy, max_plan_bytes(structure))
        names: tuple[str, ...] = (req.strategy,)
    elif req.objective == "cost":
        check_plan_size(scene, "los", max_plan_bytes(structure))
        names = ("los",)
    else:
        names = tuple(s for s in ("los", "opt") if fits_size(scene, s, structure))

    def fits(sc: Scene) -> bool:
        try:
            check_grid_fits(prof, sc.shape, sc.pitch_mm)
        except ToolpathError:
            return False
        return True

    if req.rotate and structure.no_align:
        raise InputError("--rotate turns the destination to a better placement; --no-align keeps the given "
                         "positions: give one of them")
    progress("choosing the job: placement, " + ("orientation, " if req.rotate else "") + "strategy ("
             + ", ".join(names) + ")")
    return choose_job(loaded.source, loaded.destination, scene_options(structure, prof.stock, prof.part_mm), prof,
                      names, req.objective == "time", req.rotate, req.seed,
                      Budget(None, lambda what, done, total: progress(f"{what}: {done:,} of {total:,}")),
                      req.align == "time", fits)


def build(req: BuildRequest, progress: Progress = _quiet) -> BuildResult:
    """Plan ``req.source`` -> ``req.dest`` and make a verified G-code program for the machine
    (``pnpcam build``): load and place the structures, check the job fits the machine, choose
    placement and strategy, toolpaths, timing, post-processing, the dry run; the plan JSON and
    the report page when asked for.  ``progress`` gets a line at each step.  Raises PnpcamError
    subclasses: :class:`~pnpcam.errors.JobTooLarge` (with the loading notes) when the job does
    not fit the machine, :class:`~pnpcam.errors.UnsafeProgram` (with the violations) when the
    program fails the dry run."""
    from pnpcam.job import build_job
    from pnpcam.machine.profile import load_profile
    from pnpcam.toolpath.generate import check_grid_fits
    from pnpcam.verify.simulate import verify_program

    prof = req.profile or load_profile(req.machine, req.machines_dirs, req.dialects_dirs)
    # no early planner trial here: a job that fits the machine is small, and the envelope
    # error (checked first) is the one that tells the user what to change
    loaded, scene = load_structures(req.structure, req.source, req.dest, prof.stock, prof.part_mm, progress,
                                    req.machines_dirs, req.dialects_dirs)
    t_start = time.perf_counter()
    try:
        check_grid_fits(prof, scene.shape, scene.pitch_mm)
    except ToolpathError as exc:
        if req.structure.fit is not None:
            raise JobTooLarge(str(exc), loaded.notes) from exc
        raise JobTooLarge(f"{exc}; or let pnpcam scale the meshes to the machine: --fit {shlex.quote(req.machine)}",
                          loaded.notes) from exc
    jc = choose(req, loaded, scene, prof, progress)
    scene, p, choice = jc.scene, jc.plan, jc.choice
    dt = time.perf_counter() - t_start
    progress("toolpaths, timing and post-processing")
    job = build_job(p, prof, (f"job {scene.names[0]} -> {scene.names[1]}, strategy {p.strategy}",
                              f"placement {jc.why}"),
                    choice.toolpath if choice is not None else None, choice.timing if choice is not None else None,
                    choice.time_bound if choice is not None else None)
    report = None
    if req.verify:
        progress("verifying the program (dry run)")
        report = verify_program(job.program.text, prof, p, trace=req.report_title is not None)
        if not report.ok:
            raise UnsafeProgram(f"the generated program failed verification ({len(report.violations)} violations); "
                                f"nothing was written. This is a pnpcam bug: please report it",
                                tuple(report.violations))
    plan_text = dump_json(plan_doc(p, loaded, jc.to_dict())) if req.plan_json else None
    html = None
    if req.report_title is not None:
        from pnpcam.app.reporting import report_text

        progress("writing the report")
        html = report_text(req.report_title, p, job.toolpath, job.timing, prof, report, job.program.text,
                           tuple(inputs_doc(loaded)), job.time_bound.total_s, jc.why)
    return BuildResult(prof, loaded, scene, p, jc, job, report, plan_text, html, dt)
