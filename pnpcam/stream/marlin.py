"""Marlin 2 (queue.cpp, gcode.cpp): the ``M110 N0`` handshake, draining with ``M400`` through
``Error:``/``Resend:``/``ok`` groups, the set-down wait.  Marlin has no feed hold to empty."""

from __future__ import annotations

import re

from pnpcam.errors import StopReason
from pnpcam.stream.answers import Kind
from pnpcam.stream.session import Controller, Session, Stop


def hello(s: Session) -> None:
    if s.cfg.checksums:
        s._hello("M110 N0")


def settle(s: Session) -> None:
    """After the set-down lines: ``M400`` and its ok (every line before it ran)."""
    sync = sync_line(s)
    if sync is not None:
        s._send(sync)
        s._await_ok(sync)


def no_empty(s: Session) -> tuple[bool, bool]:
    """No feed hold to come to rest: nothing is emptied, the position stands."""
    return False, True


#: the position report that ends a drain: Marlin gcode/host/M114.cpp
#: (report_current_position_projected: "X:… Y:… Z:… E:… Count …"), Klipper gcode.py cmd_M114
#: ("X:… Y:… Z:… E:…"); sent unnumbered after the sync line, it marks the end of its answers
REPORT = "M114"
_REPORT = re.compile(r"^X:\s*-?\d")


def drain(s: Session) -> None:
    """Send the firmware's sync line (M400), then ``M114``, and read every answer up to the
    position report and its ok (Marlin, Klipper): then every line sent before has been
    answered.  Both go unnumbered, so Marlin takes them whatever its line counter says.

    Marlin's refusal of a line is a group — ``Error:`` naming the line, ``Resend: N``, ``ok`` —
    whose ok answers no line.  A group may be stale (late noise about a line Marlin took: that
    line's ok still comes) or real (line N and every numbered line behind it refused, none of
    them run).  So once a group names a line in flight, the oks that follow are counted, not
    matched, until the report: the lines from N on that got an ok are the first of them (all
    but the sync line's), the rest were refused."""
    sync = sync_line(s)
    if sync is None:
        return  # nothing proves execution on this link: the lines acknowledged stand
    s._send(sync)
    s._send(REPORT)
    named: int | None = None  # the line a group named, while it is in doubt
    held_oks = 0  # oks since then
    reported = False
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while True:
        if s._pressed() >= 2:
            raise Stop(StopReason.INTERRUPT, s._concern(), "interrupted again (Ctrl-C): stopped")
        a = s._answer(deadline)
        if a is None:
            if s.clock.monotonic() >= deadline:
                raise Stop(StopReason.TIMEOUT, s._concern(), f"the controller stopped answering {sync} "
                           f"while draining ({s.cfg.timeout_s:g} s)")
            continue
        if s._progress(a):
            deadline = s.clock.monotonic() + s.cfg.timeout_s
        if a.kind is Kind.OK and s._skip_oks:
            s._skip_oks -= 1
        elif a.kind is Kind.OK and reported:
            break  # the report's ok: everything sent before it has been answered
        elif a.kind is Kind.OK:
            if named is not None:
                held_oks += 1
            elif s.pending:
                s._ack()
        elif a.kind is Kind.ERROR and s._line_error(a):
            continue  # its Resend follows
        elif a.kind is Kind.RESEND:
            s._skip_oks += 1  # the group's ok answers no line
            num = a.number
            if num is None or num <= s.acked:
                s.log(f"stale {a.text!r} for a line already acknowledged: ignored")
            elif named is None:
                named = num
        elif a.kind is Kind.ERROR and s.pending and named is None:
            s.rejected.add(s.win.answered())
        elif a.kind in (Kind.RESET, Kind.HALT):
            raise Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.HALT, s._concern(),
                       f"controller reported {a.text!r} while draining", position_lost=True)
        elif _REPORT.match(a.text):
            reported = True
        else:
            s.log(a.text)
    if named is not None:
        while s.pending and s.pending[0][0] + 1 < named and held_oks > 1:
            s._ack()  # lines before the named one
            held_oks -= 1
        taken = held_oks - 1  # one of them was the sync line's
        while s.pending and taken > 0:
            s._ack()
            taken -= 1
        refused = s.win.rewind()
        s.rejected.update(refused)
        if refused:
            s.log(f"{len(refused)} lines from line {refused[0] + 1} were refused while draining: they never run")
    s._mark_executed(s.acked - 1)


def sync_line(s: Session) -> str | None:
    """The line that waits for all motion (M400) on this link, if it has one."""
    return next((w for w in s.link.sync if w == "M400"), None)


CONTROLLER = Controller("marlin", hello, drain, settle, no_empty)
