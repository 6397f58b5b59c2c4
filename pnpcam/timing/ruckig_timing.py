"""Durations of every operation with ruckig's jerk-limited, time-optimal profiles.

Each motion op is a rest-to-rest straight segment (the template stops at every corner), timed
by ruckig's state-to-state ``Ruckig.calculate`` with phase synchronization (all axes on one
straight line), the profile's per-axis velocity, acceleration and jerk limits, and for FEED
ops the feed rate as path-speed limit.  Durations depend only on the displacement vector and
the limits, so they are cached per distinct displacement: a 100,000-move job has only a few
thousand distinct segments.  Why ruckig: its profiles are exact time-optimal jerk-limited
solutions (Berscheid & Kröger, RSS 2021), not a sampled approximation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from pnpcam.errors import TimingError
from pnpcam.machine.profile import Limits
from pnpcam.toolpath.ops import DWELL, FEED, RAPID, Toolpath


@dataclass(frozen=True)
class Timing:
    """Durations of a toolpath.

    Attributes:
        dur_s: ``float64 (n_ops,)`` duration of each op.
        move_dur_s: ``float64 (n_moves,)`` duration of each planned move (its ops).
        total_s: whole program.
        distinct_segments: how many ruckig solutions were computed (cache misses).
    """

    dur_s: npt.NDArray[np.float64]
    move_dur_s: npt.NDArray[np.float64]
    total_s: float
    distinct_segments: int


def segment_duration_s(disp_mm: tuple[float, float, float], limits: Limits, feed_mm_min: float = 0.0) -> float:
    """Time-optimal jerk-limited rest-to-rest duration of one straight segment.

    Args:
        disp_mm: displacement ``(dx, dy, dz)`` mm.
        limits: per-axis limits.
        feed_mm_min: path speed limit (mm/min) for feed moves; 0 for rapids (axis limits only).
    """
    d = np.asarray(disp_mm, dtype=np.float64)
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return 0.0
    u = np.abs(d) / length
    vmax = np.asarray(limits.max_velocity_mm_s, dtype=np.float64).copy()
    if feed_mm_min > 0:
        vmax = np.minimum(vmax, np.maximum(u * feed_mm_min / 60.0, 1e-9))
    # only moving axes take part; a fixed axis would add no time
    axes = np.nonzero(np.abs(d) > 1e-12)[0]
    n = len(axes)
    otg = Ruckig(n)
    inp = InputParameter(n)
    inp.current_position = [0.0] * n
    inp.target_position = [float(d[a]) for a in axes]
    inp.max_velocity = [float(vmax[a]) for a in axes]
    inp.max_acceleration = [float(limits.max_accel_mm_s2[a]) for a in axes]
    inp.max_jerk = [float(limits.max_jerk_mm_s3[a]) for a in axes]
    if n > 1:
        inp.synchronization = Synchronization.Phase
    traj = Trajectory(n)
    res = otg.calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise TimingError(f"ruckig could not time segment {list(d)} mm ({res})")
    return float(traj.duration)


def time_toolpath(tp: Toolpath, limits: Limits, start_mm: tuple[float, float, float]) -> Timing:
    """Durations of every op of ``tp`` (pure).  ``start_mm`` is the head position at start."""
    pos = tp.resolved_positions(start_mm)
    prev = np.vstack([np.asarray(start_mm, dtype=np.float64)[None, :], pos[:-1]])
    disp = pos - prev
    motion = (tp.kind == RAPID) | (tp.kind == FEED)
    dur = np.where(tp.kind == DWELL, tp.dwell_s, 0.0).astype(np.float64)
    idx = np.nonzero(motion)[0]
    # cache key: rounded displacement (1 µm) and feed; sign does not change the duration
    key = np.column_stack([np.round(np.abs(disp[idx]), 3), tp.feed_mm_min[idx]])
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    sol = np.array([segment_duration_s((k[0], k[1], k[2]), limits, k[3]) for k in uniq])
    dur[idx] = sol[inverse.reshape(-1)] if len(idx) else 0.0
    n_moves = tp.n_moves
    in_move = tp.move >= 0
    move_dur = np.bincount(tp.move[in_move], weights=dur[in_move], minlength=n_moves).astype(np.float64)
    return Timing(dur, move_dur, float(dur.sum()), len(uniq))
