"""Subcommands of ``pnpcam`` (registered on :data:`pnpcam.cli.main`)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import click

from pnpcam.cli import Reporter, errors_to_exit, main, structure_options, write_atomic
from pnpcam.errors import InputError, PnpcamError, StreamError, VerifyError
from pnpcam.pipeline import Loaded, LoadOptions, load_pair
from pnpcam.plan.flow import column_flow
from pnpcam.plan.model import Budget
from pnpcam.plan.planner import (
    Plan,
    assemble,
    bound_for,
    columns,
    lower_bound,
    plan,
    plan_to_dict,
    sequence,
)
from pnpcam.plan.registry import STRATEGIES
from pnpcam.plan.scene import Scene, SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.io import RasterSpec
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

#: profile used when neither --machine nor a program header names one
DEFAULT_MACHINE = "grbl-gantry"
#: violations ``verify`` prints unless --all-violations
MAX_SHOWN = 50


def build_load_options(pitch_mm: float | None, voxels: int | None, fill: bool,
                       max_cells: int | None, default_pitch: float) -> LoadOptions:
    if pitch_mm is not None and voxels is not None:
        raise InputError("give either --pitch or --voxels, not both")
    spec = RasterSpec(
        pitch_mm=None if voxels is not None else (pitch_mm if pitch_mm is not None else default_pitch),
        voxels=voxels,
        max_cells=max_cells or MAX_CELLS_DEFAULT,
    )
    return LoadOptions(spec, fill)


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


def summary_lines(scene: Scene, p: Plan, loaded: Loaded, compute_s: float) -> list[str]:
    al = scene.alignment
    lines = [f"source {scene.names[0]}: {loaded.source.count} parts {loaded.source.shape}; "
             f"destination {scene.names[1]}: {loaded.destination.count} parts {loaded.destination.shape}"]
    lines += list(loaded.notes)
    if al is not None:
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
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="RNG seed for rss (≥ 0).")
@click.option("--part-mm", type=float, default=None, help="Part size recorded in the plan (default: pitch).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the plan JSON here.")
@click.option("--pairs/--no-pairs", default=False, help="Print every move.")
@max_seconds_option
@structure_options
def plan_cmd(source: str, dest: str, strategy: str, seed: int, part_mm: float | None,
             output: Path | None, pairs: bool, max_seconds: float | None, pitch_mm: float | None, voxels: int | None,
             fill_overhangs: bool, no_align: bool, z_max: int | None, stock_side: str | None,
             stock_gap: int | None, stock_row: int | None, stock_layers: int | None,
             max_cells: int | None, quiet: bool) -> None:
    """Plan a pick-and-place sequence turning SOURCE into DEST (files or sample names)."""
    rep = Reporter(quiet)
    with errors_to_exit():
        lo = build_load_options(pitch_mm, voxels, fill_overhangs, max_cells, 10.0)
        loaded = load_pair(source, dest, lo, rep)
        part = part_mm if part_mm is not None else (lo.raster.pitch_mm or 10.0)
        sopts = SceneOptions(align=not no_align, stock=build_stock(StockSpec(), stock_side, stock_gap,
                             stock_row, stock_layers), z_max=z_max, pitch_mm=part)
        rep("aligning and classifying")
        scene = make_scene(loaded.source, loaded.destination, sopts)
        rep(f"sequencing with {strategy}")
        t0 = time.perf_counter()
        seq = sequence(scene, strategy, seed, plan_budget(rep, max_seconds))
        dt = time.perf_counter() - t0
        rep("computing the GOS lower bound")
        p = assemble(scene, strategy, seed, seq, bound_for(scene, strategy, seq))
        for line in summary_lines(scene, p, loaded, dt):
            click.echo(line)
        if pairs:
            s = p.sequence
            for n, (a, b, st, c) in enumerate(zip(s.picks.tolist(), s.places.tolist(),
                                                  s.stages.tolist(), s.costs.tolist(), strict=True)):
                click.echo(f"  {n + 1:5d}  stage {st:4d}  {a} -> {b}  cost {c}")
        if output is not None:
            write_atomic(output, dump_json(plan_to_dict(p)))
            click.echo(f"wrote {output}")


@main.command("compare")
@click.argument("source")
@click.argument("dest")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="RNG seed for rss (≥ 0).")
@click.option("--strategies", default=",".join(STRATEGIES), show_default=True,
              help="Comma-separated strategies to run (GOS is O(n³): leave it out for large jobs).")
@max_seconds_option
@structure_options
def compare_cmd(source: str, dest: str, seed: int, strategies: str, max_seconds: float | None,
                pitch_mm: float | None, voxels: int | None,
                fill_overhangs: bool, no_align: bool, z_max: int | None, stock_side: str | None,
                stock_gap: int | None, stock_row: int | None, stock_layers: int | None,
                max_cells: int | None, quiet: bool) -> None:
    """Plan SOURCE -> DEST with every strategy and print cost, stages and time side by side."""
    from pnpcam.plan.strategies import GOS_MAX_PAIRS

    rep = Reporter(quiet)
    names = [x.strip() for x in strategies.split(",") if x.strip()]
    bad = [x for x in names if x not in STRATEGIES]
    if bad or not names:
        raise click.BadParameter(f"{', '.join(bad) or 'none given'}: choose from {', '.join(STRATEGIES)}",
                                 param_hint="--strategies")
    with errors_to_exit():
        lo = build_load_options(pitch_mm, voxels, fill_overhangs, max_cells, 10.0)
        loaded = load_pair(source, dest, lo, rep)
        sopts = SceneOptions(align=not no_align, stock=build_stock(StockSpec(), stock_side, stock_gap,
                             stock_row, stock_layers), z_max=z_max, pitch_mm=lo.raster.pitch_mm or 10.0)
        scene = make_scene(loaded.source, loaded.destination, sopts)
        rep("computing the GOS lower bound (column flow)")
        budget = plan_budget(rep, max_seconds)  # one limit for the whole comparison
        t0 = time.perf_counter()
        flow = column_flow(columns(scene))  # solved once: the bound and OPT share it
        bound = lower_bound(scene, flow)
        n_pairs = scene.n_movers + len(scene.stock_initial)
        click.echo(f"{source} -> {dest}: {n_pairs} pairs, lower bound {bound} "
                   f"(column flow {time.perf_counter() - t0:.3f} s, reused by opt)")
        click.echo(f"{'strategy':8s} {'cost':>9s} {'over bound':>10s} {'stages':>7s} {'feasible':>8s} {'time s':>8s}")
        for name in names:
            if name == "gos" and n_pairs > GOS_MAX_PAIRS:
                click.echo(f"{name:8s} {'—':>9s}  skipped: {n_pairs:,} pairs exceed GOS's dense limit of {GOS_MAX_PAIRS:,}")
                continue
            rep(f"sequencing with {name}")
            t0 = time.perf_counter()
            seq = sequence(scene, name, seed, budget, flow)
            dt = time.perf_counter() - t0
            over = 100.0 * (seq.cost / bound - 1) if bound else 0.0
            click.echo(f"{name:8s} {seq.cost:9d} {over:9.2f}% {int(seq.stages.max(initial=0)):7d} "
                       f"{'yes' if seq.feasible else 'NO':>8s} {dt:8.3f}")


def dump_json(doc: dict[str, Any]) -> str:
    """Compact deterministic JSON: one move per line for readable diffs."""
    moves = doc.get("moves", [])
    head = {k: v for k, v in doc.items() if k != "moves"}
    body = json.dumps(head, separators=(",", ":"))[:-1]
    lines = [json.dumps(m, separators=(",", ":")) for m in moves]
    return body + ',"moves":[\n' + ",\n".join(lines) + "\n]}\n"


# ------------------------------------------------------------------------------- machines

machines_dir_option = click.option(
    "--machines-dir", "machines_dirs", multiple=True, type=click.Path(file_okay=False, path_type=Path),
    help="Extra folder of machine profiles (searched before $PNPCAM_MACHINES_DIR and the bundled ones).")
dialects_dir_option = click.option(
    "--dialects-dir", "dialects_dirs", multiple=True, type=click.Path(file_okay=False, path_type=Path),
    help="Extra folder of post-processor dialects (before $PNPCAM_DIALECTS_DIR and the bundled ones).")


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
@click.option("--strategy", "-s", type=click.Choice(STRATEGIES), default="los", show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="RNG seed for rss (≥ 0).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=Path("job.gcode"),
              show_default=True, help="G-code file to write (the plan goes beside it as NAME.plan.json).")
@click.option("--no-verify", is_flag=True, help="Skip the dry-run verification of the written program.")
@machines_dir_option
@dialects_dir_option
@structure_options
def build_cmd(source: str, dest: str, machine: str, strategy: str, seed: int, output: Path,
              no_verify: bool, machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...],
              pitch_mm: float | None, voxels: int | None, fill_overhangs: bool, no_align: bool,
              z_max: int | None, stock_side: str | None, stock_gap: int | None, stock_row: int | None,
              stock_layers: int | None, max_cells: int | None, quiet: bool) -> None:
    """Plan SOURCE -> DEST and write a verified G-code program for a machine."""
    from pnpcam.job import build_job
    from pnpcam.machine.profile import load_profile
    from pnpcam.toolpath.generate import check_grid_fits
    from pnpcam.verify.simulate import verify_program

    rep = Reporter(quiet)
    with errors_to_exit():
        prof = load_profile(machine, machines_dirs, dialects_dirs)
        lo = build_load_options(pitch_mm, voxels, fill_overhangs, max_cells, prof.part_mm)
        loaded = load_pair(source, dest, lo, rep)
        sopts = SceneOptions(align=not no_align, stock=build_stock(prof.stock, stock_side, stock_gap,
                             stock_row, stock_layers), z_max=z_max, pitch_mm=prof.part_mm)
        rep("aligning and classifying")
        scene = make_scene(loaded.source, loaded.destination, sopts)
        check_grid_fits(prof, scene.shape, scene.pitch_mm)
        rep(f"sequencing with {strategy}")
        t0 = time.perf_counter()
        p = plan(scene, strategy, seed)
        dt = time.perf_counter() - t0
        rep("toolpaths, ruckig timing and post-processing")
        job = build_job(p, prof, (f"job {scene.names[0]} -> {scene.names[1]}, strategy {strategy}",))
        report = None
        if not no_verify:
            rep("verifying the program (dry run)")
            report = verify_program(job.program.text, prof, p)
            if not report.ok:
                for v in report.violations[:20]:
                    click.echo(f"  {v}", err=True)
                raise VerifyError(
                    f"the generated program failed verification ({len(report.violations)} violations); "
                    f"nothing was written. This is a pnpcam bug: please report it"
                )
        plan_path = plan_path_for(output)
        write_atomic(plan_path, dump_json(plan_to_dict(p)))
        write_atomic(output, job.program.text)
        for line in summary_lines(scene, p, loaded, dt):
            click.echo(line)
        click.echo(f"machine {prof.name} ({prof.dialect.firmware}): {job.program.n_lines} G-code lines, "
                   f"estimated machine time {_hms(job.timing.total_s)}")
        if report is not None:
            click.echo(f"verified: {report.picks} picks, {report.places} places, {report.distance_mm / 1000:.1f} m travel")
        click.echo(f"wrote {output} and {plan_path}")




def plan_path_for(program: Path) -> Path:
    """``job.gcode`` -> ``job.plan.json`` (``a.b.nc`` -> ``a.b.plan.json``), beside the program."""
    return program.with_name((program.stem if program.suffix else program.name) + ".plan.json")


def read_program(program: Path) -> str:
    try:
        return program.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{program}: cannot be read ({exc})") from exc


def read_plan(path: Path, what_to_do: str) -> Plan:
    """The plan in ``path`` (``pnpcam.plan/1`` JSON), or an InputError/PlanError naming it."""
    from pnpcam.plan.planner import plan_from_dict

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no plan file (build writes NAME.plan.json beside the program); "
                         f"{what_to_do}") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read the plan ({exc}); {what_to_do}") from exc
    return plan_from_dict(doc, str(path))


def machine_for(program: Path, text: str, machine: str | None) -> str:
    """The profile to check/stream ``program`` with: ``--machine``, else the one its header
    names, else the default; a note on stderr when ``--machine`` differs from the header."""
    from pnpcam.program_text import built_for

    named = built_for(text)
    if machine is None:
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
               machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...], pitch_mm: float | None,
               voxels: int | None, fill_overhangs: bool, no_align: bool, z_max: int | None,
               stock_side: str | None, stock_gap: int | None, stock_row: int | None,
               stock_layers: int | None, max_cells: int | None, quiet: bool) -> None:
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
            lo = build_load_options(pitch_mm, voxels, fill_overhangs, max_cells, prof.part_mm)
            loaded = load_pair(source, dest, lo, Reporter(quiet))
            worlds = make_scene(loaded.source, loaded.destination, SceneOptions(
                align=not no_align, stock=build_stock(prof.stock, stock_side, stock_gap, stock_row, stock_layers),
                z_max=z_max, pitch_mm=prof.part_mm))
        else:
            worlds = read_plan(plan_path or plan_path_for(program), "give --plan, or --source and --dest")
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
            raise VerifyError(f"{program}: {len(rep.violations)} violations — do not run this program")
        click.echo("safe: every pick, place and motion checks out")


# --------------------------------------------------------------------------------- stream

@main.command("preview")
@click.argument("plan_file", metavar="PLAN", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="PNG to write.")
@click.option("--max-panels", type=click.IntRange(min=2, max=64), default=12, show_default=True,
              help="Pictures on the sheet, the finished structure included.")
@click.option("--cell-px", type=click.FloatRange(min=1.0, max=40.0), default=6.0, show_default=True,
              help="Size of one part in pixels.")
def preview_cmd(plan_file: Path, output: Path, max_panels: int, cell_px: float) -> None:
    """Draw PLAN (a plan JSON, or a program with its NAME.plan.json beside it) stage by stage,
    as in the paper's Fig. 10: red = picked in these stages, green = moves later, grey = in place,
    blue = stock."""
    import io

    from pnpcam.render.stages import sheet

    with errors_to_exit():
        pp = plan_file if plan_file.name.endswith(".json") else plan_path_for(plan_file)
        img = sheet(read_plan(pp, "give the plan JSON"), max_panels, cell_px)
        buf = io.BytesIO()
        img.save(buf, format="PNG")
        write_atomic(output, buf.getvalue())
        click.echo(f"wrote {output} ({img.width}×{img.height})")


@main.command("stream")
@click.argument("program", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("--port", "-p", required=True, help="Serial device, e.g. /dev/ttyUSB0 or /tmp/printer.")
@click.option("--machine", "-m", default=None,
              help="Machine profile name or .toml path (default: the one named in PROGRAM's first line).")
@click.option("--baud", type=int, default=None, help="Override the profile's serial.baud.")
@click.option("--from-move", type=click.IntRange(min=1), default=1, show_default=True,
              help="Resume at this move boundary (the preamble is sent first, then a lift to clearance).")
@click.option("--timeout", "timeout_s", type=float, default=60.0, show_default=True,
              help="Give up after this many seconds without an answer.")
@click.option("--startup-wait", "startup_wait_s", type=float, default=2.0, show_default=True,
              help="Seconds to wait after opening the port (boards reset when it opens).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Plan JSON for the safety check (default: PROGRAM's NAME.plan.json).")
@click.option("--no-verify", is_flag=True, help="Stream without the dry-run check (not recommended).")
@click.option("--quiet", "-q", is_flag=True, help="Do not echo the controller's messages.")
@click.option("--check", "check_only", is_flag=True,
              help="GRBL: run the program through the controller's check mode ($C): every line parsed by "
                   "the firmware, nothing moves.")
@machines_dir_option
@dialects_dir_option
def stream_cmd(program: Path, port: str, machine: str | None, baud: int | None, from_move: int, timeout_s: float,
               startup_wait_s: float, plan_path: Path | None, no_verify: bool, quiet: bool, check_only: bool,
               machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...]) -> None:
    """Send PROGRAM to the controller at PORT with the machine's flow control."""
    import serial

    from pnpcam.machine.profile import load_profile
    from pnpcam.post.emit import fmt_num
    from pnpcam.stream.prepare import prepare
    from pnpcam.stream.streamer import StreamConfig, Streamer
    from pnpcam.verify.simulate import verify_program

    with errors_to_exit():
        text = read_program(program)
        prof = load_profile(machine_for(program, text, machine), machines_dirs, dialects_dirs)
        if not no_verify:
            rep = verify_program(text, prof, read_plan(plan_path or plan_path_for(program),
                                                       "give --plan, or --no-verify to skip the safety check"))
            if not rep.ok:
                for v in rep.violations[:MAX_SHOWN]:
                    click.echo(str(v), err=True)
                raise VerifyError(f"{program}: {len(rep.violations)} violations — not streamed "
                                  f"(`pnpcam verify {program} --all-violations` lists them)")
        lift = (f"G0 Z{fmt_num(prof.clearance_mm - prof.tool_offset_mm[2], prof.dialect.decimals)}"
                + (f" F{fmt_num(prof.rapid_feed_mm_min, prof.dialect.decimals)}" if prof.dialect.rapid_needs_feed else ""),)
        out = prepare(text, from_move, lift if from_move > 1 else ())
        s = prof.serial
        cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, max_in_flight=s.max_in_flight,
                           checksums=s.checksums, timeout_s=timeout_s, startup_wait_s=startup_wait_s,
                           messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone)
        try:
            ser = serial.Serial(port, baud or s.baud, timeout=0.2, rtscts=s.flow_control == "rtscts",
                                xonxoff=s.flow_control == "xonxoff")
        except (serial.SerialException, OSError, ValueError) as exc:
            raise StreamError(f"{port}: cannot open the serial port ({exc})") from exc
        try:
            quiet_log = lambda m: None  # noqa: E731
            streamer = Streamer(ser, cfg, quiet_log if quiet else (lambda m: click.echo(f"  controller: {m}", err=True)),
                                progress=quiet_log if quiet else (lambda m: click.echo(f"  {m}", err=True)))
            if check_only:
                click.echo(f"checking {len(out.text)} lines ({out.n_moves} moves) in the controller's check mode "
                           f"at {port} (nothing moves)")
                res = streamer.check(out)
            else:
                click.echo(f"streaming {len(out.text)} lines ({out.n_moves} moves) to {port} "
                           f"({s.protocol}, {baud or s.baud} baud)")
                res = streamer.stream(out)
        finally:
            ser.close()
        if check_only:
            click.echo(f"checked: the controller accepted all {res.lines_acked} lines, {_hms(res.elapsed_s)}")
        else:
            click.echo(f"done: {res.lines_acked} lines acknowledged, {res.moves_done} moves, {_hms(res.elapsed_s)}")
