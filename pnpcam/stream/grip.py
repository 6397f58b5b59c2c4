"""The streamer at a sense point (:mod:`pnpcam.stream.sense`): read the vacuum switch, retry a
failed pick, stop when the retries run out or a carried part is gone.

Called by the streamer before it sends the line of a sense point, with nothing in flight.
Every line before the point has run first (the settle dwell's ``ok`` proves it on GRBL and
Marlin; else the firmware's drain), so the switch is read with the machine at rest: one round
trip — GRBL ``?`` (the ``Pn:`` field), Marlin ``M400`` + ``M119``, Klipper ``M400`` +
``QUERY_BUTTON``.
"""

from __future__ import annotations

from pnpcam.errors import StopReason
from pnpcam.stream.answers import Kind
from pnpcam.stream.sense import SenseJob, held_in_answer, held_in_status
from pnpcam.stream.session import Controller, Session, Stop, lost_text


def read_switch(s: Session, sj: SenseJob) -> bool:
    """Whether the switch shows a part held now (the machine at rest); Stop ``no-sensor`` when
    the controller does not report it."""
    if sj.how == "status":
        s._rt(s.link.status)
        deadline = s.clock.monotonic() + 2.0
        while True:
            a = s._answer(deadline)
            if a is None:
                if s.clock.monotonic() >= deadline:
                    raise Stop(StopReason.NO_SENSOR, s._concern(), "no status report within 2 s to read the "
                                "vacuum switch (the controller stopped answering ?)")
                if s._pressed():
                    raise Stop(StopReason.INTERRUPT, s._concern(), "interrupted (Ctrl-C)")
                continue
            if a.kind is Kind.STATUS:
                held = held_in_status(sj, a.text)
                s._on_status(a.text)
                if held is not None:
                    return held
            elif a.kind in (Kind.ALARM, Kind.RESET, Kind.HALT):
                raise Stop(StopReason.ALARM if a.kind is Kind.ALARM else StopReason.RESET, s._concern(),
                           f"controller reported {s._why(a.text)} while the vacuum switch was read",
                           position_lost=a.kind is not Kind.ALARM or a.text.strip() not in s.link.position_kept)
            else:
                s.log(a.text)
    got: list[str] = []
    for q in sj.query:
        s._send(q)
        got = s._collect(q)
        bad = [g for g in got if g.startswith(s.link.error) or g.startswith(s.link.halt)]
        if bad:
            raise Stop(StopReason.NO_SENSOR, s._concern(), f"the controller answered {bad[0]!r} to {q!r} (reading "
                       "the vacuum switch)")
    held = held_in_answer(sj, got)
    if held is None:
        assert sj.answer is not None
        raise Stop(StopReason.NO_SENSOR, s._concern(),
                   f"the vacuum switch did not report: no line like {sj.answer.pattern!r} in the answer to "
                   f"{sj.query[-1]!r} (check [vacuum.sense] input and the firmware's configuration)")
    return held


def _executed(s: Session) -> tuple[str, ...]:
    out = s.job.out
    return (*(out.text[i] for i in range(s.exec_idx + 1) if i not in s.rejected), *s._extra)


def _send_all(s: Session, ctrl: Controller, lines: tuple[str, ...]) -> None:
    for line in lines:
        s._send(line)
        s._await_ok(line)
        s._extra.append(line)
    ctrl.settle(s)


def check(s: Session, ctrl: Controller, i: int) -> None:
    """The sense point before line ``i`` (see module doc)."""
    sj = s.job.sense
    assert sj is not None
    if s.exec_idx < i - 1:
        ctrl.drain(s)
    move = sj.grip.get(i)
    if move is None:  # a carry point: the descent onto the place
        move = sj.carry[i]
        if not read_switch(s, sj):
            raise Stop(StopReason.PART_LOST, max(s.exec_idx, 0), lost_text(s, move, s._tip()))
        return
    cells = s.job.cells.get(move)
    tries = 1
    while not read_switch(s, sj):
        if tries > sj.retries:
            _give_up(s, ctrl, sj, move, tries, "")
        lines = sj.retry_lines[move]
        if sj.prove is not None and not sj.prove(_executed(s), move, (*lines, *sj.release_lines[move])):
            _give_up(s, ctrl, sj, move, tries, "; a retry could not be proven safe on the live world")
        s.retries += 1
        where = f" at {list(cells[0])}" if cells else ""
        s.log(f"pick of move {move}{where} not held: retry {tries} of {sj.retries} ({s.retries} pick "
              f"retr{'y' if s.retries == 1 else 'ies'} so far)")
        _send_all(s, ctrl, lines)
        tries += 1
    if sj.how == "status":
        s._carrying = move  # watched in every status report until its vacuum-off ran


def _give_up(s: Session, ctrl: Controller, sj: SenseJob, move: int, tries: int, why: str) -> None:
    """Let go of a failed pick (vacuum off, rise: proven safe) and stop with no part held."""
    lines = sj.release_lines[move]
    if sj.prove is not None and not sj.prove(_executed(s), move, lines):
        lines = sj.vacuum_off  # the vacuum off where it stands
    _send_all(s, ctrl, lines)
    s.trk.released()
    cells = s.job.cells.get(move)
    where = f" at {list(cells[0])}" if cells else ""
    raise Stop(StopReason.PICK_FAILED, max(s.exec_idx, 0),
               f"pick of move {move}{where} failed {tries} time{'s' if tries > 1 else ''}: the cell may be empty or "
               f"the part stuck{why}; the vacuum is off and the gripper above the cell")
