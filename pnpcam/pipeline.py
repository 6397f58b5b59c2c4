"""Composition of the pure stages into jobs used by the CLI and the benchmarks.

``load_pair`` reads files (resource loading); the stages after it are pure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pnpcam.resources import resolve_structure
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.io import RasterSpec, load_structure

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class LoadOptions:
    """How to turn two structure arguments into grids.

    Attributes:
        raster: rasterization spec for meshes (pitch or voxel target).
        fill_overhangs: fill the cells under overhangs of both structures.
    """

    raster: RasterSpec = field(default_factory=lambda: RasterSpec(pitch_mm=10.0))
    fill_overhangs: bool = False


@dataclass(frozen=True)
class Loaded:
    """Two grids and what loading did to them (notes for the user)."""

    source: VoxelGrid
    destination: VoxelGrid
    notes: tuple[str, ...]


def load_pair(source: str, dest: str, opts: LoadOptions, progress: Progress = _quiet) -> Loaded:
    """Read and rasterize both structures (file names or sample names)."""
    grids: list[VoxelGrid] = []
    notes: list[str] = []
    for role, arg in (("source", source), ("destination", dest)):
        path: Path = resolve_structure(arg)
        progress(f"rasterizing {role} {arg}")
        g = load_structure(path, opts.raster)
        if opts.fill_overhangs:
            g, added = g.with_overhangs_filled()
            if added:
                notes.append(f"--fill-overhangs added {added} parts under overhangs of {role} {g.name}")
        grids.append(g)
    return Loaded(grids[0], grids[1], tuple(notes))
