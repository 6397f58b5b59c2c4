from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pnpcam.errors import InputError
from pnpcam.voxel.io import RasterSpec, load_structure
from pnpcam.voxel.vox_format import encode_vox, parse_vox


def _shape() -> np.ndarray:
    occ = np.zeros((4, 3, 5), bool)
    occ[1:3, :, :2] = True
    occ[2, 1, 2:4] = True
    return occ


def test_vox_roundtrip(tmp_path: Path):
    occ = _shape()
    assert np.array_equal(parse_vox(encode_vox(occ)), occ)
    f = tmp_path / "s.vox"
    f.write_bytes(encode_vox(occ))
    g = load_structure(f, RasterSpec(pitch_mm=10))
    assert g.count == occ.sum() and g.shape == (2, 3, 4)  # cropped


def test_vox_errors():
    with pytest.raises(InputError, match="magic"):
        parse_vox(b"RIFF0000")
    data = encode_vox(_shape())
    with pytest.raises(InputError, match=r"past the end|declares"):
        parse_vox(data[:-8])
    two = data + data[20:]
    with pytest.raises(InputError):
        parse_vox(two)


def test_npy(tmp_path: Path):
    f = tmp_path / "s.npy"
    np.save(f, _shape().astype(np.uint8))
    g = load_structure(f, RasterSpec(pitch_mm=12.5))
    assert g.count == _shape().sum() and g.pitch_mm == 12.5
    np.save(f, np.zeros((2, 2)))
    with pytest.raises(InputError, match="3-D"):
        load_structure(f, RasterSpec(pitch_mm=10))
    np.save(f, np.zeros((2, 2, 2), bool))
    with pytest.raises(InputError, match="no occupied"):
        load_structure(f, RasterSpec(pitch_mm=10))


def test_binvox(tmp_path: Path):
    import trimesh
    from trimesh.exchange.binvox import export_binvox
    from trimesh.voxel import VoxelGrid

    occ = np.zeros((5, 5, 5), bool)
    occ[:4, :3, :5] = _shape()
    data = export_binvox(VoxelGrid(occ))
    f = tmp_path / "s.binvox"
    f.write_bytes(data)
    g = load_structure(f, RasterSpec(pitch_mm=10))
    assert g.count == occ.sum()
    assert trimesh is not None


def test_voxels_option_rejected_for_voxel_files(tmp_path: Path):
    f = tmp_path / "s.npy"
    np.save(f, _shape())
    with pytest.raises(InputError, match="--voxels"):
        load_structure(f, RasterSpec(voxels=100))
