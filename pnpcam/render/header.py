"""The strip on top of every picture (pure): a title and the axes of the isometric view.

The stage sheet and each frame of the animation get the same strip: the job in words (what,
from what to what, on which machine) on the left, and on the right the directions of X, Y and
Z as the isometric view draws them (:func:`pnpcam.render.isometric._project`) with the part
size, so a reader can tell which way the structure faces and how large it is.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pnpcam.render.isometric import pillow

if TYPE_CHECKING:
    from PIL import Image as PILImage

INK = (40, 40, 40)
#: the pixel direction of +X, +Y and +Z in the isometric view (u right, v down), per unit
AXIS_DIRS = (("X", (0.866, 0.5)), ("Y", (-0.866, 0.5)), ("Z", (0.0, -1.0)))
AXIS_PX = 22


def _arrow(draw: Any, o: tuple[float, float], d: tuple[float, float], label: str, font: Any) -> None:
    tip = (o[0] + d[0] * AXIS_PX, o[1] + d[1] * AXIS_PX)
    draw.line([o, tip], fill=INK, width=2)
    # the head: two short strokes back from the tip
    for sx, sy in ((d[0] * 0.8 - d[1] * 0.45, d[1] * 0.8 + d[0] * 0.45),
                   (d[0] * 0.8 + d[1] * 0.45, d[1] * 0.8 - d[0] * 0.45)):
        draw.line([tip, (tip[0] - sx * 6, tip[1] - sy * 6)], fill=INK, width=2)
    draw.text((tip[0] + d[0] * 4 - 3, tip[1] + d[1] * 4 - 6), label, fill=INK, font=font)


def with_header(img: PILImage.Image, title: str, part_mm: float | None = None) -> PILImage.Image:
    """``img`` with the strip on top: ``title`` on the left (may be empty), the X/Y/Z triad and
    ``"parts: {part_mm} mm"`` on the right.  Returns a new RGB image."""
    image, image_draw, image_font = pillow()
    font = image_font.load_default()
    strip_h = 2 * AXIS_PX + 14
    scale = "" if part_mm is None else f"parts: {part_mm:g} mm cubes"
    scale_w = int(font.getlength(scale)) if scale else 0
    triad_w = 2 * AXIS_PX + 24
    title_w = int(font.getlength(title)) if title else 0
    w = max(img.width, 10 + title_w + 20 + scale_w + 10 + triad_w)
    out: PILImage.Image = image.new("RGB", (w, img.height + strip_h), (255, 255, 255))
    out.paste(img, (0, strip_h))
    draw = image_draw.Draw(out)
    if title:
        draw.text((10, 8), title, fill=INK, font=font)
    o = (w - AXIS_PX - 14, AXIS_PX + 6)
    for label, d in AXIS_DIRS:
        _arrow(draw, o, d, label, font)
    if scale:
        draw.text((w - triad_w - scale_w - 6, strip_h - 18), scale, fill=INK, font=font)
    return out
