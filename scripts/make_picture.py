"""Render the README picture (docs/img/wall-to-pyramid.png) with numpy only.

    python scripts/make_picture.py

Three isometric views: the source (wall), the aligned classification — movers green, voids
yellow, kept parts grey, as in the paper's Fig. 2 — and the destination (pyramid).
"""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pnpcam.plan.scene import SceneOptions, make_scene  # noqa: E402
from pnpcam.resources import sample_path  # noqa: E402
from pnpcam.voxel.io import RasterSpec, load_structure  # noqa: E402

S = 7  # pixels per cell edge


def project(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = (x - y) * S * 0.866
    v = (x + y) * S * 0.5 - z * S
    return u, v


def fill(img: np.ndarray, poly: np.ndarray, colour: np.ndarray) -> None:
    """Fill a convex polygon (k, 2) in pixel coordinates."""
    x0, y0 = np.floor(poly.min(axis=0)).astype(int)
    x1, y1 = np.ceil(poly.max(axis=0)).astype(int)
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
    inside = np.ones(gx.shape, bool)
    k = len(poly)
    area = sum(poly[i, 0] * poly[(i + 1) % k, 1] - poly[(i + 1) % k, 0] * poly[i, 1] for i in range(k))
    sgn = 1 if area > 0 else -1
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        inside &= sgn * ((b[0] - a[0]) * (gy - a[1]) - (b[1] - a[1]) * (gx - a[0])) >= 0
    ys, xs = np.nonzero(inside)
    ys, xs = ys + y0, xs + x0
    ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
    img[ys[ok], xs[ok]] = colour


def render(cells: np.ndarray, colours: np.ndarray, size: tuple[int, int], shift: tuple[float, float]) -> np.ndarray:
    img = np.full((size[1], size[0], 3), 255, np.uint8)
    order = np.lexsort((cells[:, 2], cells[:, 0] + cells[:, 1]))  # back to front, bottom to top
    shade = np.array([1.0, 0.78, 0.6])
    for n in order:
        x, y, z = cells[n]
        c = colours[n].astype(float)
        faces = [  # top, left (+y side), right (+x side)
            [(x, y, z + 1), (x + 1, y, z + 1), (x + 1, y + 1, z + 1), (x, y + 1, z + 1)],
            [(x, y + 1, z), (x + 1, y + 1, z), (x + 1, y + 1, z + 1), (x, y + 1, z + 1)],
            [(x + 1, y, z), (x + 1, y + 1, z), (x + 1, y + 1, z + 1), (x + 1, y, z + 1)],
        ]
        for f, sh in zip(faces, shade, strict=True):
            p = np.array(f, float)
            u, v = project(p[:, 0], p[:, 1], p[:, 2])
            fill(img, np.stack([u + shift[0], v + shift[1]], axis=1), (c * sh).astype(np.uint8))
    return img


def write_png(path: Path, img: np.ndarray) -> None:
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    path.write_bytes(png)


def main() -> None:
    spec = RasterSpec(pitch_mm=10.0)
    src = load_structure(sample_path("wall"), spec)
    dst = load_structure(sample_path("pyramid"), spec)
    sc = make_scene(src, dst, SceneOptions())
    s, d = sc.source, sc.destination
    grey, green, yellow, blue = (np.array(c) for c in ((170, 170, 170), (60, 170, 80), (240, 200, 40), (90, 130, 200)))
    panels = []
    for occ, colour_of in (
        (s, lambda m, v, o: blue),
        (s | d, lambda m, v, o: green if m else (yellow if v else grey)),
        (d, lambda m, v, o: blue),
    ):
        cells = np.argwhere(occ)
        cols = np.array([colour_of(s[tuple(c)] and not d[tuple(c)], d[tuple(c)] and not s[tuple(c)], True) for c in cells])
        panels.append(render(cells, cols, (430, 400), (215, 170)))
    gap = np.full((400, 20, 3), 255, np.uint8)
    img = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
    out = ROOT / "docs" / "img" / "wall-to-pyramid.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_png(out, img)
    print(f"wrote {out} ({img.shape[1]}×{img.shape[0]})")


if __name__ == "__main__":
    main()
