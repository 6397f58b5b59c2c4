"""Subcommands of ``pnpcam`` (registered on :data:`pnpcam.cli.main`; ``report`` is in
:mod:`pnpcam.cli_report`, ``stream`` in :mod:`pnpcam.cli_stream`)."""

from __future__ import annotations

import json
import shlex
import time
from pathlib import Path
from typing import Any

import click

from pnpcam.cli import (
    Reporter,
    StructureArgs,
    dialects_dir_option,
    errors_to_exit,
    machines_dir_option,
    main,
    seed_option,
    structure_options,
)
from pnpcam.errors import (
    InputError,
    PlanError,
    PnpcamError,
    ToolpathError,
    VerifyError,
)
from pnpcam.outputs import Target, is_stdout, prepare, write_outputs
from pnpcam.pipeline import Loaded, LoadOptions, check_plan_size, fit_scene, load_scene, read_pair
from pnpcam.plan.flow import column_flow
from pnpcam.plan.memory import limit_bytes
from pnpcam.plan.model import Budget
from pnpcam.plan.planner import (
    Plan,
    assemble,
    bound_for,
    columns,
    lower_bound,
    plan_to_dict,
    sequence,
)
from pnpcam.plan.registry import OPTIMAL, STRATEGIES
from pnpcam.plan.scene import Scene, SceneOptions
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

#: profile used when neither --machine nor a program header names one
DEFAULT_MACHINE = "grbl-gantry"
#: violations ``verify`` prints unless --all-violations
MAX_SHOWN = 50


def build_load_options(structure: StructureArgs, part_mm: float) -> LoadOptions:
    """The loading options of a command line; ``part_mm`` is the size of one built part."""
    from pnpcam.pipeline import UNITS_MM

    scale = UNITS_MM[structure.units or "mm"] * (1.0 if structure.scale is None else structure.scale)
    return LoadOptions(
        pitch_mm=structure.pitch_mm,
        voxels=structure.voxels,
        voxels_each=structure.voxels_each,
        scale=scale,
        fill_overhangs=structure.fill_overhangs,
        max_cells=MAX_CELLS_DEFAULT if structure.max_cells is None else structure.max_cells,
        part_mm=part_mm,
    )


def load_scene_from_args(structure: StructureArgs, source: str, dest: str, base_stock: StockSpec,
                         part_mm: float, rep: Reporter, machines_dirs: tuple[Path, ...] = (),
                         dialects_dirs: tuple[Path, ...] = (), strategy: str | None = None) -> tuple[Loaded, Scene]:
    """The one way every command turns its SOURCE, DEST and structure options into a scene:
    read, repair, scale (``--units``, ``--scale``, ``--voxels``, ``--fit``), guard sizes,
    rasterize, align.  Raises PnpcamError subclasses; the notes say what was done."""
    lo = build_load_options(structure, part_mm)
    sopts = scene_options(structure, base_stock, part_mm)
    if structure.fit is None:
        return load_scene(source, dest, lo, sopts, rep, strategy, max_plan_bytes(structure))
    from pnpcam.machine.profile import load_profile
    from pnpcam.toolpath.generate import check_grid_fits

    target = load_profile(structure.fit, machines_dirs, dialects_dirs)
    if abs(target.part_mm - part_mm) > 1e-9:
        raise InputError(f"--fit {structure.fit}: that machine handles {target.part_mm:g} mm parts, this job "
                         f"{part_mm:g} mm (give --part-mm {target.part_mm:g}, or build for that machine)")
    fit_opts = LoadOptions(scale=lo.scale, fill_overhangs=lo.fill_overhangs, max_cells=lo.max_cells,
                           part_mm=part_mm)
    if lo.pitch_mm is not None or lo.voxels is not None:
        raise InputError(f"--fit {structure.fit} chooses the pitch: leave out --pitch and --voxels")

    def fits(scene: Scene) -> str | None:
        try:
            check_grid_fits(target, scene.shape, scene.pitch_mm)
        except ToolpathError as exc:
            return str(exc)
        return None

    (x0, x1), (y0, y1), (_z0, z1) = target.envelope_mm
    o = target.grid_origin_mm
    p = target.part_mm
    z_room = min(target.clearance_mm - target.tool_offset_mm[2], z1) - o[2]
    cap = (int((x1 - max(o[0], x0)) // p), int((y1 - max(o[1], y0)) // p), int(z_room // p) - 1)
    rp = read_pair(source, dest, fit_opts, rep)
    return fit_scene(rp, fit_opts, sopts, cap, fits, target.name, rep)


def scene_options(structure: StructureArgs, base_stock: StockSpec, part_mm: float) -> SceneOptions:
    """The alignment/stock options of a command line."""
    return SceneOptions(align=not structure.no_align,
                        stock=build_stock(base_stock, structure.stock_side, structure.stock_gap,
                                          structure.stock_row, structure.stock_layers),
                        z_max=structure.z_max, pitch_mm=part_mm)


def inputs_doc(loaded: Loaded) -> list[dict[str, Any]]:
    """The plan JSON's ``inputs``: what was read and how it was scaled and repaired."""
    return [r.to_dict() for r in loaded.inputs]


def build_stock(base: StockSpec, side: str | None, gap: int | None, row: int | None,
                layers: int | None) -> StockSpec:
    return StockSpec(
        side=side or base.side,
        gap_cells=base.gap_cells if gap is None else gap,
        offset_cells=base.offset_cells,
        row_cells=base.row_cells if row is None else row,
        layers=base.layers if layers is None else layers,
    )


def plan_budget(rep: Reporter, max_seconds: float | None) -> Budget:
    """Progress on stderr every few seconds of planning, and the --max-seconds limit."""
    return Budget(max_seconds, lambda what, done, total: rep(f"{what}: {done:,} of {total:,}"))


max_seconds_option = click.option(
    "--max-seconds", type=click.FloatRange(min=0, min_open=True), default=None,
    help="Stop planning with an error after this many seconds (default: no limit).")


def summary_lines(scene: Scene, p: Plan, loaded: Loaded, compute_s: float, why: str | None = None) -> list[str]:
    al = scene.alignment
    lines = [f"source {scene.names[0]}: {loaded.source.count} parts {loaded.source.shape}; "
             f"destination {scene.names[1]}: {loaded.destination.count} parts {loaded.destination.shape}"]
    lines += list(loaded.notes)
    if why is not None:
        lines.append(f"alignment: {why}")
    elif al is not None:
        lines.append(f"alignment: shift {list(al.shift)} cells, overlap {al.overlap} parts"
                     + (f" ({al.ties} equally good shifts, tie broken by centring)" if al.ties > 1 else ""))
    else:
        lines.append("alignment: kept given positions (--no-align)")
    lines.append(f"movers {scene.n_movers}, voids {scene.n_voids}, overlapped {scene.n_overlap}; "
                 f"stock {len(scene.stock_initial)} parts supplied, {len(scene.stock_final)} parts received")
    bound = "lower bound unknown" if p.lower_bound is None else (
        f"lower bound {p.lower_bound}, +{(p.cost / p.lower_bound - 1) * 100 if p.lower_bound else 0.0:.2f} %")
    lines.append(f"strategy {p.strategy}: {p.n_moves} pairs (moves) in {p.n_stages} stages, cost {p.cost} "
                 f"({bound}), z_max {p.z_max}, "
                 f"compute {compute_s * 1000:.1f} ms")
    if not p.sequence.feasible:
        lines.append("warning: the GOS assignment has no feasible order (deadlock under top access); "
                     "it is a lower bound only — use opt (the same cost, always feasible) or los")
    return lines


@main.command("plan")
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
        if part_mm is not None and not (part_mm > 0 and part_mm < float("inf")):
            raise InputError(f"--part-mm must be a positive number of mm, got {part_mm}")
        inputs = structure_inputs(source, dest)
        outs = prepare([(output, "the plan", "-o/--output")] if output is not None else [], inputs)
        err = is_stdout(output)  # the plan on stdout: everything else on stderr
        part = part_mm if part_mm is not None else (structure.pitch_mm or 10.0)
        loaded, scene = load_scene_from_args(structure, source, dest, StockSpec(), part, rep, strategy=strategy)
        check_plan_size(scene, strategy, max_plan_bytes(structure))
        rep(f"sequencing with {strategy}")
        t0 = time.perf_counter()
        seq = sequence(scene, strategy, seed, plan_budget(rep, max_seconds))
        dt = time.perf_counter() - t0
        rep("computing the GOS lower bound")
        t0 = time.perf_counter()
        bound = bound_for(scene, strategy, seq)
        dt_bound = time.perf_counter() - t0
        p = assemble(scene, strategy, seed, seq, bound)
        for line in summary_lines(scene, p, loaded, dt):
            click.echo(line, err=err)
        click.echo(f"planner time: sequence {dt:.3f} s, lower bound {dt_bound:.3f} s"
                   + (" (the sequence's own cost)" if strategy in OPTIMAL else " (column flow)"), err=err)
        if pairs:
            s = p.sequence
            for n, (a, b, st, c) in enumerate(zip(s.picks.tolist(), s.places.tolist(),
                                                  s.stages.tolist(), s.costs.tolist(), strict=True)):
                click.echo(f"  {n + 1:5d}  stage {st:4d}  {a} -> {b}  cost {c}", err=err)
        if outs:
            write_outputs([(outs[0], dump_json(plan_doc(p, loaded)))], inputs)
            click.echo(f"wrote {outs[0].shown}", err=err)


def structure_inputs(source: str, dest: str) -> list[tuple[str, Path]]:
    """The files a command reads for SOURCE and DEST (meshes, voxel files, bundled samples),
    which no output of it may overwrite."""
    from pnpcam.resources import resolve_structure

    return [("the source", resolve_structure(source)), ("the destination", resolve_structure(dest))]


def profile_inputs(prof: Any) -> list[tuple[str, Path]]:
    """The machine profile's and its dialect's files (also inputs no output may overwrite)."""
    return [("the machine profile", Path(prof.source)), ("the dialect", Path(prof.dialect.path))]


def max_plan_bytes(structure: StructureArgs) -> int:
    """The planner's memory limit, bytes: --max-cells × ``PLAN_BYTES_PER_CELL`` (1 GB by default)."""
    return limit_bytes(MAX_CELLS_DEFAULT if structure.max_cells is None else structure.max_cells)


def plan_doc(p: Plan, loaded: Loaded, job_choice: dict[str, Any] | None = None) -> dict[str, Any]:
    """The plan JSON with its ``inputs`` record (files, scale, pitch, repairs) and, from
    ``build``, its ``job_choice`` (placement, strategy and why: :mod:`pnpcam.order.jobchoice`)."""
    doc = plan_to_dict(p)
    doc["inputs"] = inputs_doc(loaded)
    if job_choice is not None:
        doc["job_choice"] = job_choice
    return doc


@main.command("compare")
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
    from pnpcam.machine.profile import load_profile
    from pnpcam.plan.strategies import GOS_MAX_PAIRS
    from pnpcam.report.model import machine_time_s

    rep = Reporter(structure.quiet)
    names = [x.strip() for x in strategies.split(",") if x.strip()]
    bad = [x for x in names if x not in STRATEGIES]
    if bad or not names:
        raise click.BadParameter(f"{', '.join(bad) or 'none given'}: choose from {', '.join(STRATEGIES)}",
                                 param_hint="--strategies")
    with errors_to_exit():
        prof = load_profile(machine, machines_dirs, dialects_dirs)
        loaded, scene = load_scene_from_args(structure, source, dest, prof.stock, structure.pitch_mm or prof.part_mm,
                                             rep)
        rep("computing the GOS lower bound (column flow)")
        budget = plan_budget(rep, max_seconds)  # one limit for the whole comparison
        t0 = time.perf_counter()
        flow = column_flow(columns(scene))  # solved once: the bound and OPT share it
        bound = lower_bound(scene, flow)
        n_pairs = scene.n_movers + len(scene.stock_initial)
        click.echo(f"{source} -> {dest}: {n_pairs} pairs, lower bound {bound}")
        click.echo(f"{'strategy':8s} {'cost':>9s} {'over bound':>10s} {'stages':>7s} {'feasible':>8s} "
                   f"{'compute s':>9s}  {'machine time (est.)':>19s} {'bound':>19s} {'ratio':>6s}")
        for name in names:
            if name == "gos" and n_pairs > GOS_MAX_PAIRS:
                click.echo(f"{name:8s} {'—':>9s}  skipped: {n_pairs:,} pairs exceed GOS's dense limit of {GOS_MAX_PAIRS:,}")
                continue
            try:
                check_plan_size(scene, name, max_plan_bytes(structure))
            except PlanError as exc:
                click.echo(f"{name:8s} {'—':>9s}  skipped: {exc}")
                continue
            rep(f"sequencing with {name}")
            t0 = time.perf_counter()
            seq = sequence(scene, name, seed, budget, flow)
            dt = time.perf_counter() - t0
            over = 100.0 * (seq.cost / bound - 1) if bound else 0.0
            est = machine_time_s(assemble(scene, name, seed, seq, bound), prof, objective)
            click.echo(f"{name:8s} {seq.cost:9d} {over:9.2f}% {int(seq.stages.max(initial=0)):7d} "
                       f"{'yes' if seq.feasible else 'NO':>8s} {dt:9.3f}  "
                       f"{_hms(est[0]) if isinstance(est, tuple) else est:>19s}"
                       + (f" {_hms(est[1]):>19s} {est[0] / max(est[1], 1e-9):6.2f}" if isinstance(est, tuple) else ""))
        whose = ("the sequence build --objective time keeps" if objective == "time"
                 else "the strategy's own sequence (build's default --objective time is never slower)")
        click.echo(f"compute s: time to sequence on this computer; machine time: estimate on "
                   f"{prof.name} (firmware junction model) of {whose}, homing excluded; bound: its lower bound")
        if not structure.no_align:
            turn = _turn_line(loaded, scene, prof, structure, names, seed, rep)
            if turn is not None:
                click.echo(turn)
        for line in loaded.notes:  # after the table, which scripts read by its rows
            click.echo(line)


def _turn_line(loaded: Loaded, scene: Scene, prof: Any, structure: StructureArgs, names: list[str], seed: int,
               rep: Reporter) -> str | None:
    """``compare``'s line on what a quarter turn of the destination would save (build --rotate),
    with the first of LOS/OPT compared (else LOS), on the straight-travel estimates."""
    from pnpcam.order.jobchoice import turn_hint
    from pnpcam.order.objective import quick_best_s
    from pnpcam.plan.planner import plan as plan_scene

    st = next((n for n in names if n in ("los", "opt")), "los")
    rep("what a quarter turn would save (build --rotate)")
    kept_s = quick_best_s(plan_scene(scene, st, seed), prof)
    h = turn_hint(loaded.source, loaded.destination, scene_options(structure, prof.stock, structure.pitch_mm or prof.part_mm),
                  prof, lower_bound(scene), kept_s, st, seed)
    if h is None:
        return f"--rotate: no quarter turn of the destination is faster with {st.upper()} (Eq. 1 bounds and straight travels)"
    return (f"--rotate: {90 * h.turn}° saves {_hms(h.saving_s)} with {st.upper()} (straight-travel estimates, the "
            f"paper's alignment against the best turned one; Eq. 1 bound {h.bound} against {lower_bound(scene)})")


def dump_json(doc: dict[str, Any]) -> str:
    """Compact deterministic JSON: one move per line for readable diffs."""
    moves = doc.get("moves", [])
    head = {k: v for k, v in doc.items() if k != "moves"}
    body = json.dumps(head, separators=(",", ":"))[:-1]
    lines = [json.dumps(m, separators=(",", ":")) for m in moves]
    return body + ',"moves":[\n' + ",\n".join(lines) + "\n]}\n"


# ------------------------------------------------------------------------------- machines


@main.group("machines", invoke_without_command=True)
@machines_dir_option
@dialects_dir_option
@click.pass_context
def machines_cmd(ctx: click.Context, machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...]) -> None:
    """List machine profiles and where each came from."""
    from pnpcam.machine.profile import list_profiles, load_profile

    ctx.obj = (machines_dirs, dialects_dirs)
    if ctx.invoked_subcommand is not None:
        return
    with errors_to_exit():
        for name, path in list_profiles(machines_dirs):
            try:
                prof = load_profile(str(path), machines_dirs, dialects_dirs)
                click.echo(f"{name:22s} {prof.dialect.name:9s} {prof.description}  [{path}]")
            except PnpcamError as exc:
                click.echo(f"{name:22s} INVALID   {exc}  [{path}]")


@machines_cmd.command("show")
@click.argument("name")
@click.pass_context
def machines_show(ctx: click.Context, name: str) -> None:
    """Print the resolved profile NAME (after `extends`) as TOML-like text."""
    from dataclasses import asdict

    from pnpcam.machine.profile import load_profile

    machines_dirs, dialects_dirs = ctx.obj
    with errors_to_exit():
        prof = load_profile(name, machines_dirs, dialects_dirs)
        doc = asdict(prof)
        doc["dialect"] = f"{prof.dialect.name} ({prof.dialect.path})"
        click.echo(f"# {prof.name} from {prof.source}" + (f" (extends {prof.extends})" if prof.extends else ""))
        for k, v in doc.items():
            if k in ("source", "extends"):
                continue
            click.echo(f"{k} = {json.dumps(v, ensure_ascii=False, default=str)}")
        click.echo(f"vacuum_on = {json.dumps(prof.vacuum_lines(True))}")
        click.echo(f"vacuum_off = {json.dumps(prof.vacuum_lines(False))}")



# ---------------------------------------------------------------------------------- build

@main.command("build")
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
    from pnpcam.job import build_job
    from pnpcam.machine.profile import load_profile
    from pnpcam.toolpath.generate import check_grid_fits
    from pnpcam.verify.simulate import verify_program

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
        # no early planner trial here: a job that fits the machine is small, and the envelope
        # error (checked first) is the one that tells the user what to change
        loaded, scene = load_scene_from_args(structure, source, dest, prof.stock, prof.part_mm, rep,
                                             machines_dirs, dialects_dirs)
        t_start = time.perf_counter()
        try:
            check_grid_fits(prof, scene.shape, scene.pitch_mm)
        except ToolpathError as exc:
            for line in loaded.notes:  # the scale lines say why the job is this big
                click.echo(line, err=True)
            if structure.fit is not None:
                raise
            raise ToolpathError(f"{exc}; or let pnpcam scale the meshes to the machine: "
                                f"--fit {shlex.quote(machine)}") from exc
        jc = choose_build(loaded, scene, prof, structure, strategy, align_mode, rotate, seed, objective, rep)
        scene, p, choice = jc.scene, jc.plan, jc.choice
        dt = time.perf_counter() - t_start
        rep("toolpaths, timing and post-processing")
        job = build_job(p, prof, (f"job {scene.names[0]} -> {scene.names[1]}, strategy {p.strategy}",
                                  f"placement {jc.why}"),
                        choice.toolpath if choice is not None else None, choice.timing if choice is not None else None,
                        choice.time_bound if choice is not None else None)
        report = None
        if not no_verify:
            rep("verifying the program (dry run)")
            report = verify_program(job.program.text, prof, p, trace=report_path is not None)
            if not report.ok:
                for v in report.violations[:20]:
                    click.echo(f"  {v}", err=True)
                raise VerifyError(
                    f"the generated program failed verification ({len(report.violations)} violations); "
                    f"nothing was written. This is a pnpcam bug: please report it"
                )
        items: list[tuple[Target, str]] = [(outs["program"], job.program.text)]
        if "plan" in outs:
            items.append((outs["plan"], dump_json(plan_doc(p, loaded, jc.to_dict()))))
        if "report" in outs:
            from pnpcam.cli_report import report_text

            rep("writing the report")
            title = "job.gcode" if outs["program"].kind == "stdout" else output.name
            items.append((outs["report"], report_text(title, p, job.toolpath, job.timing, prof, report,
                                                      job.program.text, tuple(inputs_doc(loaded)),
                                                      job.time_bound.total_s, jc.why)))
        write_outputs(items, inputs)  # all of them or none
        for line in summary_lines(scene, p, loaded, dt, jc.why):
            click.echo(line, err=err)
        for line in (jc.strategy_line(), jc.turn_line()):
            if line is not None:
                click.echo(line, err=err)
        if choice is not None:
            click.echo(f"objective time: kept the {choice.kept} (" +
                       ", ".join(f"{name} {_hms(t)}" for name, t in choice.times_s) +
                       f"); Eq. 1 cost {p.cost}, the strategy's own {choice.strategy_cost}", err=err)
        click.echo(f"machine {prof.name} ({prof.dialect.firmware}): {job.program.n_lines} G-code lines, "
                   f"estimated machine time {_hms(job.timing.total_s)} (lower bound {_hms(job.time_bound.total_s)}, "
                   f"estimate {job.timing.total_s / max(job.time_bound.total_s, 1e-9):.2f}× the bound)", err=err)
        if report is not None:
            click.echo(f"verified: {report.picks} picks, {report.places} places, {report.distance_mm / 1000:.1f} m travel",
                       err=err)
        if prof.sense is not None:
            click.echo(prof.sense_text(), err=err)
        click.echo("wrote " + " and ".join(t.shown for t, _ in items), err=err)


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




def choose_build(loaded: Loaded, scene: Scene, prof: Any, structure: StructureArgs, strategy: str | None,
                 align_mode: str, rotate: bool, seed: int, objective: str, rep: Reporter) -> Any:
    """``build``'s job: placement, orientation and strategy (:func:`pnpcam.order.jobchoice.choose_job`);
    the strategies whose dense matrices are over the limit are left out of the default pair."""
    from pnpcam.order.jobchoice import choose_job
    from pnpcam.toolpath.generate import check_grid_fits

    if strategy is not None:
        check_plan_size(scene, strategy, max_plan_bytes(structure))
        names: tuple[str, ...] = (strategy,)
    elif objective == "cost":
        check_plan_size(scene, "los", max_plan_bytes(structure))
        names = ("los",)
    else:
        names = tuple(s for s in ("los", "opt") if _fits_size(scene, s, structure))

    def fits(sc: Scene) -> bool:
        try:
            check_grid_fits(prof, sc.shape, sc.pitch_mm)
        except ToolpathError:
            return False
        return True

    if rotate and structure.no_align:
        raise InputError("--rotate turns the destination to a better placement; --no-align keeps the given "
                         "positions: give one of them")
    rep("choosing the job: placement, " + ("orientation, " if rotate else "") + "strategy ("
        + ", ".join(names) + ")")
    return choose_job(loaded.source, loaded.destination, scene_options(structure, prof.stock, prof.part_mm), prof,
                      names, objective == "time", rotate, seed,
                      Budget(None, lambda what, done, total: rep(f"{what}: {done:,} of {total:,}")),
                      align_mode == "time", fits)


def _fits_size(scene: Scene, strategy: str, structure: StructureArgs) -> bool:
    try:
        check_plan_size(scene, strategy, max_plan_bytes(structure))
    except PlanError:
        return False
    return True


def plan_path_for(program: Path) -> Path:
    """``job.gcode`` -> ``job.plan.json`` (``a.b.nc`` -> ``a.b.plan.json``), beside the program."""
    return program.with_name((program.stem if program.suffix else program.name) + ".plan.json")


def read_program(program: Path) -> str:
    try:
        return program.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{program}: cannot be read ({exc})") from exc


def read_plan(path: Path, what_to_do: str, prof: Any = None) -> Plan:
    """The plan in ``path`` (``pnpcam.plan/1`` JSON), or an InputError/PlanError naming it.

    With a machine profile ``prof``, the plan's parts must be the machine's ``grid.part_mm``.
    """
    from pnpcam.plan.planner import plan_from_dict

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no plan file (build writes NAME.plan.json beside the program); "
                         f"{what_to_do}") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read the plan ({exc}); {what_to_do}") from exc
    p = plan_from_dict(doc, str(path))
    if prof is not None and abs(p.pitch_mm - prof.part_mm) > 1e-9 * max(1.0, prof.part_mm):
        raise PlanError(
            f"{path}: key 'pitch_mm' is {p.pitch_mm:g} mm but machine {prof.name} handles {prof.part_mm:g} mm "
            f"parts ({prof.source}: grid.part_mm); rebuild the plan with `pnpcam build SOURCE DEST "
            f"--machine {prof.name}`"
        )
    return p


def plan_inputs(path: Path) -> tuple[dict[str, Any], ...]:
    """The ``inputs`` records of the plan JSON at ``path`` (already read once by ``read_plan``,
    which has checked it); empty when it has none."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ()
    raw = doc.get("inputs") if isinstance(doc, dict) else None
    return tuple(d for d in raw if isinstance(d, dict)) if isinstance(raw, list) else ()


def plan_placement(path: Path) -> str | None:
    """The ``job_choice.why`` of the plan JSON at ``path`` (where the destination sits and why),
    or None when it has none."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    jc = doc.get("job_choice") if isinstance(doc, dict) else None
    why = jc.get("why") if isinstance(jc, dict) else None
    return why if isinstance(why, str) else None


def picture_title(name: str, p: Plan, inputs: tuple[dict[str, Any], ...], machine: str | None) -> str:
    """The line heading the preview pictures: the job, source -> destination (ASCII: the pictures
    are drawn in Pillow's default font), strategy, moves,
    and the machine when known."""
    files = {str(d.get("role")): str(d.get("file")) for d in inputs}
    job = f" {files['source']} -> {files['destination']}" if "source" in files and "destination" in files else ""
    on = f" · machine {machine}" if machine else ""
    return f"{name}:{job} · {p.strategy.upper()} · {p.n_moves:,} moves in {p.n_stages:,} stages{on}"


def machine_for(program: Path, text: str, machine: str | None) -> str:
    """The profile to check/stream ``program`` with: ``--machine``, else the one its header
    names, else the default; a note on stderr when ``--machine`` differs from the header, a
    warning when the program names no machine and the default is assumed."""
    from pnpcam.program_text import built_for

    named = built_for(text)
    if machine is None:
        if named is None:
            click.echo(f"warning: {program} names no machine (its first line is not a pnpcam header); assuming "
                       f"the default machine {DEFAULT_MACHINE}: give --machine NAME for the one it is for", err=True)
        return named or DEFAULT_MACHINE
    if named is not None and named not in (machine, Path(machine).stem):
        click.echo(f"note: {program} was built for machine {named}, not {machine}", err=True)
    return machine


def _hms(s: float) -> str:
    h, r = divmod(round(s), 3600)
    m, sec = divmod(r, 60)
    return f"{h}:{m:02d}:{sec:02d} ({s:.1f} s)"


# --------------------------------------------------------------------------------- verify

@main.command("verify")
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
    from pnpcam.verify.simulate import Worlds, verify_program

    with errors_to_exit():
        text = read_program(program)
        prof = load_profile(machine_for(program, text, machine), machines_dirs, dialects_dirs)
        worlds: Worlds
        if (source is None) != (dest is None):
            raise InputError("give both --source and --dest to rebuild the worlds, or neither")
        if source is not None and dest is not None:
            if plan_path is not None:
                raise InputError("give either --plan or --source/--dest, not both")
            loaded, worlds = load_scene_from_args(structure, source, dest, prof.stock, prof.part_mm,
                                                  Reporter(structure.quiet), machines_dirs, dialects_dirs)
            for line in loaded.notes:
                click.echo(line, err=True)
        else:
            worlds = read_plan(plan_path or plan_path_for(program), "give --plan, or --source and --dest", prof)
        t0 = time.perf_counter()
        rep = verify_program(text, prof, worlds)
        dt = time.perf_counter() - t0
        shown = rep.violations if all_violations else rep.violations[:MAX_SHOWN]
        for v in shown:
            click.echo(str(v))
        if len(shown) < len(rep.violations):
            click.echo(f"… and {len(rep.violations) - len(shown):,} more (--all-violations lists them)")
        click.echo(f"{program}: {rep.lines} lines in {dt:.2f} s ({rep.lines / max(dt, 1e-9):,.0f} lines/s); "
                   f"{rep.picks} picks, {rep.places} places, {rep.distance_mm / 1000:.2f} m, "
                   f"estimated {_hms(rep.est_time_s)}")
        if not rep.ok:
            n_bad = len(rep.violations)
            raise VerifyError(f"{program}: {n_bad} violation{'' if n_bad == 1 else 's'} — do not run this program")
        click.echo("safe: every pick, place and motion checks out")


# --------------------------------------------------------------------------------- stream

@main.command("preview")
@click.argument("plan_file", metavar="PLAN", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG of the stage sheet to write (- for standard output).")
@click.option("--gif", "gif_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also (or instead) write the whole job as an animated GIF (- for standard output).")
@click.option("--frames", "n_frames", type=click.IntRange(min=2, max=400), default=40, show_default=True,
              help="Frames of the GIF (0.1 s each, the last held 1.5 s).")
@click.option("--max-panels", type=click.IntRange(min=2, max=64), default=12, show_default=True,
              help="Pictures on the sheet, the finished structure included.")
@click.option("--cell-px", type=click.FloatRange(min=1.0, max=40.0), default=6.0, show_default=True,
              help="Size of one part in pixels.")
def preview_cmd(plan_file: Path, output: Path | None, gif_path: Path | None, n_frames: int, max_panels: int,
                cell_px: float) -> None:
    """Draw PLAN (a plan JSON, or a program with its NAME.plan.json beside it) stage by stage,
    as in the paper's Fig. 10: red = picked in these stages, green = moves later, grey = in place,
    blue = stock (a gauge under each panel); with --gif, the whole job as an animation."""
    import io

    from pnpcam.render.stages import sheet

    if output is None and gif_path is None:
        raise click.UsageError("give -o STAGES.png, --gif JOB.gif, or both")
    with errors_to_exit():
        pp = plan_file if plan_file.name.endswith(".json") else plan_path_for(plan_file)
        inputs = [("the plan", pp)] + ([("the program", plan_file)] if pp != plan_file else [])
        specs = ([(output, "the stage sheet", "-o/--output")] if output is not None else []) + \
                ([(gif_path, "the animation", "--gif")] if gif_path is not None else [])
        targets = prepare(specs, inputs)
        err = any(t.kind == "stdout" for t in targets)
        p = read_plan(pp, "give the plan JSON")
        from pnpcam.program_text import built_for

        on = None if pp == plan_file else built_for(read_program(plan_file))
        title = picture_title(pp.name.removesuffix(".plan.json").removesuffix(".json"), p, plan_inputs(pp), on)
        items: list[tuple[Target, bytes]] = []
        said: list[str] = []
        if output is not None:
            img = sheet(p, max_panels, cell_px, title=title)
            buf = io.BytesIO()
            img.save(buf, format="PNG")
            items.append((targets[0], buf.getvalue()))
            said.append(f"wrote {targets[0].shown} ({img.width}×{img.height})")
        if gif_path is not None:
            from pnpcam.render.animation import Animation, frame_moves, gif

            anim = Animation(n_frames=n_frames)
            items.append((targets[-1], gif(p, anim, title)))
            n = len(frame_moves(p.n_moves, n_frames))
            said.append(f"wrote {targets[-1].shown} ({n} frames, {((n - 1) * anim.frame_ms + anim.hold_ms) / 1000:.1f} s)")
        write_outputs(items, inputs)  # both or neither
        for line in said:
            click.echo(line, err=err)
