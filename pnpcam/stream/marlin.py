"""Marlin 2 (queue.cpp, gcode.cpp): the ``M110 N0`` handshake, draining with ``M400`` through
``Error:``/``Resend:``/``ok`` groups, the set-down wait.  Marlin has no feed hold to empty."""

from __future__ import annotations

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


def drain(s: Session) -> None:
    """Send the firmware's sync line (M400) and wait for its ok (Marlin, Klipper).  Marlin's
    refusal of a line is a group — ``Error:`` naming the line, ``Resend: N``, ``ok`` — whose
    ok answers no line: a group for a line already acknowledged (stale) changes nothing; one
    for a line in flight means it and every line behind it were refused (never run)."""
    sync = sync_line(s)
    if sync is None:
        return  # nothing proves execution on this link: the lines acknowledged stand
    s._send(sync)
    waiting = len(s.pending) + 1
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while waiting:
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
        elif a.kind is Kind.OK:
            waiting -= 1
            if s.pending:
                s._ack()
        elif a.kind is Kind.ERROR and s._line_error(a):
            continue  # its Resend follows
        elif a.kind is Kind.RESEND:
            s._skip_oks += 1  # the group's ok answers no line
            num = a.number
            if num is not None and num > s.acked and s.pending:
                # a line in flight refused: Marlin refuses every numbered line behind it too
                # (each with its own group), nothing of them runs; the sync line is unnumbered
                refused = s.win.drop_from(num - 1)
                s.rejected.update(refused)
                s._skip_oks += max(0, len(refused) - 1)
                waiting -= len(refused)
                s.log(f"lines from {num} refused while draining ({a.text}): they never run")
            else:
                s.log(f"stale {a.text!r} for a line already acknowledged: ignored")
        elif a.kind is Kind.ERROR and s.pending:
            s.rejected.add(s.win.answered())
            waiting -= 1
        elif a.kind in (Kind.RESET, Kind.HALT):
            raise Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.HALT, s._concern(),
                        f"controller reported {a.text!r} while draining", position_lost=True)
        else:
            s.log(a.text)
    s._mark_executed(s.acked - 1)


def sync_line(s: Session) -> str | None:
    """The line that waits for all motion (M400) on this link, if it has one."""
    return next((w for w in s.link.sync if w == "M400"), None)


CONTROLLER = Controller("marlin", hello, drain, settle, no_empty)
