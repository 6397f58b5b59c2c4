"""The stage sheet: a plan drawn stage by stage, as in the paper's Fig. 10 (pure).

Each panel shows the world at the start of a group of stages: the parts those stages pick in
red, parts that move later in green, parts already where they belong in grey, and the stock
in blue. The last panel shows the finished structure. Plans with more stages than panels
(GSS and RSS have one stage per move) are grouped into equal runs of stages.

The sheet carries its own legend, and the stock is drawn compactly: not as the parts it holds
(a big job's stock would fill most of the picture) but as a gauge under each panel, filled in
proportion to the stock parts present, the part picked from it in those stages in red. The
layout (:func:`layout`) sizes every panel to its caption, so no text overlaps at any cell size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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
INK = (40, 40, 40)
EMPTY = (228, 228, 228)

#: the legend drawn on every sheet: colour and meaning
LEGEND = ((RED, "picked in these stages"), (GREEN, "moves later"), (GREY, "in place"),
          (BLUE, "stock (gauge: parts in stock)"))

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 pixels (x1, y1 exclusive)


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
    stock = stock_mask(plan)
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


def stock_mask(plan: Plan) -> npt.NDArray[np.bool_]:
    """``bool (NX, NY, NZ)``: the cells of the stock (filled at the start or at the end)."""
    stock = np.zeros(plan.grid_shape, dtype=bool)
    for cells in (plan.stock_initial, plan.stock_final):
        if len(cells):
            stock[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return stock


@dataclass(frozen=True)
class Gauge:
    """The stock of one panel: ``present`` parts of ``capacity`` places, ``picked`` of them red."""

    present: int
    picked: int
    capacity: int

    @property
    def text(self) -> str:
        return f"stock {self.present:,}/{self.capacity:,} parts" + (f", {self.picked:,} picked" if self.picked else "")


@dataclass(frozen=True)
class Layout:
    """Where everything of the sheet goes, in pixels (see :func:`layout`).

    Attributes:
        size: ``(width, height)`` of the sheet.
        legend: ``(swatch box, text box, label)`` per legend entry.
        titles, views, gauges, gauge_texts: one box per panel (gauge boxes empty without stock).
        view_offset: pixel position of cell ``[0, 0, 0]``'s corner in each view box.
    """

    size: tuple[int, int]
    legend: tuple[tuple[Box, Box, str], ...]
    titles: tuple[Box, ...]
    views: tuple[Box, ...]
    gauges: tuple[Box, ...]
    gauge_texts: tuple[Box, ...]
    view_offset: tuple[tuple[float, float], ...]

    def text_boxes(self) -> list[Box]:
        return [t for _, t, _ in self.legend] + list(self.titles) + [b for b in self.gauge_texts if b[2] > b[0]]


def _text_size(font: Any, text: str) -> tuple[int, int]:
    _, _, x1, y1 = font.getbbox(text)
    return int(np.ceil(x1)), int(np.ceil(y1))


def layout(plan: Plan, ps: list[Panel], font: Any, cell_px: float = 6.0, columns: int = 4) -> Layout:
    """The sheet's boxes: the legend on top (wrapped to the sheet's width), then a grid of panels,
    each as wide as its view, its caption and its gauge caption, whichever is widest."""
    stock = stock_mask(plan)
    pad, gap = 10, 4
    line_h = max(_text_size(font, "Ag")[1], 8) + 2
    has_stock = bool(stock.any())
    # one frame for all panels: the union of what ever stands outside the stock, so panels line up
    everything = np.argwhere((plan.world_initial() | plan.world_final()) & ~stock).astype(np.int64)
    build = [p.cells[~stock[p.cells[:, 0], p.cells[:, 1], p.cells[:, 2]]] for p in ps]
    box = extent_px(np.concatenate([everything, *build]), cell_px)
    view_w, view_h = int(np.ceil(box[2] - box[0])) + 1, int(np.ceil(box[3] - box[1])) + 1
    gauges = [_gauge(plan, p, stock) for p in ps]
    text_w = max([_text_size(font, p.title)[0] for p in ps]
                 + [_text_size(font, g.text)[0] for g in gauges if has_stock])
    w = max(view_w, text_w, 40) + 2 * pad
    gauge_h = (8 + gap + line_h) if has_stock else 0
    h = pad + line_h + gap + view_h + (gap + gauge_h if has_stock else 0) + pad
    cols = min(columns, len(ps))
    rows = -(-len(ps) // cols)
    sheet_w = cols * w
    # legend: entries left to right, wrapped; the sheet widens if one entry alone is wider
    entries = []
    x, y = pad, pad
    sw = line_h - 2
    for colour, label in LEGEND:
        if colour == BLUE and not has_stock:
            continue
        tw = _text_size(font, label)[0]
        ew = sw + 4 + tw
        if x > pad and x + ew > sheet_w - pad:
            x, y = pad, y + line_h + gap
        entries.append(((x, y + 1, x + sw, y + 1 + sw), (x + sw + 4, y, x + ew, y + line_h), label))
        x += ew + 16
        sheet_w = max(sheet_w, x - 16 + pad)
    top = y + line_h + pad
    titles, views, gboxes, gtexts, offsets = [], [], [], [], []
    for n in range(len(ps)):
        x0, y0 = (n % cols) * w, top + (n // cols) * h
        titles.append((x0 + pad, y0 + pad, x0 + pad + _text_size(font, ps[n].title)[0], y0 + pad + line_h))
        vy = y0 + pad + line_h + gap
        views.append((x0 + pad, vy, x0 + pad + view_w, vy + view_h))
        offsets.append((x0 + pad - box[0], vy - box[1]))
        if has_stock:
            gy = vy + view_h + gap
            gboxes.append((x0 + pad, gy, x0 + w - pad, gy + 8))
            gtexts.append((x0 + pad, gy + 8 + gap, x0 + pad + _text_size(font, gauges[n].text)[0], gy + 8 + gap + line_h))
        else:
            gboxes.append((x0, vy + view_h, x0, vy + view_h))
            gtexts.append((x0, vy + view_h, x0, vy + view_h))
    return Layout((sheet_w, top + rows * h), tuple(entries), tuple(titles), tuple(views), tuple(gboxes),
                  tuple(gtexts), tuple(offsets))


def _gauge(plan: Plan, p: Panel, stock: npt.NDArray[np.bool_]) -> Gauge:
    in_stock = stock[p.cells[:, 0], p.cells[:, 1], p.cells[:, 2]]
    red = (p.colours[in_stock] == np.array(RED, dtype=np.uint8)).all(axis=1)
    return Gauge(int(in_stock.sum()), int(red.sum()), int(stock.sum()))


def sheet(plan: Plan, max_panels: int = 12, cell_px: float = 6.0, columns: int = 4,
          title: str | None = None) -> PILImage.Image:
    """The stage sheet of ``plan`` as an RGB image (in memory; the CLI writes it); with a
    ``title``, under the strip of :func:`pnpcam.render.header.with_header` (the title, the axes,
    the part size)."""
    from pnpcam.render.header import with_header

    image, image_draw, image_font = pillow()
    ps = panels(plan, max_panels)
    font = image_font.load_default()
    lay = layout(plan, ps, font, cell_px, columns)
    stock = stock_mask(plan)
    img: PILImage.Image = image.new("RGB", lay.size, (255, 255, 255))
    draw = image_draw.Draw(img)
    for sw, tb, label in lay.legend:
        colour = next(c for c, t in LEGEND if t == label)
        draw.rectangle((sw[0], sw[1], sw[2] - 1, sw[3] - 1), fill=colour)
        draw.text((tb[0], tb[1]), label, fill=INK, font=font)
    for n, p in enumerate(ps):
        draw.text(lay.titles[n][:2], p.title, fill=INK, font=font)
        keep = ~stock[p.cells[:, 0], p.cells[:, 1], p.cells[:, 2]]
        draw_cells(img, p.cells[keep], p.colours[keep], lay.view_offset[n], cell_px)
        g = _gauge(plan, p, stock)
        if g.capacity:
            x0, y0, x1, y1 = lay.gauges[n]
            draw.rectangle((x0, y0, x1 - 1, y1 - 1), fill=EMPTY)
            full = x0 + round((x1 - x0) * g.present / g.capacity)
            red = x0 + round((x1 - x0) * g.picked / g.capacity)
            if full > x0:
                draw.rectangle((x0, y0, full - 1, y1 - 1), fill=BLUE)
            if red > x0:
                draw.rectangle((x0, y0, red - 1, y1 - 1), fill=RED)
            draw.text(lay.gauge_texts[n][:2], g.text, fill=INK, font=font)
    return img if title is None else with_header(img, title, plan.pitch_mm)
