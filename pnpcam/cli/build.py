"""``pnpcam build`` (:func:`pnpcam.app.building.build`): its options, its outputs and what it
prints."""

from __future__ import annotations

from pathlib import Path

import click

from pnpcam.app.building import BuildRequest, build
from pnpcam.app.files import plan_path_for
from pnpcam.app.structures import DEFAULT_MACHINE, profile_inputs, structure_inputs
from pnpcam.cli.common import (
    Reporter,
    StructureArgs,
    dialects_dir_option,
    errors_to_exit,
    hms,
    machines_dir_option,
    say_violations,
    seed_option,
    structure_options,
)
from pnpcam.cli.summary import summary_lines
from pnpcam.errors import JobTooLarge, UnsafeProgram
from pnpcam.outputs import Target, prepare, write_outputs
from pnpcam.plan.registry import STRATEGIES


def build_targets(output: Path, plan_out: Path | None, report_path: Path | None,
                  inputs: list[tuple[str, Path]]) -> dict[str, Target]:
    """build's outputs by role (``program``, ``plan``, ``report``), checked before the work:
    the plan goes to --plan-out, else beside a program written to a file; beside standard
    output, a device or a FIFO nothing is written (no ``plan`` entry then)."""
    program = prepare([(output, "the program", "-o/--output")])[0]
    specs: list[tuple[str, Path, str, str]] = [("program", output, "the program", "-o/--output")]
    if plan_out is not None:
        specs.append(("plan", plan_out, "the plan", "--plan-out"))
    elif program.renamed:
        specs.append(("plan", plan_path_for(output), "the plan", "-o/--output (NAME.plan.json beside the program)"))
    if report_path is not None:
        specs.append(("report", report_path, "the report", "--report"))
    targets = prepare([(given, what, option) for _, given, what, option in specs], inputs)
    return {role: t for (role, *_), t in zip(specs, targets, strict=True)}


@click.command("build")
@click.argument("source")
@click.argument("dest")
@click.option("--machine", "-m", default=DEFAULT_MACHINE, show_default=True, help="Machine profile name or .toml path.")
@click.option("--strategy", "-s", type=click.Choice(STRATEGIES), default=None,
              help="Build this strategy only (default: LOS and OPT, the fastest program kept; with "
                   "--objective cost: los).")
@click.option("--align", "align_mode", type=click.Choice(["time", "overlap"]), default="time", show_default=True,
              help="time: of the best-overlap shifts, the one the machine runs fastest (scored by the Eq. 1 "
                   "bound first); overlap: the paper's choice (maximum overlap, ties broken by centring).")
@click.option("--rotate", is_flag=True,
              help="Let the destination turn by 90°, 180° or 270° about Z when that is faster (default: the "
                   "file's orientation; build says how much a turn would save).")
@seed_option
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=Path("job.gcode"),
              show_default=True, help="G-code file to write (the plan goes beside it as NAME.plan.json); - for "
                                      "standard output (the summary then goes to stderr).")
@click.option("--plan-out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the plan here instead of beside the program (needed to keep it when -o is -, a "
                   "device or a FIFO: nothing is written beside those).")
@click.option("--no-verify", is_flag=True, help="Skip the dry-run verification of the written program.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the job's HTML report here (as `pnpcam report`; - for standard output).")
@click.option("--objective", type=click.Choice(["time", "cost"]), default="time", show_default=True,
              help="time: of the strategy's sequence and its stage-wise re-pairing by time, keep the one the "
                   "machine runs fastest; cost: the strategy's sequence as it is (the paper's Eq. 1).")
@machines_dir_option
@dialects_dir_option
@structure_options
def build_cmd(source: str, dest: str, machine: str, strategy: str | None, align_mode: str, rotate: bool,
              seed: int, output: Path, plan_out: Path | None,
              no_verify: bool, report_path: Path | None, objective: str, machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...],
              structure: StructureArgs) -> None:
    """Plan SOURCE -> DEST and write a verified G-code program for a machine."""
    from pnpcam.machine.profile import load_profile

    rep = Reporter(structure.quiet)
    with errors_to_exit():
        prof = load_profile(machine, machines_dirs, dialects_dirs)
        inputs = [*structure_inputs(source, dest), *profile_inputs(prof)]
        outs = build_targets(output, plan_out, report_path, inputs)
        err = any(t.kind == "stdout" for t in outs.values())  # an output on stdout: messages on stderr
        if "plan" not in outs:
            click.echo(f"note: no plan file: {outs['program'].shown} is not a regular file and pnpcam writes "
                       "nothing beside it; give --plan-out PATH to keep the plan (verify, preview, report and "
                       "stream read it)", err=True)
        title = None if "report" not in outs else ("job.gcode" if outs["program"].kind == "stdout" else output.name)
        req = BuildRequest(source, dest, machine, prof, structure.options, strategy, align_mode, rotate, seed,
                           objective, not no_verify, title, "plan" in outs, machines_dirs, dialects_dirs)
        try:
            res = build(req, rep)
        except JobTooLarge as exc:
            for line in exc.notes:  # the scale lines say why the job is this big
                click.echo(line, err=True)
            raise
        except UnsafeProgram as exc:
            say_violations(exc.violations, "  ", err=True)
            raise
        items: list[tuple[Target, str]] = [(outs["program"], res.program_text)]
        if res.plan_text is not None:
            items.append((outs["plan"], res.plan_text))
        if res.report_html is not None:
            items.append((outs["report"], res.report_html))
        write_outputs(items, inputs)  # all of them or none
        p, jc, choice, job = res.plan, res.choice, res.choice.choice, res.job
        for line in summary_lines(res.scene, p, res.loaded, res.compute_s, jc.why):
            click.echo(line, err=err)
        for said in (jc.strategy_line(), jc.turn_line()):
            if said is not None:
                click.echo(said, err=err)
        if choice is not None:
            click.echo(f"objective time: kept the {choice.kept} (" +
                       ", ".join(f"{name} {hms(t)}" for name, t in choice.times_s) +
                       f"); Eq. 1 cost {p.cost}, the strategy's own {choice.strategy_cost}", err=err)
        click.echo(f"machine {prof.name} ({prof.dialect.firmware}): {job.program.n_lines} G-code lines, "
                   f"estimated machine time {hms(job.timing.total_s)} (lower bound {hms(job.time_bound.total_s)}, "
                   f"estimate {job.timing.total_s / max(job.time_bound.total_s, 1e-9):.2f}× the bound)", err=err)
        if res.report is not None:
            click.echo(f"verified: {res.report.picks} picks, {res.report.places} places, "
                       f"{res.report.distance_mm / 1000:.1f} m travel", err=err)
        if prof.sense is not None:
            click.echo(prof.sense_text(), err=err)
        click.echo("wrote " + " and ".join(t.shown for t, _ in items), err=err)
