"""Streaming figures: receive-buffer fill and the cost of tracking, guards and journalling.

Streams the castle -> starfish job on grbl-gantry (~19,000 program lines) to the fake GRBL of
the tests (pty, 15-block planner, 127-byte receive buffer, execution at 1e-5 real s per
machine s: an "instant" controller, so every microsecond of the sender shows; run in a process
of its own, as a controller is another device), several ways:

* ``bare``: a minimal character-counting sender (the GRBL wiki's stream.py loop: send while the
  unanswered bytes fit in 127, pop one line per ``ok``, pyserial ``readline``) on the program's
  lines — no tracking, no journal, no guards: the baseline;
* ``own``: pnpcam's streamer on the same lines, taken as proven with no hazard (no guards, no
  barriers: the same bytes as ``bare``), the journal in memory — the sender's own work;
* ``bare-whole``: the bare sender with pnpcam's I/O (one read of what the port holds, split into
  lines; one write of the lines that fit): what is left of the difference is the sender's work;
* ``bare+guards`` / ``bare-whole+guards`` / ``own+guards``: the same on the program with its
  guard lines;
* ``shipped``: pnpcam's streamer as ``pnpcam stream`` runs it — the program proven by the
  verifier, its rejection hazards guarded (:mod:`pnpcam.stream.guards`), execution tracking,
  the journal file on disk (:class:`~pnpcam.stream.journal.JournalFile`);
* ``unproven (--no-verify)``: no world to prove guards on, so the blunt barriers.

Each way runs ``--repeat`` times (default 5), interleaved; the table shows medians and, for the
sender's CPU, the spread of the ratios paired within a round.  The streaming phase is timed from
the first program line sent to the last answer (the handshake, the same for every sender, is
left out); the CPU is the sending process's (``time.process_time``: user + system, the fake runs
in a process of its own) over that phase.  Fill is the bytes of sent, unanswered lines, averaged
over that time ("time") and over the sender's turns, one per answer ("turns").  "Off the pty":
the same loops against a port object that answers ``ok`` at once (no system calls), µs a line.

``--against TREE`` runs, in each round, the streamer of another checkout (``TREE``, e.g. an
unpacked ``git archive`` of the base commit) and this one's in turn, each in a process of its
own, and prints both tables: before/after figures from one run.

Run: ``python scripts/bench_stream.py`` (about a minute). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import multiprocessing
import os
import statistics
import subprocess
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

from pnpcam.app.streaming import cells_by_move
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


def bare(lines: tuple[str, ...], time_scale: float = 1e-5, whole: bool = False) -> tuple[float, float, float, float]:
    """The baseline sender: (streaming s, its CPU s, time-weighted fill, per-turn fill); with
    ``whole``, the bare sender with pnpcam's I/O (:func:`_bare_whole`)."""
    with external_fake(time_scale) as path:
        port = serial.Serial(path, 115200, timeout=0.05)
        return _bare_whole(port, lines) if whole else _bare(port, lines)


def _bare_whole(port: serial.Serial, lines: tuple[str, ...]) -> tuple[float, float, float, float]:
    """The bare sender with the I/O of pnpcam's streamer: what the port holds read in one read
    and split, and the lines that fit written in one write."""
    try:
        time.sleep(0.1)
        port.reset_input_buffer()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        n = len(data)
        area = turns_sum = 0.0
        turns = 0
        rest = b""
        c0 = time.process_time()
        t0 = last = time.perf_counter()
        while acked < n:
            first = sent
            while sent < n and used + len(data[sent]) <= RX:
                pending.append(len(data[sent]))
                used += len(data[sent])
                sent += 1
            if sent > first:
                port.write(b"".join(data[first:sent]))
            now = time.perf_counter()
            area += used * (now - last)
            last = now
            turns_sum += used
            turns += 1
            chunk = port.read(port.in_waiting or 1)
            if b"\n" not in chunk:
                rest += chunk
                continue
            got = (rest + chunk).split(b"\n")
            rest = got.pop()
            for raw in got:
                answer = raw.strip()
                if answer == b"ok":
                    used -= pending.popleft()
                    acked += 1
                elif answer.startswith(b"error") or answer.startswith(b"ALARM"):
                    raise SystemExit(f"bare sender: {answer!r} at line {acked + 1}")
        span = time.perf_counter() - t0
        return span, time.process_time() - c0, area / span, turns_sum / turns
    finally:
        port.close()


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


class _TimedStreamer(Streamer):
    """The shipped streamer, with the CPU time of its send loop (first program line sent to the
    last answer: what :func:`_bare` times) taken in this, the sending, process."""

    loop_cpu_s = 0.0

    def _loop(self, n: int) -> None:
        c0 = time.process_time()
        try:
            super()._loop(n)
        finally:
            self.loop_cpu_s = time.process_time() - c0


def shipped(prof: MachineProfile, out: Outgoing, unguarded: frozenset[int] | None, text: str,
            journal_file: Path | None, time_scale: float = 1e-5) -> tuple[float, float, float, float, float, int]:
    """(streaming s, CPU s of the send loop, time-weighted fill, per-turn fill, s in the journal
    writes, journal writes); with ``journal_file`` None the journal stays in memory."""
    cfg = _config(prof)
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
            streamer = _TimedStreamer(port, cfg)
            res = streamer.stream(job)
        finally:
            port.close()
            if jf is not None:
                jf.close()
    assert res.lines_acked == len(out.text), res
    return (res.streaming_s, streamer.loop_cpu_s, res.time_fill_bytes, res.mean_fill_bytes, spent[0],
            writes[0])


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


class _InstantWhole(_InstantPort):
    """:class:`_InstantPort` that says what it holds (``in_waiting``, ``read``): pnpcam's
    reader takes it whole, as it does a pyserial port."""

    def __init__(self) -> None:
        super().__init__()
        self.held = bytearray()

    def write(self, data: bytes) -> int:
        self.held += b"ok\r\n" * data.count(b"\n")
        if b"?" in data:
            self.held += b"<Idle|MPos:0.000,0.000,0.000|Bf:15,127|FS:0,0>\r\n"
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self.held)

    def read(self, size: int = 1) -> bytes:
        got = bytes(self.held[:size])
        del self.held[:size]
        return got

    def readline(self) -> bytes:  # for a reader that does not look at in_waiting
        return self.read(self.held.find(b"\n") + 1 or len(self.held))

    def reset_input_buffer(self) -> None:
        self.held.clear()


def in_process_cpu(out: Outgoing, unguarded: frozenset[int] | None, prof: MachineProfile,
                   text: str) -> tuple[float, float, float, float]:
    """µs a line of (the bare loop, pnpcam's streamer with tracking and a journal sink that
    serialises each record) on ``out`` against :class:`_InstantPort`, then the same two with
    one read of what the port holds and one write of the lines that fit (:class:`_InstantWhole`),
    CPU (``time.process_time``), best of 7."""
    lines = out.text

    def bare_whole() -> float:
        port = _InstantWhole()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        n = len(data)
        rest = b""
        t0 = time.process_time()
        while acked < n:
            first = sent
            while sent < n and used + len(data[sent]) <= RX:
                pending.append(len(data[sent]))
                used += len(data[sent])
                sent += 1
            if sent > first:
                port.write(b"".join(data[first:sent]))
            chunk = port.read(port.in_waiting or 1)
            if b"\n" not in chunk:
                rest += chunk
                continue
            got = (rest + chunk).split(b"\n")
            rest = got.pop()
            for raw in got:
                if raw.strip() == b"ok":
                    used -= pending.popleft()
                    acked += 1
        return time.process_time() - t0

    def bare_loop() -> float:
        port = _InstantPort()
        data = [(ln + "\n").encode("ascii") for ln in lines]
        pending: deque[int] = deque()
        used = sent = acked = 0
        t0 = time.process_time()
        while acked < len(data):
            while sent < len(data) and used + len(data[sent]) <= RX:
                port.write(data[sent])
                pending.append(len(data[sent]))
                used += len(data[sent])
                sent += 1
            if port.readline().strip() == b"ok":
                used -= pending.popleft()
                acked += 1
        return time.process_time() - t0

    cfg = _config(prof)

    def save_journal(j: Journal) -> None:
        json.dumps(to_dict(j)).encode()  # the work of a journal write, without the file

    def pnpcam_loop(port: type[_InstantPort]) -> float:
        job = StreamJob(out, facts(out, prof, unguarded=unguarded), cells_by_move(text),
                        Journal("job.gcode", program_hash(text), prof.name, out.n_moves), save_journal)
        streamer = _TimedStreamer(port(), cfg)
        streamer.stream(job)
        return streamer.loop_cpu_s

    n = len(lines)
    return (min(bare_loop() for _ in range(7)) / n * 1e6, min(pnpcam_loop(_InstantPort) for _ in range(7)) / n * 1e6,
            min(bare_whole() for _ in range(7)) / n * 1e6, min(pnpcam_loop(_InstantWhole) for _ in range(7)) / n * 1e6)


def _config(prof: MachineProfile) -> StreamConfig:
    s = prof.serial
    return StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, timeout_s=10, startup_wait_s=0.0,
                        messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                        link=prof.dialect.link, status_s=0.25)


#: the rows of the table: key, name, and the bare row of the same lines (CPU compared with it)
ROWS = (
    ("bare", "bare character counting, program lines (baseline)", "bare"),
    ("bare-whole", "bare character counting, program lines, pnpcam's I/O (one read, one write)", "bare-whole"),
    ("own", "pnpcam, program lines: tracking, no guards, journal in memory", "bare"),
    ("own ", "the same, against the bare sender with pnpcam's I/O", "bare-whole"),
    ("bare+guards", "bare character counting, program + guard lines", "bare+guards"),
    ("bare-whole+guards", "bare character counting, program + guard lines, pnpcam's I/O", "bare-whole+guards"),
    ("own+guards", "pnpcam, program + guard lines: guards + tracking, journal in memory", "bare+guards"),
    ("own+guards ", "the same, against the bare sender with pnpcam's I/O", "bare-whole+guards"),
    ("shipped", "pnpcam as shipped: guards + tracking + journal file", "bare+guards"),
    ("unproven", "pnpcam unproven (--no-verify): blunt barriers, no guards, journal file", "bare"),
)


def measure(repeat: int, timed: float) -> dict[str, Any]:
    """Every figure of the table, ``repeat`` interleaved rounds in this process."""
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
    proven: frozenset[int] = frozenset()  # the plain lines taken as proven with no hazard: no barriers
    rows: dict[str, list[tuple[float, ...]]] = {k: [] for k, _, _ in ROWS if k == k.strip()}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(repeat):  # interleaved, so that the load of the machine hits all alike
            sp, cpu, tf, pf = bare(out.text)
            rows["bare"].append((sp, cpu, tf, pf, 0.0, 0))
            rows["bare-whole"].append((*bare(out.text, whole=True), 0.0, 0))
            rows["own"].append(shipped(prof, out, proven, text, None))
            sp, cpu, tf, pf = bare(g.out.text)
            rows["bare+guards"].append((sp, cpu, tf, pf, 0.0, 0))
            rows["bare-whole+guards"].append((*bare(g.out.text, whole=True), 0.0, 0))
            rows["own+guards"].append(shipped(prof, g.out, g.unguarded, text, None))
            rows["shipped"].append(shipped(prof, g.out, g.unguarded, text, Path(d) / "job.stream.json"))
            rows["unproven"].append(shipped(prof, out, None, text, Path(d) / "unproven.stream.json"))
    with external_fake(1e-5) as path:
        port = serial.Serial(path, 115200, timeout=0.05)
        try:
            t0 = time.perf_counter()
            Streamer(port, dataclasses.replace(_config(prof), stream_alone=())).check(g.out)
            t_check = time.perf_counter() - t0
        finally:
            port.close()
    res: dict[str, Any] = {
        "rows": rows, "n_plain": len(out.text), "n_guarded": len(g.out.text),
        "n_guard": sum(g.is_guard), "bytes_plain": sum(len(x) + 1 for x in out.text),
        "bytes_guarded": sum(len(x) + 1 for x in g.out.text), "t_verify": t_verify, "t_guard": t_guard,
        "per_line_us": {"plain": in_process_cpu(out, proven, prof, text),
                        "guarded": in_process_cpu(g.out, g.unguarded, prof, text)},
        "t_check": t_check, "est_time_s": rep.est_time_s, "baud": prof.serial.baud, "timed": None}
    if timed > 0:
        b_t = bare(out.text, timed)[0]
        with tempfile.TemporaryDirectory() as d:
            p_t = shipped(prof, g.out, g.unguarded, text, Path(d) / "job.stream.json", timed)[0]
        res["timed"] = (timed, b_t, p_t)
    return res


def _spread(xs: list[float]) -> str:
    return f"{min(xs):+.0f}…{max(xs):+.0f}" if len(xs) > 1 else ""


def report(m: dict[str, Any], title: str) -> None:
    """Print ``m`` (from :func:`measure`, or several merged) as a Markdown table and notes."""
    rows = m["rows"]
    repeat = len(rows["bare"])
    med = {k: tuple(statistics.median(r[i] for r in v) for i in range(6)) for k, v in rows.items()}
    print(f"# {title}: streaming {m['n_plain']:,} program lines to the instant fake GRBL (median of {repeat})\n")
    print(f"guards: {m['n_guard']:,} lines ({100 * m['n_guard'] / m['n_plain']:.0f} % more lines, "
          f"{100 * (m['bytes_guarded'] - m['bytes_plain']) / m['bytes_plain']:.0f} % more bytes); before streaming "
          f"(not timed below): the verifier with hazards {m['t_verify']:.2f} s (run in any case), guards + line facts "
          f"{m['t_guard']:.2f} s\n")
    print("| sender | lines sent | streaming s | send-loop CPU s | CPU against the bare sender of the same lines "
          "(median, spread %) | fill, time (of 127) | fill, turns (of 127) | journal writes (s in them) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for key, name, base in ROWS:
        k = key.strip()  # "own " is the row "own" against another base
        sp, cpu, tf, pf, js, w = med[k]
        n = m["n_plain"] if k in ("bare", "bare-whole", "own", "unproven") else m["n_guarded"]
        ratios = [100 * (p[1] / q[1] - 1) for p, q in zip(rows[k], rows[base], strict=True)]
        vs = "—" if k == base else f"{statistics.median(ratios):+.1f} % ({_spread(ratios)})"
        print(f"| {name} | {n:,} | {sp:.2f} | {cpu:.3f} | {vs} | {tf:.0f} ({100 * tf / RX:.0f} %) "
              f"| {pf:.0f} ({100 * pf / RX:.0f} %) | {int(w):,} ({js:.3f} s) |")
    print()
    for k, base in (("own", "bare"), ("own+guards", "bare+guards"), ("shipped", "bare+guards")):
        walls = [100 * (p[0] / q[0] - 1) for p, q in zip(rows[k], rows[base], strict=True)]
        print(f"- wall time, {k} against {base}: median of the paired ratios {statistics.median(walls):+.1f} % "
              f"(spread {_spread(walls)} %)")
    for which, (b_us, p_us, bw_us, pw_us) in m["per_line_us"].items():
        print(f"- off the pty (a port object that answers ok at once), {which} lines: {p_us:.2f} µs a line for "
              f"pnpcam's streamer against {b_us:.2f} µs for the bare loop (readline); with one read of what the "
              f"port holds and one write of the lines that fit, {pw_us:.2f} µs against {bw_us:.2f} µs")
    baud_s = m["bytes_guarded"] * 10 / m["baud"]  # 8N1: 10 bits a byte
    print(f"- GRBL check-mode pass (pre-flight, default before a new job): {m['t_check']:.2f} s here for "
          f"{m['n_guarded']:,} lines; on a real link at least {baud_s:.0f} s ({m['bytes_guarded']:,} bytes at "
          f"{m['baud']:,} baud), {100 * baud_s / m['est_time_s']:.2f} % of the job's {m['est_time_s'] / 3600:.2f} h")
    if m["timed"] is not None:
        scale, b_t, p_t = m["timed"]
        print(f"- timed fake ({scale:g} real s per machine s): bare sender {b_t:.2f} s, pnpcam {p_t:.2f} s "
              f"({100 * (p_t - b_t) / b_t:+.1f} %): the planner is kept fed")


def _merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One result from rounds run in separate processes (medians of the scalar timings)."""
    m = dict(parts[0])
    m["rows"] = {k: [r for p in parts for r in p["rows"][k]] for k in parts[0]["rows"]}
    for key in ("t_verify", "t_guard", "t_check"):
        m[key] = statistics.median(p[key] for p in parts)
    m["per_line_us"] = {w: tuple(statistics.median(p["per_line_us"][w][i] for p in parts) for i in range(4))
                        for w in parts[0]["per_line_us"]}
    m["timed"] = next((p["timed"] for p in parts if p["timed"] is not None), None)
    return m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--timed", type=float, default=0.0, metavar="SCALE",
                    help="also stream once to a fake running at SCALE real s per machine s (e.g. 0.002): "
                         "if the sender never starves the planner, both senders take the same time")
    ap.add_argument("--against", type=Path, metavar="TREE",
                    help="a checkout of another pnpcam (e.g. `git worktree add /tmp/before main`): each round "
                         "runs that tree's streamer and this one's in turn, each in a process of its own, and "
                         "both tables are printed (before = TREE, after = this tree)")
    ap.add_argument("--json", action="store_true", help="print the raw figures as JSON (for --against)")
    args = ap.parse_args()
    if args.against is None:
        m = measure(args.repeat, args.timed)
        if args.json:
            print(json.dumps(m))
        else:
            report(m, "pnpcam")
        return
    here = Path(__file__).resolve().parents[1]
    parts: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    for i in range(args.repeat):
        for name, tree in (("before", args.against.resolve()), ("after", here)):
            cmd = [sys.executable, str(Path(__file__).resolve()), "--repeat", "1", "--json"]
            if i == 0 and args.timed > 0:
                cmd += ["--timed", str(args.timed)]
            env = dict(os.environ, PYTHONPATH=str(tree))
            done = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
            parts[name].append(json.loads(done.stdout))
    for name, tree in (("before", args.against.resolve()), ("after", here)):
        report(_merge(parts[name]), f"{name} ({tree})")
        print()
    for name in parts:
        for own, base in (("own", "bare"), ("own", "bare-whole"), ("own+guards", "bare+guards"),
                          ("own+guards", "bare-whole+guards"), ("shipped", "bare+guards")):
            r = [p["rows"][own][0][1] / p["rows"][base][0][1] - 1 for p in parts[name]]
            print(f"- {name}: send-loop CPU of {own} against {base} {100 * statistics.median(r):+.1f} % (rounds: "
                  f"{', '.join(f'{100 * x:+.0f}' for x in r)})")


if __name__ == "__main__":
    main()
