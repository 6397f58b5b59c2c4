"""Progress of a running job: parts placed, percent, elapsed and time left (no I/O of its own).

The model knows the build's estimated machine time of every move and is fed events by the
caller (the streamer); it writes to a text stream the caller passes in (the CLI passes
``sys.stderr``) and reads time from an injected clock, so tests drive it with a fake terminal
(``io.StringIO``) and a fake clock.

API::

    p = Progress(cum_est_s, stream, quiet=False, tty=None, width=80, clock=time.monotonic,
                 start_move=0, line_interval_s=30.0, bar_interval_s=0.2)
    p.update(parts_placed, moves_done, elapsed_s=None)   # after each acknowledged move (any rate)
    p.message("controller: ...")                         # a line of its own, the bar redrawn after
    p.finish()                                           # last state, newline on a terminal

* ``cum_est_s``: ``float64 (n_moves,)``, cumulative estimated machine seconds at the end of each
  move (``numpy.cumsum(job.timing.move_dur_s)``; non-decreasing).  ``n_moves = len(cum_est_s)``.
* ``stream``: any text stream with ``write`` / ``flush`` (``isatty`` is asked when ``tty`` is None).
* ``tty``: True draws a one-line bar redrawn in place with ``\\r`` (at most every
  ``bar_interval_s``), fitted to ``width`` columns; False writes a plain line at most every
  ``line_interval_s`` (for logs and pipes); None asks ``stream.isatty()``.
* ``width``: columns, or a callable returning them (``lambda: shutil.get_terminal_size().columns``),
  asked at every redraw so a resized terminal is followed.
* ``quiet``: nothing is written at all (``message`` too).
* ``start_move``: moves already done before this run (``--from-move K`` gives ``K - 1``); the
  observed pace is measured over the moves of this run only.
* ``moves_done``: moves completed so far, counted from the program start (so ``start_move`` ≤
  ``moves_done`` ≤ ``n_moves``); ``parts_placed`` is shown as given.
* ``elapsed_s``: seconds since this run started; None measures it with ``clock``.

Time left (:func:`time_left_s`): the estimate of the moves still to run, scaled by the observed
pace (elapsed seconds per estimated second of the moves done in this run).  While little has run
the pace is uncertain, so it is shrunk towards 1 (the estimate as built):
``pace = w · observed + (1 − w)`` with ``w = done_est / (done_est + PACE_PRIOR_S)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

#: estimated seconds of run moves at which the observed pace counts as much as the estimate
PACE_PRIOR_S = 30.0


class TextOut(Protocol):
    def write(self, s: str, /) -> int: ...

    def flush(self) -> None: ...


@dataclass(frozen=True)
class State:
    """What is shown.

    Attributes:
        parts_placed, moves_done, n_moves: counts (moves from the program start).
        elapsed_s: seconds since the run started.
        left_s: estimated seconds left (pace-corrected), None before any move of the run is done.
        pace: elapsed / estimated seconds of this run's moves (1.0 = as estimated).
    """

    parts_placed: int
    moves_done: int
    n_moves: int
    elapsed_s: float
    left_s: float | None
    pace: float

    @property
    def fraction(self) -> float:
        return self.moves_done / self.n_moves if self.n_moves else 1.0


def hms(s: float) -> str:
    """``3725.2`` -> ``"1:02:05"``."""
    h, r = divmod(max(0, round(s)), 3600)
    m, sec = divmod(r, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def _cum_at(cum_est_s: npt.NDArray[np.float64], moves: int) -> float:
    return float(cum_est_s[moves - 1]) if moves > 0 else 0.0


def time_left_s(cum_est_s: npt.NDArray[np.float64], start_move: int, moves_done: int,
                elapsed_s: float) -> tuple[float | None, float]:
    """``(left_s, pace)``: seconds left after ``moves_done`` moves and the pace used (see module doc).

    ``left_s`` is None while no move of this run is done (nothing observed) and 0 at the end.
    """
    n = len(cum_est_s)
    moves_done = min(max(moves_done, 0), n)
    rest = _cum_at(cum_est_s, n) - _cum_at(cum_est_s, moves_done)
    done_est = _cum_at(cum_est_s, moves_done) - _cum_at(cum_est_s, start_move)
    if moves_done <= start_move:
        return (None if moves_done < n else 0.0), 1.0
    observed = elapsed_s / done_est if done_est > 1e-9 else 1.0
    w = done_est / (done_est + PACE_PRIOR_S)
    pace = w * observed + (1.0 - w)
    return rest * pace, pace


def render_line(st: State, width: int) -> str:
    """The terminal line for ``st``, at most ``width - 1`` columns (the last column is left free so
    the cursor never wraps): bar, parts, percent, elapsed, time left; the bar and then the labels
    are dropped when the terminal is narrow."""
    pct = f"{st.fraction * 100:3.0f} %"
    parts = f"{st.parts_placed:,}/{st.n_moves:,} parts"
    left = "left ?" if st.left_s is None else f"left {hms(st.left_s)}"
    el = f"elapsed {hms(st.elapsed_s)}"
    room = max(width - 1, 1)
    for fields in ((parts, pct, el, left), (parts, pct, left), (pct, left), (pct,)):
        text = "  ".join(fields)
        bar_w = room - len(text) - 3  # "[" "]" and a space
        if bar_w >= 10:
            fill = round(st.fraction * bar_w)
            return f"[{'#' * fill}{'.' * (bar_w - fill)}] {text}"
        if len(text) <= room:
            return text
    return pct[:room]


def render_plain(st: State) -> str:
    """The line written when the stream is not a terminal."""
    left = "time left unknown yet" if st.left_s is None else f"about {hms(st.left_s)} left"
    return (f"{st.moves_done:,} of {st.n_moves:,} moves done ({st.fraction * 100:.0f} %), "
            f"{st.parts_placed:,} parts placed, elapsed {hms(st.elapsed_s)}, {left}")


class Progress:
    """A progress display fed with events (see the module docstring for the API)."""

    def __init__(self, cum_est_s: npt.NDArray[np.float64], stream: TextOut, *, quiet: bool = False,
                 tty: bool | None = None, width: int | Callable[[], int] = 80,
                 clock: Callable[[], float] | None = None, start_move: int = 0,
                 line_interval_s: float = 30.0, bar_interval_s: float = 0.2) -> None:
        self.cum_est_s = np.asarray(cum_est_s, dtype=np.float64)
        self.stream = stream
        self.quiet = quiet
        if tty is None:
            isatty = getattr(stream, "isatty", None)
            tty = bool(isatty()) if callable(isatty) else False
        self.tty = tty
        self._width = width
        self.clock = clock or time.monotonic
        self.start_move = start_move
        self.line_interval_s = line_interval_s
        self.bar_interval_s = bar_interval_s
        self.t0 = self.clock()
        # plain lines: the first one after one interval; the bar: at the first update
        self._last_draw: float | None = None if tty else self.t0
        self._drawn = 0  # columns of the bar now on the terminal line
        self._state = State(0, start_move, len(self.cum_est_s), 0.0, None, 1.0)

    @property
    def n_moves(self) -> int:
        return len(self.cum_est_s)

    @property
    def state(self) -> State:
        """The last state (after the last ``update``)."""
        return self._state

    def width(self) -> int:
        return int(self._width() if callable(self._width) else self._width)

    def update(self, parts_placed: int, moves_done: int, elapsed_s: float | None = None) -> None:
        """Record progress; redraw (terminal) or write a line (otherwise) when it is time to."""
        now = self.clock()
        el = now - self.t0 if elapsed_s is None else elapsed_s
        left, pace = time_left_s(self.cum_est_s, self.start_move, moves_done, el)
        self._state = State(parts_placed, min(moves_done, self.n_moves), self.n_moves, el, left, pace)
        interval = self.bar_interval_s if self.tty else self.line_interval_s
        if self._last_draw is None or now - self._last_draw >= interval:
            self._draw(now)

    def message(self, text: str) -> None:
        """Write ``text`` on a line of its own (the bar is cleared first and redrawn after)."""
        if self.quiet:
            return
        if self.tty and self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r" + text + "\n")
            self._drawn = 0
            self._draw(self.clock())
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def finish(self) -> None:
        """Show the last state; on a terminal end the bar's line."""
        if self.quiet:
            return
        self._draw(self.clock())
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = 0

    def _draw(self, now: float) -> None:
        self._last_draw = now
        if self.quiet:
            return
        if self.tty:
            w = self.width()
            line = render_line(self._state, w)
            pad = max(min(self._drawn, w - 1) - len(line), 0)  # blank what a longer line left
            self.stream.write("\r" + line + " " * pad)
            self._drawn = len(line)
        else:
            self.stream.write(render_plain(self._state) + "\n")
        self.stream.flush()
