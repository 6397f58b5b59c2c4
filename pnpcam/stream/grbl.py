"""GRBL 1.1 (gnea/grbl): the handshake, draining by status reports, the set-down wait, the
feed hold that comes to rest and is emptied, ``$22`` (homing enabled), check mode (``$C``).

Sources: protocol.c (an empty line answered ``ok``; a completed hold suspends the main loop),
report.c (status ``<Idle|…|Bf:planner,rx>``, ``Hold:0`` complete / ``Hold:1`` decelerating,
``[MSG:Enabled]`` / ``[MSG:Disabled]``), system.c (``$C`` needs Idle, leaving it soft-resets),
motion_control.c ``mc_reset()`` and main.c (what a reset keeps: see :func:`hold_and_empty`).
What a banner or an alarm means is the dialect's data (``[link]``: ``reset``, ``position_kept``).
"""

from __future__ import annotations

import re

from pnpcam.errors import StopReason, StreamError
from pnpcam.stream.answers import Answer, Kind
from pnpcam.stream.prepare import Outgoing
from pnpcam.stream.session import Controller, Session, Stop
from pnpcam.stream.state import State
from pnpcam.stream.window import CharCount

_HOMING = re.compile(r"^\$22=(\d+)", re.MULTILINE)  # GRBL $$: homing cycle enabled (settings.c, report.c)


def hello(s: Session) -> None:
    s._hello("")  # GRBL answers an empty line with ok ("for syncing", protocol.c)


def drain(s: Session) -> None:
    """Poll ``?`` until the controller is Idle with nothing outstanding (GRBL).  The wait
    ends ``timeout_s`` after the last sign of work (:meth:`_progress`)."""
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while True:
        if s._pressed() >= (1 if s.state is State.STREAMING else 2):
            s._rt(s.link.feed_hold)
            raise Stop(StopReason.INTERRUPT, s._concern(), "interrupted again (Ctrl-C): feed hold, stopped")
        a = s._answer(deadline, poll=True)
        if a is None:
            if s.clock.monotonic() >= deadline:
                raise Stop(StopReason.TIMEOUT, s._concern(),
                            f"the controller showed no progress for {s.cfg.timeout_s:g} s while draining")
            continue
        if s._progress(a):
            deadline = s.clock.monotonic() + s.cfg.timeout_s
        if a.kind is Kind.STATUS:
            s._on_status(a.text)
            st = s.status
            if st is not None and st.state == "Idle" and s.pending and st.rx_free is not None \
                    and st.rx_free >= s._rx_max and (st.planner_free or 0) >= s._planner_max:
                # idle, planner and receive buffer empty: the unanswered lines never arrived
                s.log(f"{len(s.pending)} lines sent were never received (lost on the line)")
                s.rejected.update(s.win.rewind())
                return
            if st is not None and st.state == "Hold" and st.sub == 1:
                continue  # GRBL report.c: Hold:1 still decelerating, Hold:0 complete
            if st is not None and st.state == "Hold":
                s._rt(s.link.cycle_start)
            if s.exec_idx >= s.acked - 1 and not s.pending:
                return
        elif a.kind is Kind.OK and s.pending:
            s._ack()
        elif a.kind is Kind.ERROR and s.pending:
            s.rejected.add(s.win.answered())  # rejected: it never runs
        elif a.kind in (Kind.ALARM, Kind.RESET):
            raise Stop(StopReason.ALARM if a.kind is Kind.ALARM else StopReason.RESET, s._concern(),
                        f"controller reported {s._why(a.text)} while draining",
                        position_lost=a.kind is Kind.RESET or a.text.strip() not in s.link.position_kept)
        else:
            s.log(a.text)


def wait_idle(s: Session) -> None:
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while True:
        a = s._answer(deadline, poll=True)
        if a is None:
            if s._pressed() >= 2:
                s._rt(s.link.feed_hold)
                raise Stop(StopReason.INTERRUPT, s._concern(), "interrupted again (Ctrl-C): feed hold while "
                            "setting the part down")
            if s.clock.monotonic() >= deadline:
                raise Stop(StopReason.TIMEOUT, s._concern(), "the controller stopped answering while "
                            "setting the part down")
            continue
        if s._progress(a):
            deadline = s.clock.monotonic() + s.cfg.timeout_s
        if a.kind is Kind.STATUS:
            s._on_status(a.text)
            if s.status is not None and s.status.state == "Idle":
                return
        elif a.kind in (Kind.ALARM, Kind.RESET):
            raise Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.ALARM, s._concern(),
                        f"controller reported {a.text!r} while setting the part down", position_lost=True)


def hold_and_empty(s: Session) -> tuple[bool, bool]:
    """GRBL after a feed hold: wait until the hold has come to rest (``Hold:0``), then
    soft-reset to empty the planner and the receive buffer, so that no later cycle start
    runs what was sent.  Returns (emptied, position kept).

    The position survives: grbl motion_control.c ``mc_reset()`` kills the steppers (and
    raises ALARM:3, position lost) only in a motion state — cycle, homing, jog — or while a
    hold still decelerates (``STEP_CONTROL_EXECUTE_HOLD``); once the hold is complete
    protocol.c (``EXEC_CYCLE_STOP``) has cleared that flag and the state is HOLD, and
    main.c zeroes ``sys_position`` only at power-up.  The reset does switch the spindle
    and coolant off (``mc_reset()``: ``spindle_stop()``, ``coolant_stop()``): a held part
    is let go.  Line noise meanwhile is tolerated: status reports get through.  When no report
    says the hold came to rest before the deadline, the controller is reset all the same and
    the position counted lost: nothing it holds may run on a later cycle start."""
    if not (s.link.feed_hold and s.link.soft_reset and s.link.status):
        return False, True
    end = s._until(min(10.0, s.cfg.timeout_s))  # within the stop's cap
    at_rest = False
    while not at_rest:
        a = s._answer_through_noise(end, poll=True)
        if a is None:
            if s.clock.monotonic() >= end:
                break  # no report of rest in time: empty it all the same, the position then lost
            s._pressed()
            continue
        if a.kind is Kind.STATUS:
            s._on_status(a.text)
            st = s.status
            at_rest = st is not None and (st.state == "Idle" or (st.state == "Hold" and st.sub == 0))
        elif a.kind is Kind.OK and s.pending:
            s._ack()
        elif a.kind is Kind.ERROR and s.pending:
            s.rejected.add(s.win.answered())
        elif a.kind in (Kind.ALARM, Kind.RESET):
            return True, False
    st = s.status
    if (at_rest and not s.pending and st is not None and st.planner_free is not None and s._planner_max
            and st.planner_free >= s._planner_max):
        return False, True  # nothing left in the controller: no reset (it would let a part go)
    if at_rest:
        s.log("the hold has come to rest: soft reset to empty the controller (position kept)")
    else:
        # a loaded planner that a cycle start would run unwatched is worse than a lost position
        # (the resume then homes first, or asks for the hand-homing steps)
        s.log("no report that the hold came to rest: soft reset to empty the controller (position lost)")
    s._rt(s.link.soft_reset)
    kept = at_rest
    end = s._until(min(10.0, s.cfg.timeout_s))  # within the stop's cap
    while True:
        a = s._answer_through_noise(end)
        if a is None:
            if s.clock.monotonic() >= end:
                break
            s._pressed()
            continue
        if a.kind is Kind.ALARM:
            kept = False  # ALARM:3: the reset came during motion after all
        elif a.kind is Kind.RESET:
            break
        elif a.kind is Kind.OK and s.pending:
            s._ack()
        elif a.kind is Kind.ERROR and s.pending:
            s.rejected.add(s.win.answered())
    # every line not answered by now was dropped with the buffers: it never runs
    s.rejected.update(s.win.rewind())
    s.status = s._query_status()
    return True, kept


def read_homing(s: Session, settings_text: str) -> None:
    m = _HOMING.search(settings_text)
    if m:
        s.homing_enabled = m.group(1) != "0"


def ask_homing(s: Session) -> None:
    """GRBL: read ``$$`` for ``$22`` (homing enabled); allowed in alarm."""
    s._send("$$")
    read_homing(s, "\n".join(s._collect("$$")))


def check_pass(s: Session, out: Outgoing) -> int:
    """Enter check mode, stream ``out`` ($ lines skipped), leave it (GRBL soft-resets)."""
    keep = [n for n, t in enumerate(out.text) if not t.startswith("$")]
    out = Outgoing(tuple(out.text[n] for n in keep), tuple(out.file_line[n] for n in keep),
                   tuple(out.move[n] for n in keep), out.n_moves)
    _toggle_check(s, "[MSG:Enabled]", entering=True)
    s._in_flight = 0
    try:
        acked = _check_lines(s, out)
    except StreamError as exc:
        try:
            _leave_check(s)
        except StreamError as exc2:
            raise StreamError(f"{exc}; leaving check mode failed too ({exc2}): reset the controller") from exc
        raise
    _leave_check(s)
    return acked


def _check_answer(s: Session, deadline: float) -> Answer:
    a = s._answer(deadline)
    while a is None:
        if s._pressed():
            raise Stop(StopReason.INTERRUPT, 0, f"interrupted ({s.interrupted_by()}) in check mode, before anything moved")
        if s.clock.monotonic() >= deadline:
            raise Stop(StopReason.TIMEOUT, 0, f"no answer from the controller for {s.cfg.timeout_s:g} s")
        a = s._answer(deadline)
    return a


def _check_lines(s: Session, out: Outgoing) -> int:
    win = CharCount(s.cfg.rx_buffer_bytes - 1)  # check mode streams by character counting too
    i = acked = 0
    n = len(out.text)
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while acked < n:
        while i < n and win.room(len(out.text[i]) + 1):
            s._send(out.text[i])
            win.sent(i, len(out.text[i]) + 1)
            i += 1
        a = _check_answer(s, deadline)
        if a.kind in (Kind.OK, Kind.ERROR) and win.pending:
            deadline = s.clock.monotonic() + s.cfg.timeout_s
            idx = win.answered()
            s._in_flight = len(win.pending)
            if a.kind is Kind.ERROR:
                raise StreamError(f"line {out.file_line[idx]} (move {out.move[idx]}): controller answered "
                                  f"{s._why(a.text)} to {out.text[idx]!r}")
            acked += 1
        elif a.kind in (Kind.ALARM, Kind.RESET):
            raise StreamError(f"line {out.file_line[min(acked, n - 1)]}: controller reported {s._why(a.text)}")
        else:
            s.log(a.text)
    return acked


def _leave_check(s: Session) -> None:
    _toggle_check(s, "[MSG:Disabled]", skip=s._in_flight)
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while _check_answer(s, deadline).kind is not Kind.RESET:
        pass  # leaving $C soft-resets: wait for the banner (pnpcam's own reset, the machine idle)


def _toggle_check(s: Session, expect: str, skip: int = 0, entering: bool = False) -> None:
    """Send ``$C``; its answer is ``expect`` then ``ok`` — or, on builds that print no
    feedback messages, a bare ``ok``: then a status report must show the mode entered."""
    s._send("$C")
    seen = False
    deadline = s.clock.monotonic() + s.cfg.timeout_s
    while True:
        a = _check_answer(s, deadline)
        if skip and a.kind in (Kind.OK, Kind.ERROR):
            skip -= 1
        elif a.text == expect:
            seen = True
        elif a.kind is Kind.OK:
            if not seen and entering and s.link.status:
                st = s._query_status()
                if st is None or st.state != "Check":
                    raise StreamError(f"the controller answered a bare ok to $C but reports "
                                      f"{st.state if st else 'no status'}, not Check: its check mode cannot be "
                                      "used — run with --no-preflight after pnpcam verify")
                s.log("$C answered with a bare ok; the status report shows check mode")
            return
        elif a.kind in (Kind.ERROR, Kind.ALARM):
            raise StreamError(f"the controller refused $C ({s._why(a.text)}): check mode needs it idle — "
                              "home it first (pnpcam stream --home)")
        else:
            s.log(a.text)


CONTROLLER = Controller("grbl", hello, drain, wait_idle, hold_and_empty)
