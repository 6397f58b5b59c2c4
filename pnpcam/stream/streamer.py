"""The serial streamer: flow control by the controller's own protocol.

* **char-count** (GRBL, per the GRBL wiki "Interface" page): keep the bytes of sent but not
  yet acknowledged lines within the controller's receive buffer (``serial.rx_buffer_bytes``,
  127 usable of GRBL's 128); each ``ok`` or ``error:N`` acknowledges the oldest line.
  ``error:N`` stops the job with a feed hold (``!``); ``ALARM:N`` stops it; a ``Grbl …`` banner
  mid-job means the controller reset.
* **ok-per-line** (Marlin, Klipper): at most ``serial.max_in_flight`` lines unacknowledged.
  With ``serial.checksums`` every line is sent as ``N<n> <code>*<xor>`` after ``M110 N0``
  and a ``Resend: N`` (Marlin's answer to a garbled line) rewinds to line N;
  ``echo:busy: processing`` keeps the link alive; ``Error:`` without a resend, or Klipper's
  ``!!``, stops the job.

**Check mode** (GRBL only, :meth:`Streamer.check`): ``$C`` switches GRBL's parser to "check
G-code" mode — every line is parsed and executed as usual but no axis moves, dwells are
skipped, spindle and coolant stay off (GRBL wiki, "Commands": ``$C``); the program is streamed
with character counting, then a second ``$C`` leaves the mode, which soft-resets the
controller (``[MSG:Disabled]``, ``ok``, then the ``Grbl …`` banner; grbl/system.c).  Any
``error:N`` is the firmware's own verdict on that line.

**Handshake**: before the program, a line the controller must answer with ``ok`` (GRBL: an
empty line; Marlin: ``M110 N0``) is repeated every second until it does — boards that reset
when the port opens drop what arrives during boot — and extra answers are read off.

A job that stops reports the last move whose lines were all acknowledged, so it can be resumed
with ``--from-move`` at the next move boundary (a safe point).  The port is any object with
``write(bytes)``, ``readline() -> bytes`` (with a timeout) and ``reset_input_buffer()``: a
``serial.Serial`` in the CLI, a pseudo-terminal in the tests.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from pnpcam.errors import StreamError
from pnpcam.stream.prepare import Outgoing, numbered


class Port(Protocol):
    def write(self, data: bytes) -> int | None: ...

    def readline(self) -> bytes: ...

    def reset_input_buffer(self) -> None: ...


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
        messages: documented meanings of controller answers (the dialect's ``[messages]``),
            added to the report when the job stops on one of them.
    """

    protocol: str
    rx_buffer_bytes: int = 128
    max_in_flight: int = 1
    checksums: bool = False
    timeout_s: float = 60.0
    startup_wait_s: float = 2.0
    messages: tuple[tuple[str, str], ...] = ()
    stream_alone: tuple[str, ...] = ()  # char-count: first words of lines sent alone (EEPROM writes)


@dataclass(frozen=True)
class StreamResult:
    """What was streamed: lines acknowledged, moves completed, wall time."""

    lines_acked: int
    moves_done: int
    elapsed_s: float


Log = Callable[[str], None]


def _nolog(_: str) -> None:
    return None


class Streamer:
    """Streams :class:`Outgoing` lines to a :class:`Port` (see module doc)."""

    def __init__(self, port: Port, cfg: StreamConfig, log: Log = _nolog, progress: Log = _nolog,
                 progress_s: float = 30.0) -> None:
        if cfg.protocol not in ("char-count", "ok-per-line"):
            raise StreamError(f"unknown serial protocol {cfg.protocol!r}")
        self.port = port
        self.cfg = cfg
        self.log = log
        self.progress = progress  # "move K of M acknowledged …", at most every progress_s
        self.progress_s = progress_s
        self._last_report = 0.0
        self._last_move = 0
        self._t0 = time.monotonic()
        self._in_flight = 0  # lines sent but unanswered when char-count streaming stopped
        self._checking = False  # in GRBL check mode ($C): nothing moves, no feed hold needed

    # -- helpers ----------------------------------------------------------------------
    def _send(self, line: str) -> None:
        self.port.write((line + "\n").encode("ascii"))

    def _read(self) -> str:
        raw = self.port.readline()
        return raw.decode("ascii", "replace").strip()

    def _report(self, out: Outgoing, acked: int) -> None:
        """A progress line when a move completed and ``progress_s`` passed since the last one."""
        now = time.monotonic()
        if now - self._last_report < self.progress_s:
            return
        done = self._moves_done(out, acked)
        if done == self._last_move or out.n_moves == 0:
            return
        self._last_report, self._last_move = now, done
        self.progress(f"{done} of {out.n_moves} moves acknowledged ({100 * done / out.n_moves:.0f} %), "
                      f"{acked} of {len(out.text)} lines, {now - self._t0:.0f} s")

    def _moves_done(self, out: Outgoing, acked: int) -> int:
        """Moves whose every line is acknowledged (acked = count of leading lines)."""
        if acked >= len(out.text):
            return out.n_moves
        m = out.move[acked]  # the move of the first unacknowledged line
        return max(0, m - 1)

    def _alone(self, line: str) -> bool:
        """Whether ``line`` must be streamed alone (its first word is in ``stream_alone``)."""
        word = line.split(" ", 1)[0].upper()
        return any(word == w or (w == "$" and word.startswith("$")) for w in self.cfg.stream_alone)

    def _why(self, answer: str) -> str:
        """``answer`` with its documented meaning, if the dialect has one."""
        meaning = dict(self.cfg.messages).get(answer.strip(), "")
        return f"{answer} ({meaning})" if meaning else answer

    def _fail(self, out: Outgoing, idx: int, acked: int, why: str) -> StreamError:
        line = out.file_line[idx] if idx < len(out.file_line) else out.file_line[-1]
        move = out.move[idx] if idx < len(out.move) else out.n_moves
        done = self._moves_done(out, acked)
        return StreamError(
            f"line {line} (move {move}): {why}; {done} of {out.n_moves} moves completed — after fixing the "
            f"cause, resume with --from-move {done + 1}"
        )

    def wake(self) -> None:
        """Let the controller start, drop its start-up chatter (and, for GRBL, handshake)."""
        if self.cfg.startup_wait_s > 0:
            time.sleep(self.cfg.startup_wait_s)
        self.port.reset_input_buffer()

    # -- protocols --------------------------------------------------------------------
    def stream(self, out: Outgoing) -> StreamResult:
        t0 = self._t0 = time.monotonic()
        self.wake()
        if self.cfg.protocol == "char-count":
            self._hello(out, "")  # GRBL answers an empty line with ok ("for syncing", protocol.c)
            acked = self._char_count(out)
        else:
            acked = self._ok_per_line(out)
        return StreamResult(acked, self._moves_done(out, acked), time.monotonic() - t0)

    def check(self, out: Outgoing) -> StreamResult:
        """Run ``out`` through GRBL's check mode (``$C``): no motion; every line parsed by the
        firmware.  StreamError at the first line it rejects; the mode is left either way."""
        if self.cfg.protocol != "char-count":
            raise StreamError("check mode is GRBL's $C; this machine's protocol "
                              f"({self.cfg.protocol}) has none — use pnpcam verify")
        t0 = time.monotonic()
        # "$" system commands (homing "$H") are not G-code, and GRBL refuses them in check mode
        keep = [n for n, t in enumerate(out.text) if not t.startswith("$")]
        for n in sorted(set(range(len(out.text))) - set(keep)):
            self.log(f"check mode skips line {out.file_line[n]} ({out.text[n]}): a system command, not G-code")
        out = Outgoing(tuple(out.text[n] for n in keep), tuple(out.file_line[n] for n in keep),
                       tuple(out.move[n] for n in keep), out.n_moves)
        self.wake()
        self._hello(out, "")
        self._toggle_check(out, "[MSG:Enabled]")
        self._in_flight = 0
        self._checking = True
        try:
            acked = self._char_count(out)
        except StreamError as exc:
            self._checking = False
            try:
                self._leave_check(out)
            except StreamError as exc2:
                raise StreamError(f"{exc}; leaving check mode failed too ({exc2}): reset the controller") from exc
            raise
        self._checking = False
        self._leave_check(out)
        return StreamResult(acked, self._moves_done(out, acked), time.monotonic() - t0)

    def _leave_check(self, out: Outgoing) -> None:
        # lines still in GRBL's buffer after a rejected one are answered before the $C
        self._toggle_check(out, "[MSG:Disabled]", skip=self._in_flight)
        self._await(out, lambda r: r.startswith("Grbl "))  # leaving $C soft-resets

    def _toggle_check(self, out: Outgoing, expect: str, skip: int = 0) -> None:
        self._send("$C")
        seen = False
        while True:
            resp = self._next(out, 0)
            if skip and (resp == "ok" or resp.startswith("error:")):
                skip -= 1
            elif resp == expect:
                seen = True
            elif resp == "ok" and seen:
                return
            elif resp.startswith(("error:", "ALARM:")) or resp == "ok":
                raise StreamError(f"the controller refused $C ({self._why(resp)}): check mode needs it idle — "
                                  "clear an alarm with $X or home it first")
            else:
                self.log(resp)

    def _await(self, out: Outgoing, done: Callable[[str], bool]) -> None:
        while not done(self._next(out, 0)):
            pass

    def _char_count(self, out: Outgoing) -> int:
        cap = self.cfg.rx_buffer_bytes - 1
        pending: deque[tuple[int, int]] = deque()  # (index, bytes)
        used = 0
        i = acked = 0
        n = len(out.text)
        alone = self._alone
        holding = False  # a line that must be alone is outstanding: send nothing more
        while acked < n:
            while i < n and not holding:
                size = len(out.text[i]) + 1
                if size > cap:
                    raise self._fail(out, i, acked, f"line of {size} bytes exceeds the {cap}-byte receive buffer")
                if used + size > cap:
                    break
                if alone(out.text[i]):
                    if pending:
                        break  # let every earlier line be answered first
                    holding = True
                self._send(out.text[i])
                pending.append((i, size))
                used += size
                i += 1
            resp = self._next(out, acked)
            if resp == "ok" or resp.startswith("error:"):
                if not pending:
                    self.log(f"unexpected {resp!r} with nothing outstanding")
                    continue
                idx, size = pending.popleft()
                used -= size
                holding = holding and bool(pending)
                self._in_flight = len(pending)
                if resp != "ok":
                    if not self._checking:
                        self.port.write(b"!")  # feed hold: stop what is already buffered
                    raise self._fail(out, idx, acked, f"controller answered {self._why(resp)} to {out.text[idx]!r}")
                acked += 1
                self._report(out, acked)
            elif resp.startswith("ALARM:"):
                raise self._fail(out, acked, acked, f"controller raised {self._why(resp)}")
            elif resp.startswith("Grbl "):
                raise self._fail(out, acked, acked, f"controller reset during the job ({resp!r})")
            else:
                self.log(resp)  # status reports <…>, [MSG:…], feedback
        return acked

    def _ok_per_line(self, out: Outgoing) -> int:
        cks = self.cfg.checksums
        if cks:
            self._hello(out, "M110 N0")
        pending: deque[int] = deque()
        i = acked = 0
        n = len(out.text)
        skip_oks = 0
        resend_at: int | None = None
        while acked < n:
            while i < n and len(pending) < self.cfg.max_in_flight:
                self._send(numbered(i + 1, out.text[i]) if cks else out.text[i])
                pending.append(i)
                i += 1
            resp = self._next(out, acked)
            low = resp.lower()
            if low.startswith("ok"):
                if skip_oks:
                    skip_oks -= 1
                    continue
                if pending:
                    pending.popleft()
                    acked += 1
                    self._report(out, acked)
            elif low.startswith(("resend:", "rs ")) and cks:
                num = int("".join(ch for ch in resp.split(":", 1)[-1] if ch.isdigit()) or 0)
                if resend_at == num and skip_oks:
                    continue  # repeated for each rejected in-flight line: already rewound
                if not (1 <= num <= acked + len(pending) + 1):
                    raise self._fail(out, acked, acked, f"controller asked to resend unknown line {num}")
                self.log(f"resend from line {num}")
                skip_oks += len(pending)  # each rejected in-flight line is still answered "ok"
                pending.clear()
                acked = num - 1
                i = acked
                resend_at = num
            elif low.startswith("error:"):
                if "line" in low or "checksum" in low:
                    continue  # Marlin follows with "Resend: N"
                raise self._fail(out, pending[0] if pending else acked, acked, f"controller reported {resp}")
            elif resp.startswith("!!"):
                raise self._fail(out, pending[0] if pending else acked, acked, f"controller reported {resp}")
            elif low.startswith("echo:unknown command"):
                # Marlin skips a command it was built without and still answers "ok"
                # (gcode.cpp, STR_UNKNOWN_COMMAND): a skipped vacuum code would drop or keep a part
                raise self._fail(out, pending[0] if pending else acked, acked,
                                 f"controller skipped a command it does not know ({resp}); enable it in the "
                                 f"firmware or pick the machine profile's other vacuum method")
            else:
                self.log(resp)  # echo:busy: processing, // info, temperatures
        return acked

    def _next(self, out: Outgoing, acked: int) -> str:
        """The next non-empty response; StreamError after ``timeout_s`` of silence."""
        t = time.monotonic()
        while True:
            resp = self._read()
            if resp:
                return resp
            if time.monotonic() - t > self.cfg.timeout_s:
                raise self._fail(out, acked, acked, f"no answer from the controller for {self.cfg.timeout_s:g} s")

    def _hello(self, out: Outgoing, line: str, retry_s: float = 1.0, quiet_s: float = 1.0) -> None:
        """Send ``line`` (Marlin ``M110 N0``: reset the line numbers; GRBL: an empty line)
        until the controller answers ``ok``.

        A board that resets when the port opens (an Arduino-class board) drops what arrives
        while its bootloader runs, so ``line`` is repeated every ``retry_s`` until the first
        ``ok``.  Every copy that was heard is answered, so after the first ``ok`` the extra
        ones are read off (until as many ``ok`` as copies, or ``quiet_s`` of silence) before
        streaming: none of them may count as the acknowledgement of a program line.
        """
        sent = oks = 0
        t0 = last_send = time.monotonic()
        last_heard = t0
        while True:
            now = time.monotonic()
            if oks == 0:
                if now - t0 > self.cfg.timeout_s:
                    raise self._fail(out, 0, 0, f"no answer to {line or 'an empty line'} for {self.cfg.timeout_s:g} s "
                                                "(wrong port or baud, or the board did not start)")
                if sent == 0 or now - last_send >= retry_s:
                    self._send(line)
                    sent += 1
                    last_send = now
            elif oks >= sent or now - last_heard >= quiet_s:
                return
            resp = self._read()
            if resp.lower().startswith("ok"):
                oks += 1
                last_heard = time.monotonic()
            elif resp:
                self.log(resp)  # start-up chatter: "start", "echo:…", the "Grbl 1.1h" banner
