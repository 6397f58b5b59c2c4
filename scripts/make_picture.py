"""Render the README pictures with pnpcam's own renderer (needs the ``preview`` extra).

    pip install -e ".[preview]"
    python scripts/make_picture.py

docs/img/wall-to-pyramid.png: three isometric views — the source (wall), the aligned
classification (movers green, voids yellow, kept parts grey, as in the paper's Fig. 2) and the
destination (pyramid).  docs/img/wall-to-pyramid-stages.png: the LOS plan stage by stage
(`pnpcam preview`, as in the paper's Fig. 10).  docs/img/wall-to-pyramid.gif: the same plan
as an animation (`pnpcam preview --gif`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pnpcam.plan.planner import plan  # noqa: E402
from pnpcam.plan.scene import SceneOptions, make_scene  # noqa: E402
from pnpcam.render.animation import gif  # noqa: E402
from pnpcam.render.isometric import draw_cells, extent_px, pillow  # noqa: E402
from pnpcam.render.stages import sheet  # noqa: E402
from pnpcam.resources import bundled_sample  # noqa: E402
from pnpcam.voxel.io import RasterSpec, load_structure  # noqa: E402

CELL_PX = 7.0
GREY, GREEN, YELLOW, BLUE = (170, 170, 170), (60, 170, 80), (240, 200, 40), (90, 130, 200)


def main() -> None:
    image, _, _ = pillow()
    spec = RasterSpec(pitch_mm=10.0)
    sc = make_scene(load_structure(bundled_sample("wall"), spec), load_structure(bundled_sample("pyramid"), spec),
                    SceneOptions())
    s, d = sc.source, sc.destination
    views = []
    for occ in (s, s | d, d):
        cells = np.argwhere(occ).astype(np.int64)
        c = (cells[:, 0], cells[:, 1], cells[:, 2])
        colours = np.empty((len(cells), 3), dtype=np.uint8)
        if occ is s or occ is d:
            colours[:] = BLUE
        else:
            colours[:] = GREY
            colours[s[c] & ~d[c]] = GREEN
            colours[d[c] & ~s[c]] = YELLOW
        views.append((cells, colours))
    box = extent_px(np.argwhere(s | d).astype(np.int64), CELL_PX)
    w, h, gap = int(box[2] - box[0]) + 20, int(box[3] - box[1]) + 20, 20
    img = image.new("RGB", (3 * w + 2 * gap, h), (255, 255, 255))
    for n, (cells, colours) in enumerate(views):
        draw_cells(img, cells, colours, (n * (w + gap) + 10 - box[0], 10 - box[1]), CELL_PX)
    out = ROOT / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    img.save(out / "wall-to-pyramid.png")
    los = plan(sc, "los")
    stages = sheet(los, max_panels=8, cell_px=5.0)
    stages.save(out / "wall-to-pyramid-stages.png")
    (out / "wall-to-pyramid.gif").write_bytes(gif(los))
    print(f"wrote {out / 'wall-to-pyramid.png'} {img.size} and {out / 'wall-to-pyramid-stages.png'} {stages.size}")


if __name__ == "__main__":
    main()
