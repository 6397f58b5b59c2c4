"""``report``: a built job as one self-contained HTML page (:func:`report_text`, and
:func:`report` for a program file with its plan).  Prints and writes nothing."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pnpcam.app.files import plan_inputs, plan_path_for, plan_placement, read_plan
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import Timing
from pnpcam.toolpath.ops import Toolpath
from pnpcam.verify.simulate import Report


def report_text(title: str, p: Plan, tp: Toolpath, tm: Timing, prof: MachineProfile, rep: Report | None,
                program: str | None = None, inputs: tuple[dict[str, Any], ...] = (),
                time_bound_s: float | None = None, placement: str | None = None) -> str:
    """The report page of a built job: with the ``program`` text, the 3-D view draws what the
    file commands and each move knows its G-code lines; ``inputs``: the plan JSON's records of
    the files it was made from (for the setup sheet); ``time_bound_s``: the plan's machine-time
    lower bound when the caller has it (``build`` does), else it is computed here;
    ``placement``: where the destination sits and why (the plan JSON's ``job_choice.why``)."""
    from pnpcam.errors import RenderError
    from pnpcam.report.model import summary, viewer_data
    from pnpcam.report.page import report_html
    from pnpcam.report.setup import setup_sheet
    from pnpcam.timing.bound import machine_time_lower_bound

    png: bytes | None = None
    note = ""
    try:
        from pnpcam.render.stages import sheet

        buf = io.BytesIO()
        sheet(p, 12, 6.0).save(buf, format="PNG")
        png = buf.getvalue()
    except RenderError as exc:
        note = f"stage sheet left out: {exc}"
    bound = time_bound_s
    if bound is None and p.sequence.feasible:
        bound = machine_time_lower_bound(p, prof).total_s
    return report_html(summary(title, p, prof, tm, rep, bound), viewer_data(p, tp, tm, prof, program, rep), png, note,
                       setup_sheet(p, prof, inputs, placement))


@dataclass(frozen=True)
class ReportRequest:
    """A report of the program file ``program`` (its ``text`` already read) on machine
    ``profile``, from the plan at ``plan_path`` (default: the program's NAME.plan.json);
    ``verify``: with the dry run's verdict."""

    program: Path
    text: str
    profile: MachineProfile
    plan_path: Path | None = None
    verify: bool = True

    @property
    def plan_file(self) -> Path:
        return self.plan_path or plan_path_for(self.program)


@dataclass(frozen=True)
class ReportResult:
    """The page, the plan it shows and the dry run's report (None when not verified)."""

    html: str
    plan: Plan
    report: Report | None


def report(req: ReportRequest) -> ReportResult:
    """The report page of ``req.program`` (``pnpcam report``): the plan's toolpath and timing on
    the machine (the path build emitted, which the dry run checks the program against)."""
    from pnpcam.job import start_position
    from pnpcam.timing.ruckig_timing import time_toolpath
    from pnpcam.toolpath.generate import toolpath
    from pnpcam.verify.simulate import verify_program

    prof = req.profile
    pp = req.plan_file
    p = read_plan(pp, "give --plan")
    tp = toolpath(p, prof)
    tm = time_toolpath(tp, prof, start_position(prof))
    rep = verify_program(req.text, prof, p, trace=True) if req.verify else None
    html = report_text(req.program.name, p, tp, tm, prof, rep, req.text, plan_inputs(pp), placement=plan_placement(pp))
    return ReportResult(html, p, rep)
