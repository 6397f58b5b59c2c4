"""pnpcam's time-order code before the per-stage cost matrix (commit ce8fd5b), kept verbatim
as the oracle :func:`pnpcam.order.timepair.time_order` and ``_line_level`` are tested against:
every step estimated as it comes, all samples of a line at once."""

from __future__ import annotations

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import _T, I64, _around, _cheb_mm, travel_s
from pnpcam.timing.passheight import corner_levels


def line_level(corners: I64, a: I64, b: I64) -> I64:
    """The highest corner level (``corner_levels``) nearest to the straight line between the
    centres of columns ``a`` and ``b`` (broadcast ``(..., 2)`` cells), sampled."""
    # between two centres, so every sample is inside the grid and its nearest corner exists
    u = (a[..., 0, None] + 0.5) + _T * (b[..., 0, None] - a[..., 0, None])
    v = (a[..., 1, None] + 0.5) + _T * (b[..., 1, None] - a[..., 1, None])
    return np.asarray(corners[np.rint(u).astype(np.intp), np.rint(v).astype(np.intp)].max(axis=-1), dtype=np.int64)


def time_order(h: I64, prof: MachineProfile, picks: I64, places: I64, last: I64 | None,
               live: I64 | None = None) -> I64 | None:
    """Greedy order of a stage's moves: next, the move whose pick the empty gripper reaches
    soonest (:func:`travel_s`) from the last seat (``last``, or the first move first), lowest
    index on ties; ``h``: the heights with the stage's seats filled and its picks still there
    (the most the gripper meets).  ``live``: the heights at the stage's start when its moves
    depend on each other (an OPT round may pick twice from a column or fill a column it picks
    from): then only a move whose pick is on top and whose seat is supported at that moment is
    a candidate, and None is returned if none is left before the end.  ``int64 (m,)``."""
    p, ap = prof.part_mm, prof.approach_mm
    m = len(picks)
    hl = None if live is None else live.copy()
    corners = corner_levels(h)
    near_pick = _around(h, picks)
    near_seat = _around(h, places)
    zt = np.asarray((picks[:, 2] + 1.0) * p + ap, dtype=np.float64)
    rem = np.arange(m)  # the moves left, in index order (argmin keeps the lowest on ties)
    order = np.empty(m, dtype=np.int64)
    at, at_near = (None, 0) if last is None else (last, int(_around(h, last[None, :])[0]))
    for k in range(m):
        ok = None
        if hl is not None:  # on top, and supported once the part is off its column
            pk, qk = picks[rem], places[rem]
            same = (pk[:, 0] == qk[:, 0]) & (pk[:, 1] == qk[:, 1])
            ok = (hl[pk[:, 0], pk[:, 1]] == pk[:, 2] + 1) & (hl[qk[:, 0], qk[:, 1]] - same == qk[:, 2])
            if not ok.any():
                return None
        if at is None:
            r = 0 if ok is None else int(np.argmax(ok))
        else:
            pk = picks[rem]
            level = np.maximum(line_level(corners, np.broadcast_to(at[:2], (len(rem), 2)), pk[:, :2]),
                               np.maximum(near_pick[rem], at_near))
            c = travel_s(prof, level, np.full(len(rem), at_near), near_pick[rem], np.full(len(rem), (at[2] + 1.0) * p),
                         zt[rem], _cheb_mm(at[None, :], pk, p), 0.0)
            if ok is not None:
                c = np.where(ok, c, np.inf)
            r = int(np.argmin(c))
        j = int(rem[r])
        if hl is not None:
            hl[picks[j, 0], picks[j, 1]] -= 1
            hl[places[j, 0], places[j, 1]] += 1
        order[k] = j
        rem = np.delete(rem, r)
        at, at_near = places[j], int(near_seat[j])
    return order


