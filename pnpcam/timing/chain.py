"""Timing of a program as the controller runs it: chains of straight segments between stops.

A *chain* is the run of motion segments between two points where the machine is at rest
(program start, a dwell, a vacuum switch — every dialect synchronises motion before switching
the output — homing, the program end).  :class:`ChainTimer` collects segments and times each
chain with :func:`pnpcam.timing.planner.segments_durations_s`, the profile's firmware planner
model (all chains at once, when the total is asked for).  The build's timing and the verifier's estimate both use it, so they
agree by construction on the same program.
"""

from __future__ import annotations

import math

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.timing.planner import segments_durations_s


class ChainTimer:
    """Accumulates the segments and dwells of a program (work mm, s); timed all at once."""

    def __init__(self, prof: MachineProfile) -> None:
        self.prof = prof
        self._a: list[tuple[float, float, float]] = []
        self._b: list[tuple[float, float, float]] = []
        self._feeds: list[float] = []
        self._rest: list[bool] = []
        self._at_rest = True
        self._last: tuple[float, float, float] | None = None
        self._dwell_s = 0.0

    def add(self, a: tuple[float, float, float], b: tuple[float, float, float], feed_mm_min: float) -> float:
        """Append the segment ``a -> b`` (``feed_mm_min`` 0 = rapid); returns its length in mm."""
        self._rest.append(self._at_rest or self._last != a)
        self._a.append(a)
        self._b.append(b)
        self._feeds.append(feed_mm_min)
        self._at_rest = False
        self._last = b
        return math.dist(a, b)

    def dwell(self, dur_s: float) -> None:
        self.sync()
        self._dwell_s += dur_s

    def sync(self) -> None:
        """The machine comes to rest before the next segment."""
        self._at_rest = True

    @property
    def total_s(self) -> float:
        """Motion time of every segment so far, the firmware's stop delay at the end of each chain
        (``[timing] stop_delay_s``) and the dwells."""
        if not self._a:
            return self._dwell_s
        d = segments_durations_s(np.asarray(self._a), np.asarray(self._b), np.asarray(self._feeds),
                                 np.asarray(self._rest), self.prof.timing, self.prof.limits)
        return float(d.sum()) + sum(self._rest) * self.prof.timing.stop_delay_s + self._dwell_s
