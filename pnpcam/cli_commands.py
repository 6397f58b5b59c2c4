"""Subcommands of ``pnpcam`` (registered on :data:`pnpcam.cli.main`)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import click

from pnpcam.cli import Reporter, errors_to_exit, main, structure_options, write_atomic
from pnpcam.errors import InputError
from pnpcam.pipeline import LoadOptions, Loaded, load_pair
from pnpcam.plan.planner import Plan, assemble, lower_bound, plan_to_dict, sequence
from pnpcam.plan.scene import Scene, SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec
from pnpcam.plan.strategies import STRATEGIES
from pnpcam.voxel.io import RasterSpec
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT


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
    gap = (p.cost / p.lower_bound - 1) * 100 if p.lower_bound else 0.0
    lines.append(f"strategy {p.strategy}: {p.n_moves} moves in {p.n_stages} stages, cost {p.cost} "
                 f"(lower bound {p.lower_bound}, +{gap:.2f} %), z_max {p.z_max}, "
                 f"compute {compute_s * 1000:.1f} ms")
    if not p.sequence.feasible:
        lines.append("warning: the GOS assignment has no feasible order (deadlock under top access); "
                     "it is a lower bound only — use los, gss or rss to get a runnable sequence")
    return lines


@main.command("plan")
@click.argument("source")
@click.argument("dest")
@click.option("--strategy", "-s", type=click.Choice(STRATEGIES), default="los", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="RNG seed for rss.")
@click.option("--part-mm", type=float, default=None, help="Part size recorded in the plan (default: pitch).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the plan JSON here.")
@click.option("--pairs/--no-pairs", default=False, help="Print every move.")
@structure_options
def plan_cmd(source: str, dest: str, strategy: str, seed: int, part_mm: float | None,
             output: Path | None, pairs: bool, pitch_mm: float | None, voxels: int | None,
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
        seq = sequence(scene, strategy, seed)
        dt = time.perf_counter() - t0
        rep("computing the GOS lower bound")
        p = assemble(scene, strategy, seed, seq, lower_bound(scene) if strategy != "gos" else seq.cost)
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


def dump_json(doc: dict[str, Any]) -> str:
    """Compact deterministic JSON: one move per line for readable diffs."""
    moves = doc.get("moves", [])
    head = {k: v for k, v in doc.items() if k != "moves"}
    body = json.dumps(head, separators=(",", ":"))[:-1]
    lines = [json.dumps(m, separators=(",", ":")) for m in moves]
    return body + ',"moves":[\n' + ",\n".join(lines) + "\n]}\n"
