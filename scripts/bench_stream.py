"""Streaming figures: receive-buffer fill and the cost of tracking, guards and journalling.

Streams the castle -> starfish job on grbl-gantry (~19,000 program lines) to the fake GRBL of
the tests (pty, 15-block planner, 127-byte receive buffer, execution at 1e-5 real s per
machine s: an "instant" controller, so every microsecond of the sender shows; run in a process
of its own, as a controller is another device), several ways:

* ``bare``: a minimal character-counting sender (the GRBL wiki's stream.py loop: send while the
  unanswered bytes fit in 127, pop one line per ``ok``) on the program's lines — no tracking, no
  journal, no guards: the baseline;
* ``shipped``: pnpcam's streamer as ``pnpcam stream`` runs it — the program proven by the
  verifier, its rejection hazards guarded (:mod:`pnpcam.stream.guards`), execution tracking,
  the journal file on disk (:class:`~pnpcam.stream.journal.JournalFile`);
* ``shipped, journal in memory``: the same without the file (what the writes cost);
* ``unproven (--no-verify)``: no world to prove guards on, so the blunt barriers.

Each way runs ``--repeat`` times (default 3), interleaved; the table shows medians.  The
streaming phase is timed from the first program line sent to the last answer (the handshake,
the same for every sender, is left out).  Fill is the bytes of sent, unanswered lines, averaged
over that time ("time") and over the sender's turns, one per answer ("turns").

Run: ``python scripts/bench_stream.py`` (about a minute). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import statistics
import sys
import tempfile
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import serial
from fake_controllers import FakeController
from jobs import sample_job

from pnpcam.cli_stream import cells_by_move
from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.stream.facts import facts
from pnpcam.stream.guards import by_file_line, guard_for
from pnpcam.stream.journal import Journal, JournalFile, program_hash, to_dict
from pnpcam.stream.prepare import Outgoing, prepare
from pnpcam.stream.streamer import StreamConfig, Streamer, StreamJob
from pnpcam.verify.simulate import verify_program

RX = 127


@contextlib.contextmanager
def external_fake(time_scale: float) -> Iterator[str]:
    """The fake GRBL in a process of its own (a controller is another device: in this process
    its thread would take the GIL whenever the sender blocks in a system call); yields its port."""
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve, args=(child, time_scale), daemon=True)
    proc.start()
    try:
        yield str(parent.recv())
    finally:
        parent.send("stop")
        proc.join(timeout=10)


def _serve(conn: Any, time_scale: float) -> None:
    fake = FakeController("grbl", None, time_scale=time_scale)
    fake.start()
    conn.send(fake.path)
    conn.recv()
    fake.close()


def bare(lines: tuple[str, ...], time_scale: float = 1e-5) -> tuple[float, float, float, float]:
    """The baseline sender: (streaming s, its CPU s, time-weighted fill, per-turn fill)."""
    with external_fake(time_scale) as path:
        return _bare(serial.Serial(path, 115200, timeout=0.05), lines)


def _bare(port: serial.Serial, lines: tuple[str, ...]) -> tuple[float, float, float, float]:
    try:
        time.sleep(0.1)
        port.reset_input_buffer()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        n = len(data)
        area = turns_sum = 0.0
        turns = 0
        c0 = time.process_time()
        t0 = last = time.perf_counter()
        while acked < n:
            while sent < n and used + len(data[sent]) <= RX:
                port.write(data[sent])
                pending.append(len(data[sent]))
                used += len(data[sent])
                sent += 1
            now = time.perf_counter()
            area += used * (now - last)
            last = now
            turns_sum += used
            turns += 1
            answer = port.readline().strip()
            if answer == b"ok":
                used -= pending.popleft()
                acked += 1
            elif answer.startswith(b"error") or answer.startswith(b"ALARM"):
                raise SystemExit(f"bare sender: {answer!r} at line {acked + 1}")
        span = time.perf_counter() - t0
        return span, time.process_time() - c0, area / span, turns_sum / turns
    finally:
        port.close()


def shipped(prof: MachineProfile, out: Outgoing, unguarded: frozenset[int] | None, text: str,
            journal_file: Path | None, time_scale: float = 1e-5) -> tuple[float, float, float, float, float, int]:
    """(streaming s, CPU s of the whole run, time-weighted fill, per-turn fill, s in the journal
    writes, journal writes)."""
    s = prof.serial
    cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, timeout_s=10, startup_wait_s=0.0,
                       messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                       link=prof.dialect.link, status_s=0.25)
    writes = [0]
    spent = [0.0]
    jf = JournalFile(journal_file) if journal_file is not None else None

    def sink(j: Journal) -> None:
        writes[0] += 1
        if jf is not None:
            t = time.perf_counter()
            jf.write(j)
            spent[0] += time.perf_counter() - t

    job = StreamJob(out, facts(out, prof, unguarded=unguarded), cells_by_move(text),
              Journal("job.gcode", program_hash(text), prof.name, out.n_moves), sink)
    with external_fake(time_scale) as path:
        port = serial.Serial(path, 115200, timeout=0.05)
        try:
            c0 = time.process_time()
            res = Streamer(port, cfg).stream(job)
            cpu = time.process_time() - c0
        finally:
            port.close()
            if jf is not None:
                jf.close()
    assert res.lines_acked == len(out.text), res
    return res.streaming_s, cpu, res.time_fill_bytes, res.mean_fill_bytes, spent[0], writes[0]


class _InstantPort:
    """A port that answers ``ok`` to each line at once (and ``<Idle…>`` to ``?``): no pty, no
    controller — what is left is the sender's own work."""

    def __init__(self) -> None:
        self.answers: deque[bytes] = deque()

    def write(self, data: bytes) -> int:
        self.answers.extend(b"ok\r\n" for _ in range(data.count(b"\n")))
        if b"?" in data:
            self.answers.append(b"<Idle|MPos:0.000,0.000,0.000|Bf:15,127|FS:0,0>\r\n")
        return len(data)

    def readline(self) -> bytes:
        return self.answers.popleft() if self.answers else b""

    def reset_input_buffer(self) -> None:
        self.answers.clear()


def in_process_cpu(lines: tuple[str, ...], prof: MachineProfile, g: Any, text: str) -> tuple[float, float]:
    """µs a line of (the bare loop, pnpcam's streamer with tracking and a journal sink that
    serialises each record) against :class:`_InstantPort`, best of 5."""
    def bare_loop() -> float:
        port = _InstantPort()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        t0 = time.perf_counter()
        while acked < len(data):
            while sent < len(data) and used + len(data[sent]) <= RX:
                port.write(data[sent])
                pending.append(len(data[sent]))
                used += len(data[sent])
                sent += 1
            if port.readline().strip() == b"ok":
                used -= pending.popleft()
                acked += 1
        return time.perf_counter() - t0

    s = prof.serial
    cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, timeout_s=10, startup_wait_s=0.0,
                       messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                       link=prof.dialect.link, status_s=0.25)

    def save_journal(j: Journal) -> None:
        json.dumps(to_dict(j)).encode()  # the work of a journal write, without the file

    def pnpcam_loop() -> float:
        job = StreamJob(g.out, facts(g.out, prof, unguarded=g.unguarded), cells_by_move(text),
                  Journal("job.gcode", program_hash(text), prof.name, g.out.n_moves),
                  save_journal)
        return Streamer(_InstantPort(), cfg).stream(job).streaming_s

    n = len(lines)
    return (min(bare_loop() for _ in range(5)) / n * 1e6, min(pnpcam_loop() for _ in range(5)) / n * 1e6)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--timed", type=float, default=0.0, metavar="SCALE",
                    help="also stream once to a fake running at SCALE real s per machine s (e.g. 0.002): "
                         "if the sender never starves the planner, both senders take the same time")
    args = ap.parse_args()
    prof = load_profile("grbl-gantry")
    job = sample_job("grbl-gantry", "castle", "starfish")
    text = job.program.text
    t0 = time.perf_counter()
    rep = verify_program(text, prof, job.plan, hazards=True)
    t_verify = time.perf_counter() - t0
    out = prepare(text)
    t0 = time.perf_counter()
    g = guard_for(prof, out, by_file_line(out, {h.line: h.guard for h in rep.hazards}))
    facts(g.out, prof, unguarded=g.unguarded)
    t_guard = time.perf_counter() - t0
    n_guard = sum(g.is_guard)
    bytes_plain = sum(len(x) + 1 for x in out.text)
    bytes_guarded = sum(len(x) + 1 for x in g.out.text)
    rows: dict[str, list[tuple[float, ...]]] = {k: [] for k in ("bare", "bare+guards", "shipped", "unproven")}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.repeat):  # interleaved, so that the load of the machine hits all alike
            sp, cpu, tf, pf = bare(out.text)
            rows["bare"].append((sp, cpu, tf, pf, 0.0, 0))
            sp, cpu, tf, pf = bare(g.out.text)
            rows["bare+guards"].append((sp, cpu, tf, pf, 0.0, 0))
            rows["shipped"].append(shipped(prof, g.out, g.unguarded, text, Path(d) / "job.stream.json"))
            rows["unproven"].append(shipped(prof, out, None, text, Path(d) / "unproven.stream.json"))
    med = {k: tuple(statistics.median(r[i] for r in v) for i in range(6)) for k, v in rows.items()}
    print(f"# Streaming {len(out.text):,} program lines to the instant fake GRBL (median of {args.repeat})\n")
    print(f"guards: {n_guard:,} lines ({100 * n_guard / len(out.text):.0f} % more lines, "
          f"{100 * (bytes_guarded - bytes_plain) / bytes_plain:.0f} % more bytes); before streaming (not timed "
          f"below): the verifier with hazards {t_verify:.2f} s (run in any case), guards + line facts "
          f"{t_guard:.2f} s\n")
    print("| sender | lines sent | streaming s | sender CPU s | fill, time (of 127) | fill, turns (of 127) "
          "| journal writes (s in them) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    names = {"bare": "bare character counting, program lines (baseline)",
             "bare+guards": "bare character counting, program + guard lines",
             "shipped": "pnpcam: guards + tracking + journal file",
             "unproven": "pnpcam unproven (--no-verify): blunt barriers, no guards"}
    for k, name in names.items():
        sp, cpu, tf, pf, js, w = med[k]
        n = len(out.text) if k in ("bare", "unproven") else len(g.out.text)
        print(f"| {name} | {n:,} | {sp:.2f} | {cpu:.2f} | {tf:.0f} ({100 * tf / RX:.0f} %) "
              f"| {pf:.0f} ({100 * pf / RX:.0f} %) | {int(w):,} ({js:.3f} s) |")
    b, bg, sh = med["bare"][0], med["bare+guards"][0], med["shipped"][0]
    paired = statistics.median(p[0] / q[0] - 1 for p, q in zip(rows["shipped"], rows["bare+guards"], strict=True))
    cpu_bare, cpu_ship = in_process_cpu(g.out.text, prof, g, text)
    extra = (cpu_ship - cpu_bare) * len(g.out.text) / 1e6
    print(f"\n- tracking + journal: pnpcam {sh:.2f} s against {bg:.2f} s for a bare sender of the same lines "
          f"(median of the paired runs' ratios {100 * paired:+.1f} %; the run-to-run spread on this shared machine "
          f"is ±10 %); of that the journal writes {med['shipped'][4]:.3f} s "
          f"({100 * med['shipped'][4] / sh:.1f} % of pnpcam's streaming time)")
    print(f"- the sender's own work, without a pty (a port object that answers ok at once): {cpu_ship:.1f} µs a line "
          f"for pnpcam's streamer against {cpu_bare:.1f} µs for the bare loop: {extra:.2f} s on "
          f"{len(g.out.text):,} lines, {100 * extra / sh:.1f} % of pnpcam's streaming time here")
    print(f"- guard lines: a bare sender takes {bg:.2f} s with them against {b:.2f} s without "
          f"({100 * (bg - b) / b:+.0f} %): more lines for the link, no motion for the machine")
    cfg = StreamConfig(protocol="char-count", rx_buffer_bytes=prof.serial.rx_buffer_bytes, timeout_s=10,
                       startup_wait_s=0.0, messages=prof.dialect.messages, link=prof.dialect.link)
    with external_fake(1e-5) as path:
        port = serial.Serial(path, 115200, timeout=0.05)
        try:
            t0 = time.perf_counter()
            Streamer(port, cfg).check(g.out)
            t_check = time.perf_counter() - t0
        finally:
            port.close()
    baud_s = bytes_guarded * 10 / prof.serial.baud  # 8N1: 10 bits a byte
    print(f"- GRBL check-mode pass (pre-flight, default before a new job): {t_check:.2f} s here for "
          f"{len(g.out.text):,} lines; on a real link at least {baud_s:.0f} s ({bytes_guarded:,} bytes at "
          f"{prof.serial.baud:,} baud), {100 * baud_s / rep.est_time_s:.2f} % of the job's "
          f"{rep.est_time_s / 3600:.2f} h")
    if args.timed > 0:
        b_t = bare(out.text, args.timed)[0]
        with tempfile.TemporaryDirectory() as d:
            p_t = shipped(prof, g.out, g.unguarded, text, Path(d) / "job.stream.json", args.timed)[0]
        print(f"- timed fake ({args.timed:g} real s per machine s): bare sender {b_t:.2f} s, pnpcam {p_t:.2f} s "
              f"({100 * (p_t - b_t) / b_t:+.1f} %): the planner is kept fed")


if __name__ == "__main__":
    main()
