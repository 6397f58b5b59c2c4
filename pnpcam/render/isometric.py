"""Isometric voxel drawing with Pillow (pure: arrays in, an in-memory image out).

A cell ``[i, j, k]`` is a unit cube. The view looks down from +x, +y, +z, so the visible faces
are a cube's top (+z), +y and +x faces, drawn back to front (painter's order) and only where
no neighbouring cell covers them.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pnpcam.errors import RenderError

if TYPE_CHECKING:
    from PIL import Image as PILImage

#: brightness of the top, +y and +x faces
SHADE = (1.0, 0.78, 0.6)


def pillow() -> tuple[ModuleType, ModuleType, ModuleType]:
    """``(Image, ImageDraw, ImageFont)`` from Pillow, or a RenderError saying how to get it."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise RenderError('pictures need Pillow: pip install "pnpcam[preview]"') from exc
    return Image, ImageDraw, ImageFont


def _project(p: npt.NDArray[np.float64], cell_px: float) -> npt.NDArray[np.float64]:
    """``(..., 3)`` cell coordinates -> ``(..., 2)`` pixel offsets (u right, v down)."""
    u = (p[..., 0] - p[..., 1]) * cell_px * 0.866
    v = (p[..., 0] + p[..., 1]) * cell_px * 0.5 - p[..., 2] * cell_px
    return np.stack([u, v], axis=-1)


def _faces(cells: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """Corner coordinates of the top, +y and +x faces: ``float64 (n, 3, 4, 3)``."""
    x, y, z = (cells[:, a, None].astype(np.float64) for a in range(3))
    top = np.stack([np.c_[x, y, z + 1], np.c_[x + 1, y, z + 1], np.c_[x + 1, y + 1, z + 1], np.c_[x, y + 1, z + 1]], 1)
    py = np.stack([np.c_[x, y + 1, z], np.c_[x + 1, y + 1, z], np.c_[x + 1, y + 1, z + 1], np.c_[x, y + 1, z + 1]], 1)
    px = np.stack([np.c_[x + 1, y, z], np.c_[x + 1, y + 1, z], np.c_[x + 1, y + 1, z + 1], np.c_[x + 1, y, z + 1]], 1)
    return np.stack([top, py, px], axis=1)


def _exposed(cells: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
    """Which of each cell's top, +y and +x faces no other cell covers: ``bool (n, 3)``."""
    lo = cells.min(axis=0)
    c = cells - lo
    occ = np.zeros(tuple(int(v) + 2 for v in c.max(axis=0)), dtype=bool)  # one spare layer per axis
    occ[c[:, 0], c[:, 1], c[:, 2]] = True
    i, j, k = c[:, 0], c[:, 1], c[:, 2]
    return np.stack([~occ[i, j, k + 1], ~occ[i, j + 1, k], ~occ[i + 1, j, k]], axis=1)


def extent_px(cells: npt.NDArray[np.int64], cell_px: float) -> tuple[float, float, float, float]:
    """Pixel bounding box ``(u0, v0, u1, v1)`` of the drawn cells (before any offset)."""
    if len(cells) == 0:
        return (0.0, 0.0, 1.0, 1.0)
    uv = _project(_faces(cells).reshape(-1, 3), cell_px)
    return (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))


def draw_cells(img: PILImage.Image, cells: npt.NDArray[np.int64], colours: npt.NDArray[np.uint8],
               offset_px: tuple[float, float], cell_px: float) -> None:
    """Draw ``cells`` (``int64 (n, 3)``) in ``colours`` (``uint8 (n, 3)`` RGB) onto ``img``,
    cell ``[0, 0, 0]``'s corner at ``offset_px``."""
    _, image_draw, _ = pillow()
    if len(cells) == 0:
        return
    draw = image_draw.Draw(img)
    vis = _exposed(cells)
    surface = vis.any(axis=1)  # cells with no face showing draw nothing: skip them
    cells, colours, vis = cells[surface], colours[surface], vis[surface]
    order = np.lexsort((cells[:, 2], cells[:, 0] + cells[:, 1]))  # back to front, bottom up
    cells, colours, vis = cells[order], colours[order], vis[order]
    uv = _project(_faces(cells), cell_px) + np.asarray(offset_px)
    for n in range(len(cells)):
        for f in range(3):
            if vis[n, f]:
                rgb = tuple(int(c * SHADE[f]) for c in colours[n])
                draw.polygon([tuple(p) for p in uv[n, f].tolist()], fill=rgb)
