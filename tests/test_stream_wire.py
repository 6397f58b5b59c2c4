"""The streamer's fast paths on the wire: answers read whole and split (the reader), plain lines
written several to one write (GRBL's byte window) — the same bytes, in the same order, as line
by line, and never more in flight than the receive buffer holds."""

from __future__ import annotations

import itertools

import serial
from fake_controllers import RX_BYTES, FakeController
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import guarded, sample_job
from test_stream import GRBL, make_job

from pnpcam.machine.profile import load_profile
from pnpcam.post.dialect import Link
from pnpcam.stream.facts import facts
from pnpcam.stream.reader import Reader
from pnpcam.stream.streamer import Streamer


class _Recording:
    """A pyserial port that records each ``write`` (what went in one system call)."""

    def __init__(self, port: serial.Serial) -> None:
        self._port = port
        self.writes: list[bytes] = []

    def write(self, data: bytes) -> int | None:
        self.writes.append(bytes(data))
        return self._port.write(data)

    def readline(self) -> bytes:
        return self._port.readline()

    def read(self, size: int = 1) -> bytes:
        return self._port.read(size)

    @property
    def in_waiting(self) -> int:
        return self._port.in_waiting

    def reset_input_buffer(self) -> None:
        self._port.reset_input_buffer()


def test_batched_writes_carry_the_program_in_order_within_the_window():
    prof = load_profile("grbl-gantry")
    sample = sample_job("grbl-gantry", "pyramid", "igloo")
    g = guarded(sample.program.text, prof, sample.plan)
    job = make_job(sample.program.text, "grbl-gantry")
    job.out, job.facts = g.out, facts(g.out, prof, unguarded=g.unguarded)
    fake = FakeController("grbl", None)
    fake.start()
    try:
        port = _Recording(serial.Serial(fake.path, 115200, timeout=0.05))
        try:
            res = Streamer(port, GRBL).stream(job)
        finally:
            port._port.close()
    finally:
        fake.close()
    lines = [w for w in port.writes if w != GRBL.link.status.encode()]  # the status queries go alone
    wire = b"".join(lines)
    program = b"".join((t + "\n").encode("ascii") for t in g.out.text)
    assert wire.lstrip(b"\n") == program  # after the handshake's empty line(s): every line once, in order
    assert fake.received == list(g.out.text)
    assert max(w.count(b"\n") for w in lines) > 1  # several lines went in one write
    assert all(len(w) <= RX_BYTES - 1 for w in lines)
    assert not fake.overflow and fake.max_buffered_bytes <= RX_BYTES - 1  # the window never overflowed
    assert res.lines_acked == len(g.out.text) and res.time_fill_bytes > 100


class _Chunks:
    """A port that receives ``chunks`` one after the other, with the port's timeout between
    two (a read that returns nothing); pyserial's ``readline`` semantics with ``readline``."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = [bytearray(c) for c in chunks]

    def read(self, size: int = 1) -> bytes:
        if not self.chunks:
            return b""
        c = self.chunks[0]
        if not c:  # the timeout between two chunks
            self.chunks.pop(0)
            return b""
        got = bytes(c[:size])
        del c[:size]
        return got

    def readline(self) -> bytes:  # pyserial: io.IOBase.readline, a byte at a time
        line = b""
        while not line.endswith(b"\n"):
            b = self.read(1)
            if not b:
                break
            line += b
        return line

    def write(self, data: bytes) -> int:
        return len(data)

    def reset_input_buffer(self) -> None:
        self.chunks.clear()


class _ChunksWaiting(_Chunks):
    @property
    def in_waiting(self) -> int:
        return len(self.chunks[0]) if self.chunks else 0


class _Clock:
    def monotonic(self) -> float:
        return 0.0

    def sleep(self, s: float) -> None:
        return None


_TEXT = st.lists(st.sampled_from([b"ok", b"error:20", b"<Idle|MPos:0.000,0.000,0.000|Bf:15,127>", b"", b"\r",
                                  b"ALARM:1", b"\xff\xfe", b"[MSG:Pgm End]"]), max_size=12)


@settings(max_examples=200, deadline=None)
@given(parts=_TEXT, cuts=st.lists(st.integers(min_value=0, max_value=400), max_size=8))
def test_reader_split_reads_the_lines_readline_reads(parts, cuts):
    """However the answers arrive in pieces (a port timeout between two), reading what the port
    holds and splitting it gives the lines pyserial's readline gives, in order — a line's start
    at a timeout included, as readline returns it."""
    stream = b"".join(p + b"\r\n" for p in parts) + (b"ok" if cuts and cuts[0] % 2 else b"")
    bounds = sorted({min(c, len(stream)) for c in cuts} | {0, len(stream)})
    chunks = [stream[a:b] for a, b in itertools.pairwise(bounds)]
    got = {}
    for whole in (False, True):
        port = (_ChunksWaiting if whole else _Chunks)(chunks)
        r = Reader(port, Link(), _Clock())
        assert (r._read is not None) == whole  # the fast path only where the port says what it holds
        lines = []
        for _ in range(4 * len(stream) + 2 * len(chunks) + 4):
            lines.append(r.line())
        got[whole] = lines
    assert got[True] == got[False]
    if len(chunks) <= 1:  # in one piece: the lines as sent
        assert [x for x in got[True] if x] == [x for x in (p.decode("latin-1").strip() for p in
                                                          stream.split(b"\n")) if x]
