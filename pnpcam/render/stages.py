"""The stage sheet: a plan drawn stage by stage, as in the paper's Fig. 10 (pure).

Each panel shows the world at the start of a group of stages: the parts those stages pick in
red, parts that move later in green, parts already where they belong in grey, and the stock
in blue. The last panel shows the finished structure. Plans with more stages than panels
(GSS and RSS have one stage per move) are grouped into equal runs of stages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pnpcam.plan.planner import Plan
from pnpcam.render.isometric import draw_cells, extent_px, pillow

if TYPE_CHECKING:
    from PIL import Image as PILImage

RED = (215, 60, 50)
GREEN = (60, 170, 80)
GREY = (175, 175, 175)
BLUE = (90, 130, 200)


@dataclass(frozen=True)
class Panel:
    """One picture of the sheet.

    Attributes:
        title: caption, e.g. ``"stages 1-3 · 412 moves"``.
        cells: ``int64 (n, 3)`` occupied cells at the start of the panel's stages.
        colours: ``uint8 (n, 3)`` RGB per cell.
    """

    title: str
    cells: npt.NDArray[np.int64]
    colours: npt.NDArray[np.uint8]


def panels(plan: Plan, max_panels: int = 12) -> list[Panel]:
    """The panels of ``plan``'s sheet: at most ``max_panels`` (≥ 2) including the result."""
    seq = plan.sequence
    n_st = plan.n_stages
    groups = max(1, min(n_st, max_panels - 1))
    # stage s (1-based) belongs to group floor((s - 1) * groups / n_st)
    group_of_move = ((seq.stages - 1) * groups) // max(n_st, 1)
    final = plan.world_final()
    stock = np.zeros(plan.grid_shape, dtype=bool)
    for cells in (plan.stock_initial, plan.stock_final):
        if len(cells):
            stock[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    world = plan.world_initial()
    out = []
    for g in range(groups):
        sel = group_of_move == g
        if not sel.any():
            continue
        cells = np.argwhere(world).astype(np.int64)
        colour = np.empty((len(cells), 3), dtype=np.uint8)
        now = np.zeros(plan.grid_shape, dtype=bool)
        picks = seq.picks[sel]
        now[picks[:, 0], picks[:, 1], picks[:, 2]] = True
        c = (cells[:, 0], cells[:, 1], cells[:, 2])
        colour[:] = GREY
        colour[~final[c]] = GREEN
        colour[stock[c] & final[c]] = BLUE
        colour[now[c]] = RED
        stages = np.unique(seq.stages[sel])
        span = f"stage {stages[0]}" if len(stages) == 1 else f"stages {stages[0]}-{stages[-1]}"
        out.append(Panel(f"{span} of {n_st} · {int(sel.sum())} moves", cells, colour))
        for p, q in zip(seq.picks[sel].tolist(), seq.places[sel].tolist(), strict=True):
            world[tuple(p)] = False
            world[tuple(q)] = True
    cells = np.argwhere(world).astype(np.int64)
    colour = np.empty((len(cells), 3), dtype=np.uint8)
    colour[:] = GREY
    colour[stock[cells[:, 0], cells[:, 1], cells[:, 2]]] = BLUE
    out.append(Panel(f"done: {plan.n_moves} moves, cost {plan.cost}", cells, colour))
    return out


def sheet(plan: Plan, max_panels: int = 12, cell_px: float = 6.0, columns: int = 4) -> PILImage.Image:
    """The stage sheet of ``plan`` as an RGB image (in memory; the CLI writes it)."""
    image, image_draw, image_font = pillow()
    ps = panels(plan, max_panels)
    everything = np.argwhere(plan.world_initial() | plan.world_final()).astype(np.int64)
    # one frame for all panels: the union of what ever stands, so panels line up
    box = extent_px(np.concatenate([everything] + [p.cells for p in ps]), cell_px)
    pad, title_h = 10, 16
    w = int(box[2] - box[0]) + 2 * pad
    h = int(box[3] - box[1]) + 2 * pad + title_h
    cols = min(columns, len(ps))
    rows = -(-len(ps) // cols)
    img: PILImage.Image = image.new("RGB", (cols * w, rows * h), (255, 255, 255))
    draw = image_draw.Draw(img)
    font = image_font.load_default()
    for n, p in enumerate(ps):
        x0, y0 = (n % cols) * w, (n // cols) * h
        draw.text((x0 + pad, y0 + 3), p.title, fill=(40, 40, 40), font=font)
        draw_cells(img, p.cells, p.colours, (x0 + pad - box[0], y0 + pad + title_h - box[1]), cell_px)
    return img
