"""Property tests: any ``.npy`` / ``.vox`` a user brings is either read exactly or refused
with an InputError / VoxelizeError naming the file — never another exception."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pnpcam.errors import InputError, VoxelizeError
from pnpcam.voxel.io import read_voxels
from pnpcam.voxel.vox_format import encode_vox, parse_vox

DTYPES = st.sampled_from([np.bool_, np.int8, np.uint8, np.int16, np.uint32, np.int64, np.float32,
                          np.float64, np.complex64, np.dtype("U2"), np.dtype([("a", "i4")])])


@settings(max_examples=80, deadline=None)
@given(dtype=DTYPES, shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5),
       data=st.data(), max_cells=st.sampled_from([10, 1000]))
def test_npy_read_exactly_or_refused(dtype: np.dtype, shape: tuple[int, ...], data: st.DataObject,
                                     max_cells: int):
    arr = data.draw(hnp.arrays(dtype, shape))
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "x.npy"
        np.save(f, arr)
        try:
            g = read_voxels(f, 10.0, max_cells)
        except (InputError, VoxelizeError) as exc:
            assert "x.npy" in str(exc)
            usable = (arr.ndim == 3 and (arr.dtype == bool or np.issubdtype(arr.dtype, np.integer))
                      and arr.size <= max_cells and np.count_nonzero(arr) > 0)
            assert not usable, exc
            return
    assert arr.ndim == 3 and arr.size <= max_cells
    assert g.count == int(np.count_nonzero(arr))
    # cropped to its parts, so the lowest occupied layer is the floor
    assert g.occ[:, :, 0].any()


@settings(max_examples=60, deadline=None)
@given(occ=hnp.arrays(np.bool_, hnp.array_shapes(min_dims=3, max_dims=3, min_side=1, max_side=6)))
def test_vox_roundtrip_any_grid(occ: np.ndarray):
    assert np.array_equal(parse_vox(encode_vox(occ)), occ)


@settings(max_examples=120, deadline=None)
@given(occ=hnp.arrays(np.bool_, (3, 2, 4)), cut=st.integers(0, 200), flip=st.integers(0, 255),
       at=st.integers(0, 200))
def test_vox_damaged_bytes_refused_cleanly(occ: np.ndarray, cut: int, flip: int, at: int):
    raw = bytearray(encode_vox(occ))
    if at < len(raw):
        raw[at] = flip
    data = bytes(raw[: max(0, len(raw) - cut)]) if cut else bytes(raw)
    try:
        out = parse_vox(data, "d.vox", max_cells=1000)
    except (InputError, VoxelizeError) as exc:
        assert "d.vox" in str(exc)
        return
    assert out.dtype == bool and out.ndim == 3 and out.size <= 1000


@settings(max_examples=150, deadline=None)
@given(cut=st.integers(0, 200), flips=st.lists(st.tuples(st.integers(0, 127), st.integers(0, 255)), max_size=3))
def test_npy_damaged_bytes_refused_cleanly(cut: int, flips: list[tuple[int, int]]):
    import io

    buf = io.BytesIO()
    np.save(buf, np.arange(60).reshape(5, 4, 3) % 3 == 0)
    raw = bytearray(buf.getvalue())
    for at, val in flips:
        raw[at] = val  # the header lives in the first 128 bytes
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "d.npy"
        f.write_bytes(bytes(raw[: max(0, len(raw) - cut)]))
        try:
            g = read_voxels(f, 10.0, 1000)
        except (InputError, VoxelizeError) as exc:
            assert "d.npy" in str(exc)
            return
    assert g.count > 0
