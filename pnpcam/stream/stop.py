"""The stop procedure: every stop ends the same way, in one function returning a
:class:`StopReport` that the CLI only formats (via :class:`~pnpcam.errors.StreamStopped`).

Stop sending; where the link works, feed hold and drain (every accepted line runs, nothing is
left for a later cycle start); a part held is set down with lines pnpcam generates and proves
safe (:mod:`pnpcam.stream.recovery`).  A reset by the controller needs no drain (it dropped its
planner, its outputs are off).  A second fault during the procedure — a second Ctrl-C, line
noise, silence — holds the machine and, where the firmware can (GRBL), empties it once the hold
has come to rest (:func:`pnpcam.stream.grbl.hold_and_empty`, position kept).  The part's status
follows what ran: a vacuum-on never answered did not run, so its part was never lifted.  The
journal is written last, with the position lost where any reset in the procedure says so.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.errors import HeldStatus, StopReason, StreamError, StreamStopped
from pnpcam.stream.answers import Kind, parse_status
from pnpcam.stream.facts import VAC_OFF, VAC_ON
from pnpcam.stream.journal import Ended, HeldPart
from pnpcam.stream.session import Controller, Session, Stop
from pnpcam.stream.state import State

Cell = tuple[int, int, int]


@dataclass(frozen=True)
class StopReport:
    """What a stop leaves (the fields of :class:`~pnpcam.errors.StreamStopped`)."""

    reason: StopReason
    detail: str
    line: int
    move: int
    moves_done: int
    n_moves: int
    held: tuple[int, Cell, Cell] | None
    held_status: HeldStatus
    machine_now: str
    position_lost: bool
    resumable: bool
    ran_to_line: int

    def error(self) -> StreamStopped:
        return StreamStopped(self.reason, self.detail, self.line, self.move, self.moves_done, self.n_moves,
                             self.held, self.held_status, self.machine_now, self.position_lost, self.resumable,
                             self.ran_to_line)


def part_after_reset(s: Session) -> tuple[HeldPart | None, HeldStatus]:
    """The part after the controller reset itself (vacuum off): one proven held may have
    fallen; a vacuum-on never answered did not run before the reset, and nothing after it
    did (the firmwares answer a vacuum line before the next line runs), so its part was
    never lifted: no part is involved."""
    held = s._held_part()
    if held is None:
        return None, HeldStatus.NONE
    return held, HeldStatus.MAY_HAVE_FALLEN if held.certain else HeldStatus.UNCERTAIN


def doubt(s: Session, held: HeldPart | None) -> HeldPart | None:
    """``held`` made uncertain when a vacuum line's answer arrived unreadable — unless a later
    line of the same kind and move (the guard that repeats it) was answered ``ok`` and is known
    executed: the vacuum is then in that state whatever became of the first."""
    f = s.job.facts
    out = s.job.out
    last = s.trk.exec_idx

    def settled(i: int) -> bool:
        return any(f.kind[j] == f.kind[i] and out.move[j] == out.move[i] and j not in s.rejected
                   and j not in s.doubtful for j in range(i + 1, last + 1))

    moves = {out.move[i] for i in s.doubtful if f.kind[i] in (VAC_ON, VAC_OFF) and not settled(i)}
    if held is not None and held.move in moves:
        return HeldPart(held.move, held.pick, held.place, False)
    if held is None and moves:
        return s.trk.part_of(max(moves), certain=False)
    return held


def set_down(s: Session, ctrl: Controller, held: HeldPart, notes: list[str], why: str = "") -> tuple[HeldPart, HeldStatus, str]:
    """Send verified lines that set ``held`` down; (part, status, machine now)."""
    tip = s._tip()
    if s.job.recover is None or tip is None:
        notes.append("the held part cannot be set down automatically (no plan to prove it safe)")
        return held, HeldStatus.HELD, "stopped with the part in the gripper, vacuum on"
    executed = tuple(s.job.out.text[i] for i in range(s.exec_idx + 1)
                     if i not in s.rejected)
    rec = s.job.recover(executed, (tip[0], tip[1]), held)
    if rec is None:
        notes.append("no proven-safe way to set the held part down was found")
        return held, HeldStatus.HELD, "stopped with the part in the gripper, vacuum on"
    lines, where = rec
    s._to(State.RECOVERING)
    cell = "place" if where == "placed" else "pick"
    s.log(f"setting the held part down at its {cell} cell ({len(lines)} verified lines)")
    for line in lines:
        s._send(line)
        s._await_ok(line)
    s._to(State.DRAINING)
    ctrl.settle(s)
    if where == "placed":
        s.job.moves_before += 1  # this move's part is where the plan wants it
        s.trk.moves_before += 1
    s.trk.released()
    if not held.certain:
        notes.append(f"{why or 'the settle dwell after the vacuum switch was rejected, so the head moved on at once'}: "
                     f"the part of move {held.move} may not have been gripped; the gripper was set down at its "
                     f"{cell} cell and released — check where the part is")
        return held, HeldStatus.UNCERTAIN, f"stopped, gripper set down at the {cell} cell, vacuum off"
    return held, HeldStatus(where), (f"stopped, the part of move {held.move} set down at its {cell} cell "
                                     f"{list(held.place if where == 'placed' else held.pick)}, vacuum off")


def stop(s: Session, ctrl: Controller, e: Stop) -> StopReport:
    """The safe stop after ``e`` (see module doc): what the report says."""
    out = s.job.out
    reason = e.reason
    # a controller with no status report (Marlin, Klipper) shows nothing after a reboot but its
    # banner (Marlin MarlinCore.cpp setup(): SERIAL_ECHOLNPGM("start"), then current_position =
    # home_offset, every axis unhomed; Klipper gcode.py _respond_state("Ready")), and a banner
    # printed while the port was gone is lost with it (pyserial flushes the input at open):
    # a replugged USB-powered board has rebooted unseen, so a port loss loses the position
    lost = e.position_lost or (reason is StopReason.PORT_LOST and not s.link.status)
    if reason is StopReason.TIMEOUT:
        s.cap = s.clock.monotonic() + AFTER_SILENCE_S  # one deadline for the whole stop (issue 20)
    machine_reset = reason in (StopReason.ALARM, StopReason.RESET, StopReason.HALT)
    notes: list[str] = []
    held_status = HeldStatus.NONE
    machine_now = ""
    held: HeldPart | None = None
    try:
        if s.state is State.HANDSHAKE and not machine_reset:
            machine_now = "nothing of the program ran (stopped before streaming)"
        elif machine_reset:
            # the firmware dropped its planner and switched its outputs off: the vacuum is off
            held, held_status = part_after_reset(s)
            machine_now = "reset by the controller itself: motion stopped, vacuum off, planner empty"
        elif reason is StopReason.PART_LOST:
            held, held_status, machine_now, kept = part_lost(s, ctrl, out.move[min(max(e.idx, 0), len(out.text) - 1)])
            lost = lost or not kept
        elif reason is StopReason.LINE_NOISE:
            s._rt(s.link.feed_hold)
            held, held_status, machine_now, kept = held_and_emptied(s, ctrl)
            lost = lost or not kept
        elif reason is not StopReason.PORT_LOST and (reason is not StopReason.TIMEOUT or alive(s)):
            if s.state in (State.STREAMING, State.HANDSHAKE) and s.link.feed_hold:
                s._rt(s.link.feed_hold)
                s._to(State.HOLDING)
            s._to(State.DRAINING)
            s._rt(s.link.cycle_start)
            ctrl.drain(s)
            held = doubt(s, s._held_part())
            unsure = s.trk.effective(s.exec_idx)[2]
            why = ""
            if held is not None and reason is StopReason.NO_SENSOR:
                held, why = HeldPart(held.move, held.pick, held.place, False), "the vacuum switch could not be read"
            if held is not None:
                held, held_status, machine_now = set_down(s, ctrl, held, notes, why)
            elif unsure is not None:
                held, held_status = s.trk.part_of(unsure, certain=False), HeldStatus.UNCERTAIN
                machine_now = "stopped, nothing left to run, vacuum off"
                notes.append(f"the settle dwell of move {unsure} was rejected, so the head moved on at once: "
                             "its part may not have been carried — check where it is")
            else:
                machine_now = "stopped, nothing left to run, vacuum off"
        else:
            # the controller may run on through every line it took (Klipper answers a line when
            # it is queued; GRBL and Marlin run their buffers): a vacuum line among them that is
            # not proven run leaves its part in doubt, whatever the executed line says
            held = s._uncertain_part() or s._held_part()
            held_status = (HeldStatus.UNCERTAIN if held is not None and not held.certain
                           else HeldStatus.HELD if held is not None else HeldStatus.NONE)
            last = out.file_line[min(s.sent, len(out.text)) - 1] if s.sent else 0
            machine_now = ("unknown: the link is gone — the controller may still run the lines it had, up to "
                           f"file line {last} (each safe to run: pnpcam never leaves an unsafe line in flight)")
    except Stop as s2:
        notes.append(f"then: {s2.detail}")
        lost = lost or s2.position_lost
        if s2.reason is StopReason.LINE_NOISE:
            reason = StopReason.LINE_NOISE
        if s2.reason in (StopReason.ALARM, StopReason.RESET, StopReason.HALT):
            held, held_status = part_after_reset(s)
            machine_now = "reset by the controller itself: motion stopped, vacuum off, planner empty"
        elif s2.reason in (StopReason.INTERRUPT, StopReason.LINE_NOISE, StopReason.TIMEOUT) and s.link.feed_hold:
            try:
                if s2.reason is not StopReason.INTERRUPT:
                    s._rt(s.link.feed_hold)
                if s.state is not State.HOLDING:
                    s._to(State.HOLDING)
                held, held_status, machine_now, kept = held_and_emptied(s, ctrl)
                lost = lost or not kept
                if s2.reason is StopReason.INTERRUPT:
                    machine_now = "feed hold (second Ctrl-C), then " + machine_now
            except Stop as s3:
                notes.append(f"then: {s3.detail}")
                held = s._held_part() or s._uncertain_part()
                held_status = HeldStatus.UNCERTAIN if held is not None else HeldStatus.NONE
                machine_now = "unknown after a second fault"
        else:
            held = s._held_part() or s._uncertain_part()
            held_status = HeldStatus.UNCERTAIN if held is not None else HeldStatus.NONE
            machine_now = "unknown after a second fault"
    if s.state is not State.FAILED:
        s._to(State.FAILED)
    before = reason is StopReason.REFUSED and s.acked == 0  # nothing of the program was sent
    idx = min(max(e.idx, 0), len(out.text) - 1) if out.text else 0
    line = 0 if before else (out.file_line[idx] if out.text else 0)
    move = 0 if before else (out.move[idx] if out.text else 0)
    detail = e.detail + ("; " + "; ".join(notes) if notes else "")
    gone = held_status in (HeldStatus.PLACED, HeldStatus.RETURNED)
    try:
        s._journal_now(state="stopped", held_part=None if gone else held,
                          vacuum="off" if machine_reset or held is None or gone or held_status in (
                              HeldStatus.MAY_HAVE_FALLEN,) else ("on" if held_status is HeldStatus.HELD
                                                                 else "unknown"),
                          position_lost=lost or s.job.journal.position_lost,
                          ended=Ended(str(reason), line, move, detail))
    except StreamError as exc:
        notes.append(str(exc))
    s.progress(s._moves_done(), s.job.journal.n_moves, s.acked, len(out.text))
    ran = out.file_line[s.exec_idx] if s.exec_idx >= 0 else 0
    return StopReport(reason, detail, line, move, s._moves_done(), s.job.journal.n_moves,
                      None if held is None else (held.move, held.pick, held.place), held_status, machine_now,
                      lost, reason is not StopReason.REFUSED, ran)


def part_lost(s: Session, ctrl: Controller, move: int) -> tuple[HeldPart | None, HeldStatus, str, bool]:
    """The vacuum switch showed the carried part of ``move`` gone: never go on, never place air.
    GRBL (feed hold already sent): the hold comes to rest and a soft reset empties the controller
    with the position kept (the vacuum goes off with it).  Marlin, Klipper: nothing is in flight
    (the descent onto the place waits for the switch), so the vacuum goes off where the head
    stands.  (part, "may have fallen", machine now, position kept)."""
    part = s.trk.part_of(move, certain=True)
    kept = True
    if s.link.feed_hold:
        if s.state is not State.HOLDING:
            s._to(State.HOLDING)
        emptied, kept = ctrl.empty(s)
        now = ("feed hold at once, then emptied by a soft reset (position "
               f"{'kept' if kept else 'lost'}): stopped where the grip was lost, vacuum off" if emptied else
               "feed hold at once: stopped where the grip was lost, vacuum still on (nothing was emptied: reset the "
               "controller before a cycle start)")
    else:
        s._to(State.DRAINING)
        for line in s.job.sense.vacuum_off if s.job.sense is not None else ():
            s._send(line)
            s._await_ok(line)
        ctrl.settle(s)
        now = "stopped above the place before setting anything down, vacuum off"
    s.trk.released()
    return part, HeldStatus.MAY_HAVE_FALLEN, now, kept


def held_and_emptied(s: Session, ctrl: Controller) -> tuple[HeldPart | None, HeldStatus, str, bool]:
    """Feed hold sent: :meth:`_hold_and_empty`, then where the part is; (part, status,
    machine now, position kept)."""
    emptied, kept = ctrl.empty(s)
    if emptied:
        held, status = part_after_reset(s)  # the reset switched the vacuum off
        held = doubt(s, held)
        if held is not None and not held.certain:
            status = HeldStatus.UNCERTAIN
        ran = s.job.out.file_line[s.exec_idx] if s.exec_idx >= 0 else 0
        now = (f"{'held at rest' if kept else 'held'}, then emptied by a soft reset (position "
               f"{'kept' if kept else 'lost'}): the lines "
               f"up to file line {ran} ran, perhaps a few motions after it, and nothing more will (a cycle "
               "start runs nothing); vacuum off")
        return held, status, now, kept
    held = doubt(s, s._held_part())
    status = HeldStatus.NONE if held is None else (HeldStatus.HELD if held.certain else HeldStatus.UNCERTAIN)
    st = s.status
    if not s.pending and st is not None and st.planner_free is not None and st.planner_free >= s._planner_max:
        return held, status, "feed hold with nothing left in the controller (a cycle start runs nothing)", kept
    return held, status, ("feed hold: motion stopped where it was; the controller still holds lines "
                          "(a cycle start would run them)"), kept


#: how long the stop after a silence listens for a sign of life: the controller has been silent
#: for the whole timeout already, so the stop must not wait another (issue 20: a stop within the
#: timeout plus 2 s); a status report (GRBL ``?``) comes back within milliseconds
PROBE_S = 0.5

#: everything the stop after a silence does — the probe, a drain, a set-down — ends this long after
#: it began (:attr:`Session.cap`), whatever the controller sends meanwhile: a controller that
#: answers again but does not finish in time is reported as it stands
AFTER_SILENCE_S = 1.5

#: answers that show the controller working: an answer to a line (or Marlin's busy keepalive), a
#: status report (GRBL, to the probe's ``?``); anything else — a stray line, ``echo:``/``//``
#: chatter, garbage — shows nothing and does not end or extend the probe
_LIFE = (Kind.OK, Kind.ERROR, Kind.RESEND, Kind.BUSY, Kind.STATUS)


def alive(s: Session) -> bool:
    """Whether the controller still works: a status report (after a status query) or an answer
    to a line within one probe of :data:`PROBE_S` (at most the timeout) that no other answer
    extends.  A reset, halt or alarm announced meanwhile is that stop."""
    if s.link.status:
        s._rt(s.link.status)
    deadline = s.clock.monotonic() + min(PROBE_S, s.cfg.timeout_s)
    while True:
        try:
            a = s._answer(deadline)
        except Stop:
            return False
        if a is None:
            if s.clock.monotonic() >= deadline:
                return False
            continue
        if a.kind is Kind.STATUS:
            if parse_status(a.text) is None:
                continue
            s._on_status(a.text)
        if a.kind in _LIFE:
            s._unread(a)  # the drain that follows takes it as the answer it is
            return True
        if a.kind in (Kind.ALARM, Kind.RESET, Kind.HALT):
            reason = {Kind.ALARM: StopReason.ALARM, Kind.RESET: StopReason.RESET}.get(a.kind, StopReason.HALT)
            raise Stop(reason, s._concern(), f"controller reported {s._why(a.text)} after its silence",
                       position_lost=a.kind is not Kind.ALARM or a.text.strip() not in s.link.position_kept)
        s.log(f"{a.text!r} after the silence: no sign that the controller works")
        if s.clock.monotonic() >= deadline:
            return False
