"""The serial streamer: the firmware's own flow control, execution tracking, safe stops.

Flow control (the send *window*):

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

**Every stop ends the same way** (:func:`pnpcam.stream.stop.stop`): stop sending; where the link still
works, feed hold (GRBL ``!``); drain (cycle start, wait until every accepted line ran — nothing
is left in the planner for a later cycle start); if a part is held, set it down with lines
pnpcam generates and proves safe (:mod:`pnpcam.stream.recovery`); journal; raise
:class:`~pnpcam.errors.StreamStopped` with the data the CLI reports.  A second Ctrl-C during
this holds the machine at once; on GRBL, once the hold has come to rest, a soft reset empties the
controller with the position kept (:func:`pnpcam.stream.grbl.hold_and_empty`).

The pieces: :mod:`pnpcam.stream.reader` (the one read loop), :mod:`pnpcam.stream.tracker`
(executed line -> move, held part, tip), :mod:`pnpcam.stream.session` (port, state, journal),
one module per firmware (:mod:`~pnpcam.stream.grbl`, :mod:`~pnpcam.stream.marlin`,
:mod:`~pnpcam.stream.klipper`), :mod:`pnpcam.stream.stop`.

The port is any object with ``write(bytes)``, ``readline() -> bytes`` (with a timeout) and
``reset_input_buffer()``: a ``serial.Serial`` in the CLI, a pseudo-terminal in the tests.  A
port that says what it holds (pyserial's ``in_waiting`` and ``read``) is read whole and split
(:class:`~pnpcam.stream.reader.Reader`); the plain lines that fit GRBL's byte window go in one
``write``, once the answers already read are taken.  The
clock is injected.  Port failures (``OSError`` and pyserial's ``SerialException``, an
``OSError`` subclass… or not: anything the port raises that is an ``OSError`` or has "Serial"
in its class name) are the ``port-lost`` stop.
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Callable

from pnpcam.errors import StopReason, StreamError
from pnpcam.program_text import numbered
from pnpcam.stream import grbl, grip, klipper, marlin, stop
from pnpcam.stream.answers import Answer, Kind
from pnpcam.stream.facts import HOME, MOTION, VAC_OFF, VAC_ON
from pnpcam.stream.prepare import Outgoing
from pnpcam.stream.reader import Clock, LineNoise, Port, PortLost, port_error
from pnpcam.stream.run import (
    Log,
    ProgressFn,
    StreamConfig,
    StreamJob,
    StreamResult,
    _nolog,
    _noprogress,
)
from pnpcam.stream.session import Controller, Session, Stop, SystemClock, window_for
from pnpcam.stream.state import State
from pnpcam.stream.tracker import Tracker
from pnpcam.stream.window import CharCount

__all__ = ["Clock", "Port", "StreamConfig", "StreamJob", "StreamResult", "Streamer", "SystemClock"]

_LAST_LINE = re.compile(r"Last Line:\s*(\d+)")


def controller_for(cfg: StreamConfig) -> Controller:
    """The firmware module for ``cfg``: character counting is GRBL's, numbered lines Marlin's,
    plain ok-per-line Klipper's."""
    if cfg.protocol == "char-count":
        return grbl.CONTROLLER
    return marlin.CONTROLLER if cfg.checksums else klipper.CONTROLLER


class Streamer(Session):
    """Streams a :class:`StreamJob` to a :class:`Port` (see module doc)."""

    def __init__(self, port: Port, cfg: StreamConfig, log: Log = _nolog, progress: ProgressFn = _noprogress,
                 clock: Clock | None = None, interrupts: Callable[[], int] = lambda: 0,
                 interrupted_by: Callable[[], str] = lambda: "Ctrl-C") -> None:
        super().__init__(port, cfg, log, progress, clock, interrupts, interrupted_by)
        self.ctrl = controller_for(cfg)

    def stream(self, job: StreamJob) -> StreamResult:
        """Stream ``job``; StreamStopped (after the safe-stop procedure) if it cannot finish."""
        self.job = job
        out, f = job.out, job.facts
        n = len(out.text)
        self.trk = Tracker(out, f, job.cells, job.moves_before)
        self.win = window_for(self.cfg)
        self.sent = self.acked = 0
        self._skip_oks = 0
        self._strays = 0
        self._expect_resend = None
        self._planner_max = 0
        self._rx_max = 0
        self.doubtful: set[int] = set()  # lines whose answer arrived unreadable
        self._last_journal = self.clock.monotonic()
        self.retries, self._sensed, self._carrying, self._extra = 0, -1, None, []
        sense_at = job.sense.points() if job.sense is not None else frozenset()
        if job.sense is not None and job.sense.how == "status" and self.link.status:
            self.cfg = dataclasses.replace(self.cfg, status_s=min(self.cfg.status_s, job.sense.poll_s))
        words = {w.upper() for w in self.cfg.stream_alone}
        self._alone_at = frozenset(i for i, t in enumerate(out.text)
                                   if ("$" in words and t[:1] == "$") or t.split(" ", 1)[0].upper() in words)
        # per line, whether _fill must look closer (barrier, alone, fence), and its bytes on the wire
        self._special = [b or fe or i in self._alone_at or i in sense_at
                         for i, (b, fe) in enumerate(zip(f.barrier, f.fence, strict=True))]
        # per line, whether the line after it must wait for its answer whatever it is (it was
        # sent alone: _held_back's one rule about the line before)
        self._alone_before = [i in self._alone_at for i in range(n)]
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
        except Stop as s:
            raise stop.stop(self, self.ctrl, s).error() from None
        mean = self._fill_sum / self._fill_n if self._fill_n else 0.0
        span = self._area_t - self._area_t0 if self._area_t0 is not None else 0.0
        return StreamResult(self.acked, self._moves_done(), self.clock.monotonic() - t0, mean,
                            self._area / span if span > 0 else 0.0, span, self.retries)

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
                grbl.check_pass(self, out)
            except StreamError as exc:
                raise Stop(StopReason.REFUSED, 0, f"pre-flight in check mode: {exc}") from exc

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
            grbl.read_homing(self, answers["$$"])
        fatal = []
        try:
            findings = self.job.judge(answers)
        except StreamError as exc:  # an answer that cannot be read is no ground to move
            raise Stop(StopReason.REFUSED, 0, f"pre-flight: {exc}") from exc
        for is_fatal, msg in findings:
            if is_fatal:
                fatal.append(msg)
            else:
                self.log(f"pre-flight: {msg}")
        if fatal:
            raise Stop(StopReason.REFUSED, 0, "pre-flight against the controller's settings: " + "; ".join(fatal))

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
        lost = ((self.reset_seen and (resuming or alarm)) or (alarm and (not self.job.may_unlock or zero))
                or (resuming and self.job.journal.position_lost))  # the last run lost it (a reset, a port loss)
        if lost and not alarm and self.reset_seen and self.link.status:
            # GRBL with homing enabled powers up locked (main.c HOMING_INIT_LOCK): a banner with
            # the controller idle is a soft reset while idle, which keeps sys_position (main.c
            # clears it at power-up only; mc_reset() raises ALARM:3 when it comes during motion)
            if self.homing_enabled is None:
                grbl.ask_homing(self)
            if self.homing_enabled:
                self.log("the controller was reset while idle: GRBL keeps its position")
                lost = False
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
            grbl.ask_homing(self)
        if home and self.homing_enabled:
            question = (f"{why} and its position is lost: home it now with {home}? The machine moves to its "
                        "limit switches: the gripper must be empty and the way clear")
            if self.job.confirm_home(question):
                self.log(f"{why}: homing ({home}) as the operator confirmed")
                self._home_now(list(self.cfg.home))
                return
            raise Stop(StopReason.REFUSED, 0, f"{why} and its position is lost: nothing was sent. Make sure the "
                        f"gripper is empty and the way to the limit switches is clear, then run again with --home "
                        f"(pnpcam homes with {home}); never unlock it with {self.link.unlock or 'an unlock'} — "
                        "it would run unhomed", position_lost=True)
        raise Stop(StopReason.REFUSED, 0, f"{why} and its position is lost, and it does not home"
                    f"{' (homing disabled: $22=0)' if self.homing_enabled is False else ''}: nothing was sent. Home "
                    "it by hand: move the head to the machine origin (as when the machine was set up), switch the "
                    "controller off and on there so that it takes that point as its zero, set the work offset as "
                    "for a new job, then start the remaining moves with --from-move", position_lost=True)

    def _home_now(self, lines: list[str]) -> None:
        for line in lines:
            self._send(line)
            self._await_ok(line)
        self.reset_seen = self.locked = False
        if self.job.journal.position_lost:
            self._journal(position_lost=False)  # homed: the position is known again
        if self.link.status:
            self.status = self._query_status()

    def _loop(self, n: int) -> None:
        """Send and answer until every line is acknowledged.  The common answer, a plain ``ok``
        to a line with nothing unusual pending, takes the short way (the window, the tracker);
        every other answer goes through :meth:`_handle`."""
        try:
            self._loop_on(n)
        except PortLost as exc:
            raise Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc.cause})") from exc
        except LineNoise as exc:
            raise Stop(StopReason.LINE_NOISE, self._concern(), f"line noise: {exc}") from exc
        except Exception as exc:
            if port_error(exc):
                raise Stop(StopReason.PORT_LOST, self._concern(), f"the serial port failed ({exc})") from exc
            raise

    def _loop_on(self, n: int) -> None:
        clock = time.monotonic if isinstance(self.clock, SystemClock) else self.clock.monotonic
        status_due = clock()
        poll = bool(self.link.status)
        timeout = self.cfg.timeout_s
        reader, win = self.reader, self.win
        read = reader.next
        buffered = reader.lines  # complete answer lines read from the port, not yet taken
        interrupts = self.interrupts
        f = self.job.facts
        proves = f.proves
        look = [p or k != MOTION for p, k in zip(proves, f.kind, strict=True)]  # an ok that may prove execution
        take_ok = reader.take_ok
        trk = self.trk
        n_moves = self.job.journal.n_moves
        pending = win.pending
        ok = Kind.OK
        done = -1
        while self.acked < n:
            if interrupts() > reader.seen_interrupts and self._pressed():
                raise Stop(StopReason.INTERRUPT, self._concern(), f"interrupted ({self.interrupted_by()})")
            now = clock()
            if not buffered:  # answers already read go first: the room they free goes in one write
                self._fill(n, now)  # plain lines the short way, the rest with every rule
            if poll and now >= status_due:
                self._rt(self.link.status)
                status_due = now + self.cfg.status_s
            deadline = self._last_heard + (timeout if self._expect_resend is None else min(2.0, timeout))
            a = read(status_due if poll and status_due < deadline else deadline)
            if a is None:
                if self.pending and clock() >= deadline:
                    if self._expect_resend is not None:
                        # Marlin names the line it refused and then asks for it ("Resend: N") at
                        # once; an Error about a line with no Resend is reported as itself
                        raise self._no_resend()
                    raise Stop(StopReason.TIMEOUT, self._concern(),
                                f"no answer from the controller for {timeout:g} s")
                continue
            if a.kind is ok and pending and not self._skip_oks and self._expect_resend is None:
                self._last_heard = now
                while True:  # the short way: Window.answered() and _ack(), for each ok already read
                    idx, size = pending.popleft()
                    win.used -= size
                    if idx >= self.acked:
                        self.acked = idx + 1
                    if look[idx] and (proves[idx] or trk.exec_idx == idx - 1):
                        self._mark_executed(idx)
                    if trk.exec_idx != done:  # moves change only with the executed line
                        done = trk.exec_idx
                        self.progress(self._moves_done(), n_moves, self.acked, n)
                    if not (pending and take_ok()):
                        break
            else:
                if self._progress(a):
                    self._last_heard = clock()
                self._handle(a)
                if trk.exec_idx != done:  # moves change only with the executed line
                    done = trk.exec_idx
                    self.progress(self._moves_done(), n_moves, self.acked, n)
        self.progress(self._moves_done(), n_moves, self.acked, n)

    def _fill(self, n: int, now: float) -> None:
        """Send what the window takes: runs of plain lines the short way (GRBL's byte window,
        one write a run), each line that needs a closer look (:attr:`_special`) with every rule."""
        win = self.win
        if not isinstance(win, CharCount):
            self._fill_slow(n)
            return
        if self._wire:
            while not self._fill_short(n, now) and self.sent < n:
                sent = self.sent
                self._fill_slow(n, short=True)
                if self.sent == sent:
                    break  # held back: a barrier, a fence, a line sent alone, a switch to read
        else:
            self._fill_slow(n)
        used = win.used  # the fill statistics (char-count)
        if self._area_t0 is None:
            self._area_t0 = now
        else:
            self._area += self._area_bytes * (now - self._area_t)
        self._area_t, self._area_bytes = now, used
        if used:
            self._fill_sum += used
            self._fill_n += 1

    def _fill_short(self, n: int, now: float) -> bool:
        """The short way (GRBL): the plain lines from :attr:`sent` on that fit the byte window,
        in one write; whether the window is full (the next line does not fit)."""
        win = self.win
        assert isinstance(win, CharCount)
        pending, special, alone, wire = win.pending, self._special, self._alone_before, self._wire
        cap, used = win.cap, win.used
        sent = first = self.sent
        full = False
        while sent < n:
            if special[sent] or (pending and alone[pending[-1][0]]):
                break
            size = len(wire[sent])
            if used + size > cap:
                full = True  # nothing for the slow way either
                break
            if not pending:
                self._last_heard = now  # silence counts from here
            pending.append((sent, size))
            used += size
            sent += 1
        if sent > first:  # the lines that fit, in one write
            try:
                self.port.write(wire[first] if sent == first + 1 else b"".join(wire[first:sent]))
            except Exception:
                for _ in range(sent - first):  # none of them counts as sent (as a failed write of the first)
                    pending.pop()
                raise
            win.used = used
            self.sent = sent
        return full

    def _fill_slow(self, n: int, short: bool = False) -> None:
        """Send what the window takes, line by line with every rule (barriers, lines sent
        alone, fences and their write-ahead journal, Marlin's line numbers); with ``short``,
        only up to the next line the short way takes (:meth:`_fill_short`)."""
        f = self.job.facts
        win = self.win
        pending, special, alone, wire = win.pending, self._special, self._alone_before, self._wire
        sense = self.job.sense
        while self.sent < n:
            i = self.sent
            if short and not special[i] and not (pending and alone[pending[-1][0]]):
                break  # a plain line: the short way's
            if sense is not None and self._sensed < i and (i in sense.grip or i in sense.carry):
                if pending:
                    break  # read the switch with nothing in flight
                grip.check(self, self.ctrl, i)
                self._sensed = i
            if pending and (special[i] or special[pending[-1][0]]) and self._held_back(i):
                break
            data = wire[i] if wire else (numbered(i + 1, self.job.out.text[i]) + "\n").encode("ascii")
            size = len(data)
            if not win.room(size):
                if not win.fits(size):
                    raise Stop(StopReason.REFUSED, i, f"a line of {size} bytes exceeds the "
                               f"{self.cfg.rx_buffer_bytes - 1}-byte receive buffer")
                break
            if f.fence[i]:
                self._journal_before_vacuum(i)
            if not pending:
                self._last_heard = self.clock.monotonic()  # silence counts from here
            self._write(data)
            win.sent(i, size)
            self.sent += 1

    def _held_back(self, i: int) -> bool:
        """Line ``i`` waits while lines are in flight: a barrier, a line sent alone or after one
        sent alone, or a fenced vacuum line while another vacuum line is unanswered."""
        f, alone = self.job.facts, self._alone_at
        return (f.barrier[i] or i in alone or self.pending[-1][0] in alone
                or (f.fence[i] and any(f.kind[j] in (VAC_ON, VAC_OFF) for j, _ in self.pending)))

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
            idx = self.win.answered() if self.pending else self._concern()
            self.rejected.add(idx)
            if self.link.error_ok:
                self._skip_oks += 1  # Klipper answers ok after the error line too
            raise Stop(StopReason.ERROR, idx, f"controller answered {self._why(a.text)} to {self.job.out.text[idx]!r}")
        elif k is Kind.RESEND:
            self._resend(a)
        elif k is Kind.ALARM:
            raise Stop(StopReason.ALARM, self._concern(), f"controller raised {self._why(a.text)}",
                        position_lost=a.text.strip() not in self.link.position_kept)
        elif k is Kind.RESET:
            raise Stop(StopReason.RESET, self._concern(), f"the controller reset during the job ({a.text!r})",
                        position_lost=True)
        elif k is Kind.HALT:
            raise Stop(StopReason.HALT, self._concern(), f"controller reported {a.text!r}", position_lost=True)
        elif k is Kind.UNKNOWN_COMMAND:
            raise Stop(StopReason.UNKNOWN_COMMAND, self._concern(),
                        f"controller skipped a command it does not know ({a.text}); enable it in the "
                        "firmware or pick the machine profile's other vacuum method")
        elif k is Kind.GARBLED:
            if self.pending:  # the answer to the oldest line, unreadable: taken as run, in doubt
                self.doubtful.add(self._ack())
            raise Stop(StopReason.GARBLED, self._concern(), f"unreadable answer from the controller ({a.text!r}): "
                        "noise on the line, or the wrong baud rate")
        elif k is Kind.STATUS:
            self._on_status(a.text)
            self._still_silent()
        else:
            self.log(a.text)
            self._still_silent()

    def _no_resend(self) -> Stop:
        """Marlin named a line it refused and asked for nothing: that line never runs."""
        assert self._expect_resend is not None
        idx, said = self._expect_resend
        self._expect_resend = None
        self.win.drop(idx)
        self.rejected.add(idx)
        return Stop(StopReason.ERROR, idx, f"controller reported {said!r} and did not ask to resend the line")

    def _resend(self, a: Answer) -> None:
        num = a.number
        self._expect_resend = None
        if not self.cfg.checksums:
            raise Stop(StopReason.RESEND_REFUSED, self._concern(),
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
            raise Stop(StopReason.RESEND_REFUSED, self._concern(),
                        f"controller asked to resend line {num} but line {self.acked} was the last acknowledged "
                        f"(a board that rebooted, or noise): refused, so nothing runs twice")
        self.log(f"resend from line {num}")
        self._strays = max(0, len(self.pending) - 1)
        self.win.rewind()
        self.sent = num - 1

    def _await_executed(self) -> None:
        """After the last ack: wait until the controller has run everything (journal done)."""
        if self.exec_idx >= len(self.job.out.text) - 1:
            return
        self.ctrl.drain(self)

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
            acked = grbl.check_pass(self, out)
        except Stop as s:
            raise StreamError(f"check mode: {s.detail}") from None
        return StreamResult(acked, out.n_moves if acked == len(out.text) else 0, self.clock.monotonic() - t0)
