"""``pnpcam report``: the job as one self-contained HTML page (registered on :data:`pnpcam.cli.main`).

Also the helper ``build --report`` calls.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import click

from pnpcam.cli import dialects_dir_option, errors_to_exit, machines_dir_option, main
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


@main.command("report")
@click.argument("program", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="HTML file to write (default: PROGRAM with .html; - for standard output).")
@click.option("--machine", "-m", default=None,
              help="Machine profile name or .toml path (default: the one named in PROGRAM's first line).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Plan JSON written by build (default: PROGRAM's NAME.plan.json).")
@click.option("--no-verify", is_flag=True, help="Leave out the dry-run verdict (faster on huge jobs).")
@machines_dir_option
@dialects_dir_option
def report_cmd(program: Path, output: Path | None, machine: str | None, plan_path: Path | None, no_verify: bool,
               machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...]) -> None:
    """Write a self-contained HTML report of PROGRAM (a built job with its NAME.plan.json): summary,
    3-D view with a slider over the moves, stage sheet. Opens offline in any browser."""
    from pnpcam.cli_commands import (
        machine_for,
        plan_inputs,
        plan_path_for,
        plan_placement,
        profile_inputs,
        read_plan,
        read_program,
    )
    from pnpcam.job import start_position
    from pnpcam.machine.profile import load_profile
    from pnpcam.outputs import prepare, write_outputs
    from pnpcam.timing.ruckig_timing import time_toolpath
    from pnpcam.toolpath.generate import toolpath
    from pnpcam.verify.simulate import verify_program

    with errors_to_exit():
        text = read_program(program)
        prof = load_profile(machine_for(program, text, machine), machines_dirs, dialects_dirs)
        pp = plan_path or plan_path_for(program)
        inputs = [("the program", program), ("the plan", pp), *profile_inputs(prof)]
        out = prepare([(output or program.with_suffix(".html"), "the report", "-o/--output")], inputs)[0]
        p = read_plan(pp, "give --plan")
        # the path shown is the plan's toolpath on this machine: the one build emitted, and the one
        # the dry run below checks the program against
        tp = toolpath(p, prof)
        tm = time_toolpath(tp, prof, start_position(prof))
        rep = None if no_verify else verify_program(text, prof, p, trace=True)
        pj = plan_path or plan_path_for(program)
        write_outputs([(out, report_text(program.name, p, tp, tm, prof, rep, text, plan_inputs(pj),
                                         placement=plan_placement(pj)))], inputs)
        verdict = "" if rep is None else ("; verified safe" if rep.ok else f"; {len(rep.violations)} VIOLATIONS")
        click.echo(f"wrote {out.shown} ({p.n_moves} moves{verdict})", err=out.kind == "stdout")
