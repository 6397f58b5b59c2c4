"""Model alignment (paper §3.1): the horizontal integer shift of the source that maximizes the
overlapping volume with the destination, by exhaustive search done as one FFT
cross-correlation over (x, y) summed over all layers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from pnpcam.voxel.grid import BoolGrid


@dataclass(frozen=True)
class Alignment:
    """Result of the search.

    Attributes:
        shift: ``(tx, ty)`` cells: source cell ``[i, j, k]`` lands on destination cell
            ``[i + tx, j + ty, k]``.
        overlap: number of cells in both structures after the shift.
        ties: how many shifts reach the same overlap (1 = unique optimum).
    """

    shift: tuple[int, int]
    overlap: int
    ties: int


def overlap_table(source: BoolGrid, dest: BoolGrid) -> np.ndarray:
    """Overlap for every shift, ``int64`` shape ``(sx + dx - 1, sy + dy - 1)``.

    Entry ``[a, b]`` is the overlap for shift ``(a - (sx - 1), b - (sy - 1))``.
    """
    sx, sy, sz = source.shape
    dx, dy, dz = dest.shape
    nz = min(sz, dz)
    shape = (sx + dx - 1, sy + dy - 1)
    fs = scipy.fft.rfft2(source[:, :, :nz].astype(np.float64), s=shape, axes=(0, 1))
    fd = scipy.fft.rfft2(dest[:, :, :nz].astype(np.float64), s=shape, axes=(0, 1))
    corr = scipy.fft.irfft2((np.conj(fs) * fd).sum(axis=2), s=shape, axes=(0, 1))
    # circular index t mod N -> linear shift in [-(sx-1), dx-1]
    table = np.roll(np.asarray(corr, dtype=np.float64), (sx - 1, sy - 1), axis=(0, 1))
    out: np.ndarray = np.rint(table).astype(np.int64)
    return out


def align(source: BoolGrid, dest: BoolGrid) -> Alignment:
    """Best shift of ``source`` onto ``dest`` (both ``bool (x, y, z)``, floor at k = 0).

    Ties are broken deterministically: the shift whose footprint centre is closest to the
    destination's footprint centre, then the smallest ``tx``, then the smallest ``ty``.
    """
    sx, sy, _ = source.shape
    dx, dy, _ = dest.shape
    table = overlap_table(source, dest)
    best = int(table.max())
    a, b = np.nonzero(table == best)
    tx = a - (sx - 1)
    ty = b - (sy - 1)
    # distance² between footprint centres, ×4 to stay in integers
    d2 = (2 * tx + sx - dx) ** 2 + (2 * ty + sy - dy) ** 2
    pick = np.lexsort((ty, tx, d2))[0]
    return Alignment((int(tx[pick]), int(ty[pick])), best, len(a))


def best_shifts(source: BoolGrid, dest: BoolGrid, n: int) -> list[Alignment]:
    """The ``n`` shifts of largest overlap, and every shift tied with the ``n``-th (so every tie of
    the best is in), in the order :func:`align` ranks them (overlap, then centring, then ``tx``,
    ``ty``); ``ties`` of each is how many shifts share its overlap.  The first is :func:`align`'s."""
    sx, sy, _ = source.shape
    dx, dy, _ = dest.shape
    table = overlap_table(source, dest)
    flat = np.sort(table.reshape(-1))[::-1]
    floor = int(flat[min(max(n, 1), flat.size) - 1])
    a, b = np.nonzero(table >= floor)
    tx = a - (sx - 1)
    ty = b - (sy - 1)
    ov = table[a, b]
    d2 = (2 * tx + sx - dx) ** 2 + (2 * ty + sy - dy) ** 2
    order = np.lexsort((ty, tx, d2, -ov))
    values, counts = np.unique(table, return_counts=True)
    ties = dict(zip(values.tolist(), counts.tolist(), strict=True))
    return [Alignment((int(tx[k]), int(ty[k])), int(ov[k]), int(ties[int(ov[k])])) for k in order]
