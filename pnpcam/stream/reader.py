"""The one read loop of the streamer: answer lines against a deadline that no answer extends.

Every wait of :mod:`pnpcam.stream.streamer` (the stream, the drains, the handshake, the
pre-flight queries, check mode, the set-down) reads through :meth:`Reader.next`: it returns the
next classified answer, or None once ``deadline`` (the clock's monotonic seconds) has passed —
or the operator has pressed Ctrl-C since the caller last looked — with none.  A deadline is set
by the caller when its wait begins; answers that carry no progress (status reports, ``echo:``
chatter, garbage) never move it, so line noise cannot keep a wait alive for ever (issue 20).

A port that says what it holds (pyserial ``in_waiting``) is read whole, one ``read`` of what
it holds, and split into lines kept in :attr:`Reader.lines` (pyserial's ``readline`` costs a
``select`` and a ``read`` per byte); other ports are read with ``readline``.  Either way the
same lines come out, in order, a line's start included when the port's own timeout ends it.

A burst of unreadable answers is itself a fault: after ``noise_burst`` garbled lines with no
readable answer to a line in between (status reports do not count: GRBL's are short and get
through noise that garbles the rest) :class:`LineNoise` is raised.  Port failures (``OSError``
and pyserial's ``SerialException``, by class name) raise :class:`PortLost`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Protocol

from pnpcam.post.dialect import Link
from pnpcam.stream.answers import Answer, Kind, classify


class Port(Protocol):
    def write(self, data: bytes) -> int | None: ...

    def readline(self) -> bytes: ...

    def reset_input_buffer(self) -> None: ...


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def sleep(self, s: float) -> None: ...


class PortLost(Exception):
    """The port raised an error (the cable, the driver): ``cause`` is the port's exception."""

    def __init__(self, cause: BaseException) -> None:
        super().__init__(str(cause))
        self.cause = cause


class LineNoise(Exception):
    """``count`` unreadable answers in a row; ``last`` is the last of them, as received."""

    def __init__(self, count: int, last: str) -> None:
        super().__init__(f"{count} unreadable answers in a row, the last {last!r}")
        self.count, self.last = count, last


def port_error(exc: BaseException) -> bool:
    """Whether ``exc`` from a port means the port failed."""
    return isinstance(exc, OSError) or "Serial" in type(exc).__name__


#: garbled answers in a row that make a line-noise stop
NOISE_BURST = 8


class Reader:
    """Reads classified answers from ``port`` (see module doc).

    Args:
        port: the serial port (``readline`` returns within its own short timeout).
        link: the dialect's answer patterns.
        clock: monotonic time.
        interrupts: how many times the operator pressed Ctrl-C so far.
        noise_burst: garbled answers in a row that raise :class:`LineNoise`.
    """

    def __init__(self, port: Port, link: Link, clock: Clock, interrupts: Callable[[], int] = lambda: 0,
                 noise_burst: int = NOISE_BURST) -> None:
        self.port = port
        self.link = link
        self.clock = clock
        self.interrupts = interrupts
        self.noise_burst = noise_burst
        self.garbled = 0  # garbled answers since the last readable answer to a line
        self.seen_interrupts = 0  # Ctrl-C presses the caller has looked at
        self._ok = {t: Answer(Kind.OK, t) for t in link.ok}  # one answer object each, reused
        self._ok_raw = {t.encode("latin-1") + end: a for t, a in self._ok.items() for end in (b"", b"\r", b"\n", b"\r\n")}
        # pyserial's readline reads a byte at a time (a select and a read each); a port that can
        # say what it holds (``in_waiting``) is read whole and split here instead
        self._read: Callable[[int], bytes] | None = (
            getattr(port, "read", None) if hasattr(type(port), "in_waiting") else None)
        self.lines: deque[bytes] = deque()  # complete lines read and not yet returned
        self._rest = b""  # a line's start, its end not yet received

    def _raw(self) -> bytes:
        """One raw line from the port (no line end; b"" after the port's own timeout with
        nothing received, or for an empty line; a line's start, as pyserial's ``readline``
        returns it, when the port's timeout ends it)."""
        lines = self.lines
        if lines:
            return lines.popleft()
        read = self._read
        if read is None:
            return self.port.readline()
        port = self.port
        while True:
            chunk = read(port.in_waiting or 1)  # type: ignore[attr-defined]
            if not chunk:  # the port's timeout
                rest, self._rest = self._rest, b""
                return rest
            if b"\n" not in chunk:
                self._rest += chunk
                continue
            got = (self._rest + chunk).split(b"\n")
            self._rest = got.pop()
            if len(got) > 1:
                lines.extend(got[1:])
            return got[0]

    def waiting(self) -> int | None:
        """Bytes received and not yet returned (pyserial ``in_waiting`` plus what this reader
        holds), None where the port cannot say (then a read tells, within its own timeout)."""
        held = sum(len(x) + 1 for x in self.lines) + len(self._rest)
        try:
            n = getattr(self.port, "in_waiting", None)
        except Exception as exc:  # a failed port: the read that follows raises PortLost
            if port_error(exc):
                return held or None
            raise
        return held + n if isinstance(n, int) else (held or None)

    def line(self) -> str:
        """One raw line (stripped; "" after the port's own timeout). PortLost on a port failure."""
        try:
            raw = self._raw()
        except Exception as exc:
            if port_error(exc):
                raise PortLost(exc) from exc
            raise
        return raw.decode("latin-1").strip()

    def next(self, deadline: float) -> Answer | None:
        """The next answer; None when ``deadline`` passed first, or the operator pressed Ctrl-C
        since :attr:`seen_interrupts`.  LineNoise after a burst of garbled answers."""
        lines = self.lines
        if lines:  # nearly every answer: a line already read, as the firmware spells its ok
            ok = self._ok_raw.get(lines[0])
            if ok is not None:
                lines.popleft()
                self.garbled = 0
                return ok
        while True:
            try:
                raw = self._raw()
            except Exception as exc:
                if port_error(exc):
                    raise PortLost(exc) from exc
                raise
            ok = self._ok_raw.get(raw)
            if ok is not None:
                self.garbled = 0
                return ok
            text = raw.decode("latin-1").strip()
            if text:
                ok = self._ok.get(text)
                if ok is not None:  # nearly every answer: no classification needed
                    self.garbled = 0
                    return ok
                a = classify(text, self.link)
                if a.kind is Kind.GARBLED:
                    self.garbled += 1
                    if self.garbled >= self.noise_burst:
                        n, self.garbled = self.garbled, 0
                        raise LineNoise(n, text)
                elif a.kind is not Kind.STATUS:
                    self.garbled = 0
                return a
            if self.interrupts() > self.seen_interrupts or self.clock.monotonic() >= deadline:
                return None

    def take_ok(self) -> bool:
        """Whether the next line already read is a plain ok (then taken, as :meth:`next`
        would return it); False, and nothing taken, otherwise."""
        lines = self.lines
        if lines and lines[0] in self._ok_raw:
            lines.popleft()
            self.garbled = 0
            return True
        return False

    def interrupted(self) -> int:
        """Ctrl-C presses so far, marking them seen."""
        self.seen_interrupts = self.interrupts()
        return self.seen_interrupts

    def drop_input(self) -> None:
        """Discard what the port has received and not yet read."""
        self.lines.clear()
        self._rest = b""
        try:
            self.port.reset_input_buffer()
        except Exception as exc:
            if port_error(exc):
                raise PortLost(exc) from exc
            raise
