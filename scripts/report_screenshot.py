"""The report screenshot of the docs: the wall -> pyramid job on grbl-gantry, opened in headless
chromium at move 700, written to docs/img/report.png (needs chromium: apt-get install chromium).

    python scripts/report_screenshot.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the DevTools client of the tests

from browser import CHROMIUM, Browser  # noqa: E402

from pnpcam.app.reporting import report_text  # noqa: E402
from pnpcam.job import build_job  # noqa: E402
from pnpcam.machine.profile import load_profile  # noqa: E402
from pnpcam.plan.planner import plan  # noqa: E402
from pnpcam.plan.scene import SceneOptions, make_scene  # noqa: E402
from pnpcam.resources import bundled_sample  # noqa: E402
from pnpcam.verify.simulate import verify_program  # noqa: E402
from pnpcam.voxel.io import RasterSpec, load_structure  # noqa: E402

MOVE = 700


def main() -> None:
    if CHROMIUM is None:
        sys.exit("needs chromium (Debian: apt-get install chromium)")
    prof = load_profile("grbl-gantry")
    spec = RasterSpec(pitch_mm=prof.part_mm)
    sc = make_scene(load_structure(bundled_sample("wall"), spec), load_structure(bundled_sample("pyramid"), spec),
                    SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    p = plan(sc, "los")
    job = build_job(p, prof)
    html = report_text("wall -> pyramid (LOS)", p, job.toolpath, job.timing, prof,
                       verify_program(job.program.text, prof, p))
    with tempfile.TemporaryDirectory() as d:
        page = Path(d) / "job.html"
        page.write_text(html, encoding="utf-8")
        b = Browser(1280, 1200)
        try:
            b.goto(page)
            b.wait_for("document.body?.getAttribute('data-rendered')")
            b.evaluate(f"(() => {{ const s = document.getElementById('move'); s.value = '{MOVE}';"
                       " s.dispatchEvent(new Event('input')); return true; })()")
            b.wait_for(f"document.body.getAttribute('data-rendered') === '{MOVE}'")
            b.pump(0.5)
            png = b.screenshot()
        finally:
            b.close()
    out = ROOT / "docs" / "img" / "report.png"
    out.write_bytes(png)
    print(f"wrote {out} ({len(png):,} bytes)")


if __name__ == "__main__":
    main()
