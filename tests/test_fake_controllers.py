"""The fake controllers themselves, driven by a raw pyserial client over the pty: what tests of
the streamer rely on (ok on entry vs execution, sync points, hold, resets, alarms, reports,
DTR/HUPCL, Marlin reboots and resends, the executed log)."""

from __future__ import annotations

import contextlib
import termios
import time
from collections.abc import Callable, Iterator

import pytest
import serial
from fake_controllers import BANNER, Event, FakeController, Faults
from hypothesis import given, settings
from hypothesis import strategies as st

REAL = 1.0  # time_scale: machine seconds run in real time (the test ends them with a reset)


class Client:
    """A raw serial client: write text, read answer lines until a condition (with a deadline)."""

    def __init__(self, fake: FakeController) -> None:
        self.port = serial.Serial(fake.path, 115200, timeout=0.005)
        self.buf = b""
        self.seen: list[str] = []
        self.backlog: list[str] = []  # answers read while waiting for a status report

    def send(self, text: str) -> None:
        self.port.write(text.encode())

    def line(self, timeout_s: float = 3.0) -> str:
        if self.backlog:
            return self.backlog.pop(0)
        end = time.monotonic() + timeout_s
        while b"\n" not in self.buf:
            if time.monotonic() > end:
                raise TimeoutError(f"no line within {timeout_s} s; seen {self.seen[-8:]}")
            self.buf += self.port.read(256)
        raw, self.buf = self.buf.split(b"\n", 1)
        text = raw.decode(errors="replace").strip()
        self.seen.append(text)
        return text

    def until(self, pred: Callable[[str], bool], timeout_s: float = 3.0) -> list[str]:
        """Lines up to and including the first for which ``pred`` holds."""
        out = []
        while True:
            out.append(self.line(timeout_s))
            if pred(out[-1]):
                return out

    def oks(self, k: int, timeout_s: float = 3.0) -> list[str]:
        got: list[str] = []
        while sum(x == "ok" or x.startswith("error:") for x in got) < k:
            got.append(self.line(timeout_s))
        return got

    def status(self) -> str:
        """A status report; other lines read meanwhile stay for :meth:`line`."""
        self.send("?")
        keep = list(self.backlog)
        self.backlog.clear()
        while True:
            x = self.line()
            if x.startswith("<"):
                self.backlog = keep
                return x
            keep.append(x)

    def wait_status(self, pred: Callable[[str], bool], timeout_s: float = 3.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            s = self.status()
            if pred(s):
                return s
        raise TimeoutError(f"status never matched; last {s}")

    def close(self) -> None:
        self.port.close()


@contextlib.contextmanager
def grbl(faults: Faults | None = None, **kw: object) -> Iterator[tuple[FakeController, Client]]:
    fake = FakeController("grbl", faults, **kw)  # type: ignore[arg-type]
    fake.start()
    cl = Client(fake)
    try:
        cl.send("\n")  # GRBL answers an empty line with ok
        cl.until(lambda x: x == "ok")
        yield fake, cl
    finally:
        cl.close()
        fake.close()


def motions(fake: FakeController) -> list[Event]:
    return [e for e in fake.executed if e.kind == "motion"]


# -- GRBL: planner, acknowledgement and execution ---------------------------------------


def test_grbl_ok_on_entry_execution_lags_and_the_planner_holds_15() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("".join(f"G0 X{i}\n" for i in range(1, 17)))  # 16 moves, 7.9 s then 1 s each; 108 bytes
        assert fake.wait(lambda f: len(f.planner) == 15 and len(f.received) == 16)
        got = cl.oks(15)
        assert got.count("ok") == 15  # 15 planned and acknowledged; the 16th waits for a free block
        st = cl.status()
        assert st.startswith("<Run|") and "|Bf:0,128|" in st
        assert len(motions(fake)) == 0  # nothing has finished: acknowledged is not executed
        assert fake.state == "Run"
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)


def test_grbl_motion_runs_at_the_programmed_rate_and_is_logged_normalised() -> None:
    with grbl(time_scale=0.001) as (fake, cl):
        cl.send("G1 X10 Y20 Z30 F600\nG91\nG0 X5\nG90\n")
        cl.oks(4)
        assert fake.wait(lambda f: len(motions(f)) == 2 and f.state == "Idle")
        assert [e.line for e in motions(fake)] == ["G1 X10 Y20 Z30 F600", "G0 X15 Y20 Z30"]
        assert fake.position_mm == (15.0, 20.0, 30.0)
        st = cl.status()
        assert st.startswith("<Idle|MPos:-785.000,-780.000,-270.000|")  # MPos = WPos + G54
        cl.send("G0 X15 Y20 Z30\n")  # zero length: nothing planned, still ok
        cl.oks(1)
        assert len(motions(fake)) == 2


def test_grbl_sync_commands_answer_after_the_planner_empties() -> None:
    with grbl(time_scale=0.02) as (fake, cl):
        cl.send("G0 X100 Y10 Z200\nG0 X200 Y10 Z200\nG0 X300 Y10 Z200\nM8\n")
        got = cl.oks(4)
        assert got[-1] == "ok" and len(motions(fake)) == 3  # M8's ok came after all three ran
        on = next(e for e in fake.executed if e.kind == "vacuum_on")
        assert on.t_s >= motions(fake)[-1].t_s and on.wpos_mm == (300.0, 10.0, 200.0) and fake.vacuum
        # M8 while the flood output is already on changes nothing and does not synchronise
        cl.send("G0 X100 Y10 Z200\nM8\n")
        cl.oks(2)
        assert [e.kind for e in fake.executed].count("vacuum_on") == 1
        cl.send("G4 P0.5\n")
        cl.oks(1)
        assert fake.executed[-1].kind == "dwell" and fake.executed[-2].kind == "motion"
        cl.send("G0 X50 Y10 Z200\nM9\nM2\n")
        got = cl.oks(3)
        assert got[-2:] == ["[MSG:Pgm End]", "ok"]
        kinds = [e.kind for e in fake.executed[-3:]]
        assert kinds == ["motion", "vacuum_off", "other"] and not fake.vacuum


def test_grbl_feed_hold_suspends_motion_and_parsing_until_cycle_start() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("G0 X700 Y700 Z200\n")
        cl.oks(1)
        cl.wait_status(lambda s: s.startswith("<Run|"))
        cl.send("!")
        st = cl.wait_status(lambda s: s.startswith("<Hold:0|"))  # decelerated (Hold:1) and stopped
        assert fake.state == "Hold" and "FS:0," in st
        here = fake.position_mm
        more = "G0 X10 Y10 Z200\nM9\n"
        cl.send(more)  # they stay in the RX buffer
        st = cl.wait_status(lambda s: f"|Bf:14,{128 - len(more)}|" in s)
        assert st.startswith("<Hold:0|") and len(fake.received) == 1  # not parsed while held
        assert fake.position_mm == here and len(motions(fake)) == 0
        cl.send("~")
        assert cl.oks(1) == ["ok"]  # parsing resumed: the G0 was planned
        cl.send("\x18")  # a reset while running: ALARM:3
        got = cl.until(lambda x: x == BANNER)
        assert "ALARM:3" in got


def char_count_stream(cl: Client, lines: list[str], hold_at: set[int]) -> None:
    """Stream ``lines`` keeping at most 127 unanswered bytes (GRBL's RX); a feed hold and
    cycle start after each answer index in ``hold_at``."""
    pending: list[int] = []
    i = answered = 0
    while answered < len(lines):
        while i < len(lines) and sum(pending) + len(lines[i]) + 1 <= 127:
            cl.send(lines[i] + "\n")
            pending.append(len(lines[i]) + 1)
            i += 1
        x = cl.line()
        if x == "ok" or x.startswith("error:"):
            assert x == "ok", (lines[answered], x)
            pending.pop(0)
            answered += 1
            if answered in hold_at:
                cl.send("!")
                cl.wait_status(lambda st: st.startswith(("<Hold:0|", "<Idle|")))
                cl.send("~")


@settings(max_examples=10, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["G0", "G1", "M8", "M9", "G4"]),
                          st.integers(0, 800), st.integers(0, 800), st.integers(0, 300)),
                min_size=1, max_size=40),
       st.sets(st.integers(1, 40), max_size=3))
def test_grbl_executes_every_planned_move_once_in_order(ops: list[tuple[str, int, int, int]],
                                                       hold_at: set[int]) -> None:
    """Whatever the program and wherever feed holds fall, the machine runs each move once, in
    order, to its target, and switches the vacuum where the program says."""
    lines, want = [], []
    pos, vac = (800, 800, 300), False
    for word, x, y, z in ops:
        if word in ("G0", "G1"):
            lines.append(f"{word} X{x} Y{y} Z{z}" + (" F3000" if word == "G1" else ""))
            if (x, y, z) != pos:
                want.append(("motion", lines[-1]))
            pos = (x, y, z)
        elif word == "G4":
            lines.append("G4 P0.01")
            want.append(("dwell", lines[-1]))
        else:
            lines.append(word)
            if (word == "M8") != vac:
                vac = word == "M8"
                want.append(("vacuum_on" if vac else "vacuum_off", word))
    with grbl(time_scale=0.0005, min_block_s=0.0002) as (fake, cl):
        char_count_stream(cl, lines, hold_at)
        assert fake.wait(lambda f: f.state == "Idle" and not f.planner)
        got = [(e.kind, e.line) for e in fake.executed if e.kind != "other"]
        assert got == want
        assert fake.position_mm == tuple(float(c) for c in pos) and fake.vacuum == vac


def test_grbl_hold_parses_option_runs_the_parser_on_until_a_sync_blocks() -> None:
    """The behaviour issue 8 describes (not GRBL 1.1h's): parsing goes on in a completed hold
    until a synchronising command; after it, only realtime bytes are answered."""
    with grbl(time_scale=REAL, hold_parses=True) as (fake, cl):
        cl.send("G0 X700 Y700 Z200\n")
        cl.oks(1)
        cl.wait_status(lambda s: s.startswith("<Run|"))
        cl.send("!")
        cl.wait_status(lambda s: s.startswith("<Hold:0|"))
        cl.send("G0 X10 Y10 Z200\nM8\nG0 X20 Y10 Z200\n")
        assert cl.oks(1) == ["ok"]  # the G0 was planned during the hold
        st = cl.wait_status(lambda s: "|Bf:13," in s and len(fake.received) == 3)
        assert st.startswith("<Hold:0|") and not fake.vacuum  # M8 waits for the planner
        assert len(fake.received) == 3 and fake.received[-1] == "M8"
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)
        assert not fake.vacuum and not fake.position_lost  # reset in a completed hold


def test_grbl_check_mode_soft_limits_still_work() -> None:
    with grbl() as (fake, cl):
        cl.send("$C\n")
        assert cl.oks(1) == ["[MSG:Enabled]", "ok"]
        assert cl.status().startswith("<Check|")
        cl.send("G0 X100 Y100 Z200\nG0 Z310\n")  # machine Z +10: outside the travel
        got = cl.until(lambda x: x == "[MSG:Reset to continue]")
        assert got == ["ok", "ALARM:2", "[MSG:Reset to continue]"]
        assert not motions(fake) and fake.checked == ["G0 X100 Y100 Z200", "G0 Z310"]
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)
        assert cl.line() == "[MSG:'$H'|'$X' to unlock]" and fake.state == "Alarm"


def test_grbl_every_line_starts_executing_once() -> None:
    """Motion starts when the stepper reaches its block, synchronising lines after the planner
    empties, the rest (modal words, a repeated M8, a zero-length move) when parsed."""
    box: list[FakeController] = []
    seen: list[tuple[int, int]] = []

    def note(n: int, line: str) -> None:
        seen.append((n, len(motions(box[0]))))

    with grbl(Faults(on_execute=note), time_scale=0.001) as (fake, cl):
        box.append(fake)
        program = ["G21", "G90", "M9", "G0 X10 Y10 Z10", "G0 X10 Y10 Z10", "M8", "M8", "G4 P0.01",
                   "G10 L20 P1 X0", "$G", "M9", "F600", "M2"]
        cl.send("".join(x + "\n" for x in program))  # 82 bytes
        cl.oks(len(program))
        assert sorted(n for n, _ in seen) == list(range(1, len(program) + 1))  # each exactly once
        when = dict(seen)
        assert when[4] == 0 and when[6] == 1  # M8 (a change) waited for the move to finish


def test_grbl_hold_then_reset_drops_the_planner_and_keeps_the_position() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("M8\nG0 X700 Y700 Z200\nG0 X10 Y10 Z200\n")
        cl.oks(3)
        cl.wait_status(lambda s: s.startswith("<Run|"))
        cl.send("!")
        cl.wait_status(lambda s: s.startswith("<Hold:0|"))
        cl.send("\x18")
        got = cl.until(lambda x: x == BANNER)
        assert not any(x.startswith("ALARM") for x in got)  # mc_reset: not in a motion state
        assert cl.status().startswith("<Idle|") and not fake.planner and not fake.position_lost
        assert not fake.vacuum
        kinds = [(e.kind, e.cause) for e in fake.executed]
        assert kinds[-3:] == [("motion", ""), ("vacuum_off", "reset"), ("reset", "reset")]


def test_grbl_reset_while_moving_raises_alarm3_drops_planner_and_vacuum() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("M8\nG0 X700 Y10 Z200\nG0 X10 Y700 Z200\n")
        cl.oks(3)
        cl.wait_status(lambda s: s.startswith("<Run|") and "MPos:-800.000" not in s)
        cl.send("\x18")
        got = cl.until(lambda x: x == BANNER)
        assert got[0] == "ALARM:3"
        assert cl.line() == "[MSG:'$H'|'$X' to unlock]"
        assert fake.state == "Alarm" and fake.position_lost and not fake.vacuum and not fake.planner
        part = motions(fake)[-1]
        assert part.line.startswith("G0 X") and part.wpos_mm[0] < 800 and part.wpos_mm[0] > 700
        assert [e.kind for e in fake.executed[-4:]] == ["motion", "alarm", "vacuum_off", "reset"]
        assert fake.executed[-2].cause == "reset"
        # Alarm: G-code is locked, $X unlocks, $H homes
        cl.send("G0 X1\n")
        assert cl.oks(1) == ["error:9"]
        cl.send("$X\n")
        assert cl.oks(1) == ["[MSG:Caution: Unlocked]", "ok"]
        assert cl.status().startswith("<Idle|")


def test_grbl_locked_after_power_up_homes() -> None:
    with grbl(time_scale=0.001, locked=True) as (fake, cl):
        assert cl.status().startswith("<Alarm|")
        cl.send("G0 X10\n$H\n")
        assert cl.oks(2) == ["error:9", "ok"]
        assert fake.executed[-1].kind == "home" and not fake.position_lost
        assert cl.status().startswith("<Idle|MPos:0.000,0.000,0.000|")


def test_grbl_reports() -> None:
    with grbl(settings={10: 2}) as (_fake, cl):  # $10=2: WPos and buffer state
        first, second = cl.status(), cl.status()
        assert first == "<Idle|WPos:800.000,800.000,300.000|Bf:15,128|FS:0,0|WCO:-800.000,-800.000,-300.000>"
        assert second == "<Idle|WPos:800.000,800.000,300.000|Bf:15,128|FS:0,0|Ov:100,100,100>"
        reports = [cl.status() for _ in range(10)]
        assert sum("WCO:" in r for r in reports) == 1  # every 10th report when idle
        cl.send("$$\n")
        got = cl.until(lambda x: x == "ok")
        assert got[0] == "$0=10" and "$10=2" in got and "$22=1" in got and "$20=1" in got
        assert "$110=6000.000" in got and "$122=200.000" in got and got[-2] == "$132=300.000"
        cl.send("G10 L2 P1 X-700 Y-700 Z-290\n$#\n")
        got = cl.until(lambda x: x == "ok" and len(cl.seen) > 2 and cl.seen[-2].startswith("[PRB"))
        assert "[G54:-700.000,-700.000,-290.000]" in got and "[G28:0.000,0.000,0.000]" in got
        assert got[-4:] == ["[G92:0.000,0.000,0.000]", "[TLO:0.000]", "[PRB:0.000,0.000,0.000:0]", "ok"]
        cl.send("G10 L20 P1 X0 Y0 Z0\nM8\nG1 F600\n$G\n")
        got = cl.until(lambda x: x.startswith("[GC:"))
        assert got[-1] == "[GC:G1 G54 G17 G21 G90 G94 M5 M8 T0 F600 S0]" and cl.line() == "ok"
        assert cl.status().startswith("<Idle|WPos:0.000,0.000,0.000|")
        cl.send("G2 X1\nQ5\nG1 X1.1 X2\nG1 X1." + "0" * 80 + "\n")  # arcs not modelled; no Q
        assert cl.oks(4) == ["error:20", "error:20", "error:25", "error:11"]  # repeated word; too long


def test_grbl_soft_limit_alarm2_holds_then_resets_keeping_the_position() -> None:
    with grbl(time_scale=0.01) as (fake, cl):
        cl.send("M8\nG0 X100 Y100 Z200\nG0 X100 Y100 Z310\nG0 X1\n")  # Z310 = machine +10: outside
        got = cl.until(lambda x: x == "[MSG:Reset to continue]")
        assert got[-2:] == ["ALARM:2", "[MSG:Reset to continue]"] and got.count("ok") == 2
        assert not fake.vacuum and not fake.position_lost and fake.state == "Alarm"
        assert cl.status().startswith("<Alarm|")
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)
        assert cl.line() == "[MSG:'$H'|'$X' to unlock]"
        assert not fake.position_lost
        assert [e.kind for e in fake.executed if e.kind != "motion"][-3:] == ["alarm", "vacuum_off", "reset"]


def test_grbl_hard_limit_fault_and_brown_out() -> None:
    with grbl(Faults(alarm_at=3), time_scale=0.01) as (fake, cl):
        cl.send("M8\nG0 X700 Y10 Z200\nG0 X10 Y10 Z200\n")
        got = cl.until(lambda x: x == "[MSG:Reset to continue]")
        assert got[-2] == "ALARM:1" and fake.position_lost and not fake.vacuum
        assert [e.kind for e in fake.executed][-3:] == ["motion", "alarm", "vacuum_off"]
        assert motions(fake)[-1].line == "G0 X700 Y10 Z200"  # line 2 ran, line 3 hit the switch
        cl.send("G0 X1\n")
        cl.send("?")
        assert cl.until(lambda x: x.startswith("<"))[-1].startswith("<Alarm|")  # blocked but reporting
        assert len(fake.received) == 3  # the locked-up main loop takes no line
    with grbl(Faults(reset_at=3), time_scale=0.01) as (fake, cl):
        cl.send("M8\nG0 X700 Y10 Z200\nG0 X10 Y10 Z200\n")
        got = cl.until(lambda x: x == BANNER)
        assert "ALARM:3" not in got and cl.line() == "[MSG:'$H'|'$X' to unlock]"
        assert fake.position_mm == (700.0, 10.0, 200.0) and fake.position_lost and not fake.vacuum
        assert cl.status().startswith("<Alarm|MPos:0.000,0.000,0.000|")  # it believes it is at 0,0,0
        assert fake.executed[-1] == Event("reset", "power-up", (700.0, 10.0, 200.0), False,
                                          fake.executed[-1].t_s, 0, "brown-out")


def test_grbl_answer_faults() -> None:
    with grbl(Faults(error_at=2, garbage_at=3, error_code=24)) as (fake, cl):
        cl.send("G21\nG0 X10 Y10 Z10\nG0 X20 Y10 Z10\nG4 P0\n")
        assert cl.line() == "ok" and cl.line() == "error:24"
        raw = cl.buf
        while raw.count(b"\n") < 2:
            raw += cl.port.read(64)
        assert raw.startswith(b"o\xfek\r\nok\r\n")
        assert [e.line for e in motions(fake)] == ["G0 X20 Y10 Z10"]  # the rejected line never ran
    with grbl(Faults(silent_after=1), time_scale=0.001) as (fake, cl):
        cl.send("G21\nG0 X10 Y10 Z10\nG0 X20 Y10 Z10\n")
        assert cl.line() == "ok"
        assert fake.wait(lambda f: len(motions(f)) == 2)  # executes, answers nothing
        cl.send("?")
        with pytest.raises(TimeoutError):
            cl.line(0.2)
    seen: list[tuple[int, str]] = []
    with grbl(Faults(on_execute=lambda n, line: seen.append((n, line))), time_scale=0.001) as (fake, cl):
        cl.send("G21\nG0 X10 Y10 Z10\nM8\n")
        cl.oks(3)
        assert seen == [(1, "G21"), (2, "G0 X10 Y10 Z10"), (3, "M8")]


def test_grbl_port_loss() -> None:
    with grbl(Faults(port_loss_at=2), time_scale=0.001) as (fake, cl):
        cl.send("G21\nG0 X10 Y10 Z10\n")
        assert fake.wait(lambda f: f.port_lost)
        with pytest.raises(serial.SerialException):
            for _ in range(50):
                cl.port.read(10)
                cl.port.write(b"?")
        assert fake.wait(lambda f: len(motions(f)) == 1)  # the board keeps running what it has


def test_grbl_rx_buffer_overflow_is_recorded() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("".join(f"G0 X{i} Y1 Z1\n" for i in range(1, 40)))  # planner full, RX overflows
        assert fake.wait(lambda f: f.overflow)
        assert fake.max_buffered_bytes == 127
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)


# -- DTR and HUPCL ------------------------------------------------------------------------


def set_hupcl(port: serial.Serial, on: bool) -> None:
    a = termios.tcgetattr(port.fd)
    a[2] = a[2] | termios.HUPCL if on else a[2] & ~termios.HUPCL
    termios.tcsetattr(port.fd, termios.TCSANOW, a)


def test_dtr_reset_on_open_and_hupcl_on_close() -> None:
    fake = FakeController("grbl", Faults(boot_s=0.05), reset_on_open=True, time_scale=REAL)
    fake.start()
    try:
        cl = Client(fake)
        cl.until(lambda x: x == BANNER)  # the first open resets the board (DTR asserted)
        assert cl.line() == "[MSG:'$H'|'$X' to unlock]" and fake.executed[-1].cause == "dtr"
        cl.send("$X\nM8\nG0 X700 Y700 Z200\n")
        cl.oks(3)
        cl.close()  # pyserial leaves HUPCL as it was: set, like a real serial port's default
        assert fake.wait(lambda f: not f.attached) and fake.hupcl_at_close == [True]
        assert fake.vacuum and fake.state == "Run"  # closing does not reset: DTR just dropped
        cl = Client(fake)
        cl.until(lambda x: x == BANNER)  # DTR asserted again: reset
        assert not fake.vacuum and fake.position_lost and fake.executed[-1].cause == "dtr"
        assert fake.executed[-2].kind == "vacuum_off" and fake.executed[-3].kind == "motion"
        # a sender that clears HUPCL keeps DTR asserted across the close: no reset at reopen
        cl.send("$X\nM8\nG0 X700 Y700 Z100\n")
        cl.oks(3)
        set_hupcl(cl.port, False)
        cl.close()
        assert fake.wait(lambda f: not f.attached) and fake.hupcl_at_close[-1] is False
        n = len(fake.executed)
        cl = Client(fake)
        assert "Run|" in cl.status() or "Idle|" in cl.status()  # answers at once: it never rebooted
        assert fake.vacuum and fake.opens == 3 and all(e.kind != "reset" for e in fake.executed[n:])
        cl.send("\x18")
        cl.until(lambda x: x == BANNER)
        cl.close()
    finally:
        fake.close()


def test_board_runs_on_while_no_host_is_attached() -> None:
    fake = FakeController("grbl", time_scale=0.01)
    fake.start()
    try:
        cl = Client(fake)
        cl.send("G0 X100 Y100 Z200\nG0 X200 Y100 Z200\nM8\n")
        cl.close()  # the bytes already sent are in the controller's RX buffer
        assert fake.wait(lambda f: f.vacuum and f.state == "Idle")
        assert [e.kind for e in fake.executed] == ["motion", "motion", "vacuum_on"]
        assert not fake.reset_on_open and fake.opens == 1
    finally:
        fake.close()


# -- Marlin 2 -------------------------------------------------------------------------------


def nline(n: int, code: str) -> str:
    body = f"N{n} {code}"
    cs = 0
    for b in body.encode():
        cs ^= b
    return f"{body}*{cs}\n"


@contextlib.contextmanager
def board(kind: str, faults: Faults | None = None, **kw: object) -> Iterator[tuple[FakeController, Client]]:
    fake = FakeController(kind, faults, **kw)  # type: ignore[arg-type]
    fake.start()
    cl = Client(fake)
    try:
        yield fake, cl
    finally:
        cl.close()
        fake.close()


def test_marlin_ok_when_planned_m400_waits_with_busy_and_fan_is_not_synchronised() -> None:
    with board("marlin", time_scale=0.05) as (fake, cl):
        cl.send("M110 N0\n")
        assert cl.oks(1) == ["ok"]
        cl.send(nline(1, "G0 X100 Y100 Z200 F9000") + nline(2, "M106 P0 S255"))
        cl.oks(2)
        assert fake.vacuum and len(motions(fake)) == 0  # the fan came on before the move ran
        cl.send(nline(3, "M400"))
        got = cl.oks(1)
        assert "echo:busy: processing" in got and len(motions(fake)) == 1  # M400: after the motion
        assert motions(fake)[0].line == "G0 X100 Y100 Z200 F9000"  # as programmed (runs at M203's cap)
        on = next(e for e in fake.executed if e.kind == "vacuum_on")
        assert on.t_s < motions(fake)[0].t_s and on.wpos_mm == (0.0, 0.0, 0.0)
        cl.send(nline(4, "G4 P100") + nline(5, "M114"))
        got = cl.oks(2)
        assert fake.executed[-1].kind == "dwell"
        assert "X:100.00 Y:100.00 Z:200.00 E:0.00 Count X:8000 Y:8000 Z:80000" in got


def test_marlin_planner_and_command_ring_fill_then_ok_waits() -> None:
    with board("marlin", time_scale=REAL) as (fake, cl):
        cl.send("".join(nline(i, f"G1 X{10 * i} F600") for i in range(1, 21)))  # 20 moves of 1 s
        assert fake.wait(lambda f: len(f.planner) == 15 and len(f._queue) == 3)
        got = cl.oks(15)
        assert got.count("ok") == 15 and len(fake.received) == 19  # 15 planned, 1 waiting, 3 queued
        assert not motions(fake)
        fake.power_cycle()
        assert cl.until(lambda x: x == "start")


def test_marlin_resend_for_a_bad_checksum_and_the_rx_flush() -> None:
    with board("marlin") as (fake, cl):
        cl.send(nline(1, "G90") + "N2 G0 X1*0\n")
        got = cl.until(lambda x: x.startswith("Resend:"))
        assert got[-2:] == ["Error:checksum mismatch, Last Line: 1", "Resend: 2"] and cl.line() == "ok"
        cl.send(nline(3, "G0 X2"))  # skipped a number
        got = cl.until(lambda x: x.startswith("Resend:"))
        assert got[-2:] == ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2"]
    with board("marlin", marlin_flush_rx=True) as (fake, cl):
        cl.send(nline(1, "G90") + "N2 G0 X1*0\n" + nline(3, "G0 X2") + nline(4, "G0 X3"))
        cl.until(lambda x: x.startswith("Resend:"))
        assert cl.line() == "ok"
        assert fake.wait(lambda f: f.lost == 2) and fake.received == ["G90"]
        assert fake.sent.count("ok") == 2  # G90's and the resend's: lines 3 and 4 were flushed


def test_marlin_reboot_bogus_resend_and_error_without_resend() -> None:
    with board("marlin", Faults(reboot_at=3), time_scale=0.01) as (fake, cl):
        cl.send(nline(1, "M106 P0") + nline(2, "G0 X100 F6000"))
        cl.oks(2)
        cl.send(nline(3, "G0 X200 F6000"))
        got = cl.until(lambda x: x == "start")
        assert cl.line() == "echo: Watchdog Reset"
        assert not fake.vacuum and fake.position_lost and fake.last_line == 0
        assert [e.kind for e in fake.executed][-2:] == ["vacuum_off", "reset"]
        cl.send(nline(4, "G0 X300"))  # the host goes on numbering: Marlin wants line 1
        got = cl.until(lambda x: x.startswith("Resend:"))
        assert got[-1] == "Resend: 1"
    with board("marlin", Faults(bogus_resend_at=6)) as (fake, cl):
        cl.send("".join(nline(i, f"G0 X{i}") for i in range(1, 6)))
        cl.oks(5)
        cl.send(nline(6, "G0 X6"))
        got = cl.until(lambda x: x.startswith("Resend:"))
        assert got[-1] == "Resend: 2" and fake.received == [f"G0 X{i}" for i in range(1, 6)]
    with board("marlin", Faults(error_no_resend_at=2)) as (fake, cl):
        cl.send(nline(1, "G90") + nline(2, "G0 X1"))
        got = cl.oks(1)
        assert got[0].startswith("Error:Line Number") and fake.received == ["G90"]
        with pytest.raises(TimeoutError):
            cl.line(0.2)  # no Resend, no ok


def test_marlin_reports_m503_m211_and_clamping_soft_endstops() -> None:
    with board("marlin") as (fake, cl):
        cl.send("M503\n")
        got = cl.until(lambda x: x == "ok")
        assert "echo:  M92 X80.00 Y80.00 Z400.00" in got and "echo:  M203 X150.00 Y150.00 Z20.00" in got
        assert "echo:  M201 X1000.00 Y1000.00 Z100.00" in got and "echo:  M206 X0.00 Y0.00 Z0.00" in got
        assert "echo:  M211 S1 ; ON" in got and any(x.startswith("echo:  M204 P") for x in got)
        cl.send("M211\n")
        assert cl.oks(1)[:2] == ["echo:  M211 S1 ; ON",  # Marlin 2.1 M211.cpp M211_report()
                                 "echo:  Min:  X0.00 Y0.00 Z0.00   Max:  X700.00 Y700.00 Z300.00"]
        cl.send("G0 X800 Y-5 Z10\nM400\n")  # clamped to the soft endstops, no error
        cl.oks(2)
        assert fake.position_mm == (700.0, 0.0, 10.0)


def test_dtr_reset_on_open_marlin() -> None:
    with board("marlin", Faults(boot_s=0.05), reset_on_open=True) as (_fake, cl):
        assert cl.until(lambda x: x == "start") and cl.line() == "echo: External Reset"
        cl.send("M110 N0\n")
        assert cl.oks(1) == ["ok"]


# -- Klipper --------------------------------------------------------------------------------


def test_klipper_set_pin_runs_in_step_with_motion_and_m400_waits() -> None:
    with board("klipper", time_scale=0.05) as (fake, cl):
        cl.send("G0 X100 Y100 Z200 F6000\nSET_PIN PIN=vacuum VALUE=1\nG4 P100\n")
        cl.oks(3)
        assert not fake.vacuum  # queued behind the move
        cl.send("M400\n")
        cl.oks(1)
        assert [e.kind for e in fake.executed] == ["motion", "vacuum_on", "dwell"] and fake.vacuum
        cl.send("G0 X900\nFOO\n")
        assert cl.oks(2) == ["!! Move out of range: 900.000 100.000 200.000 [0.000]", "ok",
                             '// Unknown command:"FOO"', "ok"]


def test_klipper_faults() -> None:
    with board("klipper", Faults(error_at=2, reset_at=4), time_scale=0.01) as (fake, cl):
        cl.send("G90\nG0 X1\nSET_PIN PIN=vacuum VALUE=1\nG0 X50 F6000\nM400\n")
        got = cl.until(lambda x: x.startswith("!! Lost"))
        assert '!! Unknown command:"G0"' in got
        assert not fake.vacuum and fake.state == "Shutdown" and fake.position_lost
        cl.send("G0 X1\n")
        assert "!! Printer is not ready" in cl.until(lambda x: x == "!! Printer is not ready")


def test_marlin_quickstop_and_emergency_parser() -> None:
    for emergency in (False, True):
        with board("marlin", time_scale=REAL, emergency_parser=emergency) as (fake, cl):
            cl.send(nline(1, "M106 P0") + nline(2, "G1 X100 F600") + nline(3, "G1 X200 F600")
                    + nline(4, "M400"))
            assert fake.wait(lambda f: f.state == "Run" and len(f.planner) == 2)
            cl.send(nline(5, "M410"))  # (in one burst with the moves it would act before them)
            if emergency:  # acted on at once: the moves stop where they are, M400 then returns
                cl.oks(5)
                assert not fake.planner and fake.state == "Idle"
                x = fake.position_mm[0]
                assert 0 <= x < 100 and fake.executed[-1].cause == "quickstop"
                assert fake.vacuum and not fake.position_lost  # Marlin keeps the stepper position
                cl.send(nline(6, "M114"))
                assert cl.oks(1)[0].startswith(f"X:{x:.2f} ")
            else:  # M400 blocks, and Marlin reads no command meanwhile: M410 waits its turn
                assert fake.wait(lambda f: len(f._rx) > 0)
                assert len(fake.received) == 4 and len(fake.planner) == 2 and fake.state == "Run"
                fake.power_cycle()


def test_estop_button() -> None:
    with grbl(time_scale=REAL) as (fake, cl):
        cl.send("M8\nG0 X100 Y100 Z200\n")
        cl.oks(2)
        assert fake.wait(lambda f: f.state == "Run")
        fake.estop()
        got = cl.until(lambda x: x == BANNER)
        assert got[0] == "ALARM:3" and not fake.vacuum and fake.position_lost
    with board("marlin", time_scale=REAL) as (fake, cl):
        cl.send("M106 P0\nG0 X100 F600\n")
        cl.oks(2)
        fake.estop()
        assert cl.line() == "Error:Printer halted. kill() called!" and fake.state == "Killed"
        cl.send("M114\n")
        with pytest.raises(TimeoutError):
            cl.line(0.1)  # halted: nothing is answered until a reset


def test_grbl_power_cycle_boots_into_the_homing_lock() -> None:
    """$22=1: banner, the lock message, Alarm at MPos 0; G-code error:9 until $H."""
    with grbl(Faults(power_cycle_at=3), time_scale=0.01) as (fake, cl):
        cl.send("M8\nG0 X700 Y10 Z200\nG0 X10 Y10 Z200\n")
        got = cl.until(lambda x: x == BANNER)
        assert "ALARM:3" not in got and cl.line() == "[MSG:'$H'|'$X' to unlock]"
        assert fake.position_lost and not fake.vacuum and fake.alarm
        assert fake.executed[-1].cause == "power-cycle"
        assert cl.status().startswith("<Alarm|MPos:0.000,0.000,0.000|")
        cl.send("G0 X1\n")
        assert cl.line() == "error:9"
        cl.send("$H\n")
        assert cl.oks(1)[-1] == "ok" and not fake.position_lost and not fake.alarm


def test_grbl_line_noise_with_and_without_the_buffer_field() -> None:
    for mask, bf in ((3, True), (1, False)):
        with grbl(Faults(noise_at=2), time_scale=0.001, settings={10: mask}) as (fake, cl):
            cl.send("G21\n")
            assert cl.line() == "ok"
            cl.send("G0 X10 Y10 Z10\n")
            raw = b""
            while raw.count(b"\n") < 4:
                raw += cl.port.read(64)
            assert b"o\xfek" in raw and b"\xfe\x07" in raw  # the ok garbled, noise between
            assert fake.wait(lambda f: len(motions(f)) == 1)  # the line ran all the same
            cl.buf = b""
            cl.send("?")
            st = cl.until(lambda x: x.startswith("<"))[-1]
            assert ("|Bf:" in st) == bf
            fake.faults.noise_at = None
            cl.port.reset_input_buffer()
            cl.buf = b""
            cl.send("G4 P0\n")
            assert cl.until(lambda x: x == "ok")


def test_grbl_check_mode_answers_and_a_bare_ok() -> None:
    with grbl() as (fake, cl):
        cl.send("$C\n")
        assert cl.oks(1) == ["[MSG:Enabled]", "ok"] and fake.check_mode
        cl.send("$C\n")
        assert cl.until(lambda x: x == BANNER)[:2] == ["[MSG:Disabled]", "ok"] and not fake.check_mode
    with grbl(Faults(check_bare_ok=True)) as (fake, cl):
        cl.send("$C\n")
        assert cl.oks(1) == ["ok"] and fake.check_mode
        assert cl.status().startswith("<Check|")
        cl.send("$C\n")
        assert cl.until(lambda x: x == BANNER)[0] == "ok" and not fake.check_mode


def test_grbl_reset_when_a_line_starts() -> None:
    with grbl(Faults(reset_when=lambda n, line: line.startswith("M9")), time_scale=0.01) as (fake, cl):
        cl.send("M8\nG0 X10 Y10 Z10\nM9\n")
        cl.until(lambda x: x == BANNER)
        assert fake.executed[-1].kind == "reset" and fake.position_lost and fake.faults.reset_when is None


def test_marlin_stale_resend_for_an_acknowledged_line() -> None:
    with board("marlin", Faults(stale_resend_at=3)) as (fake, cl):
        cl.send(nline(1, "G90") + nline(2, "G0 X1"))
        cl.oks(2)
        cl.send(nline(3, "M400"))
        got = cl.oks(2)
        assert got == ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok", "ok"]
        assert fake.received == ["G90", "G0 X1", "M400"]  # line 3 taken all the same, line 2 once
