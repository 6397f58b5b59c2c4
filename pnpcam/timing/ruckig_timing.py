"""Durations of every operation of a toolpath, as the profile's firmware planner runs them.

Motion ops between two stops (a dwell, a vacuum switch, the program start and end) form one
chain, timed by :func:`pnpcam.timing.planner.chain_durations_s` with the profile's
``[timing]`` model: ruckig's jerk-limited rest-to-rest profiles where the firmware stops at
every vertex (``stop``), constant-acceleration look-ahead with the firmware's junction rule
otherwise.  The last segment of each chain also holds the firmware's stop delay (``[timing]
stop_delay_s``: GRBL's ``$1`` stepper idle lock).  The verifier times a program text with the same function.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pnpcam.machine.profile import MachineProfile
from pnpcam.timing.planner import segments_durations_s
from pnpcam.toolpath.ops import DWELL, FEED, MARK, RAPID, Toolpath

__all__ = ["Timing", "time_toolpath"]


@dataclass(frozen=True)
class Timing:
    """Durations of a toolpath.

    Attributes:
        dur_s: ``float64 (n_ops,)`` duration of each op.
        move_dur_s: ``float64 (n_moves,)`` duration of each planned move (its ops).
        total_s: whole program.
        chains: how many chains (runs of motion between stops) were timed.
    """

    dur_s: npt.NDArray[np.float64]
    move_dur_s: npt.NDArray[np.float64]
    total_s: float
    chains: int


def time_toolpath(tp: Toolpath, prof: MachineProfile, start_mm: tuple[float, float, float]) -> Timing:
    """Durations of every op of ``tp`` on ``prof`` (pure).  ``start_mm``: head position at start."""
    pos = tp.resolved_positions(start_mm)
    prev = np.vstack([np.asarray(start_mm, dtype=np.float64)[None, :], pos[:-1]])
    motion = (tp.kind == RAPID) | (tp.kind == FEED)
    dur = np.where(tp.kind == DWELL, tp.dwell_s, 0.0).astype(np.float64)
    # a chain: consecutive motion ops, with only move boundary comments between them
    stop = ~(motion | (tp.kind == MARK))
    chain_id = np.cumsum(stop)
    idx = np.nonzero(motion)[0]
    n_chains = 0
    if len(idx):
        cid = chain_id[idx]
        rest = np.ones(len(idx), dtype=bool)
        rest[1:] = cid[1:] != cid[:-1]
        dur[idx] = segments_durations_s(prev[idx], pos[idx], tp.feed_mm_min[idx], rest, prof.timing, prof.limits)
        n_chains = int(rest.sum())
        # the firmware's stop delay ([timing] stop_delay_s) ends each chain: on its last segment
        last = np.ones(len(idx), dtype=bool)
        last[:-1] = rest[1:]
        dur[idx[last]] += prof.timing.stop_delay_s
    in_move = tp.move >= 0
    move_dur = np.bincount(tp.move[in_move], weights=dur[in_move], minlength=tp.n_moves).astype(np.float64)
    return Timing(dur, move_dur, float(dur.sum()), n_chains)
