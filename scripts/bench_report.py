"""Benchmark of the pictures at 25,000 parts: HTML report (size, time to write, time to first
render and per slider step in headless chromium), GIF and stage sheet.  Prints a Markdown table
and writes it to docs/benchmarks/report.md.

    python scripts/bench_report.py          # ~1-2 min on 2 cores; the browser part needs chromium
"""

from __future__ import annotations

import dataclasses
import io
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the DevTools client of the tests

from pnpcam.app.reporting import report_text  # noqa: E402
from pnpcam.job import build_job  # noqa: E402
from pnpcam.machine.profile import load_profile  # noqa: E402
from pnpcam.plan.planner import plan  # noqa: E402
from pnpcam.plan.scene import SceneOptions, make_scene  # noqa: E402
from pnpcam.render.animation import gif  # noqa: E402
from pnpcam.render.stages import sheet  # noqa: E402
from pnpcam.resources import bundled_sample  # noqa: E402
from pnpcam.verify.simulate import verify_program  # noqa: E402
from pnpcam.voxel.io import RasterSpec, read_mesh, voxelize  # noqa: E402

R = TypeVar("R")


def timed(f: Callable[..., R], *a: Any) -> tuple[R, float]:
    """``(f(*a), wall seconds)``."""
    t = time.perf_counter()
    r = f(*a)
    return r, time.perf_counter() - t


def main() -> None:
    rows = []
    for src, dst, n in (("wall", "pyramid", None), ("castle", "starfish", 25000)):
        spec = RasterSpec(pitch_mm=10.0) if n is None else RasterSpec(voxels=n)
        scene = make_scene(voxelize(read_mesh(bundled_sample(src)), spec), voxelize(read_mesh(bundled_sample(dst)), spec),
                           SceneOptions(pitch_mm=10.0))
        p = plan(scene, "los")
        prof = load_profile("grbl-gantry")
        nz = p.grid_shape[2]
        prof = dataclasses.replace(prof, envelope_mm=((0.0, 5000.0), (0.0, 5000.0), (0.0, 2000.0)),
                                   clearance_mm=max(prof.clearance_mm, (nz + 2) * 10.0 + 20))
        job = build_job(p, prof)
        # as `pnpcam report` makes it: the dry run's verdict, the file's own path, the setup sheet
        rep = verify_program(job.program.text, prof, p, trace=True)
        html, t_html = timed(report_text, f"{src} -> {dst}", p, job.toolpath, job.timing, prof, rep, job.program.text)
        g, t_gif = timed(gif, p)
        img, t_sheet = timed(sheet, p)
        buf = io.BytesIO()
        img.save(buf, format="PNG")
        first = step = None
        faces = 0
        try:
            from browser import CHROMIUM, Browser
        except ImportError:
            CHROMIUM = None
        if CHROMIUM is not None:
            with tempfile.TemporaryDirectory() as d:
                page = Path(d) / "r.html"
                page.write_text(html, encoding="utf-8")
                b = Browser()
                try:
                    t0 = time.perf_counter()
                    b.goto(page)
                    b.wait_for(f"document.body?.getAttribute('data-rendered') === '{p.n_moves}'", 300)
                    first = time.perf_counter() - t0
                    faces = b.evaluate("document.getElementById('view').data[0].i.length") // 2
                    ts = []
                    for k in (p.n_moves // 2, p.n_moves // 4, p.n_moves // 2 + 1):
                        t0 = time.perf_counter()
                        b.evaluate(f"(() => {{ const s = document.getElementById('move'); s.value = '{k}';"
                                   " s.dispatchEvent(new Event('input')); return true; })()")
                        b.wait_for(f"document.body.getAttribute('data-rendered') === '{k}'", 300)
                        ts.append(time.perf_counter() - t0)
                    step = sorted(ts)[1]
                finally:
                    b.close()
        parts = len(p.source) + len(p.stock_initial)
        rows.append(f"| {src} -> {dst} | {parts:,} | {p.n_moves:,} | {len(html) / 1e6:.1f} MB | {t_html:.2f} | "
                    f"{'—' if first is None else f'{first:.1f}'} | {'—' if step is None else f'{step:.2f}'} | "
                    f"{faces:,} | {len(g) / 1e6:.2f} MB, {t_gif:.1f} s | {img.width}×{img.height}, {t_sheet:.1f} s |")
        print(rows[-1], flush=True)
    lines = ["# Pictures: report, animation, stage sheet", "",
             "Headless chromium 156 (SwiftShader software WebGL, no GPU), 2 shared cores. The page's first render "
             "includes parsing the inlined plotly.js (4.8 MB).", "",
             "| job | parts | moves | HTML | write s | first render s | slider step s | faces drawn | GIF (40 frames) | stage sheet |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|", *rows]
    (ROOT / "docs" / "benchmarks" / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
