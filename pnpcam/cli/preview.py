"""``pnpcam preview``: a plan drawn stage by stage (PNG) or as an animation (GIF)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from pnpcam.app.files import plan_inputs, plan_path_for, read_plan, read_program
from pnpcam.cli.common import errors_to_exit
from pnpcam.outputs import Target, prepare, write_outputs
from pnpcam.plan.planner import Plan


def picture_title(name: str, p: Plan, inputs: tuple[dict[str, Any], ...], machine: str | None) -> str:
    """The line heading the preview pictures: the job, source -> destination (ASCII: the pictures
    are drawn in Pillow's default font), strategy, moves,
    and the machine when known."""
    files = {str(d.get("role")): str(d.get("file")) for d in inputs}
    job = f" {files['source']} -> {files['destination']}" if "source" in files and "destination" in files else ""
    on = f" · machine {machine}" if machine else ""
    return f"{name}:{job} · {p.strategy.upper()} · {p.n_moves:,} moves in {p.n_stages:,} stages{on}"


@click.command("preview")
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
