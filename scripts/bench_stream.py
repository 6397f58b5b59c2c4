"""Streaming figures: receive-buffer fill and the cost of tracking and journalling.

Streams a ~20,000-line GRBL program (the castle -> starfish job on grbl-gantry) to the fake
GRBL of the tests (pty, planner model, execution at 1e-5 real s per machine s, i.e. an
"instant" controller) three ways, each timed end to end:

* pnpcam's streamer as shipped: barriers, execution tracking, journal file on disk;
* the same with the journal written to memory only (the cost of the file writes);
* the same without barriers (what pure character counting would fill the buffer to).

Run: ``python scripts/bench_stream.py`` (about a minute). Prints a Markdown table.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import serial
from fake_controllers import FakeController
from jobs import sample_job

from pnpcam.cli_stream import cells_by_move
from pnpcam.machine.profile import load_profile
from pnpcam.stream.facts import facts
from pnpcam.stream.journal import Journal, program_hash, write_journal
from pnpcam.stream.prepare import prepare
from pnpcam.stream.streamer import Job, StreamConfig, Streamer


def run(text: str, journal_file: Path | None, barriers: bool) -> tuple[float, float, int, float]:
    prof = load_profile("grbl-gantry")
    s = prof.serial
    cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, timeout_s=10, startup_wait_s=0.0,
                       messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                       link=prof.dialect.link, status_s=0.25)
    t0 = time.perf_counter()
    out = prepare(text)
    f = facts(out, prof)
    t_facts = time.perf_counter() - t0
    if not barriers:
        f = dataclasses.replace(f, barrier=(False,) * len(f.barrier))
    writes = [0]

    def sink(j: Journal) -> None:
        writes[0] += 1
        if journal_file is not None:
            write_journal(journal_file, j)

    job = Job(out, f, cells_by_move(text), Journal("job.gcode", program_hash(text), prof.name, out.n_moves), sink)
    fake = FakeController("grbl", None, time_scale=1e-5)
    fake.start()
    port = serial.Serial(fake.path, 115200, timeout=0.05)
    try:
        t0 = time.perf_counter()
        res = Streamer(port, cfg).stream(job)
        wall = time.perf_counter() - t0
    finally:
        port.close()
        fake.close()
    return wall, res.mean_fill_bytes, writes[0], t_facts


def main() -> None:
    text = sample_job("grbl-gantry", "castle", "starfish").program.text
    n = len(prepare(text).text)
    with tempfile.TemporaryDirectory() as d:
        shipped = run(text, Path(d) / "job.stream.json", True)
    memory = run(text, None, True)
    free = run(text, None, False)
    print(f"# Streaming a {n:,}-line GRBL program to the instant fake GRBL\n")
    print("| run | wall s | mean RX fill (bytes of 127) | journal writes |")
    print("|---|---:|---:|---:|")
    for name, r in (("shipped: barriers + tracking + journal file", shipped),
                    ("journal in memory only", memory), ("no barriers (pure character counting)", free)):
        print(f"| {name} | {r[0]:.2f} | {r[1]:.1f} ({100 * r[1] / 127:.0f} %) | {r[2]:,} |")
    print(f"\nline facts (kinds, positions, barriers): {shipped[3]:.3f} s; journal file writes: "
          f"{shipped[0] - memory[0]:+.2f} s ({100 * (shipped[0] - memory[0]) / memory[0]:+.1f} % of the wall time)")


if __name__ == "__main__":
    main()
