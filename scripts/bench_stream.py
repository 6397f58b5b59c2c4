"""Streaming figures: receive-buffer fill and the cost of tracking, guards and journalling.

Streams the castle -> starfish job on grbl-gantry (~19,000 program lines) to the fake GRBL of
the tests (pty, 15-block planner, 127-byte receive buffer, execution at 1e-5 real s per
machine s: an "instant" controller, so every microsecond of the sender shows), several ways:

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
import statistics
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import serial
from fake_controllers import FakeController
from jobs import sample_job

from pnpcam.cli_stream import cells_by_move
from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.stream.facts import facts
from pnpcam.stream.guards import by_file_line, guard_for
from pnpcam.stream.journal import Journal, JournalFile, program_hash
from pnpcam.stream.prepare import Outgoing, prepare
from pnpcam.stream.streamer import Job, StreamConfig, Streamer
from pnpcam.verify.simulate import verify_program

RX = 127


def bare(lines: tuple[str, ...]) -> tuple[float, float, float]:
    """The baseline sender: (streaming s, time-weighted fill, per-turn fill)."""
    fake = FakeController("grbl", None, time_scale=1e-5)
    fake.start()
    port = serial.Serial(fake.path, 115200, timeout=0.05)
    try:
        time.sleep(0.1)
        port.reset_input_buffer()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        n = len(data)
        area = turns_sum = 0.0
        turns = 0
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
        return span, area / span, turns_sum / turns
    finally:
        port.close()
        fake.close()


def shipped(prof: MachineProfile, out: Outgoing, unguarded: frozenset[int] | None, text: str,
            journal_file: Path | None) -> tuple[float, float, float, int]:
    """(streaming s, time-weighted fill, per-turn fill, journal writes)."""
    s = prof.serial
    cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, timeout_s=10, startup_wait_s=0.0,
                       messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                       link=prof.dialect.link, status_s=0.25)
    writes = [0]
    jf = JournalFile(journal_file) if journal_file is not None else None

    def sink(j: Journal) -> None:
        writes[0] += 1
        if jf is not None:
            jf.write(j)

    job = Job(out, facts(out, prof, unguarded=unguarded), cells_by_move(text),
              Journal("job.gcode", program_hash(text), prof.name, out.n_moves), sink)
    fake = FakeController("grbl", None, time_scale=1e-5)
    fake.start()
    port = serial.Serial(fake.path, 115200, timeout=0.05)
    try:
        res = Streamer(port, cfg).stream(job)
    finally:
        port.close()
        fake.close()
        if jf is not None:
            jf.close()
    assert res.lines_acked == len(out.text), res
    return res.streaming_s, res.time_fill_bytes, res.mean_fill_bytes, writes[0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    prof = load_profile("grbl-gantry")
    job = sample_job("grbl-gantry", "castle", "starfish")
    text = job.program.text
    t0 = time.perf_counter()
    rep = verify_program(text, prof, job.plan)
    t_verify = time.perf_counter() - t0
    out = prepare(text)
    t0 = time.perf_counter()
    g = guard_for(prof, out, by_file_line(out, {h.line: h.guard for h in rep.hazards}))
    facts(g.out, prof, unguarded=g.unguarded)
    t_guard = time.perf_counter() - t0
    n_guard = sum(g.is_guard)
    bytes_plain = sum(len(x) + 1 for x in out.text)
    bytes_guarded = sum(len(x) + 1 for x in g.out.text)
    runs: dict[str, list[tuple[float, ...]]] = {k: [] for k in ("bare", "shipped", "memory", "unproven")}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.repeat):
            runs["bare"].append((*bare(out.text), 0))
            runs["shipped"].append(shipped(prof, g.out, g.unguarded, text, Path(d) / "job.stream.json"))
            runs["memory"].append(shipped(prof, g.out, g.unguarded, text, None))
            runs["unproven"].append(shipped(prof, out, None, text, None))
    med = {k: tuple(statistics.median(r[i] for r in v) for i in range(4)) for k, v in runs.items()}
    base = med["bare"][0]
    print(f"# Streaming {len(out.text):,} program lines to the instant fake GRBL (median of {args.repeat})\n")
    print(f"guards: {n_guard:,} lines ({100 * n_guard / len(out.text):.0f} % more lines, "
          f"{100 * (bytes_guarded - bytes_plain) / bytes_plain:.0f} % more bytes); verifier with hazards "
          f"{t_verify:.2f} s (run before streaming in any case); guards + line facts {t_guard:.2f} s\n")
    print("| sender | lines sent | streaming s | vs bare | fill, time (of 127) | fill, turns (of 127) | journal writes |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    names = {"bare": "bare character counting (baseline)", "shipped": "pnpcam: guards + tracking + journal file",
             "memory": "pnpcam, journal in memory", "unproven": "pnpcam unproven (--no-verify): blunt barriers"}
    for k, name in names.items():
        sp, tf, pf, w = med[k]
        n = len(out.text) if k in ("bare", "unproven") else len(g.out.text)
        print(f"| {name} | {n:,} | {sp:.2f} | {100 * (sp - base) / base:+.0f} % | {tf:.0f} ({100 * tf / RX:.0f} %) "
              f"| {pf:.0f} ({100 * pf / RX:.0f} %) | {int(w):,} |")


if __name__ == "__main__":
    main()
