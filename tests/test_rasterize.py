from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pnpcam.errors import InputError, VoxelizeError
from pnpcam.resources import SAMPLE_NAMES, sample_path
from pnpcam.voxel.io import RasterSpec, load_structure, read_mesh, voxelize
from pnpcam.voxel.rasterize import rasterize


def test_box_is_exact():
    m = trimesh.creation.box((13, 7, 5))
    occ = rasterize(m.vertices, m.faces, 1.0)
    assert occ.shape == (13, 7, 5) and occ.all()


def test_sphere_count_close_to_volume():
    m = trimesh.creation.icosphere(4, 10.0)
    occ = rasterize(m.vertices, m.faces, 1.0)
    assert abs(occ.sum() / m.volume - 1) < 0.02


def test_overlapping_shells_counted_once():
    a = trimesh.creation.box((4, 4, 4))
    b = trimesh.creation.box((4, 4, 4))
    b.apply_translation((2, 0, 0))
    both = trimesh.util.concatenate([a, b])
    occ = rasterize(both.vertices, both.faces, 1.0)
    assert occ.sum() == 6 * 4 * 4


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_samples_fill_ratio_and_size(name):
    p = sample_path(name)
    mesh = read_mesh(p)
    g = voxelize(mesh, RasterSpec(pitch_mm=10.0))
    ratio = g.count / (mesh.volume / 1000.0)
    print(f"{name}: {g.count} parts, filled/volume ratio {ratio:.3f}")
    assert 0.94 < ratio < 1.06
    assert 2200 <= g.count <= 2600
    assert len(g.floating_cells()) == 0


@pytest.mark.parametrize("name", SAMPLE_NAMES)
@pytest.mark.parametrize("target", [800, 2400, 5000])
def test_voxels_target_within_two_percent(name, target):
    g = voxelize(read_mesh(sample_path(name)), RasterSpec(voxels=target))
    assert abs(g.count - target) <= 0.02 * target


def test_memory_guard():
    m = trimesh.creation.box((1000, 1000, 1000))
    with pytest.raises(VoxelizeError, match="larger --pitch"):
        rasterize(m.vertices, m.faces, 1.0, max_cells=1_000_000)


def test_open_mesh_rejected(tmp_path: Path):
    m = trimesh.creation.box((10, 10, 10))
    top = np.flatnonzero(m.face_normals[:, 2] > 0.5)  # the two triangles of the top face
    m.update_faces(~np.isin(np.arange(len(m.faces)), top))  # a square, flat hole
    m.remove_unreferenced_vertices()
    f = tmp_path / "open.stl"
    m.export(f)
    # a single planar hole is closable: repaired and noted, the volume is the box's
    mesh = read_mesh(f)
    assert mesh.repairs and mesh.volume == pytest.approx(1000.0)
    # triangles 0 and 1 lie on two faces: the hole bends over an edge, and its patch (a guess)
    # cut a corner off (833 mm³, issue 21): refused
    m1 = trimesh.creation.box((10, 10, 10))
    assert abs(float(m1.face_normals[0] @ m1.face_normals[1])) < 0.5
    m1.update_faces(np.arange(len(m1.faces)) > 1)
    m1.remove_unreferenced_vertices()
    m1.export(tmp_path / "bent.stl")
    with pytest.raises(InputError, match="not flat"):
        read_mesh(tmp_path / "bent.stl")
    m2 = trimesh.creation.box((10, 10, 10))
    m2.update_faces(np.arange(len(m2.faces)) % 3 != 0)
    m2.remove_unreferenced_vertices()
    f2 = tmp_path / "shredded.stl"
    m2.export(f2)
    with pytest.raises(InputError, match="not closed"):
        read_mesh(f2)


def test_unreadable_and_empty(tmp_path: Path):
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"this is not an stl file at all")
    with pytest.raises(InputError):
        load_structure(bad, RasterSpec(pitch_mm=10))
    with pytest.raises(InputError, match="no such file"):
        load_structure(tmp_path / "missing.obj", RasterSpec(pitch_mm=10))
    with pytest.raises(InputError, match="unsupported"):
        (tmp_path / "x.txt").write_text("hi")
        load_structure(tmp_path / "x.txt", RasterSpec(pitch_mm=10))


def test_pitch_too_large():
    m = trimesh.creation.box((10, 10, 10))
    from pnpcam.voxel.io import MeshData

    md = MeshData(m.vertices, m.faces, m.volume, "box")
    with pytest.raises(VoxelizeError, match="smaller --pitch"):
        voxelize(md, RasterSpec(pitch_mm=25.0))


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb", "gltf", "3mf"])
def test_mesh_formats(tmp_path: Path, fmt):
    m = trimesh.creation.box((30, 20, 10))
    f = tmp_path / f"box.{fmt}"
    data = m.export(file_type=fmt)
    if isinstance(data, dict):  # glTF: the .gltf and its buffers
        for name, blob in data.items():
            (tmp_path / ("box.gltf" if name.endswith(".gltf") else name)).write_bytes(blob)
    else:
        f.write_bytes(data if isinstance(data, bytes) else data.encode())
    g = load_structure(f, RasterSpec(pitch_mm=10))
    assert g.count == 6
