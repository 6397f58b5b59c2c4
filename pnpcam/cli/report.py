"""``pnpcam report``: the job as one self-contained HTML page (:func:`pnpcam.app.reporting.report`)."""

from __future__ import annotations

from pathlib import Path

import click

from pnpcam.app.files import plan_path_for
from pnpcam.app.reporting import ReportRequest, report
from pnpcam.app.structures import profile_inputs
from pnpcam.cli.common import dialects_dir_option, errors_to_exit, machines_dir_option
from pnpcam.cli.verify import program_machine


@click.command("report")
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
    from pnpcam.machine.profile import load_profile
    from pnpcam.outputs import prepare, write_outputs

    with errors_to_exit():
        text, name = program_machine(program, machine)
        prof = load_profile(name, machines_dirs, dialects_dirs)
        pp = plan_path or plan_path_for(program)
        inputs = [("the program", program), ("the plan", pp), *profile_inputs(prof)]
        out = prepare([(output or program.with_suffix(".html"), "the report", "-o/--output")], inputs)[0]
        res = report(ReportRequest(program, text, prof, plan_path, not no_verify))
        write_outputs([(out, res.html)], inputs)
        rep = res.report
        verdict = "" if rep is None else ("; verified safe" if rep.ok else f"; {len(rep.violations)} VIOLATIONS")
        click.echo(f"wrote {out.shown} ({res.plan.n_moves} moves{verdict})", err=out.kind == "stdout")
