"""The stream progress display (pnpcam.render.progress) on a fake terminal and a fake clock."""

from __future__ import annotations

import io
import re

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pnpcam.render.progress import PACE_PRIOR_S, Progress, State, hms, render_line, time_left_s


class FakeTerminal(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def screen(raw: str) -> list[str]:
    """What a terminal shows after ``raw``: ``\\r`` returns to the line start and overwrites."""
    lines = [""]
    col = 0
    for ch in raw:
        if ch == "\r":
            col = 0
        elif ch == "\n":
            lines.append("")
            col = 0
        else:
            cur = lines[-1]
            lines[-1] = cur[:col] + ch + cur[col + 1:]
            col += 1
    return lines


CUM = np.cumsum(np.full(100, 2.0))  # 100 moves of 2 s each: 200 s estimated


def test_time_left_follows_the_estimate_then_the_observed_pace():
    assert time_left_s(CUM, 0, 0, 0.0) == (None, 1.0)
    left, pace = time_left_s(CUM, 0, 50, 100.0)  # exactly as estimated
    assert abs(left - 100.0) < 1e-9 and abs(pace - 1.0) < 1e-9
    left, pace = time_left_s(CUM, 0, 50, 200.0)  # twice as slow as estimated
    w = 100.0 / (100.0 + PACE_PRIOR_S)
    assert abs(pace - (2 * w + 1 - w)) < 1e-9 and abs(left - 100.0 * pace) < 1e-9
    assert time_left_s(CUM, 0, 100, 500.0)[0] == 0.0
    # resumed at move 41: the pace is measured over moves 41.. only
    left, pace = time_left_s(CUM, 40, 90, 100.0)
    assert abs(pace - 1.0) < 1e-9 and abs(left - 20.0) < 1e-9


@given(st.lists(st.floats(0.0, 50.0), min_size=1, max_size=60), st.data())
def test_time_left_is_never_negative_and_shrinks_to_the_estimate(durs, data):
    cum = np.cumsum(np.asarray(durs))
    n = len(cum)
    start = data.draw(st.integers(0, n - 1))
    done = data.draw(st.integers(start + 1, n))
    el = data.draw(st.floats(0.0, 1e5))
    left, pace = time_left_s(cum, start, done, el)
    assert left is not None and left >= 0.0 and pace >= 0.0
    rest = cum[-1] - cum[done - 1]
    done_est = cum[done - 1] - (cum[start - 1] if start else 0.0)
    obs = el / done_est if done_est > 1e-9 else 1.0  # a run of zero-length moves tells nothing
    lo, hi = min(1.0, obs), max(1.0, obs)
    assert lo * rest - 1e-6 <= left <= hi * rest + 1e-6  # between the estimate and the observed pace


def test_terminal_bar_is_redrawn_in_place_and_fits_the_width():
    term, clock = FakeTerminal(tty=True), Clock()
    p = Progress(CUM, term, clock=clock, width=72)
    for k in range(1, 101):
        clock.t += 2.0
        p.update(k, k)
    p.finish()
    raw = term.getvalue()
    assert raw.count("\n") == 1 and raw.endswith("\n")  # one line, redrawn with \r
    assert raw.count("\r") == 101  # each update (2 s apart), then finish
    shown = screen(raw)
    assert len(shown) == 2 and shown[1] == ""
    assert re.fullmatch(r"\[#+\] 100/100 parts  100 %  elapsed 0:03:20  left 0:00:00", shown[0]), shown[0]
    assert len(shown[0]) == 71
    # every redraw fitted the 72 columns (never wrapped)
    assert all(len(seg) <= 71 for seg in raw.replace("\n", "\r").split("\r"))


def test_bar_at_half_way_shows_time_left_and_half_the_bar():
    term, clock = FakeTerminal(tty=True), Clock()
    p = Progress(CUM, term, clock=clock, width=80)
    clock.t += 100.0
    p.update(50, 50)
    line = screen(term.getvalue())[-1]
    bar = line[1:line.index("]")]
    assert abs(bar.count("#") - len(bar) / 2) <= 0.5
    assert "50/100 parts   50 %  elapsed 0:01:40  left 0:01:40" in line


def test_narrow_terminals_drop_the_bar_then_labels():
    s = State(1234, 1234, 25000, 3600.0, 7200.0, 1.0)
    assert render_line(s, 120).startswith("[")
    assert render_line(s, 57) == "1,234/25,000 parts    5 %  elapsed 1:00:00  left 2:00:00"
    assert render_line(s, 50) == "1,234/25,000 parts    5 %  left 2:00:00"
    for w in range(1, 130):
        line = render_line(s, w)
        assert 1 <= len(line) <= max(w - 1, 1), (w, line)
    assert render_line(s, 20) == "  5 %  left 2:00:00"


def test_terminal_redraws_are_rate_limited_and_resizes_followed():
    term, clock = FakeTerminal(tty=True), Clock()
    cols = [80]
    p = Progress(CUM, term, clock=clock, width=lambda: cols[0], bar_interval_s=0.2)
    for k in range(1, 51):
        clock.t += 0.01  # 100 updates per second
        p.update(k, k)
    assert 2 <= term.getvalue().count("\r") <= 4  # not one redraw per event
    cols[0] = 40
    clock.t += 1.0
    p.update(60, 60)
    last = term.getvalue().split("\r")[-1]
    assert len(last) <= 39


def test_message_clears_the_bar_and_redraws_it():
    term, clock = FakeTerminal(tty=True), Clock()
    p = Progress(CUM, term, clock=clock, width=70)
    clock.t += 10
    p.update(5, 5)
    p.message("controller: [MSG:Pgm End]")
    shown = screen(term.getvalue())
    assert shown[0].strip() == "controller: [MSG:Pgm End]"
    assert shown[1].startswith("[") and "5/100 parts" in shown[1]


def test_plain_lines_when_not_a_terminal_at_most_every_interval():
    out, clock = FakeTerminal(tty=False), Clock()
    p = Progress(CUM, out, clock=clock, line_interval_s=30.0)
    for k in range(1, 101):
        clock.t += 2.0  # 200 s in all
        p.update(k, k)
    p.finish()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 200 // 30 + 1  # one every 30 s, and the last state
    assert lines[0] == "15 of 100 moves done (15 %), 15 parts placed, elapsed 0:00:30, about 0:02:50 left"
    assert lines[-1] == "100 of 100 moves done (100 %), 100 parts placed, elapsed 0:03:20, about 0:00:00 left"


def test_quiet_writes_nothing_and_tty_is_asked_of_the_stream():
    for tty in (True, False):
        out, clock = FakeTerminal(tty=tty), Clock()
        p = Progress(CUM, out, clock=clock, quiet=True)
        assert p.tty is tty
        clock.t += 100
        p.update(10, 10)
        p.message("x")
        p.finish()
        assert out.getvalue() == ""


def test_pty_is_a_terminal():
    import os
    import pty

    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w", closefd=True) as fh:
            p = Progress(CUM, fh, width=80, clock=Clock())
            assert p.tty
            p.update(1, 1)
            p.finish()
        data = os.read(master, 4096).decode()
        assert data.startswith("\r[") and "1/100 parts" in data
    finally:
        os.close(master)


def test_hms():
    assert hms(3725.2) == "1:02:05" and hms(-3) == "0:00:00" and hms(59.6) == "0:01:00"
