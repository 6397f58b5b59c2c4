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
from typing import Protocol

from pnpcam.errors import StreamError, StreamStopped
from pnpcam.post.dialect import Link
from pnpcam.program_text import numbered
from pnpcam.stream.answers import Answer, Kind, Status, classify, parse_status
from pnpcam.stream.facts import HOME, MOTION, SYNC, VAC_OFF, VAC_ON, Facts
from pnpcam.stream.journal import Ended, HeldPart, Journal
from pnpcam.stream.prepare import Outgoing
from pnpcam.stream.state import State, transition


class Port(Protocol):
    def write(self, data: bytes) -> int | None: ...

    def readline(self) -> bytes: ...

    def reset_input_buffer(self) -> None: ...


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def sleep(self, s: float) -> None: ...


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
    def __init__(self, reason: str, idx: int, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.idx, self.detail = reason, idx, detail


_LAST_LINE = re.compile(r"Last Line:\s*(\d+)")


def _port_error(exc: BaseException) -> bool:
    return isinstance(exc, OSError) or "Serial" in type(exc).__name__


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
        may_unlock: a controller found in alarm may be unlocked (``link.unlock``) without homing.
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
        self.state = State.HANDSHAKE
        self.reset_seen = False  # the controller announced a (re)start during the handshake
        self.status: Status | None = None
        self._in_flight = 0  # check mode: lines unanswered when it stopped
        # per run (reset by stream())
        self.pending: deque[tuple[int, int]] = deque()  # (index, bytes) sent, not yet answered
        self._used = 0  # bytes of the pending lines
        self.sent = self.acked = 0
        self.exec_idx = -1  # last line known executed
        self.rejected: set[int] = set()
        self._skip_oks = 0
        self._strays = 0
        self._expect_resend: tuple[int, str] | None = None
        self._wco: tuple[float, float, float] | None = None
        self._planner_max = 0
        self._rx_max = 0
        self._last_q = 0.0  # when the last status query went out
        self._last_journal = 0.0
        self._last_heard = 0.0
        self._off_prefix: list[int] = [0]
        self._alone_at: frozenset[int] = frozenset()  # lines sent with nothing else in flight
        self._special: list[bool] = []
        self._wire: list[bytes] = []
        self._fill_sum = 0.0
        self._fill_n = 0
        self._area = 0.0  # byte-seconds of receive-buffer fill
        self._area_t0: float | None = None
        self._area_t = 0.0
        self._area_bytes = 0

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
            if _port_error(exc):
                raise _Stop("port-lost", self._concern(), f"the serial port failed ({exc})") from exc
            raise

    def _send(self, line: str) -> None:
        self._write((line + "\n").encode("ascii"))

    def _rt(self, byte: str) -> None:
        if byte:
            self._write(byte.encode("latin-1"))

    def _read(self) -> str:
        try:
            raw = self.port.readline()
        except Exception as exc:
            if _port_error(exc):
                raise _Stop("port-lost", self._concern(), f"the serial port failed ({exc})") from exc
            raise
        return raw.decode("latin-1").strip()

    def _why(self, answer: str) -> str:
        meaning = dict(self.cfg.messages).get(answer.strip(), "")
        return f"{answer} ({meaning})" if meaning else answer

    def wake(self) -> None:
        """Let the controller start and drop its start-up chatter, noting a reset banner."""
        if self.cfg.startup_wait_s > 0:
            self.clock.sleep(self.cfg.startup_wait_s)
        self.port.reset_input_buffer()

    # -- tracking ----------------------------------------------------------------------
    def _concern(self) -> int:
        """Index of the line a stop concerns: the oldest unacknowledged one, else the last."""
        if self.pending:
            return self.pending[0][0]
        n = len(self.job.out.text) if hasattr(self, "job") else 0
        return min(self.acked, n - 1) if n else 0

    def _mark_executed(self, idx: int) -> None:
        """Every line up to ``idx`` is known executed."""
        if idx <= self.exec_idx:
            return
        self.exec_idx = idx
        if self.clock.monotonic() - self._last_journal > 2.0:
            self._journal_now()

    def _moves_done(self) -> int:
        """Moves whose vacuum-off has run (this run's), plus those done before it."""
        if not self.rejected:  # the common case, once per answer
            return self.job.moves_before + self._off_prefix[self.exec_idx + 1]
        return self.job.moves_before + self._effective(self.exec_idx)[1]

    def _effective(self, idx: int) -> tuple[bool, int, int | None]:
        """After line ``idx`` ran, with the rejected lines skipped: (part held, releases this
        run, the move whose grip is uncertain — its settle dwell after a vacuum switch was
        rejected, so the head moved on at once — or None)."""
        f = self.job.facts
        if idx < 0:
            return False, 0, None
        first = min((r for r in self.rejected if r <= idx), default=None)
        if first is None:
            return f.held[idx], self._off_prefix[idx + 1], None
        held = f.held[first - 1] if first > 0 else False
        offs = self._off_prefix[first]
        uncertain: int | None = None
        for i in range(first, idx + 1):
            k = f.kind[i]
            if i in self.rejected:
                if k == SYNC and i > 0 and f.kind[i - 1] in (VAC_ON, VAC_OFF):
                    uncertain = self.job.out.move[i]
                continue
            if k == VAC_ON:
                held = True
            elif k == VAC_OFF:
                offs += held
                held = False
        return held, offs, uncertain

    def _tip(self) -> tuple[float, float, float] | None:
        st = self.status
        if st is not None:
            if st.wpos_mm is not None:
                return st.wpos_mm
            if st.mpos_mm is not None and self._wco is not None:
                m, w = st.mpos_mm, self._wco
                return (m[0] - w[0], m[1] - w[1], m[2] - w[2])
        if self.exec_idx >= 0:
            p = self.job.facts.pos_mm[self.exec_idx]
            if not any(v != v for v in p):
                return (float(p[0]), float(p[1]), float(p[2]))
        return None

    def _held_part(self) -> HeldPart | None:
        """The part held after the executed line (None if none); not ``certain`` when a
        rejected settle dwell may have left it behind."""
        held, _, uncertain = self._effective(self.exec_idx)
        if not held:
            return None
        move = self.job.out.move[self.exec_idx]
        return self._part_of(move, uncertain != move)

    def _part_of(self, move: int, certain: bool) -> HeldPart | None:
        cells = self.job.cells.get(move)
        if cells is None:
            return None
        return HeldPart(move, cells[0], cells[1], certain)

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
        part = self._part_of(move, certain=False)
        self._journal(held_part=part, vacuum="unknown", executed_line=self.job.out.file_line[max(self.exec_idx, 0)]
                      if self.exec_idx >= 0 else 0, moves_done=self._moves_done(), tip_mm=self._tip())
        self._last_journal = self.clock.monotonic()

    def _on_status(self, text: str) -> None:
        st = parse_status(text)
        if st is None:
            return
        self.status = st
        if st.wco_mm is not None:
            self._wco = st.wco_mm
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
        self.pending = deque()
        self._used = 0
        self.sent = self.acked = 0
        self.exec_idx = -1
        self.rejected = set()
        self._skip_oks = 0
        self._strays = 0
        self._expect_resend = None
        self._wco = None
        self._planner_max = 0
        self._rx_max = 0
        self._last_journal = self.clock.monotonic()
        offs = [0]
        for i, k in enumerate(f.kind):  # releases: a vacuum-off with a part held before it
            offs.append(offs[-1] + (k == VAC_OFF and i > 0 and f.held[i - 1]))
        self._off_prefix = offs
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
        if self.status is not None and self.status.state == "Alarm":
            self._clear_alarm()
        if self.job.check_first and self.cfg.protocol == "char-count":
            out = self.job.out
            self.log(f"pre-flight: {len(out.text)} lines through the controller's check mode (nothing moves)")
            try:
                self._check_pass(out)
            except StreamError as exc:
                raise _Stop("refused", 0, f"pre-flight in check mode: {exc}") from exc

    def _preflight(self) -> None:
        """Ask the firmware for its settings and refuse, before anything moves, when the job
        does not fit them (:mod:`pnpcam.stream.preflight`)."""
        if not self.job.queries or self.job.judge is None:
            return
        answers: dict[str, str] = {}
        for q in self.job.queries:
            self._send(q)
            answers[q] = "\n".join(self._collect(q))
        fatal = []
        try:
            findings = self.job.judge(answers)
        except StreamError as exc:  # an answer that cannot be read is no ground to move
            raise _Stop("refused", 0, f"pre-flight: {exc}") from exc
        for is_fatal, msg in findings:
            if is_fatal:
                fatal.append(msg)
            else:
                self.log(f"pre-flight: {msg}")
        if fatal:
            raise _Stop("refused", 0, "pre-flight against the controller's settings: " + "; ".join(fatal))

    def _collect(self, query: str) -> list[str]:
        """Answer lines to ``query`` up to its ok (status reports set aside)."""
        got: list[str] = []
        while True:
            a = self._answer(f"to {query!r}")
            if a.kind is Kind.OK:
                return got
            if a.kind is Kind.STATUS:
                self._on_status(a.text)
            elif a.kind in (Kind.ERROR, Kind.ALARM, Kind.HALT):
                got.append(a.text)
                return got
            else:
                got.append(a.text)

    def _clear_alarm(self) -> None:
        """The controller is locked in alarm: homing in the lines clears it; else unlock when
        the position is kept; else refuse (nothing moves)."""
        f = self.job.facts
        first_motion = next((i for i, k in enumerate(f.kind) if k == MOTION), len(f.kind))
        homes = [self.job.out.text[i] for i in range(first_motion) if f.kind[i] == HOME]
        if homes:
            # GRBL refuses every G-code line in alarm (error:9), the preamble's modal codes
            # included: home first (it clears the lock), before the check-mode pass
            self.log(f"the controller is in alarm: homing first ({' '.join(homes)})")
            for line in homes:
                self._send(line)
                self._await_ok(line)
            lead = 0
            while lead < len(f.kind) and f.kind[lead] == HOME:
                lead += 1
            if lead:  # the program homes first itself (GRBL dialect program.home_first): done already
                self.sent = self.acked = lead
                self._mark_executed(lead - 1)
            return
        if self.job.may_unlock and self.link.unlock:
            self.log(f"the controller is in alarm and the position is kept: {self.link.unlock}")
            self._send(self.link.unlock)
            self._await_ok(self.link.unlock)
            return
        raise _Stop("refused", 0, "the controller is in alarm and its position may be lost, and this program "
                    "does not home: home the machine and set the work offset by hand")

    def _loop(self, n: int) -> None:
        last_status = self.clock.monotonic()
        while self.acked < n:
            if self.interrupts():
                raise _Stop("interrupt", self._concern(), "interrupted (Ctrl-C)")
            self._fill(n)
            if self.link.status and self.clock.monotonic() - last_status >= self.cfg.status_s:
                self._rt(self.link.status)
                last_status = self.clock.monotonic()
            a = self._next()
            if a is None:
                continue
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
                    raise _Stop("refused", i, f"a line of {size} bytes exceeds the {cap}-byte receive buffer")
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

    def _next(self) -> Answer | None:
        """The next answer, None after a quiet read; _Stop after ``timeout_s`` of silence
        while lines are outstanding."""
        while True:
            text = self._read()
            if text:
                a = classify(text, self.link)
                # an answer to a line is progress; a status report only while the machine is
                # busy (a long move fills the planner: no ok until a block finishes), not Idle
                st = parse_status(text) if a.kind is Kind.STATUS else None
                if st is None or st.state in ("Run", "Hold", "Home", "Jog", "Door"):
                    self._last_heard = self.clock.monotonic()
                    return a
            if not self.pending:
                return None if not text else classify(text, self.link)
            if self._expect_resend is not None and self.clock.monotonic() - self._last_heard > min(
                    2.0, self.cfg.timeout_s):
                # Marlin names the line it refused and then asks for it ("Resend: N") at once;
                # an Error about a line with no Resend is reported as itself, not as silence
                raise self._no_resend()
            if self.clock.monotonic() - self._last_heard > self.cfg.timeout_s:
                raise _Stop("timeout", self._concern(),
                            f"no answer from the controller for {self.cfg.timeout_s:g} s")
            if text:
                return classify(text, self.link)
            if self.link.status:
                return None  # let the loop send its status query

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
            if self.cfg.checksums and self.link.resend and ("line" in a.text.lower() or "checksum" in a.text.lower()):
                m = _LAST_LINE.search(a.text)  # Marlin: "…, Last Line: N" names the refused line N+1
                idx = int(m.group(1)) if m and self.acked <= int(m.group(1)) < self.sent else self._concern()
                self._expect_resend = (idx, a.text)  # Marlin follows with "Resend: N"
                return
            idx = self.pending.popleft()[0] if self.pending else self._concern()
            self._used = sum(s for _, s in self.pending)
            self.rejected.add(idx)
            if self.link.error_ok:
                self._skip_oks += 1  # Klipper answers ok after the error line too
            raise _Stop("error", idx, f"controller answered {self._why(a.text)} to {self.job.out.text[idx]!r}")
        elif k is Kind.RESEND:
            self._resend(a)
        elif k is Kind.ALARM:
            raise _Stop("alarm", self._concern(), f"controller raised {self._why(a.text)}")
        elif k is Kind.RESET:
            raise _Stop("reset", self._concern(), f"the controller reset during the job ({a.text!r})")
        elif k is Kind.HALT:
            raise _Stop("halt", self._concern(), f"controller reported {a.text!r}")
        elif k is Kind.UNKNOWN_COMMAND:
            raise _Stop("unknown-command", self._concern(),
                        f"controller skipped a command it does not know ({a.text}); enable it in the "
                        "firmware or pick the machine profile's other vacuum method")
        elif k is Kind.GARBLED:
            raise _Stop("garbled", self._concern(), f"unreadable answer from the controller ({a.text!r}): "
                        "noise on the line, or the wrong baud rate")
        elif k is Kind.STATUS:
            self._on_status(a.text)
        else:
            self.log(a.text)

    def _no_resend(self) -> _Stop:
        """Marlin named a line it refused and asked for nothing: that line never runs."""
        assert self._expect_resend is not None
        idx, said = self._expect_resend
        self._expect_resend = None
        for entry in [e for e in self.pending if e[0] == idx]:
            self.pending.remove(entry)
            self._used = sum(s for _, s in self.pending)
        self.rejected.add(idx)
        return _Stop("error", idx, f"controller reported {said!r} and did not ask to resend the line")

    def _resend(self, a: Answer) -> None:
        num = a.number
        self._expect_resend = None
        if not self.cfg.checksums:
            raise _Stop("resend-refused", self._concern(),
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
            raise _Stop("resend-refused", self._concern(),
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

    # -- the safe stop -----------------------------------------------------------------
    def _stop(self, s: _Stop) -> None:
        out = self.job.out
        link_ok = s.reason not in ("port-lost",)
        machine_reset = s.reason in ("alarm", "reset", "halt")
        notes: list[str] = []
        held_status = ""
        machine_now = ""
        held: HeldPart | None = None
        try:
            if self.state is State.HANDSHAKE and not machine_reset:
                machine_now = "nothing of the program ran (stopped before streaming)"
            elif machine_reset:
                # the firmware dropped its planner and switched its outputs off: the vacuum is off
                held = self._held_part() or self._uncertain_part()
                held_status = "may have fallen" if held is not None else ""
                machine_now = "reset by the controller itself: motion stopped, vacuum off, planner empty"
            elif (link_ok and s.reason != "timeout") or (s.reason == "timeout" and self._alive()):
                if self.state in (State.STREAMING, State.HANDSHAKE) and self.link.feed_hold:
                    self._rt(self.link.feed_hold)
                    self._to(State.HOLDING)
                self._to(State.DRAINING)
                self._rt(self.link.cycle_start)
                if self.link.status:
                    self._drain_grbl()
                else:
                    self._drain_sync()
                held = self._held_part()
                unsure = self._effective(self.exec_idx)[2]
                if held is not None:
                    held, held_status, machine_now = self._set_down(held, notes)
                elif unsure is not None:
                    held, held_status = self._part_of(unsure, certain=False), "uncertain"
                    machine_now = "stopped, nothing left to run, vacuum off"
                    notes.append(f"the settle dwell of move {unsure} was rejected, so the head moved on at once: "
                                 "its part may not have been carried — check where it is")
                else:
                    machine_now = "stopped, nothing left to run, vacuum off"
            else:
                held = self._held_part() or self._uncertain_part()
                held_status = ("uncertain" if held is not None and not held.certain
                               else "held" if held is not None else "")
                machine_now = ("unknown: the link is gone — the controller may still run the lines it had "
                               "(each safe to run: pnpcam never leaves an unsafe line in flight)")
        except _Stop as s2:
            notes.append(f"then: {s2.detail}")
            held = self._held_part() or self._uncertain_part()
            if s2.reason == "interrupt":
                machine_now = "feed hold (second Ctrl-C): motion stopped where it was"
                held_status = "held" if held is not None else ""
            else:
                held_status = "uncertain" if held is not None else ""
                machine_now = "unknown after a second fault"
        if self.state is not State.FAILED:
            self._to(State.FAILED)
        idx = min(max(s.idx, 0), len(out.text) - 1) if out.text else 0
        line = out.file_line[idx] if out.text else 0
        move = out.move[idx] if out.text else 0
        kept = any(s.detail.startswith(f"controller raised {p}") for p in self.link.position_kept)
        position_lost = machine_reset and not (s.reason == "alarm" and kept)
        detail = s.detail + ("; " + "; ".join(notes) if notes else "")
        try:
            self._journal_now(state="stopped", held_part=held if held_status not in ("placed", "returned") else None,
                              vacuum="off" if machine_reset or held is None or held_status in ("placed", "returned")
                              else ("on" if held_status == "held" else "unknown"),
                              position_lost=position_lost or self.job.journal.position_lost,
                              ended=Ended(s.reason, line, move, detail))
        except StreamError as exc:
            notes.append(str(exc))
        raise StreamStopped(
            s.reason, detail, line, move, self._moves_done(), self.job.journal.n_moves,
            None if held is None else (held.move, held.pick, held.place), held_status, machine_now,
            position_lost, resumable=s.reason != "refused")

    def _answer(self, what: str, poll: bool = False) -> Answer:
        """The next answer (GRBL ``?`` sent every ``status_s`` when ``poll``); _Stop after
        ``timeout_s`` without any."""
        last = self.clock.monotonic()
        while True:
            if poll and self.clock.monotonic() - self._last_q >= self.cfg.status_s:
                self._rt(self.link.status)
                self._last_q = self.clock.monotonic()
            text = self._read()
            if text:
                return classify(text, self.link)
            if self.clock.monotonic() - last > self.cfg.timeout_s:
                raise _Stop("timeout", self._concern(), f"the controller stopped answering {what}")

    def _uncertain_part(self) -> HeldPart | None:
        """The part whose vacuum line was sent but not proven executed, if any."""
        f = self.job.facts
        for i in range(self.exec_idx + 1, self.sent):
            # a switch to the state already reached (a guard line after its vacuum line) changes nothing
            if f.kind[i] in (VAC_ON, VAC_OFF) and i > 0 and f.held[i - 1] == (f.kind[i] == VAC_ON):
                continue
            if f.kind[i] in (VAC_ON, VAC_OFF):
                return self._part_of(self.job.out.move[i], certain=False)
        return None

    def _alive(self) -> bool:
        """Whether the controller still answers (a status query, or any line within 2 s)."""
        if self.link.status:
            self._rt(self.link.status)
        t = self.clock.monotonic()
        while self.clock.monotonic() - t < 2.0:
            text = self._read()
            if text:
                a = classify(text, self.link)
                if a.kind is Kind.STATUS:
                    self._on_status(a.text)
                return True
        return False

    def _drain_grbl(self) -> None:
        """Poll ``?`` until the controller is Idle with nothing outstanding (GRBL)."""
        while True:
            if self.interrupts() >= (1 if self.state is State.STREAMING else 2):
                self._rt(self.link.feed_hold)
                raise _Stop("interrupt", self._concern(), "interrupted again (Ctrl-C): feed hold, stopped")
            a = self._answer("while draining", poll=True)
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
                raise _Stop("alarm" if a.kind is Kind.ALARM else "reset", self._concern(),
                            f"controller reported {self._why(a.text)} while draining")
            else:
                self.log(a.text)

    def _drain_sync(self) -> None:
        """Send the firmware's sync line (M400) and wait for its ok (Marlin, Klipper)."""
        sync = self._sync_line()
        if sync is None:
            return  # nothing proves execution on this link: the lines acknowledged stand
        self._send(sync)
        waiting = len(self.pending) + 1
        while waiting:
            if self.interrupts() >= 2:
                raise _Stop("interrupt", self._concern(), "interrupted again (Ctrl-C): stopped")
            a = self._answer("while draining")
            if a.kind is Kind.OK and self._skip_oks:
                self._skip_oks -= 1
            elif a.kind is Kind.OK:
                waiting -= 1
                if self.pending:
                    self._ack()
            elif a.kind is Kind.ERROR and self.pending:
                self.rejected.add(self.pending.popleft()[0])
            elif a.kind in (Kind.RESET, Kind.HALT):
                raise _Stop("reset" if a.kind is Kind.RESET else "halt", self._concern(),
                            f"controller reported {a.text!r} while draining")
            else:
                self.log(a.text)
        self._mark_executed(self.acked - 1)

    def _set_down(self, held: HeldPart, notes: list[str]) -> tuple[HeldPart, str, str]:
        """Send verified lines that set ``held`` down; (part, status, machine now)."""
        tip = self._tip()
        if self.job.recover is None or tip is None:
            notes.append("the held part cannot be set down automatically (no plan to prove it safe)")
            return held, "held", "stopped with the part in the gripper, vacuum on"
        executed = tuple(self.job.out.text[i] for i in range(self.exec_idx + 1)
                         if i not in self.rejected)
        rec = self.job.recover(executed, (tip[0], tip[1]), held)
        if rec is None:
            notes.append("no proven-safe way to set the held part down was found")
            return held, "held", "stopped with the part in the gripper, vacuum on"
        lines, where = rec
        self._to(State.RECOVERING)
        self.log(f"setting the held part down at its {'place' if where == 'placed' else 'pick'} cell "
                 f"({len(lines)} verified lines)")
        for line in lines:
            self._send(line)
            self._await_ok(line)
        self._to(State.DRAINING)
        if self.link.status:
            self._wait_idle()
        else:
            self._drain_sync_plain()
        moves_before = self.job.moves_before
        if where == "placed":
            self.job.moves_before = moves_before + 1  # this move's part is where the plan wants it
        self.job.facts = _with_released(self.job.facts, self.exec_idx)
        if not held.certain:
            notes.append(f"the settle dwell after the vacuum switch was rejected, so the head moved on at once: the "
                         f"part of move {held.move} may not have been gripped; the gripper was set down at its "
                         f"{'place' if where == 'placed' else 'pick'} cell and released — check where the part is")
            return held, "uncertain", (f"stopped, gripper set down at the {'place' if where == 'placed' else 'pick'} "
                                       "cell, vacuum off")
        return held, where, (f"stopped, the part of move {held.move} set down at its "
                             f"{'place' if where == 'placed' else 'pick'} cell {list(held.place if where == 'placed' else held.pick)}, vacuum off")

    def _await_ok(self, line: str) -> None:
        while True:
            if self.interrupts() >= 2:
                self._rt(self.link.feed_hold)
                raise _Stop("interrupt", self._concern(), "interrupted again (Ctrl-C): feed hold while setting "
                            "the part down")
            a = self._answer(f"to {line!r}")
            if a.kind is Kind.OK:
                return
            if a.kind in (Kind.ERROR, Kind.ALARM, Kind.RESET, Kind.HALT, Kind.GARBLED):
                raise _Stop("error", self._concern(), f"controller answered {self._why(a.text)} to recovery "
                            f"line {line!r}")
            if a.kind is Kind.STATUS:
                self._on_status(a.text)

    def _wait_idle(self) -> None:
        while True:
            a = self._answer("while setting the part down", poll=True)
            if a.kind is Kind.STATUS:
                self.status = parse_status(a.text) or self.status
                if self.status is not None and self.status.state == "Idle":
                    return
            elif a.kind in (Kind.ALARM, Kind.RESET):
                raise _Stop("reset", self._concern(), f"controller reported {a.text!r} while setting the part down")

    def _sync_line(self) -> str | None:
        """The line that waits for all motion (M400) on this link, if it has one."""
        return next((w for w in self.link.sync if w == "M400"), None)

    def _drain_sync_plain(self) -> None:
        sync = self._sync_line()
        if sync is not None:
            self._send(sync)
            self._await_ok(sync)

    # -- handshake helpers -------------------------------------------------------------
    def _query_status(self) -> Status | None:
        """One status report (GRBL ``?``), or None if none comes within 2 s."""
        self._rt(self.link.status)
        t = self.clock.monotonic()
        while self.clock.monotonic() - t < 2.0:
            text = self._read()
            if not text:
                continue
            a = classify(text, self.link)
            if a.kind is Kind.STATUS:
                return parse_status(a.text)
            if a.kind is Kind.RESET:
                self.reset_seen = True
            self.log(text)
        return None

    def _hello(self, line: str, retry_s: float = 1.0, quiet_s: float = 1.0) -> None:
        """Send ``line`` (Marlin ``M110 N0``; GRBL: an empty line) until the controller answers
        ``ok``, then read off the answers to the extra copies (see the streaming docs)."""
        sent = oks = 0
        t0 = last_send = self.clock.monotonic()
        last_heard = t0
        reset_sent = False
        while True:
            now = self.clock.monotonic()
            if oks == 0 and not reset_sent and self.link.soft_reset and now - t0 > min(2.5, self.cfg.timeout_s / 2):
                # GRBL after a critical alarm (hard or soft limit) answers nothing but realtime
                # bytes until it is reset ("[MSG:Reset to continue]"): nothing runs, nothing is
                # held at a handshake, so reset it once
                self.log("no answer: soft reset (GRBL waits for one after a critical alarm)")
                self._rt(self.link.soft_reset)
                reset_sent = True
            if oks == 0:
                if now - t0 > self.cfg.timeout_s:
                    raise _Stop("timeout", 0, f"no answer to {line or 'an empty line'} for {self.cfg.timeout_s:g} s "
                                "(wrong port or baud, or the board did not start)")
                if sent == 0 or now - last_send >= retry_s:
                    self._send(line)
                    sent += 1
                    last_send = now
            elif oks >= sent or now - last_heard >= quiet_s:
                return
            text = self._read()
            if not text:
                continue
            a = classify(text, self.link)
            if a.kind is Kind.OK:
                oks += 1
                last_heard = self.clock.monotonic()
            else:
                if a.kind is Kind.RESET:
                    self.reset_seen = True
                self.log(text)  # start-up chatter: "start", "echo:…", the "Grbl 1.1h" banner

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
        if True:
            self._toggle_check("[MSG:Enabled]")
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

    def _check_lines(self, out: Outgoing) -> int:
        cap = self.cfg.rx_buffer_bytes - 1
        pending: deque[tuple[int, int]] = deque()
        used = i = acked = 0
        n = len(out.text)
        while acked < n:
            while i < n:
                size = len(out.text[i]) + 1
                if used + size > cap:
                    break
                self._send(out.text[i])
                pending.append((i, size))
                used += size
                i += 1
            text = self._read_or_timeout()
            a = classify(text, self.link)
            if a.kind in (Kind.OK, Kind.ERROR) and pending:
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

    def _read_or_timeout(self) -> str:
        t = self.clock.monotonic()
        while True:
            text = self._read()
            if text:
                return text
            if self.clock.monotonic() - t > self.cfg.timeout_s:
                raise _Stop("timeout", 0, f"no answer from the controller for {self.cfg.timeout_s:g} s")

    def _leave_check(self) -> None:
        self._toggle_check("[MSG:Disabled]", skip=self._in_flight)
        while classify(self._read_or_timeout(), self.link).kind is not Kind.RESET:
            pass  # leaving $C soft-resets: wait for the banner

    def _toggle_check(self, expect: str, skip: int = 0) -> None:
        self._send("$C")
        seen = False
        while True:
            text = self._read_or_timeout()
            a = classify(text, self.link)
            if skip and a.kind in (Kind.OK, Kind.ERROR):
                skip -= 1
            elif text == expect:
                seen = True
            elif a.kind is Kind.OK and seen:
                return
            elif a.kind in (Kind.ERROR, Kind.ALARM, Kind.OK):
                raise StreamError(f"the controller refused $C ({self._why(text)}): check mode needs it idle — "
                                  "clear an alarm with $X or home it first")
            else:
                self.log(text)


def _with_released(f: Facts, idx: int) -> Facts:
    """``f`` with no part held from line ``idx`` on (a recovery set it down)."""
    held = tuple(h if i < idx else False for i, h in enumerate(f.held))
    return Facts(f.kind, f.proves, f.pos_mm, held, f.barrier, f.fence)
