"""``pnpcam plan`` and ``pnpcam compare`` (:mod:`pnpcam.app.planning`)."""

from __future__ import annotations

from pathlib import Path

import click

from pnpcam.app.planning import CompareRequest, PlanRequest, compare, plan
from pnpcam.app.structures import DEFAULT_MACHINE, structure_inputs
from pnpcam.cli.common import (
    Reporter,
    StructureArgs,
    dialects_dir_option,
    errors_to_exit,
    hms,
    machines_dir_option,
    max_seconds_option,
    seed_option,
    structure_options,
)
from pnpcam.cli.summary import summary_lines
from pnpcam.outputs import is_stdout, prepare, write_outputs
from pnpcam.plan.registry import OPTIMAL, STRATEGIES


@click.command("plan")
@click.argument("source")
@click.argument("dest")
@click.option("--strategy", "-s", type=click.Choice(STRATEGIES), default="los", show_default=True)
@seed_option
@click.option("--part-mm", type=float, default=None, help="Part size recorded in the plan (default: pitch).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the plan JSON here (- for standard output; the summary then goes to stderr).")
@click.option("--pairs/--no-pairs", default=False, help="Print every move.")
@max_seconds_option
@structure_options
def plan_cmd(source: str, dest: str, strategy: str, seed: int, part_mm: float | None,
             output: Path | None, pairs: bool, max_seconds: float | None, structure: StructureArgs) -> None:
    """Plan a pick-and-place sequence turning SOURCE into DEST (files or sample names)."""
    rep = Reporter(structure.quiet)
    with errors_to_exit():
        req = PlanRequest(source, dest, strategy, seed, part_mm, structure.options, max_seconds)
        inputs = structure_inputs(source, dest)
        outs = prepare([(output, "the plan", "-o/--output")] if output is not None else [], inputs)
        err = is_stdout(output)  # the plan on stdout: everything else on stderr
        res = plan(req, rep)
        p = res.plan
        for line in summary_lines(res.scene, p, res.loaded, res.sequence_s):
            click.echo(line, err=err)
        click.echo(f"planner time: sequence {res.sequence_s:.3f} s, lower bound {res.bound_s:.3f} s"
                   + (" (the sequence's own cost)" if strategy in OPTIMAL else " (column flow)"), err=err)
        if pairs:
            s = p.sequence
            for n, (a, b, st, c) in enumerate(zip(s.picks.tolist(), s.places.tolist(),
                                                  s.stages.tolist(), s.costs.tolist(), strict=True)):
                click.echo(f"  {n + 1:5d}  stage {st:4d}  {a} -> {b}  cost {c}", err=err)
        if outs:
            write_outputs([(outs[0], res.plan_text())], inputs)
            click.echo(f"wrote {outs[0].shown}", err=err)


@click.command("compare")
@click.argument("source")
@click.argument("dest")
@seed_option
@click.option("--strategies", default=",".join(STRATEGIES), show_default=True,
              help="Comma-separated strategies to run (GOS is O(n³): leave it out for large jobs).")
@click.option("--machine", "-m", default=DEFAULT_MACHINE, show_default=True,
              help="Machine profile for the estimated machine time (its part size and stock, as build).")
@click.option("--objective", type=click.Choice(["cost", "time"]), default="cost", show_default=True,
              help="Whose machine time: cost: each strategy's own sequence (the paper's comparison); "
                   "time: the sequence build --objective time keeps (build's default; about 1.5 s more a strategy).")
@machines_dir_option
@dialects_dir_option
@max_seconds_option
@structure_options
def compare_cmd(source: str, dest: str, seed: int, strategies: str, machine: str, objective: str,
                machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...], max_seconds: float | None,
                structure: StructureArgs) -> None:
    """Plan SOURCE -> DEST with every strategy and print cost, stages, compute time and the
    estimated machine time side by side."""
    rep = Reporter(structure.quiet)
    names = [x.strip() for x in strategies.split(",") if x.strip()]
    bad = [x for x in names if x not in STRATEGIES]
    if bad or not names:
        raise click.BadParameter(f"{', '.join(bad) or 'none given'}: choose from {', '.join(STRATEGIES)}",
                                 param_hint="--strategies")
    with errors_to_exit():
        c = compare(CompareRequest(source, dest, tuple(names), seed, machine, objective, structure.options,
                                   max_seconds, machines_dirs, dialects_dirs), rep)
        click.echo(f"{source} -> {dest}: {c.n_pairs} pairs, lower bound {c.bound}")
        click.echo(f"{'strategy':8s} {'cost':>9s} {'over bound':>10s} {'stages':>7s} {'feasible':>8s} "
                   f"{'compute s':>9s}  {'machine time (est.)':>19s} {'bound':>19s} {'ratio':>6s}")
        for row in c.rows():
            if row.skipped is not None:
                click.echo(f"{row.strategy:8s} {'—':>9s}  skipped: {row.skipped}")
                continue
            est = row.machine_s
            click.echo(f"{row.strategy:8s} {row.cost:9d} {row.over_pct:9.2f}% {row.stages:7d} "
                       f"{'yes' if row.feasible else 'NO':>8s} {row.compute_s:9.3f}  "
                       f"{hms(est[0]) if isinstance(est, tuple) else est:>19s}"
                       + (f" {hms(est[1]):>19s} {est[0] / max(est[1], 1e-9):6.2f}" if isinstance(est, tuple) else ""))
        whose = ("the sequence build --objective time keeps" if objective == "time"
                 else "the strategy's own sequence (build's default --objective time is never slower)")
        click.echo(f"compute s: time to sequence on this computer; machine time: estimate on "
                   f"{c.profile.name} (firmware junction model) of {whose}, homing excluded; bound: its lower bound")
        if not structure.options.no_align:
            st, h = c.turn()
            if h is None:
                click.echo(f"--rotate: no quarter turn of the destination is faster with {st.upper()} (Eq. 1 bounds "
                           "and straight travels)")
            else:
                click.echo(f"--rotate: {90 * h.turn}° saves {hms(h.saving_s)} with {st.upper()} (straight-travel "
                           f"estimates, the paper's alignment against the best turned one; Eq. 1 bound {h.bound} "
                           f"against {c.bound})")
        for line in c.loaded.notes:  # after the table, which scripts read by its rows
            click.echo(line)
