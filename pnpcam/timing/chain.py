"""Timing of a program as the controller runs it: chains of straight segments between stops.

A *chain* is the run of motion segments between two points where the machine is at rest
(program start, a dwell, a vacuum switch — every dialect synchronises motion before switching
the output — homing, the program end).  :class:`ChainTimer` collects segments and times each
chain when it ends with :func:`pnpcam.timing.planner.chain_durations_s`, the profile's
firmware planner model.  The build's timing and the verifier's estimate both use it, so they
agree by construction on the same program.
"""

from __future__ import annotations

import math

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.timing.planner import chain_durations_s


class ChainTimer:
    """Accumulates the time of a program, segment by segment (work mm, s)."""

    def __init__(self, prof: MachineProfile) -> None:
        self.prof = prof
        self._pts: list[tuple[float, float, float]] = []
        self._feeds: list[float] = []
        self.total_s = 0.0
        self.durations_s: list[float] = []  # per segment, in program order, once timed

    def add(self, a: tuple[float, float, float], b: tuple[float, float, float], feed_mm_min: float) -> float:
        """Append the segment ``a -> b`` (``feed_mm_min`` 0 = rapid); returns its length in mm."""
        if not self._pts or self._pts[-1] != a:
            self.sync()
            self._pts.append(a)
        self._pts.append(b)
        self._feeds.append(feed_mm_min)
        return math.dist(a, b)

    def dwell(self, dur_s: float) -> None:
        self.sync()
        self.total_s += dur_s

    def sync(self) -> None:
        """The machine comes to rest: time the pending chain."""
        if len(self._pts) > 1:
            d = chain_durations_s(np.asarray(self._pts), np.asarray(self._feeds), self.prof.timing, self.prof.limits)
            self.durations_s += d.tolist()
            self.total_s += float(d.sum())
        self._pts = []
        self._feeds = []
