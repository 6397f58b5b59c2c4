"""``pnpcam verify`` (:func:`pnpcam.app.checking.verify`)."""

from __future__ import annotations

from pathlib import Path

import click

from pnpcam.app.checking import VerifyRequest, verify
from pnpcam.app.files import machine_for, read_program
from pnpcam.cli.common import (
    MAX_SHOWN,
    Reporter,
    StructureArgs,
    dialects_dir_option,
    errors_to_exit,
    hms,
    machines_dir_option,
    structure_options,
)
from pnpcam.errors import VerifyError


def program_machine(program: Path, machine: str | None) -> tuple[str, str]:
    """``program``'s text and the machine to read it with (:func:`pnpcam.app.files.machine_for`;
    its warning or note on stderr)."""
    text = read_program(program)
    name, note = machine_for(program, text, machine)
    if note is not None:
        click.echo(note, err=True)
    return text, name


@click.command("verify")
@click.argument("program", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("--machine", "-m", default=None,
              help="Machine profile name or .toml path (default: the one named in PROGRAM's first line).")
@click.option("--all-violations", is_flag=True, help=f"List every violation (default: the first {MAX_SHOWN}).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Plan JSON written by build (default: PROGRAM's NAME.plan.json).")
@click.option("--source", default=None, help="Rebuild the worlds from SOURCE and --dest instead of a plan file "
              "(give the same structure options as for build).")
@click.option("--dest", default=None, help="Destination structure, with --source.")
@machines_dir_option
@dialects_dir_option
@structure_options
def verify_cmd(program: Path, machine: str | None, all_violations: bool, plan_path: Path | None,
               source: str | None, dest: str | None,
               machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...],
               structure: StructureArgs) -> None:
    """Dry-run PROGRAM on the voxel world: exit 0 when safe, 8 with every violation otherwise."""
    from pnpcam.machine.profile import load_profile

    with errors_to_exit():
        text, name = program_machine(program, machine)
        prof = load_profile(name, machines_dirs, dialects_dirs)
        req = VerifyRequest(program, text, prof, plan_path, source, dest, structure.options, machines_dirs,
                            dialects_dirs)
        res = verify(req, Reporter(structure.quiet))
        for line in res.notes:
            click.echo(line, err=True)
        rep, dt = res.report, res.verify_s
        shown = rep.violations if all_violations else rep.violations[:MAX_SHOWN]
        for v in shown:
            click.echo(str(v))
        if len(shown) < len(rep.violations):
            click.echo(f"… and {len(rep.violations) - len(shown):,} more (--all-violations lists them)")
        click.echo(f"{program}: {rep.lines} lines in {dt:.2f} s ({rep.lines / max(dt, 1e-9):,.0f} lines/s); "
                   f"{rep.picks} picks, {rep.places} places, {rep.distance_mm / 1000:.2f} m, "
                   f"estimated {hms(rep.est_time_s)}")
        if not rep.ok:
            n_bad = len(rep.violations)
            raise VerifyError(f"{program}: {n_bad} violation{'' if n_bad == 1 else 's'} — do not run this program")
        click.echo("safe: every pick, place and motion checks out")
