"""The streamer's session with one controller: port I/O through the one reader,
the run's tracking, state and journal (the part every firmware module shares).

:class:`Session` holds what a run knows: the port and its :class:`~pnpcam.stream.reader.Reader`
(every wait reads through :meth:`Session._answer`, against a deadline no answer extends), the
:class:`~pnpcam.stream.tracker.Tracker`, the lines in flight, the state machine
(:mod:`pnpcam.stream.state`) and the journal.  The firmware modules (:mod:`pnpcam.stream.grbl`,
:mod:`pnpcam.stream.marlin`, :mod:`pnpcam.stream.klipper`) are functions of a session, named by
a :class:`Controller`; :mod:`pnpcam.stream.stop` is the stop procedure; the run itself is
:class:`pnpcam.stream.streamer.Streamer`.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pnpcam.errors import StopReason, StreamError
from pnpcam.stream.answers import Answer, Kind, Status, parse_status
from pnpcam.stream.facts import MOTION
from pnpcam.stream.journal import HeldPart
from pnpcam.stream.reader import Clock, LineNoise, Port, PortLost, Reader, port_error
from pnpcam.stream.run import Log, ProgressFn, StreamConfig, StreamJob, _nolog, _noprogress
from pnpcam.stream.sense import at, held_in_status
from pnpcam.stream.state import State, transition
from pnpcam.stream.tracker import Tracker
from pnpcam.stream.window import CharCount, OkPerLine, Window


class SystemClock:
    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, s: float) -> None:
        time.sleep(s)


def window_for(cfg: StreamConfig) -> Window:
    """The send window of ``cfg``'s protocol (:mod:`pnpcam.stream.window`)."""
    if cfg.protocol == "char-count":
        return CharCount(cfg.rx_buffer_bytes - 1)
    return OkPerLine(cfg.max_in_flight)


class Stop(Exception):
    """A stop: its reason, the index of the line it concerns, what happened, and whether the
    machine position survives it (data, never parsed back from ``detail``)."""

    def __init__(self, reason: StopReason, idx: int, detail: str, position_lost: bool = False) -> None:
        super().__init__(detail)
        self.reason, self.idx, self.detail, self.position_lost = reason, idx, detail, position_lost


class Session:
    """A run's link to one controller (see module doc)."""

    job: StreamJob  # the run (set by Streamer.stream)
    trk: Tracker  # what the machine has done (set by Streamer.stream)
    ctrl: Controller  # the firmware's module (set by Streamer)

    def __init__(self, port: Port, cfg: StreamConfig, log: Log = _nolog, progress: ProgressFn = _noprogress,
                 clock: Clock | None = None, interrupts: Callable[[], int] = lambda: 0,
                 interrupted_by: Callable[[], str] = lambda: "Ctrl-C") -> None:
        if cfg.protocol not in ("char-count", "ok-per-line"):
            raise StreamError(f"unknown serial protocol {cfg.protocol!r}")
        self.port = port
        self.cfg = cfg
        self.link = cfg.link
        self.log = log
        self.progress = progress
        self.clock = clock or SystemClock()
        self.interrupts = interrupts  # how many times the operator pressed Ctrl-C
        self.interrupted_by = interrupted_by  # what the first stop request was: "Ctrl-C", "SIGTERM", "SIGHUP"
        self.reader = Reader(port, cfg.link, self.clock, interrupts)
        self.state = State.HANDSHAKE
        self.reset_seen = False  # the controller announced a (re)start pnpcam did not cause: position lost
        self.locked = False  # GRBL reported its alarm lock ([MSG:'$H'|'$X' to unlock])
        self.homing_enabled: bool | None = None  # GRBL $22, once read
        self.status: Status | None = None
        self.cap: float | None = None  # no wait goes past this (the stop after a silence: pnpcam.stream.stop)
        self._back: Answer | None = None  # an answer read and put back (_unread)
        self._in_flight = 0  # check mode: lines unanswered when it stopped
        self._last_q = 0.0  # when the last status query went out
        self._moved_at: tuple[object, ...] | None = None  # last status position (progress = it changed)
        # per run (reset by stream())
        self.win = window_for(cfg)  # the lines sent, not yet answered
        self.sent = self.acked = 0
        self._skip_oks = 0
        self.doubtful: set[int] = set()  # lines whose answer arrived unreadable
        self._strays = 0
        self._expect_resend: tuple[int, str] | None = None
        self._planner_max = 0
        self._rx_max = 0
        self._last_journal = 0.0
        self._last_heard = 0.0
        self._alone_at: frozenset[int] = frozenset()  # lines sent with nothing else in flight
        self._special: list[bool] = []
        self._wire: list[bytes] = []
        self._fill_sum = 0.0
        self._fill_n = 0
        self._area = 0.0  # byte-seconds of receive-buffer fill
        self._area_t0: float | None = None
        self._area_t = 0.0
        self._area_bytes = 0
        self.retries = 0  # picks tried again (vacuum switch)
        self._sensed = -1  # the last sense point read
        self._carrying: int | None = None  # the move whose part the switch confirmed, until its vacuum-off ran
        self._extra: list[str] = []  # lines sent outside the program this run (retries), in order

    @property
    def exec_idx(self) -> int:
        return self.trk.exec_idx

    @property
    def rejected(self) -> set[int]:
        return self.trk.rejected

    def _to(self, new: State) -> None:
        old = self.state
        self.state = transition(old, new)
        self.log(f"[{old.value} -> {new.value}]")

    def _journal(self, **kw: object) -> None:
        j = self.job.journal.with_(**kw)
        self.job.journal = j
        self.job.write_journal(j)

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except Exception as exc:
            if port_error(exc):
                raise Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc})") from exc
            raise

    def _send(self, line: str) -> None:
        self._write((line + "\n").encode("ascii"))

    def _rt(self, byte: str) -> None:
        if byte:
            self._write(byte.encode("latin-1"))

    def _why(self, answer: str) -> str:
        meaning = dict(self.cfg.messages).get(answer.strip(), "")
        return f"{answer} ({meaning})" if meaning else answer

    def _answer(self, deadline: float, poll: bool = False) -> Answer | None:
        """The next answer before ``deadline`` (with ``poll``, GRBL ``?`` every ``status_s``);
        None at the deadline or at a Ctrl-C the caller has not looked at (:meth:`_pressed`).
        Once ``deadline`` has passed it is None at once, whatever the port holds, so that lines
        that keep coming (chatter, standing status reports) never keep a wait alive: they stay
        for the next wait to read.  Past :attr:`cap` (the stop after a silence) Stop
        ``timeout``: no wait outlives it."""
        back = self._back
        if back is not None:
            self._back = None
            return back
        now = self.clock.monotonic()
        if now >= deadline:
            return None
        if self.cap is not None:
            if now >= self.cap:
                raise Stop(StopReason.TIMEOUT, self._concern(), "the stop after the silence ran out of time: "
                           "the controller answered again but did not finish")
            deadline = min(deadline, self.cap)
        while True:
            until = deadline
            if poll and self.link.status:
                now = self.clock.monotonic()
                if now - self._last_q >= self.cfg.status_s:
                    self._rt(self.link.status)
                    self._last_q = now
                until = min(deadline, self._last_q + self.cfg.status_s)
            a = self._next(until)
            if a is not None:
                return a
            if self.interrupts() > self.reader.seen_interrupts or self.clock.monotonic() >= deadline:
                return None

    def _until(self, wait_s: float) -> float:
        """The deadline of a wait of ``wait_s`` that must end by itself (not with a stop) within
        :attr:`cap`."""
        end = self.clock.monotonic() + wait_s
        return end if self.cap is None else min(end, self.cap)

    def _next(self, until: float) -> Answer | None:
        """One read of the reader (:meth:`Reader.next`), its faults as stops."""
        try:
            return self.reader.next(until)
        except PortLost as exc:
            raise Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc.cause})") from exc
        except LineNoise as exc:
            raise Stop(StopReason.LINE_NOISE, self._concern(),
                       f"line noise: {exc} (a loose or unshielded cable, a ground loop near a motor or pump, "
                       "or the wrong baud rate)") from exc

    def _still_silent(self) -> None:
        """After an answer that shows no progress in the stream (chatter, a standing status
        report): past the timeout with lines outstanding, the silence stop — such answers do
        not extend the wait for one that does (issue 20), however often they come."""
        if (self.pending and self._expect_resend is None
                and self.clock.monotonic() >= self._last_heard + self.cfg.timeout_s):
            raise Stop(StopReason.TIMEOUT, self._concern(),
                       f"no answer from the controller for {self.cfg.timeout_s:g} s (only lines that answer none)")

    def _unread(self, a: Answer) -> None:
        """Put ``a`` back: the next :meth:`_answer` returns it."""
        self._back = a

    def _answer_through_noise(self, deadline: float, poll: bool = False) -> Answer | None:
        """:meth:`_answer`, with a burst of line noise read as no answer (for the waits that
        must reach their own end: the start-up chatter, GRBL's hold and reset)."""
        try:
            return self._answer(deadline, poll)
        except Stop as e:
            if e.reason is not StopReason.LINE_NOISE:
                raise
            return None

    def _pressed(self) -> int:
        """Ctrl-C presses so far (looked at)."""
        return self.reader.interrupted()

    def _progress(self, a: Answer) -> bool:
        """Whether ``a`` shows the controller working: an answer to a line, Marlin's busy
        keepalive, or a status report whose position or buffer changed.  Only such an answer
        starts a new wait; garbage, chatter and a standing status never do."""
        if a.kind in (Kind.OK, Kind.ERROR, Kind.RESEND, Kind.BUSY):
            return True
        if a.kind is Kind.STATUS:
            st = parse_status(a.text)
            if st is None:
                return False
            key = (st.state, st.mpos_mm, st.wpos_mm, st.planner_free, st.rx_free)
            moved, self._moved_at = key != self._moved_at, key
            return moved and st.state != "Idle"
        return False

    def wake(self) -> None:
        """Let the controller start (``startup_wait_s``), reading its start-up chatter: a
        banner means it has just started (:attr:`reset_seen`).  With no wait, what the port
        already holds is still read (a board replugged or reset before the port was opened
        has printed its banner: Marlin MarlinCore.cpp setup() ``SERIAL_ECHOLNPGM("start")``),
        then the rest dropped."""
        if self.cfg.startup_wait_s <= 0:
            self._read_waiting()
            try:
                self.reader.drop_input()
            except PortLost as exc:
                raise Stop(StopReason.PORT_LOST, 0, f"the serial port failed ({exc.cause})") from exc
            return
        end = self.clock.monotonic() + self.cfg.startup_wait_s
        while True:
            a = self._answer_through_noise(end)  # a bootloader's garbage while the board starts
            if a is None:
                if self.clock.monotonic() >= end:
                    return
                continue
            self._note_start(a)
            self.log(a.text)

    def _read_waiting(self) -> None:
        """Read the complete lines the port holds now (no wait), noting a banner."""
        waiting = self.reader.waiting()
        for _ in range(256):
            if waiting is not None and not waiting:
                return
            try:
                a = self._next(self.clock.monotonic())
            except Stop as s:
                if s.reason is not StopReason.LINE_NOISE:
                    raise
                continue
            if a is None:
                return
            self._note_start(a)
            self.log(a.text)
            waiting = self.reader.waiting()

    def _note_start(self, a: Answer) -> None:
        """A banner or lock message seen where pnpcam did not cause it."""
        if a.kind is Kind.RESET:
            self.reset_seen = True
        elif a.text.startswith("[MSG:'$H'"):
            self.locked = True

    def _concern(self) -> int:
        """Index of the line a stop concerns: the oldest unacknowledged one, else the last."""
        if self.pending:
            return self.pending[0][0]
        n = len(self.job.out.text) if hasattr(self, "job") else 0
        return min(self.acked, n - 1) if n else 0

    def _mark_executed(self, idx: int) -> None:
        """Every line up to ``idx`` is known executed."""
        if self.trk.executed(idx) and self.clock.monotonic() - self._last_journal > 2.0:
            self._journal_now()

    def _moves_done(self) -> int:
        return self.trk.moves_done()

    def _tip(self) -> tuple[float, float, float] | None:
        self.trk.status = self.status
        return self.trk.tip()

    def _held_part(self) -> HeldPart | None:
        return self.trk.held_part()

    def _uncertain_part(self) -> HeldPart | None:
        return self.trk.uncertain_part(self.sent)

    def _journal_now(self, **kw: object) -> None:
        out = self.job.out
        line = out.file_line[self.exec_idx] if self.exec_idx >= 0 else 0
        held = self._held_part()
        unsure = self._uncertain_part()
        fields: dict[str, object] = dict(
            executed_line=line, moves_done=self._moves_done(),
            vacuum="unknown" if unsure is not None else "on" if held is not None else (
                "off" if self.exec_idx >= 0 else self.job.journal.vacuum),
            held_part=unsure or held, tip_mm=self._tip(), state="streaming")
        fields.update(kw)
        self._journal(**fields)
        self._last_journal = self.clock.monotonic()

    def _journal_before_vacuum(self, idx: int) -> None:
        """Write-ahead, once per move (its first vacuum line, ``facts.fence``): from here until
        the next one the journal says this move's part may be held, and counts the moves
        known done.  Every earlier vacuum line must have run first: where its answer did not
        prove it (Klipper acknowledges a command when its handler returns, klippy/gcode.py
        ``_process_commands`` -> ``gcmd.ack()``, and ``SET_PIN`` only queues the change on the
        toolhead's lookahead, extras/output_pin.py ``register_lookahead_callback``), the
        firmware's drain proves it (``M400``: toolhead.py ``wait_moves``), so that at most this
        move's part is ever in doubt and the moves before it are counted done."""
        if self.trk.in_flight_vacuum(self.sent) is not None:
            self.ctrl.drain(self)
        move = self.job.out.move[idx]
        part = self.trk.part_of(move, certain=False)
        self._journal(held_part=part, vacuum="unknown", executed_line=self.job.out.file_line[max(self.exec_idx, 0)]
                      if self.exec_idx >= 0 else 0, moves_done=self._moves_done(), tip_mm=self._tip())
        self._last_journal = self.clock.monotonic()

    def _on_status(self, text: str) -> None:
        st = parse_status(text)
        if st is None:
            return
        self.status = st
        if self._carrying is not None:
            self._watch_carry(text)
        if st.wco_mm is not None:
            self.trk.wco_mm = st.wco_mm
        if st.planner_free is not None:
            self._planner_max = max(self._planner_max, st.planner_free)
        if st.rx_free is not None:
            self._rx_max = max(self._rx_max, st.rx_free)
        if (st.state == "Idle" and not self.pending and self.acked > 0
                and (st.planner_free is None or st.planner_free >= self._planner_max)):
            self._mark_executed(self.acked - 1)

    def _watch_carry(self, text: str) -> None:
        """A status report while a part is carried (GRBL): the switch must still show it held,
        unless the tip stands at the place (the vacuum-off ran before its ok came)."""
        sj, move = self.job.sense, self._carrying
        assert sj is not None and move is not None
        end = sj.carry_end.get(move)
        if end is None or self.exec_idx >= end:
            self._carrying = None
            return
        if self.state is not State.STREAMING or held_in_status(sj, text) is not False:
            return
        tip = self._tip()
        if at(tip, sj.place_mm[move], 0.05):
            return
        self._carrying = None
        self._rt(self.link.feed_hold)  # at once: the stop procedure follows
        raise Stop(StopReason.PART_LOST, max(self.exec_idx, 0), lost_text(self, move, tip))

    @property
    def pending(self) -> deque[tuple[int, int]]:
        """(index, bytes) of the lines sent and not yet answered, oldest first."""
        return self.win.pending

    def _ack(self) -> int:
        idx = self.win.answered()
        self.acked = max(self.acked, idx + 1)
        f = self.job.facts
        if f.proves[idx] or (f.kind[idx] != MOTION and self.exec_idx == idx - 1):
            self._mark_executed(idx)
        return idx

    def _line_error(self, a: Answer) -> bool:
        """Marlin's refusal of a line number or checksum (followed by ``Resend:`` and ``ok``)."""
        low = a.text.lower()
        return bool(self.cfg.checksums and self.link.resend and ("line" in low or "checksum" in low))

    def _collect(self, query: str) -> list[str]:
        """Answer lines to ``query`` up to its ok (status reports set aside)."""
        got: list[str] = []
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            a = self._answer(deadline)
            if a is None:
                if self._pressed():
                    raise Stop(StopReason.INTERRUPT, 0, f"interrupted ({self.interrupted_by()}) before anything moved")
                if self.clock.monotonic() >= deadline:
                    raise Stop(StopReason.TIMEOUT, 0, f"the controller stopped answering to {query!r}")
                continue
            if a.kind is Kind.OK:
                return got
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
            elif a.kind in (Kind.ERROR, Kind.ALARM, Kind.HALT):
                got.append(a.text)
                return got
            else:
                self._note_start(a)
                got.append(a.text)

    def _await_ok(self, line: str) -> None:
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            if self._pressed() >= 2:
                self._rt(self.link.feed_hold)
                raise Stop(StopReason.INTERRUPT, self._concern(), "interrupted again (Ctrl-C): feed hold while "
                            f"sending {line!r}")
            a = self._answer(deadline)
            if a is None:
                if self.clock.monotonic() >= deadline:
                    raise Stop(StopReason.TIMEOUT, self._concern(), f"the controller stopped answering to {line!r}")
                continue
            if self._progress(a):
                deadline = self.clock.monotonic() + self.cfg.timeout_s
            if a.kind is Kind.OK and self._skip_oks:
                self._skip_oks -= 1  # the ok of a Marlin Error/Resend/ok group
                continue
            if (a.kind is Kind.ERROR and self._line_error(a)) or a.kind is Kind.RESEND:
                # Marlin: a group about a numbered line (this one goes unnumbered, taken as it
                # comes): its ok answers no line
                self._skip_oks += a.kind is Kind.RESEND
                self.log(f"{a.text!r} while waiting for the ok to {line!r}: not about it")
                continue
            if a.kind is Kind.OK:
                return
            if a.kind in (Kind.RESET, Kind.HALT):
                raise Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.HALT, self._concern(),
                            f"controller reported {a.text!r} to {line!r}", position_lost=True)
            if a.kind is Kind.ALARM:
                raise Stop(StopReason.ALARM, self._concern(), f"controller raised {self._why(a.text)} to {line!r}",
                            position_lost=a.text.strip() not in self.link.position_kept)
            if a.kind in (Kind.ERROR, Kind.GARBLED):
                raise Stop(StopReason.ERROR, self._concern(), f"controller answered {self._why(a.text)} to {line!r}")
            if a.kind is Kind.STATUS:
                self._on_status(a.text)

    def _query_status(self) -> Status | None:
        """One status report (GRBL ``?``), or None if none comes within 2 s."""
        self._rt(self.link.status)
        deadline = self._until(2.0)
        while True:
            a = self._answer(deadline)
            if a is None:
                if self.clock.monotonic() >= deadline:
                    return None
                continue
            if a.kind is Kind.STATUS:
                return parse_status(a.text)
            self._note_start(a)
            self.log(a.text)

    def _hello(self, line: str, retry_s: float = 1.0, quiet_s: float = 1.0) -> None:
        """Send ``line`` (Marlin ``M110 N0``; GRBL: an empty line) until the controller answers
        ``ok``, then read off the answers to the extra copies (see the streaming docs).  One
        deadline: ``timeout_s`` from the first copy; answers do not extend it."""
        sent = oks = 0
        t0 = last_send = self.clock.monotonic()
        last_heard = t0
        reset_sent = False
        deadline = t0 + self.cfg.timeout_s
        while True:
            now = self.clock.monotonic()
            if oks == 0 and not reset_sent and self.link.soft_reset and now - t0 > min(2.5, self.cfg.timeout_s / 2):
                # GRBL after a critical alarm (hard or soft limit) answers nothing but realtime
                # bytes until it is reset ("[MSG:Reset to continue]"): nothing runs, nothing is
                # held at a handshake, so reset it once (its banner is pnpcam's doing; the alarm
                # lock that follows keeps the position only where the journal says so)
                self.log("no answer: soft reset (GRBL waits for one after a critical alarm)")
                self._rt(self.link.soft_reset)
                reset_sent = True
            if oks == 0:
                if now >= deadline:
                    raise Stop(StopReason.TIMEOUT, 0, f"no answer to {line or 'an empty line'} for "
                                f"{self.cfg.timeout_s:g} s (wrong port or baud, or the board did not start)")
                if sent == 0 or now - last_send >= retry_s:
                    self._send(line)
                    sent += 1
                    last_send = now
            elif oks >= sent or now - last_heard >= quiet_s:
                return
            until = min(deadline, last_send + retry_s) if oks == 0 else last_heard + quiet_s
            if not reset_sent and self.link.soft_reset and oks == 0:
                until = min(until, t0 + min(2.5, self.cfg.timeout_s / 2) + 0.001)
            a = self._answer(until)
            if a is None:
                if self._pressed():
                    raise Stop(StopReason.INTERRUPT, 0, "interrupted (Ctrl-C) before anything moved")
                continue
            if a.kind is Kind.OK:
                oks += 1
                last_heard = self.clock.monotonic()
            else:
                if not reset_sent:
                    self._note_start(a)
                self.log(a.text)  # start-up chatter: "start", "echo:…", the "Grbl 1.1h" banner


def lost_text(s: Session, move: int, tip: tuple[float, float, float] | None) -> str:
    """The stop's words when the switch showed move ``move``'s part gone in the carry."""
    cells = s.job.cells.get(move)
    where = "" if tip is None else f" with the tip at ({tip[0]:.1f}, {tip[1]:.1f}, {tip[2]:.1f}) mm"
    pick = f" (picked from {list(cells[0])})" if cells else ""
    return (f"the vacuum switch lost the part of move {move}{pick} while carrying it{where}: the part may lie on "
            "the structure below; nothing more was set down")


@dataclass(frozen=True)
class Controller:
    """What differs by firmware, as functions of a :class:`Session`.

    Attributes:
        name: ``grbl``, ``marlin`` or ``klipper``.
        hello: the handshake (GRBL: an empty line; Marlin: ``M110 N0``; Klipper: none).
        drain: wait until every accepted line ran (GRBL: ``?`` until Idle; Marlin/Klipper: ``M400``).
        settle: after pnpcam's set-down lines: wait until they ran.
        empty: after a feed hold: empty the controller without losing the position, or not;
            (emptied, position kept).
    """

    name: str
    hello: Callable[[Session], None]
    drain: Callable[[Session], None]
    settle: Callable[[Session], None]
    empty: Callable[[Session], tuple[bool, bool]]
