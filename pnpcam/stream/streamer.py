"""The serial streamer: the firmware's own flow control, execution tracking, safe stops.

Flow control (the send *window*, :mod:`pnpcam.stream.window`):

* **char-count** (GRBL, GRBL wiki "Interface"): the bytes of sent but unacknowledged lines stay
  within the controller's receive buffer (``serial.rx_buffer_bytes`` − 1);
* **ok-per-line** (Marlin, Klipper): at most ``serial.max_in_flight`` unacknowledged lines;
  with ``serial.checksums`` every line goes as ``N<n> <code>*<xor>`` after ``M110 N0`` and a
  ``Resend: N`` for the first unacknowledged line rewinds to it.

Whatever is in the controller's buffers when a line is rejected must be safe to run without
it.  A program the verifier proved comes with its rejection hazards guarded
(:mod:`pnpcam.stream.guards`: an idempotent line right after each hazard), so the window stays
full; only a hazard with no guard is a **barrier** (the next line waits for its ``ok``).  An
unproven program (``--no-verify``) gets the blunt barriers of :mod:`pnpcam.stream.facts`.  A
**fence** keeps one move's vacuum lines in flight at a time.

**Executed, not acknowledged.**  An ``ok`` means a line entered the controller's planner.  The
streamer counts a line *executed* when the firmware proves it: the ``ok`` of a sync line
(GRBL M8/M9/G4, Marlin/Klipper M400 — the dialect's ``link.sync``), or a GRBL status report
(``?`` → ``<Idle|…|Bf:15,…>``) with the planner empty.  From the executed line it knows the
move, whether a part is held and where the tip is (a rejected line counts as not run), and it
journals that (:mod:`pnpcam.stream.journal`) ahead of each move's first vacuum line.

**Every stop ends the same way** (:meth:`Streamer._stop`): stop sending; where the link still
works, feed hold (GRBL ``!``); drain (cycle start, wait until every accepted line ran — nothing
is left in the planner for a later cycle start); if a part is held, set it down with lines
pnpcam generates and proves safe (:mod:`pnpcam.stream.recovery`); journal; raise
:class:`~pnpcam.errors.StreamStopped` with the data the CLI reports.  A second Ctrl-C during
this holds the machine at once and stops.

The port is any object with ``write(bytes)``, ``readline() -> bytes`` (with a timeout) and
``reset_input_buffer()``: a ``serial.Serial`` in the CLI, a pseudo-terminal in the tests.  The
clock is injected.  Port failures (``OSError`` and pyserial's ``SerialException``, an
``OSError`` subclass… or not: anything the port raises that is an ``OSError`` or has "Serial"
in its class name) are the ``port-lost`` stop.
"""

from __future__ import annotations

import re
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from pnpcam.errors import HeldStatus, StopReason, StreamError, StreamStopped
from pnpcam.post.dialect import Link
from pnpcam.program_text import numbered
from pnpcam.stream.answers import Answer, Kind, Status, parse_status
from pnpcam.stream.facts import HOME, MOTION, VAC_OFF, VAC_ON, Facts
from pnpcam.stream.journal import Ended, HeldPart, Journal
from pnpcam.stream.prepare import Outgoing
from pnpcam.stream.reader import Clock, LineNoise, Port, PortLost, Reader, port_error
from pnpcam.stream.state import State, transition
from pnpcam.stream.tracker import Tracker

__all__ = ["Clock", "Job", "Port", "StreamConfig", "StreamResult", "Streamer", "SystemClock"]


class SystemClock:
    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, s: float) -> None:
        time.sleep(s)


@dataclass(frozen=True)
class StreamConfig:
    """How to talk to the controller.

    Attributes:
        protocol: ``"char-count"`` or ``"ok-per-line"``.
        rx_buffer_bytes: controller receive buffer (char-count).
        max_in_flight: unacknowledged lines allowed (ok-per-line).
        checksums: send line numbers and checksums (ok-per-line, Marlin).
        timeout_s: longest silence while lines are outstanding before giving up.
        startup_wait_s: wait after opening the port (boards reset on DTR) before streaming.
        messages: documented meanings of controller answers (the dialect's ``[messages]``).
        stream_alone: first words of lines sent alone (GRBL EEPROM writes).
        link: the dialect's answer patterns, sync codes and realtime bytes.
        status_s: period of status queries (GRBL ``?``) while streaming.
        home: the dialect's homing lines (GRBL ``$H``): sent when the position is lost, the
            controller reports homing enabled and the operator confirms (``--home``).
    """

    protocol: str
    rx_buffer_bytes: int = 128
    max_in_flight: int = 1
    checksums: bool = False
    timeout_s: float = 60.0
    startup_wait_s: float = 2.0
    messages: tuple[tuple[str, str], ...] = ()
    stream_alone: tuple[str, ...] = ()
    link: Link = field(default_factory=Link)
    status_s: float = 0.25
    home: tuple[str, ...] = ()


@dataclass(frozen=True)
class StreamResult:
    """What was streamed: lines acknowledged, moves completed, wall time, and the receive-buffer
    fill in bytes of sent, unanswered lines (char-count): ``mean_fill_bytes`` averaged over the
    streamer's turns (one per answer), ``time_fill_bytes`` averaged over the wall time from the
    first line sent to the last answer."""

    lines_acked: int
    moves_done: int
    elapsed_s: float
    mean_fill_bytes: float = 0.0
    time_fill_bytes: float = 0.0
    streaming_s: float = 0.0  # from the first program line sent to the last answer


Log = Callable[[str], None]
#: ``recover(executed_lines, tip_xy_mm, held) -> (lines, "placed"|"returned") or None``
Recover = Callable[[tuple[str, ...], tuple[float, float], HeldPart], tuple[tuple[str, ...], str] | None]
#: progress callback: (moves_done, n_moves, lines_acked, n_lines)
ProgressFn = Callable[[int, int, int, int], None]


def _nolog(_: str) -> None:
    return None


def _noprogress(_a: int, _b: int, _c: int, _d: int) -> None:
    return None


class _Stop(Exception):
    """A stop: its reason, the index of the line it concerns, what happened, and whether the
    machine position survives it (data, never parsed back from ``detail``)."""

    def __init__(self, reason: StopReason, idx: int, detail: str, position_lost: bool = False) -> None:
        super().__init__(detail)
        self.reason, self.idx, self.detail, self.position_lost = reason, idx, detail, position_lost


_LAST_LINE = re.compile(r"Last Line:\s*(\d+)")
_HOMING = re.compile(r"^\$22=(\d+)", re.MULTILINE)  # GRBL $$: homing cycle enabled (settings.c, report.c)


@dataclass
class Job:
    """A run: the lines, their facts, and what the journal needs.

    Attributes:
        out, facts: the lines to send and what each does.
        cells: move (1-based) -> (pick, place) cells, from the boundary comments.
        journal: the journal at the start of the run (identity, counters).
        write_journal: persists a journal (the CLI passes :func:`journal.write_journal` bound to the path).
        moves_before: moves already done before this run's first line (resume).
        recover: sets a held part down (generated and verified lines), or None when it cannot.
        may_unlock: a controller found in alarm may be unlocked (``link.unlock``) without homing
            (the CLI: only on a resume after an alarm that keeps the position, GRBL ALARM:2).
        confirm_home: asked (with a question) before pnpcam homes a machine whose position was
            lost (GRBL ``$H`` with ``$22=1``): the ``--home`` flag, a prompt, or no.
        queries, judge: the pre-flight against the firmware's own settings — the lines sent before
            any motion (GRBL ``$$``, ``$#``, ``$G``; Marlin ``M503``) and a function from their
            answers to findings ``(fatal, message)``; a fatal finding stops the run before motion.
    """

    out: Outgoing
    facts: Facts
    cells: dict[int, tuple[tuple[int, int, int], tuple[int, int, int]]]
    journal: Journal
    write_journal: Callable[[Journal], None]
    moves_before: int = 0
    recover: Recover | None = None
    may_unlock: bool = False  # an alarm lock may be cleared without homing (position kept)
    check_first: bool = False  # GRBL: run the lines through check mode ($C) before anything moves
    queries: tuple[str, ...] = ()  # pre-flight: lines whose answers report the firmware's settings
    judge: Callable[[dict[str, str]], tuple[tuple[bool, str], ...]] | None = None  # answers -> (fatal, message)
    confirm_home: Callable[[str], bool] = lambda _question: False  # the operator says the machine is clear


class Streamer:
    """Streams a :class:`Job` to a :class:`Port` (see module doc)."""

    def __init__(self, port: Port, cfg: StreamConfig, log: Log = _nolog, progress: ProgressFn = _noprogress,
                 clock: Clock | None = None, interrupts: Callable[[], int] = lambda: 0) -> None:
        if cfg.protocol not in ("char-count", "ok-per-line"):
            raise StreamError(f"unknown serial protocol {cfg.protocol!r}")
        self.port = port
        self.cfg = cfg
        self.link = cfg.link
        self.log = log
        self.progress = progress
        self.clock = clock or SystemClock()
        self.interrupts = interrupts  # how many times the operator pressed Ctrl-C
        self.reader = Reader(port, cfg.link, self.clock, interrupts)
        self.state = State.HANDSHAKE
        self.reset_seen = False  # the controller announced a (re)start pnpcam did not cause: position lost
        self.locked = False  # GRBL reported its alarm lock ([MSG:'$H'|'$X' to unlock])
        self.homing_enabled: bool | None = None  # GRBL $22, once read
        self.status: Status | None = None
        self._in_flight = 0  # check mode: lines unanswered when it stopped
        self._last_q = 0.0  # when the last status query went out
        self._moved_at: tuple[object, ...] | None = None  # last status position (progress = it changed)
        # per run (reset by stream())
        self.pending: deque[tuple[int, int]] = deque()  # (index, bytes) sent, not yet answered
        self._used = 0  # bytes of the pending lines
        self.sent = self.acked = 0
        self._skip_oks = 0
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

    # -- tracking (pnpcam.stream.tracker) ----------------------------------------------
    @property
    def exec_idx(self) -> int:
        return self.trk.exec_idx

    @property
    def rejected(self) -> set[int]:
        return self.trk.rejected

    # -- state and journal -------------------------------------------------------------
    def _to(self, new: State) -> None:
        old = self.state
        self.state = transition(old, new)
        self.log(f"[{old.value} -> {new.value}]")

    def _journal(self, **kw: object) -> None:
        j = self.job.journal.with_(**kw)
        self.job.journal = j
        self.job.write_journal(j)

    # -- I/O ---------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except Exception as exc:
            if port_error(exc):
                raise _Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc})") from exc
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
        None at the deadline or at a Ctrl-C the caller has not looked at (:meth:`_pressed`)."""
        while True:
            until = deadline
            if poll and self.link.status:
                now = self.clock.monotonic()
                if now - self._last_q >= self.cfg.status_s:
                    self._rt(self.link.status)
                    self._last_q = now
                until = min(deadline, self._last_q + self.cfg.status_s)
            try:
                a = self.reader.next(until)
            except PortLost as exc:
                raise _Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc.cause})") from exc
            except LineNoise as exc:
                raise _Stop(StopReason.LINE_NOISE, self._concern(),
                            f"line noise: {exc} (a loose or unshielded cable, a ground loop near a motor or pump, "
                            "or the wrong baud rate)") from exc
            if a is not None:
                return a
            if self.interrupts() > self.reader.seen_interrupts or self.clock.monotonic() >= deadline:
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
        banner means it has just started (:attr:`reset_seen`)."""
        if self.cfg.startup_wait_s <= 0:
            try:
                self.reader.drop_input()
            except PortLost as exc:
                raise _Stop(StopReason.PORT_LOST, 0, f"the serial port failed ({exc.cause})") from exc
            return
        end = self.clock.monotonic() + self.cfg.startup_wait_s
        while True:
            try:
                a = self._answer(end)
            except _Stop as s:
                if s.reason is not StopReason.LINE_NOISE:
                    raise
                continue  # a bootloader's garbage while the board starts
            if a is None:
                if self.clock.monotonic() >= end:
                    return
                continue
            self._note_start(a)
            self.log(a.text)

    def _note_start(self, a: Answer) -> None:
        """A banner or lock message seen where pnpcam did not cause it."""
        if a.kind is Kind.RESET:
            self.reset_seen = True
        elif a.text.startswith("[MSG:'$H'"):
            self.locked = True

    # -- tracking ----------------------------------------------------------------------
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
        known done (the fence holds this line until the last move's vacuum lines ran)."""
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
        if st.wco_mm is not None:
            self.trk.wco_mm = st.wco_mm
        if st.planner_free is not None:
            self._planner_max = max(self._planner_max, st.planner_free)
        if st.rx_free is not None:
            self._rx_max = max(self._rx_max, st.rx_free)
        if (st.state == "Idle" and not self.pending and self.acked > 0
                and (st.planner_free is None or st.planner_free >= self._planner_max)):
            self._mark_executed(self.acked - 1)

    # -- the run -----------------------------------------------------------------------
    def stream(self, job: Job) -> StreamResult:
        """Stream ``job``; StreamStopped (after the safe-stop procedure) if it cannot finish."""
        self.job = job
        out, f = job.out, job.facts
        n = len(out.text)
        self.trk = Tracker(out, f, job.cells, job.moves_before)
        self.pending = deque()
        self._used = 0
        self.sent = self.acked = 0
        self._skip_oks = 0
        self._strays = 0
        self._expect_resend = None
        self._planner_max = 0
        self._rx_max = 0
        self.doubtful: set[int] = set()  # lines whose answer arrived unreadable
        self._last_journal = self.clock.monotonic()
        words = {w.upper() for w in self.cfg.stream_alone}
        self._alone_at = frozenset(i for i, t in enumerate(out.text)
                                   if ("$" in words and t[:1] == "$") or t.split(" ", 1)[0].upper() in words)
        # per line, whether _fill must look closer (barrier, alone, fence), and its bytes on the wire
        self._special = [b or fe or i in self._alone_at for i, (b, fe) in enumerate(zip(f.barrier, f.fence,
                                                                                        strict=True))]
        self._wire = [] if self.cfg.checksums else [(t + "\n").encode("ascii") for t in out.text]
        self._fill_sum = 0.0
        self._fill_n = 0
        self._area, self._area_t0, self._area_t, self._area_bytes = 0.0, None, 0.0, 0
        t0 = self.clock.monotonic()
        try:
            self.wake()
            self._handshake()
            self._to(State.STREAMING)
            self._journal_now(runs=job.journal.runs)
            self._loop(n)
            self._await_executed()
            self._to(State.DONE)
            self._journal_now(state="done", ended=None)
        except _Stop as s:
            self._stop(s)
        mean = self._fill_sum / self._fill_n if self._fill_n else 0.0
        span = self._area_t - self._area_t0 if self._area_t0 is not None else 0.0
        return StreamResult(self.acked, self._moves_done(), self.clock.monotonic() - t0, mean,
                            self._area / span if span > 0 else 0.0, span)

    def _handshake(self) -> None:
        if self.cfg.protocol == "char-count":
            self._hello("")  # GRBL answers an empty line with ok ("for syncing", protocol.c)
        elif self.cfg.checksums:
            self._hello("M110 N0")
        if self.link.status:
            self.status = self._query_status()
        self._preflight()
        self._position()
        if self.job.check_first and self.cfg.protocol == "char-count":
            out = self.job.out
            self.log(f"pre-flight: {len(out.text)} lines through the controller's check mode (nothing moves)")
            try:
                self._check_pass(out)
            except StreamError as exc:
                raise _Stop(StopReason.REFUSED, 0, f"pre-flight in check mode: {exc}") from exc

    def _preflight(self) -> None:
        """Ask the firmware for its settings and refuse, before anything moves, when the job
        does not fit them (:mod:`pnpcam.stream.preflight`)."""
        if not self.job.queries or self.job.judge is None:
            return
        answers: dict[str, str] = {}
        for q in self.job.queries:
            self._send(q)
            answers[q] = "\n".join(self._collect(q))
        if "$$" in answers:
            self._read_homing(answers["$$"])
        fatal = []
        try:
            findings = self.job.judge(answers)
        except StreamError as exc:  # an answer that cannot be read is no ground to move
            raise _Stop(StopReason.REFUSED, 0, f"pre-flight: {exc}") from exc
        for is_fatal, msg in findings:
            if is_fatal:
                fatal.append(msg)
            else:
                self.log(f"pre-flight: {msg}")
        if fatal:
            raise _Stop(StopReason.REFUSED, 0, "pre-flight against the controller's settings: " + "; ".join(fatal))

    def _read_homing(self, settings_text: str) -> None:
        m = _HOMING.search(settings_text)
        if m:
            self.homing_enabled = m.group(1) != "0"

    def _collect(self, query: str) -> list[str]:
        """Answer lines to ``query`` up to its ok (status reports set aside)."""
        got: list[str] = []
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            a = self._answer(deadline)
            if a is None:
                if self._pressed():
                    raise _Stop(StopReason.INTERRUPT, 0, "interrupted (Ctrl-C) before anything moved")
                if self.clock.monotonic() >= deadline:
                    raise _Stop(StopReason.TIMEOUT, 0, f"the controller stopped answering to {query!r}")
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

    def _position(self) -> None:
        """Before anything moves: is the machine position known?  A (re)start the controller
        announced (a banner: power-up, reset, reboot) loses it; so does GRBL's alarm lock,
        unless the journal says the position was kept (``job.may_unlock``: a resume after an
        alarm that keeps it) and GRBL does not report the power-up zero.  A lost position is
        re-found by homing — the program's own homing lines, or ``$H`` where GRBL reports homing
        enabled (``$22=1``) and the operator confirms the machine is clear — else the run is
        refused with the steps to home by hand.  ``$X`` is sent only when the position is kept."""
        f = self.job.facts
        alarm = self.status is not None and self.status.state == "Alarm"
        first_motion = next((i for i, k in enumerate(f.kind) if k == MOTION), len(f.kind))
        homes = [self.job.out.text[i] for i in range(first_motion) if f.kind[i] == HOME]
        resuming = self.job.journal.runs > 1
        zero = self.status is not None and self.status.mpos_mm == (0.0, 0.0, 0.0)
        lost = (self.reset_seen and (resuming or alarm)) or (alarm and (not self.job.may_unlock or zero))
        if homes and (alarm or lost):
            # GRBL refuses every G-code line in alarm (error:9), the preamble's modal codes
            # included: home first (it clears the lock), before the check-mode pass
            self.log(f"the controller {'is in alarm' if alarm else 'has just started'}: homing first "
                     f"({' '.join(homes)})")
            self._home_now(homes)
            lead = 0
            while lead < len(f.kind) and f.kind[lead] == HOME:
                lead += 1
            if lead:  # the program homes first itself (GRBL dialect program.home_first): done already
                self.sent = self.acked = lead
                self._mark_executed(lead - 1)
            return
        if not lost:
            if alarm and self.link.unlock:
                self.log(f"the controller is in alarm and the journal says the position was kept: {self.link.unlock}")
                self._send(self.link.unlock)
                self._await_ok(self.link.unlock)
            elif self.reset_seen:
                self.log("the controller has just started: a new job takes its position as it stands")
            return
        why = ("the controller has just started (power-up or reset)" if self.reset_seen or zero
               else "the controller is locked in alarm")
        home = " ".join(self.cfg.home)
        if home and self.homing_enabled is None and self.link.status:
            self._ask_homing()
        if home and self.homing_enabled:
            question = (f"{why} and its position is lost: home it now with {home}? The machine moves to its "
                        "limit switches: the gripper must be empty and the way clear")
            if self.job.confirm_home(question):
                self.log(f"{why}: homing ({home}) as the operator confirmed")
                self._home_now(list(self.cfg.home))
                return
            raise _Stop(StopReason.REFUSED, 0, f"{why} and its position is lost: nothing was sent. Make sure the "
                        f"gripper is empty and the way to the limit switches is clear, then run again with --home "
                        f"(pnpcam homes with {home}); never unlock it with {self.link.unlock or 'an unlock'} — "
                        "it would run unhomed", position_lost=True)
        raise _Stop(StopReason.REFUSED, 0, f"{why} and its position is lost, and it does not home"
                    f"{' (homing disabled: $22=0)' if self.homing_enabled is False else ''}: nothing was sent. Home "
                    "it by hand: move the head to the machine origin (as when the machine was set up), switch the "
                    "controller off and on there so that it takes that point as its zero, set the work offset as "
                    "for a new job, then start the remaining moves with --from-move", position_lost=True)

    def _ask_homing(self) -> None:
        """GRBL: read ``$$`` for ``$22`` (homing enabled); allowed in alarm."""
        self._send("$$")
        self._read_homing("\n".join(self._collect("$$")))

    def _home_now(self, lines: list[str]) -> None:
        for line in lines:
            self._send(line)
            self._await_ok(line)
        self.reset_seen = self.locked = False
        if self.link.status:
            self.status = self._query_status()

    def _loop(self, n: int) -> None:
        status_due = self.clock.monotonic()
        poll = bool(self.link.status)
        timeout = self.cfg.timeout_s
        while self.acked < n:
            if self._pressed():
                raise _Stop(StopReason.INTERRUPT, self._concern(), "interrupted (Ctrl-C)")
            self._fill(n)
            now = self.clock.monotonic()
            if poll and now >= status_due:
                self._rt(self.link.status)
                status_due = now + self.cfg.status_s
            silence = timeout if self._expect_resend is None else min(2.0, timeout)
            deadline = self._last_heard + silence
            a = self._answer(min(deadline, status_due) if poll else deadline)
            if a is None:
                if self.pending and self.clock.monotonic() >= deadline:
                    if self._expect_resend is not None:
                        # Marlin names the line it refused and then asks for it ("Resend: N") at
                        # once; an Error about a line with no Resend is reported as itself
                        raise self._no_resend()
                    raise _Stop(StopReason.TIMEOUT, self._concern(),
                                f"no answer from the controller for {timeout:g} s")
                continue
            if self._progress(a):
                self._last_heard = self.clock.monotonic()
            self._handle(a)
            self.progress(self._moves_done(), self.job.journal.n_moves, self.acked, n)

    def _fill(self, n: int) -> None:
        f = self.job.facts
        cap = self.cfg.rx_buffer_bytes - 1
        count = self.cfg.protocol == "char-count"
        pending, special, wire = self.pending, self._special, self._wire
        used = self._used
        while self.sent < n:
            i = self.sent
            if pending and (special[i] or special[pending[-1][0]]) and self._held_back(i):
                break
            data = wire[i] if wire else (numbered(i + 1, self.job.out.text[i]) + "\n").encode("ascii")
            size = len(data)
            if count:
                if size > cap:
                    raise _Stop(StopReason.REFUSED, i, f"a line of {size} bytes exceeds the {cap}-byte receive buffer")
                if used + size > cap:
                    break
            elif len(pending) >= self.cfg.max_in_flight:
                break
            if f.fence[i]:
                self._journal_before_vacuum(i)
            if not pending:
                self._last_heard = self.clock.monotonic()  # silence counts from here
            self._write(data)
            pending.append((i, size))
            used += size
            self._used = used
            self.sent += 1
        if count:
            now = self.clock.monotonic()
            if self._area_t0 is None:
                self._area_t0 = now
            else:
                self._area += self._area_bytes * (now - self._area_t)
            self._area_t, self._area_bytes = now, used
            if used:
                self._fill_sum += used
                self._fill_n += 1

    def _held_back(self, i: int) -> bool:
        """Line ``i`` waits while lines are in flight: a barrier, a line sent alone or after one
        sent alone, or a fenced vacuum line while another vacuum line is unanswered."""
        f, alone = self.job.facts, self._alone_at
        return (f.barrier[i] or i in alone or self.pending[-1][0] in alone
                or (f.fence[i] and any(f.kind[j] in (VAC_ON, VAC_OFF) for j, _ in self.pending)))

    def _ack(self) -> int:
        idx, size = self.pending.popleft()
        self._used -= size
        self.acked = max(self.acked, idx + 1)
        f = self.job.facts
        if f.proves[idx] or (f.kind[idx] != MOTION and self.exec_idx == idx - 1):
            self._mark_executed(idx)
        return idx

    def _handle(self, a: Answer) -> None:
        k = a.kind
        if k is Kind.OK:
            if self._skip_oks:
                self._skip_oks -= 1
                return
            if self._expect_resend is not None:
                if self.pending and self.pending[0][0] != self._expect_resend[0]:
                    self._ack()  # the ok of a line before the refused one
                raise self._no_resend()
            if not self.pending:
                self.log(f"unexpected {a.text!r} with nothing outstanding")
                return
            self._ack()
        elif k is Kind.ERROR:
            if self._line_error(a):
                m = _LAST_LINE.search(a.text)  # Marlin: "…, Last Line: N" names the refused line N+1
                idx = int(m.group(1)) if m and self.acked <= int(m.group(1)) < self.sent else self._concern()
                self._expect_resend = (idx, a.text)  # Marlin follows with "Resend: N"
                return
            idx = self.pending.popleft()[0] if self.pending else self._concern()
            self._used = sum(s for _, s in self.pending)
            self.rejected.add(idx)
            if self.link.error_ok:
                self._skip_oks += 1  # Klipper answers ok after the error line too
            raise _Stop(StopReason.ERROR, idx, f"controller answered {self._why(a.text)} to {self.job.out.text[idx]!r}")
        elif k is Kind.RESEND:
            self._resend(a)
        elif k is Kind.ALARM:
            raise _Stop(StopReason.ALARM, self._concern(), f"controller raised {self._why(a.text)}",
                        position_lost=a.text.strip() not in self.link.position_kept)
        elif k is Kind.RESET:
            raise _Stop(StopReason.RESET, self._concern(), f"the controller reset during the job ({a.text!r})",
                        position_lost=True)
        elif k is Kind.HALT:
            raise _Stop(StopReason.HALT, self._concern(), f"controller reported {a.text!r}", position_lost=True)
        elif k is Kind.UNKNOWN_COMMAND:
            raise _Stop(StopReason.UNKNOWN_COMMAND, self._concern(),
                        f"controller skipped a command it does not know ({a.text}); enable it in the "
                        "firmware or pick the machine profile's other vacuum method")
        elif k is Kind.GARBLED:
            if self.pending:  # the answer to the oldest line, unreadable: taken as run, in doubt
                self.doubtful.add(self._ack())
            raise _Stop(StopReason.GARBLED, self._concern(), f"unreadable answer from the controller ({a.text!r}): "
                        "noise on the line, or the wrong baud rate")
        elif k is Kind.STATUS:
            self._on_status(a.text)
        else:
            self.log(a.text)

    def _line_error(self, a: Answer) -> bool:
        """Marlin's refusal of a line number or checksum (followed by ``Resend:`` and ``ok``)."""
        low = a.text.lower()
        return bool(self.cfg.checksums and self.link.resend and ("line" in low or "checksum" in low))

    def _no_resend(self) -> _Stop:
        """Marlin named a line it refused and asked for nothing: that line never runs."""
        assert self._expect_resend is not None
        idx, said = self._expect_resend
        self._expect_resend = None
        for entry in [e for e in self.pending if e[0] == idx]:
            self.pending.remove(entry)
            self._used = sum(s for _, s in self.pending)
        self.rejected.add(idx)
        return _Stop(StopReason.ERROR, idx, f"controller reported {said!r} and did not ask to resend the line")

    def _resend(self, a: Answer) -> None:
        num = a.number
        self._expect_resend = None
        if not self.cfg.checksums:
            raise _Stop(StopReason.RESEND_REFUSED, self._concern(),
                        f"controller asked to resend ({a.text!r}) but lines carry no numbers: a line was lost")
        # Marlin answers every rejected line with Error, Resend and one ok, and may flush the
        # lines behind it unanswered (queue.cpp gcode_line_error): skip one ok per Resend.
        # The lines that were in flight behind the rejected one come back as Resend for the
        # same line (unless Marlin flushed them): those do not rewind again.
        self._skip_oks += 1
        if self._strays and num == self.acked + 1:
            self._strays -= 1
            return
        if num is None or num != self.acked + 1:
            raise _Stop(StopReason.RESEND_REFUSED, self._concern(),
                        f"controller asked to resend line {num} but line {self.acked} was the last acknowledged "
                        f"(a board that rebooted, or noise): refused, so nothing runs twice")
        self.log(f"resend from line {num}")
        self._strays = max(0, len(self.pending) - 1)
        self.pending.clear()
        self.sent = num - 1
        self._used = sum(s for _, s in self.pending)

    def _await_executed(self) -> None:
        """After the last ack: wait until the controller has run everything (journal done)."""
        if self.exec_idx >= len(self.job.out.text) - 1:
            return
        if self.link.status:
            self._drain_grbl()
        else:
            self._drain_sync()

    # -- drains ------------------------------------------------------------------------
    def _drain_grbl(self) -> None:
        """Poll ``?`` until the controller is Idle with nothing outstanding (GRBL).  The wait
        ends ``timeout_s`` after the last sign of work (:meth:`_progress`)."""
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            if self._pressed() >= (1 if self.state is State.STREAMING else 2):
                self._rt(self.link.feed_hold)
                raise _Stop(StopReason.INTERRUPT, self._concern(), "interrupted again (Ctrl-C): feed hold, stopped")
            a = self._answer(deadline, poll=True)
            if a is None:
                if self.clock.monotonic() >= deadline:
                    raise _Stop(StopReason.TIMEOUT, self._concern(),
                                f"the controller showed no progress for {self.cfg.timeout_s:g} s while draining")
                continue
            if self._progress(a):
                deadline = self.clock.monotonic() + self.cfg.timeout_s
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
                st = self.status
                if st is not None and st.state == "Idle" and self.pending and st.rx_free is not None \
                        and st.rx_free >= self._rx_max and (st.planner_free or 0) >= self._planner_max:
                    # idle, planner and receive buffer empty: the unanswered lines never arrived
                    self.log(f"{len(self.pending)} lines sent were never received (lost on the line)")
                    self.rejected.update(i for i, _ in self.pending)
                    self.pending.clear()
                    return
                if st is not None and st.state == "Hold" and st.sub == 1:
                    continue  # GRBL report.c: Hold:1 still decelerating, Hold:0 complete
                if st is not None and st.state == "Hold":
                    self._rt(self.link.cycle_start)
                if self.exec_idx >= self.acked - 1 and not self.pending:
                    return
            elif a.kind is Kind.OK and self.pending:
                self._ack()
            elif a.kind is Kind.ERROR and self.pending:
                self.rejected.add(self.pending.popleft()[0])  # rejected: it never runs
            elif a.kind in (Kind.ALARM, Kind.RESET):
                raise _Stop(StopReason.ALARM if a.kind is Kind.ALARM else StopReason.RESET, self._concern(),
                            f"controller reported {self._why(a.text)} while draining",
                            position_lost=a.kind is Kind.RESET or a.text.strip() not in self.link.position_kept)
            else:
                self.log(a.text)

    def _drain_sync(self) -> None:
        """Send the firmware's sync line (M400) and wait for its ok (Marlin, Klipper).  Marlin's
        refusal of a line is a group — ``Error:`` naming the line, ``Resend: N``, ``ok`` — whose
        ok answers no line: a group for a line already acknowledged (stale) changes nothing; one
        for a line in flight means it and every line behind it were refused (never run)."""
        sync = self._sync_line()
        if sync is None:
            return  # nothing proves execution on this link: the lines acknowledged stand
        self._send(sync)
        waiting = len(self.pending) + 1
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while waiting:
            if self._pressed() >= 2:
                raise _Stop(StopReason.INTERRUPT, self._concern(), "interrupted again (Ctrl-C): stopped")
            a = self._answer(deadline)
            if a is None:
                if self.clock.monotonic() >= deadline:
                    raise _Stop(StopReason.TIMEOUT, self._concern(), f"the controller stopped answering {sync} "
                                f"while draining ({self.cfg.timeout_s:g} s)")
                continue
            if self._progress(a):
                deadline = self.clock.monotonic() + self.cfg.timeout_s
            if a.kind is Kind.OK and self._skip_oks:
                self._skip_oks -= 1
            elif a.kind is Kind.OK:
                waiting -= 1
                if self.pending:
                    self._ack()
            elif a.kind is Kind.ERROR and self._line_error(a):
                continue  # its Resend follows
            elif a.kind is Kind.RESEND:
                self._skip_oks += 1  # the group's ok answers no line
                num = a.number
                if num is not None and num > self.acked and self.pending:
                    # a line in flight refused: Marlin refuses every numbered line behind it too
                    # (each with its own group), nothing of them runs; the sync line is unnumbered
                    refused = [i for i, _ in self.pending if i + 1 >= num]
                    self.rejected.update(refused)
                    self._skip_oks += max(0, len(refused) - 1)
                    waiting -= len(refused)
                    self.pending = deque(e for e in self.pending if e[0] + 1 < num)
                    self.log(f"lines from {num} refused while draining ({a.text}): they never run")
                else:
                    self.log(f"stale {a.text!r} for a line already acknowledged: ignored")
            elif a.kind is Kind.ERROR and self.pending:
                self.rejected.add(self.pending.popleft()[0])
                waiting -= 1
            elif a.kind in (Kind.RESET, Kind.HALT):
                raise _Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.HALT, self._concern(),
                            f"controller reported {a.text!r} while draining", position_lost=True)
            else:
                self.log(a.text)
        self._mark_executed(self.acked - 1)

    def _sync_line(self) -> str | None:
        """The line that waits for all motion (M400) on this link, if it has one."""
        return next((w for w in self.link.sync if w == "M400"), None)

    # -- the held part -----------------------------------------------------------------
    def _set_down(self, held: HeldPart, notes: list[str]) -> tuple[HeldPart, HeldStatus, str]:
        """Send verified lines that set ``held`` down; (part, status, machine now)."""
        tip = self._tip()
        if self.job.recover is None or tip is None:
            notes.append("the held part cannot be set down automatically (no plan to prove it safe)")
            return held, HeldStatus.HELD, "stopped with the part in the gripper, vacuum on"
        executed = tuple(self.job.out.text[i] for i in range(self.exec_idx + 1)
                         if i not in self.rejected)
        rec = self.job.recover(executed, (tip[0], tip[1]), held)
        if rec is None:
            notes.append("no proven-safe way to set the held part down was found")
            return held, HeldStatus.HELD, "stopped with the part in the gripper, vacuum on"
        lines, where = rec
        self._to(State.RECOVERING)
        cell = "place" if where == "placed" else "pick"
        self.log(f"setting the held part down at its {cell} cell ({len(lines)} verified lines)")
        for line in lines:
            self._send(line)
            self._await_ok(line)
        self._to(State.DRAINING)
        if self.link.status:
            self._wait_idle()
        else:
            sync = self._sync_line()
            if sync is not None:
                self._send(sync)
                self._await_ok(sync)
        if where == "placed":
            self.job.moves_before += 1  # this move's part is where the plan wants it
            self.trk.moves_before += 1
        self.trk.released()
        if not held.certain:
            notes.append(f"the settle dwell after the vacuum switch was rejected, so the head moved on at once: the "
                         f"part of move {held.move} may not have been gripped; the gripper was set down at its "
                         f"{cell} cell and released — check where the part is")
            return held, HeldStatus.UNCERTAIN, f"stopped, gripper set down at the {cell} cell, vacuum off"
        return held, HeldStatus(where), (f"stopped, the part of move {held.move} set down at its {cell} cell "
                                         f"{list(held.place if where == 'placed' else held.pick)}, vacuum off")

    def _await_ok(self, line: str) -> None:
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            if self._pressed() >= 2:
                self._rt(self.link.feed_hold)
                raise _Stop(StopReason.INTERRUPT, self._concern(), "interrupted again (Ctrl-C): feed hold while "
                            f"sending {line!r}")
            a = self._answer(deadline)
            if a is None:
                if self.clock.monotonic() >= deadline:
                    raise _Stop(StopReason.TIMEOUT, self._concern(), f"the controller stopped answering to {line!r}")
                continue
            if self._progress(a):
                deadline = self.clock.monotonic() + self.cfg.timeout_s
            if a.kind is Kind.OK:
                return
            if a.kind in (Kind.RESET, Kind.HALT):
                raise _Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.HALT, self._concern(),
                            f"controller reported {a.text!r} to {line!r}", position_lost=True)
            if a.kind is Kind.ALARM:
                raise _Stop(StopReason.ALARM, self._concern(), f"controller raised {self._why(a.text)} to {line!r}",
                            position_lost=a.text.strip() not in self.link.position_kept)
            if a.kind in (Kind.ERROR, Kind.GARBLED):
                raise _Stop(StopReason.ERROR, self._concern(), f"controller answered {self._why(a.text)} to {line!r}")
            if a.kind is Kind.STATUS:
                self._on_status(a.text)

    def _wait_idle(self) -> None:
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            a = self._answer(deadline, poll=True)
            if a is None:
                if self._pressed() >= 2:
                    self._rt(self.link.feed_hold)
                    raise _Stop(StopReason.INTERRUPT, self._concern(), "interrupted again (Ctrl-C): feed hold while "
                                "setting the part down")
                if self.clock.monotonic() >= deadline:
                    raise _Stop(StopReason.TIMEOUT, self._concern(), "the controller stopped answering while "
                                "setting the part down")
                continue
            if self._progress(a):
                deadline = self.clock.monotonic() + self.cfg.timeout_s
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
                if self.status is not None and self.status.state == "Idle":
                    return
            elif a.kind in (Kind.ALARM, Kind.RESET):
                raise _Stop(StopReason.RESET if a.kind is Kind.RESET else StopReason.ALARM, self._concern(),
                            f"controller reported {a.text!r} while setting the part down", position_lost=True)

    def _hold_and_empty(self) -> tuple[bool, bool]:
        """GRBL after a feed hold: wait until the hold has come to rest (``Hold:0``), then
        soft-reset to empty the planner and the receive buffer, so that no later cycle start
        runs what was sent.  Returns (emptied, position kept).

        The position survives: grbl motion_control.c ``mc_reset()`` kills the steppers (and
        raises ALARM:3, position lost) only in a motion state — cycle, homing, jog — or while a
        hold still decelerates (``STEP_CONTROL_EXECUTE_HOLD``); once the hold is complete
        protocol.c (``EXEC_CYCLE_STOP``) has cleared that flag and the state is HOLD, and
        main.c zeroes ``sys_position`` only at power-up.  The reset does switch the spindle
        and coolant off (``mc_reset()``: ``spindle_stop()``, ``coolant_stop()``): a held part
        is let go.  Line noise meanwhile is tolerated: status reports get through."""
        if not (self.link.feed_hold and self.link.soft_reset and self.link.status):
            return False, True
        end = self.clock.monotonic() + min(10.0, self.cfg.timeout_s)
        at_rest = False
        while not at_rest:
            try:
                a = self._answer(end, poll=True)
            except _Stop as s:
                if s.reason is not StopReason.LINE_NOISE:
                    raise
                continue
            if a is None:
                if self.clock.monotonic() >= end:
                    return False, True  # not at rest in time: a reset now would lose the position
                self._pressed()
                continue
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
                st = self.status
                at_rest = st is not None and (st.state == "Idle" or (st.state == "Hold" and st.sub == 0))
            elif a.kind is Kind.OK and self.pending:
                self._ack()
            elif a.kind is Kind.ERROR and self.pending:
                self.rejected.add(self.pending.popleft()[0])
            elif a.kind in (Kind.ALARM, Kind.RESET):
                return True, False
        self.log("the hold has come to rest: soft reset to empty the controller (position kept)")
        self._rt(self.link.soft_reset)
        kept = True
        end = self.clock.monotonic() + min(10.0, self.cfg.timeout_s)
        while True:
            try:
                a = self._answer(end)
            except _Stop as s:
                if s.reason is not StopReason.LINE_NOISE:
                    raise
                continue
            if a is None:
                if self.clock.monotonic() >= end:
                    break
                self._pressed()
                continue
            if a.kind is Kind.ALARM:
                kept = False  # ALARM:3: the reset came during motion after all
            elif a.kind is Kind.RESET:
                break
            elif a.kind is Kind.OK and self.pending:
                self._ack()
            elif a.kind is Kind.ERROR and self.pending:
                self.rejected.add(self.pending.popleft()[0])
        # every line not answered by now was dropped with the buffers: it never runs
        self.rejected.update(i for i, _ in self.pending)
        self.pending.clear()
        self.status = self._query_status()
        return True, kept

    # -- the safe stop -----------------------------------------------------------------
    def _part_after_reset(self) -> tuple[HeldPart | None, HeldStatus]:
        """The part after the controller reset itself (vacuum off): one proven held may have
        fallen; a vacuum-on never answered did not run before the reset, and nothing after it
        did (the firmwares answer a vacuum line before the next line runs), so its part was
        never lifted: no part is involved."""
        held = self._held_part()
        if held is None:
            return None, HeldStatus.NONE
        return held, HeldStatus.MAY_HAVE_FALLEN if held.certain else HeldStatus.UNCERTAIN

    def _doubt(self, held: HeldPart | None) -> HeldPart | None:
        """``held`` made uncertain when a vacuum line's answer arrived unreadable."""
        f = self.job.facts
        moves = {self.job.out.move[i] for i in self.doubtful if f.kind[i] in (VAC_ON, VAC_OFF)}
        if held is not None and held.move in moves:
            return HeldPart(held.move, held.pick, held.place, False)
        if held is None and moves:
            return self.trk.part_of(max(moves), certain=False)
        return held

    def _stop(self, s: _Stop) -> None:
        out = self.job.out
        reason = s.reason
        lost = s.position_lost
        machine_reset = reason in (StopReason.ALARM, StopReason.RESET, StopReason.HALT)
        notes: list[str] = []
        held_status = HeldStatus.NONE
        machine_now = ""
        held: HeldPart | None = None
        try:
            if self.state is State.HANDSHAKE and not machine_reset:
                machine_now = "nothing of the program ran (stopped before streaming)"
            elif machine_reset:
                # the firmware dropped its planner and switched its outputs off: the vacuum is off
                held, held_status = self._part_after_reset()
                machine_now = "reset by the controller itself: motion stopped, vacuum off, planner empty"
            elif reason is StopReason.LINE_NOISE:
                self._rt(self.link.feed_hold)
                held, held_status, machine_now, kept = self._held_and_emptied()
                lost = lost or not kept
            elif reason is not StopReason.PORT_LOST and (reason is not StopReason.TIMEOUT or self._alive()):
                if self.state in (State.STREAMING, State.HANDSHAKE) and self.link.feed_hold:
                    self._rt(self.link.feed_hold)
                    self._to(State.HOLDING)
                self._to(State.DRAINING)
                self._rt(self.link.cycle_start)
                if self.link.status:
                    self._drain_grbl()
                else:
                    self._drain_sync()
                held = self._doubt(self._held_part())
                unsure = self.trk.effective(self.exec_idx)[2]
                if held is not None:
                    held, held_status, machine_now = self._set_down(held, notes)
                elif unsure is not None:
                    held, held_status = self.trk.part_of(unsure, certain=False), HeldStatus.UNCERTAIN
                    machine_now = "stopped, nothing left to run, vacuum off"
                    notes.append(f"the settle dwell of move {unsure} was rejected, so the head moved on at once: "
                                 "its part may not have been carried — check where it is")
                else:
                    machine_now = "stopped, nothing left to run, vacuum off"
            else:
                held = self._held_part() or self._uncertain_part()
                held_status = (HeldStatus.UNCERTAIN if held is not None and not held.certain
                               else HeldStatus.HELD if held is not None else HeldStatus.NONE)
                machine_now = ("unknown: the link is gone — the controller may still run the lines it had "
                               "(each safe to run: pnpcam never leaves an unsafe line in flight)")
        except _Stop as s2:
            notes.append(f"then: {s2.detail}")
            lost = lost or s2.position_lost
            if s2.reason is StopReason.LINE_NOISE:
                reason = StopReason.LINE_NOISE
            if s2.reason in (StopReason.ALARM, StopReason.RESET, StopReason.HALT):
                held, held_status = self._part_after_reset()
                machine_now = "reset by the controller itself: motion stopped, vacuum off, planner empty"
            elif s2.reason in (StopReason.INTERRUPT, StopReason.LINE_NOISE, StopReason.TIMEOUT) and self.link.feed_hold:
                try:
                    if s2.reason is not StopReason.INTERRUPT:
                        self._rt(self.link.feed_hold)
                    if self.state is not State.HOLDING:
                        self._to(State.HOLDING)
                    held, held_status, machine_now, kept = self._held_and_emptied()
                    lost = lost or not kept
                    if s2.reason is StopReason.INTERRUPT:
                        machine_now = "feed hold (second Ctrl-C), then " + machine_now
                except _Stop as s3:
                    notes.append(f"then: {s3.detail}")
                    held = self._held_part() or self._uncertain_part()
                    held_status = HeldStatus.UNCERTAIN if held is not None else HeldStatus.NONE
                    machine_now = "unknown after a second fault"
            else:
                held = self._held_part() or self._uncertain_part()
                held_status = HeldStatus.UNCERTAIN if held is not None else HeldStatus.NONE
                machine_now = "unknown after a second fault"
        if self.state is not State.FAILED:
            self._to(State.FAILED)
        before = self.state is State.FAILED and reason is StopReason.REFUSED and self.acked == 0
        idx = min(max(s.idx, 0), len(out.text) - 1) if out.text else 0
        line = 0 if before else (out.file_line[idx] if out.text else 0)
        move = 0 if before else (out.move[idx] if out.text else 0)
        detail = s.detail + ("; " + "; ".join(notes) if notes else "")
        gone = held_status in (HeldStatus.PLACED, HeldStatus.RETURNED)
        try:
            self._journal_now(state="stopped", held_part=None if gone else held,
                              vacuum="off" if machine_reset or held is None or gone or held_status in (
                                  HeldStatus.MAY_HAVE_FALLEN,) else ("on" if held_status is HeldStatus.HELD
                                                                     else "unknown"),
                              position_lost=lost or self.job.journal.position_lost,
                              ended=Ended(str(reason), line, move, detail))
        except StreamError as exc:
            notes.append(str(exc))
        self.progress(self._moves_done(), self.job.journal.n_moves, self.acked, len(out.text))
        ran = out.file_line[self.exec_idx] if self.exec_idx >= 0 else 0
        raise StreamStopped(
            reason, detail, line, move, self._moves_done(), self.job.journal.n_moves,
            None if held is None else (held.move, held.pick, held.place), held_status, machine_now,
            lost, resumable=reason is not StopReason.REFUSED, ran_to_line=ran)

    def _held_and_emptied(self) -> tuple[HeldPart | None, HeldStatus, str, bool]:
        """Feed hold sent: :meth:`_hold_and_empty`, then where the part is; (part, status,
        machine now, position kept)."""
        emptied, kept = self._hold_and_empty()
        if emptied:
            held, status = self._part_after_reset()  # the reset switched the vacuum off
            held = self._doubt(held)
            if held is not None and not held.certain:
                status = HeldStatus.UNCERTAIN
            ran = self.job.out.file_line[self.exec_idx] if self.exec_idx >= 0 else 0
            now = (f"held at rest, then emptied by a soft reset (position {'kept' if kept else 'lost'}): the lines "
                   f"up to file line {ran} ran, perhaps a few motions after it, and nothing more will (a cycle "
                   "start runs nothing); vacuum off")
            return held, status, now, kept
        held = self._doubt(self._held_part())
        status = HeldStatus.NONE if held is None else (HeldStatus.HELD if held.certain else HeldStatus.UNCERTAIN)
        return held, status, ("feed hold: motion stopped where it was; the controller still holds lines "
                              "(a cycle start would run them)"), kept

    def _alive(self) -> bool:
        """Whether the controller still answers (a status query, or any line within 2 s)."""
        if self.link.status:
            self._rt(self.link.status)
        deadline = self.clock.monotonic() + 2.0
        while True:
            try:
                a = self._answer(deadline)
            except _Stop:
                return False
            if a is None:
                if self.clock.monotonic() >= deadline:
                    return False
                continue
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
            return a.kind is not Kind.GARBLED

    # -- handshake helpers -------------------------------------------------------------
    def _query_status(self) -> Status | None:
        """One status report (GRBL ``?``), or None if none comes within 2 s."""
        self._rt(self.link.status)
        deadline = self.clock.monotonic() + 2.0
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
                    raise _Stop(StopReason.TIMEOUT, 0, f"no answer to {line or 'an empty line'} for "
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
                    raise _Stop(StopReason.INTERRUPT, 0, "interrupted (Ctrl-C) before anything moved")
                continue
            if a.kind is Kind.OK:
                oks += 1
                last_heard = self.clock.monotonic()
            else:
                if not reset_sent:
                    self._note_start(a)
                self.log(a.text)  # start-up chatter: "start", "echo:…", the "Grbl 1.1h" banner

    # -- GRBL check mode ---------------------------------------------------------------
    def check(self, out: Outgoing) -> StreamResult:
        """Run ``out`` through GRBL's check mode (``$C``): no motion; every line parsed by the
        firmware.  StreamError at the first line it rejects; the mode is left either way."""
        if self.cfg.protocol != "char-count":
            raise StreamError("check mode is GRBL's $C; this machine's protocol "
                              f"({self.cfg.protocol}) has none — use pnpcam verify")
        t0 = self.clock.monotonic()
        keep = [n for n, t in enumerate(out.text) if not t.startswith("$")]
        for n in sorted(set(range(len(out.text))) - set(keep)):
            self.log(f"check mode skips line {out.file_line[n]} ({out.text[n]}): a system command, not G-code")
        out = Outgoing(tuple(out.text[n] for n in keep), tuple(out.file_line[n] for n in keep),
                       tuple(out.move[n] for n in keep), out.n_moves)
        try:
            self.wake()
            self._hello("")
            acked = self._check_pass(out)
        except _Stop as s:
            raise StreamError(f"check mode: {s.detail}") from None
        return StreamResult(acked, out.n_moves if acked == len(out.text) else 0, self.clock.monotonic() - t0)

    def _check_pass(self, out: Outgoing) -> int:
        """Enter check mode, stream ``out`` ($ lines skipped), leave it (GRBL soft-resets)."""
        keep = [n for n, t in enumerate(out.text) if not t.startswith("$")]
        out = Outgoing(tuple(out.text[n] for n in keep), tuple(out.file_line[n] for n in keep),
                       tuple(out.move[n] for n in keep), out.n_moves)
        self._toggle_check("[MSG:Enabled]", entering=True)
        self._in_flight = 0
        try:
            acked = self._check_lines(out)
        except StreamError as exc:
            try:
                self._leave_check()
            except StreamError as exc2:
                raise StreamError(f"{exc}; leaving check mode failed too ({exc2}): reset the controller") from exc
            raise
        self._leave_check()
        return acked

    def _check_answer(self, deadline: float) -> Answer:
        a = self._answer(deadline)
        while a is None:
            if self._pressed():
                raise _Stop(StopReason.INTERRUPT, 0, "interrupted (Ctrl-C) in check mode, before anything moved")
            if self.clock.monotonic() >= deadline:
                raise _Stop(StopReason.TIMEOUT, 0, f"no answer from the controller for {self.cfg.timeout_s:g} s")
            a = self._answer(deadline)
        return a

    def _check_lines(self, out: Outgoing) -> int:
        cap = self.cfg.rx_buffer_bytes - 1
        pending: deque[tuple[int, int]] = deque()
        used = i = acked = 0
        n = len(out.text)
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while acked < n:
            while i < n:
                size = len(out.text[i]) + 1
                if used + size > cap:
                    break
                self._send(out.text[i])
                pending.append((i, size))
                used += size
                i += 1
            a = self._check_answer(deadline)
            if a.kind in (Kind.OK, Kind.ERROR) and pending:
                deadline = self.clock.monotonic() + self.cfg.timeout_s
                idx, size = pending.popleft()
                used -= size
                self._in_flight = len(pending)
                if a.kind is Kind.ERROR:
                    raise StreamError(f"line {out.file_line[idx]} (move {out.move[idx]}): controller answered "
                                      f"{self._why(a.text)} to {out.text[idx]!r}")
                acked += 1
            elif a.kind in (Kind.ALARM, Kind.RESET):
                raise StreamError(f"line {out.file_line[min(acked, n - 1)]}: controller reported {self._why(a.text)}")
            else:
                self.log(a.text)
        return acked

    def _leave_check(self) -> None:
        self._toggle_check("[MSG:Disabled]", skip=self._in_flight)
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while self._check_answer(deadline).kind is not Kind.RESET:
            pass  # leaving $C soft-resets: wait for the banner (pnpcam's own reset, the machine idle)

    def _toggle_check(self, expect: str, skip: int = 0, entering: bool = False) -> None:
        """Send ``$C``; its answer is ``expect`` then ``ok`` — or, on builds that print no
        feedback messages, a bare ``ok``: then a status report must show the mode entered."""
        self._send("$C")
        seen = False
        deadline = self.clock.monotonic() + self.cfg.timeout_s
        while True:
            a = self._check_answer(deadline)
            if skip and a.kind in (Kind.OK, Kind.ERROR):
                skip -= 1
            elif a.text == expect:
                seen = True
            elif a.kind is Kind.OK:
                if not seen and entering and self.link.status:
                    st = self._query_status()
                    if st is None or st.state != "Check":
                        raise StreamError(f"the controller answered a bare ok to $C but reports "
                                          f"{st.state if st else 'no status'}, not Check: its check mode cannot be "
                                          "used — run with --no-preflight after pnpcam verify")
                    self.log("$C answered with a bare ok; the status report shows check mode")
                return
            elif a.kind in (Kind.ERROR, Kind.ALARM):
                raise StreamError(f"the controller refused $C ({self._why(a.text)}): check mode needs it idle — "
                                  "home it first (pnpcam stream --home)")
            else:
                self.log(a.text)
