"""The whole job as a short animation (pure: a plan in, GIF bytes out).

Whatever the job's size the animation has ``n_frames`` frames (fewer only for jobs with fewer
moves): frame ``f`` shows the world after ``round(f · n_moves / (n_frames − 1))`` moves, the parts
placed since the previous frame in red, parts that still have to move in green, parts in place
in grey; the stock is the gauge under the picture, as on the stage sheet. Each frame shows
``frame_ms`` and the last one ``hold_ms``, so a job plays in a few seconds.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pnpcam.plan.planner import Plan
from pnpcam.render.isometric import draw_cells, extent_px, pillow
from pnpcam.render.stages import BLUE, EMPTY, GREEN, GREY, INK, RED, stock_mask

#: the colours of a frame
LEGEND = ((RED, "just placed"), (GREEN, "moves later"), (GREY, "in place"))

if TYPE_CHECKING:
    from PIL import Image as PILImage


@dataclass(frozen=True)
class Animation:
    """How the job is played.

    Attributes:
        n_frames: frames (at least 2).
        width_px: aimed width of a frame; the part size follows from it (1 to 16 px).
        frame_ms, hold_ms: duration of each frame and of the last one.
    """

    n_frames: int = 40
    width_px: int = 480
    frame_ms: int = 100
    hold_ms: int = 1500


def frame_moves(n_moves: int, n_frames: int) -> list[int]:
    """Moves done at each frame: from 0 to ``n_moves``, evenly spaced, no frame repeated."""
    f = max(2, min(n_frames, n_moves + 1))
    return sorted({round(i * n_moves / (f - 1)) for i in range(f)})


def frames(plan: Plan, anim: Animation = Animation(), title: str | None = None) -> list[PILImage.Image]:
    """The frames as RGB images of one size; each frame's caption names the move and its stage.
    With a ``title``, each is under the strip of :func:`pnpcam.render.header.with_header` (the
    title, the axes, the part size)."""
    from pnpcam.render.header import with_header

    image, image_draw, image_font = pillow()
    font = image_font.load_default()
    seq = plan.sequence
    stock = stock_mask(plan)
    final = plan.world_final()
    world = plan.world_initial()
    build = np.argwhere((world | final) & ~stock).astype(np.int64)
    every = np.concatenate([build, seq.places[~stock[tuple(seq.places.T)]]]) if len(seq) else build
    e1 = extent_px(every, 1.0)
    cell_px = float(np.clip(anim.width_px / max(e1[2] - e1[0], 1.0), 1.0, 16.0))
    box = extent_px(every, cell_px)
    pad, line_h = 8, 14
    w = max(int(np.ceil(box[2] - box[0])) + 1 + 2 * pad, 300)  # room for the caption and legend
    has_stock = bool(stock.any())
    h = pad + 2 * line_h + 4 + int(np.ceil(box[3] - box[1])) + 1 + (16 + line_h if has_stock else 0) + pad
    cap = int(stock.sum())
    out = []
    done = 0
    for m in frame_moves(len(seq), anim.n_frames):
        fresh = np.zeros(plan.grid_shape, dtype=bool)
        for p, q in zip(seq.picks[done:m].tolist(), seq.places[done:m].tolist(), strict=True):
            world[tuple(p)] = False
            world[tuple(q)] = True
            fresh[tuple(q)] = True
        fresh &= world
        done = m
        cells = np.argwhere(world & ~stock).astype(np.int64)
        c = (cells[:, 0], cells[:, 1], cells[:, 2])
        colour = np.empty((len(cells), 3), dtype=np.uint8)
        colour[:] = GREY
        colour[~final[c]] = GREEN
        colour[fresh[c]] = RED
        img: PILImage.Image = image.new("RGB", (w, h), (255, 255, 255))
        draw = image_draw.Draw(img)
        stage = f" · stage {int(seq.stages[m - 1])} of {plan.n_stages}" if m > 0 else " · the start"
        draw.text((pad, pad), f"after move {m:,} of {len(seq):,} ({m / max(len(seq), 1) * 100:.0f} %){stage}",
                  fill=INK, font=font)
        x = pad
        for col, label in LEGEND:
            draw.rectangle((x, pad + line_h + 2, x + 9, pad + line_h + 11), fill=col)
            draw.text((x + 13, pad + line_h), label, fill=INK, font=font)
            x += 13 + int(font.getlength(label)) + 12
        top = pad + 2 * line_h + 4
        draw_cells(img, cells, colour, (pad - box[0], top - box[1]), cell_px)
        if has_stock:
            present = int((world & stock).sum())
            gy = h - pad - line_h - 12
            draw.rectangle((pad, gy, w - pad - 1, gy + 7), fill=EMPTY)
            full = pad + round((w - 2 * pad) * present / cap)
            if full > pad:
                draw.rectangle((pad, gy, full - 1, gy + 7), fill=BLUE)
            draw.text((pad, gy + 10), f"stock {present:,}/{cap:,} parts", fill=INK, font=font)
        out.append(img if title is None else with_header(img, title, plan.pitch_mm))
    return out


def gif(plan: Plan, anim: Animation = Animation(), title: str | None = None) -> bytes:
    """The animation as GIF bytes (loops forever); a ``title`` heads every frame (see :func:`frames`)."""
    fs = frames(plan, anim, title)
    buf = io.BytesIO()
    durations = [anim.frame_ms] * (len(fs) - 1) + [anim.hold_ms]
    fs[0].save(buf, format="GIF", save_all=True, append_images=fs[1:], duration=durations, loop=0)
    return buf.getvalue()
