"""Generate the eight sample meshes of the paper's Table 1 into ``samples/`` (deterministic).

    pip install -e ".[samples]"    # trimesh + manifold3d for the boolean unions
    python scripts/make_samples.py

Each model is a solid standing on z = 0 with no overhang (every one is a height field, so a
vacuum gripper can build it), scaled so that it rasterizes to about 2,400 parts at the default
10 mm pitch.  Output: binary STL, millimetres, z up.
"""

from __future__ import annotations

import hashlib
import math
import sys
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pnpcam.voxel.rasterize import rasterize  # noqa: E402

TARGET = 2400
PITCH = 10.0


def box(ex: float, ey: float, ez: float, at: tuple[float, float] = (0.0, 0.0), z0: float = 0.0) -> trimesh.Trimesh:
    b = trimesh.creation.box((ex, ey, ez))
    b.apply_translation((at[0], at[1], z0 + ez / 2))
    return b


def union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(parts, engine="manifold")


def halfspace_cut(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """Keep z ≥ 0."""
    big = box(4000, 4000, 2000)
    return trimesh.boolean.intersection([m, big], engine="manifold")


def wall() -> trimesh.Trimesh:
    return box(300, 50, 160)


def cube() -> trimesh.Trimesh:
    return box(130, 130, 140)


def pyramid() -> trimesh.Trimesh:
    b, h = 240.0, 125.0
    v = np.array([[-b / 2, -b / 2, 0], [b / 2, -b / 2, 0], [b / 2, b / 2, 0], [-b / 2, b / 2, 0], [0, 0, h]])
    return trimesh.convex.convex_hull(v)


def half_ellipsoid(a: float, b: float, c: float, at: tuple[float, float], angle: float) -> trimesh.Trimesh:
    s = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    s.apply_scale((a, b, c))
    s.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
    s.apply_translation((at[0], at[1], 0))
    return halfspace_cut(s)


def starfish() -> trimesh.Trimesh:
    parts = [half_ellipsoid(45, 45, 40, (0, 0), 0.0)]
    for n in range(5):
        ang = 2 * math.pi * n / 5 + math.pi / 2
        r = 70.0
        parts.append(half_ellipsoid(85, 26, 32, (r * math.cos(ang), r * math.sin(ang)), ang))
    return union(parts)


def igloo() -> trimesh.Trimesh:
    dome = half_ellipsoid(100, 100, 95, (0, 0), 0.0)
    tunnel = trimesh.creation.cylinder(radius=38, height=70, sections=48)
    tunnel.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
    tunnel.apply_translation((110, 0, 0))
    return union([dome, halfspace_cut(tunnel)])


def castle() -> trimesh.Trimesh:
    parts = [box(200, 200, 50)]
    # curtain walls on the rim, with merlons on top
    for sx, sy, ex, ey in ((0, 90, 200, 20), (0, -90, 200, 20), (90, 0, 20, 200), (-90, 0, 20, 200)):
        parts.append(box(ex, ey, 30, (sx, sy), 50))
    for t in range(-80, 81, 40):
        for sx, sy in ((t, 90), (t, -90), (90, t), (-90, t)):
            parts.append(box(20, 20, 12, (sx, sy), 80))
    for cx in (-95, 95):
        for cy in (-95, 95):
            tw = trimesh.creation.cylinder(radius=26, height=110, sections=48)
            tw.apply_translation((cx, cy, 55))
            parts.append(tw)
    keep = trimesh.creation.cylinder(radius=35, height=85, sections=48)
    keep.apply_translation((0, 0, 42.5))
    parts.append(keep)
    return union(parts)


def stairs() -> trimesh.Trimesh:
    steps = 10
    run, rise, width = 30.0, 25.0, 110.0
    parts = [box(run, width, rise * (n + 1), (n * run, 0)) for n in range(steps)]
    return union(parts)


def eiger() -> trimesh.Trimesh:
    """A mountain height field: a steep main peak with a north face, a ridge and a shoulder."""
    n = 40
    half = 150.0
    xs = np.linspace(-half, half, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    h = (
        160 * np.exp(-(((gx + 10) / 55) ** 2 + ((gy - 5) / 70) ** 2))
        + 70 * np.exp(-(((gx - 60) / 45) ** 2 + ((gy + 40) / 40) ** 2))
        + 35 * np.exp(-(((gx + 40) / 90) ** 2 + ((gy + 60) / 35) ** 2))
    )
    h = np.maximum(h, 1.0)
    return heightfield(xs, h)


def heightfield(xs: np.ndarray, h: np.ndarray) -> trimesh.Trimesh:
    """A closed mesh over the square grid ``xs × xs`` with top heights ``h`` (> 0) and a flat base."""
    n = len(xs) - 1
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    top = np.stack([gx, gy, h], axis=-1).reshape(-1, 3)
    bot = np.stack([gx, gy, np.zeros_like(h)], axis=-1).reshape(-1, 3)
    verts = np.concatenate([top, bot])
    off = (n + 1) ** 2

    def vid(i: int, j: int, bottom: bool = False) -> int:
        return i * (n + 1) + j + (off if bottom else 0)

    faces = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            faces += [(a, b, c), (a, c, d)]
            a, b, c, d = (vid(i, j, True), vid(i + 1, j, True), vid(i + 1, j + 1, True), vid(i, j + 1, True))
            faces += [(a, c, b), (a, d, c)]
    ring = [(i, 0) for i in range(n)] + [(n, j) for j in range(n)]
    ring += [(i, n) for i in range(n, 0, -1)] + [(0, j) for j in range(n, 0, -1)]
    for (i0, j0), (i1, j1) in zip(ring, ring[1:] + ring[:1], strict=True):
        t0, t1, b0, b1 = vid(i0, j0), vid(i1, j1), vid(i0, j0, True), vid(i1, j1, True)
        faces += [(b0, b1, t1), (b0, t1, t0)]
    m = trimesh.Trimesh(verts, np.array(faces), process=True)
    if m.volume < 0:
        m.invert()
    return m


MODELS = {
    "wall": wall,
    "pyramid": pyramid,
    "starfish": starfish,
    "cube": cube,
    "igloo": igloo,
    "castle": castle,
    "stairs": stairs,
    "eiger": eiger,
}

#: boxes are left at their designed size (their counts are exact); the rest are scaled
EXACT = {"wall", "cube"}


def count(m: trimesh.Trimesh) -> int:
    return int(rasterize(m.vertices, m.faces, PITCH).sum())


def main() -> None:
    out = ROOT / "samples"
    out.mkdir(exist_ok=True)
    for name, make in MODELS.items():
        m = make()
        if name not in EXACT:
            for _ in range(3):
                m.apply_scale((TARGET / count(m)) ** (1 / 3))
        m.vertices -= m.bounds[0] * np.array([1.0, 1.0, 1.0])  # min corner at the origin
        m.vertices = np.round(m.vertices, 4)
        assert m.is_watertight, name
        data = m.export(file_type="stl")
        assert isinstance(data, bytes), name
        (out / f"{name}.stl").write_bytes(data)
        print(f"{name:9s} {count(m):5d} parts  {len(m.faces):6d} triangles  sha256 {hashlib.sha256(data).hexdigest()[:12]}")


if __name__ == "__main__":
    main()
