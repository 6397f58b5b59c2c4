"""pnpcam's machine-time estimate against the whole GRBL 1.1 firmware, run in simulated time.

    python scripts/grbl_sim_time.py GRBLSIM [--machine grbl-gantry] [--chains N] [SOURCE DEST ...]

GRBLSIM is GRBL 1.1h (https://github.com/gnea/grbl, unchanged but for one hook) compiled for the
host with grbl-sim's AVR stubs (https://github.com/grbl/grbl-sim) and pnpcam's simulated-time
driver (``scripts/grbl_sim/driver.c``; build: ``sh scripts/grbl_sim/build.sh GRBL_CHECKOUT
GRBL_SIM_CHECKOUT``): GRBL's parser, planner, segment preparation and step interrupt run as the
ATmega328p would run them, the 16 MHz clock advances only with the step timer, the serial bytes
(10 bit times each at the baud GRBL sets, 115,200 nominal) and GRBL's own busy waits (G4's
``delay_sec``, the ``$1`` stepper idle lock of ``st_go_idle``), and a character-counting host
streams the program (each line sent as soon as the unanswered lines and it fit in 127 bytes).

Each program is built as a user builds it (``python -m pnpcam build A B --machine MACHINE``, the
bundled samples); GRBL's settings come from the profile (``$110``-``$122`` from ``[limits]``,
``$11`` and ``$1`` from ``[timing]`` (``$1=255`` where ``stop_delay_s`` is 0), 800 steps/mm unless ``--steps-per-mm``, the rest GRBL's defaults), and ``G10
L20 P1`` puts the work origin so that the head starts where pnpcam's timing assumes (the grid
origin corner at clearance height).  Printed per job: the program header's estimate, split into
motion (with the stop delays pnpcam models) and the G4 dwells of the program, and GRBL's time,
split into step timer running, G4 delay, stepper idle lock and the rest (waiting on the serial
line or the parser).  ``--chains N``: also the N chains (motion between two stops) whose GRBL
time differs most from pnpcam's own timing of the same chain.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from built_program import build_program

from pnpcam.job import start_position
from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.program_text import strip_comment
from pnpcam.timing.planner import segments_durations_s

F_CPU_HZ = 16e6  # the ATmega328p's clock, the unit of GRBL's step timer
SYNC = re.compile(r"^(M[3-9]|G4)\b")
WORD = re.compile(r"([XYZFP])(-?[\d.]+)")


@dataclass(frozen=True)
class Row:
    """One job: pnpcam's estimate and its parts, GRBL's time and its parts (s)."""

    job: str
    moves: int
    lines: int
    est_s: float
    dwell_s: float
    stops_s: float
    total_s: float
    motion_s: float
    g4_s: float
    lock_s: float
    idle_s: float
    n_isr: int


def prelude(prof: MachineProfile, steps_per_mm: float) -> list[str]:
    """GRBL settings for ``prof`` and the work offset that puts the head at pnpcam's start."""
    lim = prof.limits
    v, a = lim.max_velocity_mm_s, lim.max_accel_mm_s2
    lines = [f"${100 + i}={steps_per_mm:g}" for i in range(3)]
    lines += [f"${110 + i}={v[i] * 60:g}" for i in range(3)] + [f"${120 + i}={a[i]:g}" for i in range(3)]
    lines.append(f"$11={prof.timing.junction_deviation_mm:g}")
    # $1 as the profile's stop delay assumes (255: steppers kept enabled, no delay at a stop)
    lines.append(f"$1={round(prof.timing.stop_delay_s * 1000) if prof.timing.stop_delay_s else 255}")
    x, y, z = start_position(prof)
    lines.append(f"G10 L20 P1 X{x:g} Y{y:g} Z{z:g}")
    return lines


def chains_of(code: list[str], prof: MachineProfile) -> tuple[list[int], list[int], list[float]]:
    """pnpcam's timing of each chain of the stripped program ``code`` (G90, mm): the index of the
    last sync line before each chain (-1 at the program start), of the sync line that ends it
    (len(code) at the program end) and its time (s): motion and the stop delay it ends with."""
    pos = start_position(prof)
    a: list[tuple[float, float, float]] = []
    b: list[tuple[float, float, float]] = []
    feeds: list[float] = []
    rest: list[bool] = []
    chain_end: list[int] = []
    chain_start: list[int] = []
    seg_chain: list[int] = []
    at_rest, feed, last_sync = True, 0.0, -1
    for i, line in enumerate(code):
        if SYNC.match(line):
            if not at_rest:
                chain_end.append(i)
            at_rest, last_sync = True, i
            continue
        if not line.startswith(("G0", "G1")):
            continue
        w = dict(WORD.findall(line))
        if "F" in w:
            feed = float(w["F"])
        new = (float(w.get("X", pos[0])), float(w.get("Y", pos[1])), float(w.get("Z", pos[2])))
        a.append(pos)
        b.append(new)
        feeds.append(0.0 if line.startswith("G0 ") or line == "G0" else feed)
        if at_rest:
            chain_start.append(last_sync)
        rest.append(at_rest)
        seg_chain.append(len(chain_end))
        at_rest, pos = False, new
    if not at_rest:
        chain_end.append(len(code))
    d = segments_durations_s(np.asarray(a), np.asarray(b), np.asarray(feeds), np.asarray(rest), prof.timing, prof.limits)
    per = np.bincount(np.asarray(seg_chain), weights=d, minlength=len(chain_end)) + prof.timing.stop_delay_s
    return chain_start, chain_end, per.tolist()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("grblsim")
    ap.add_argument("pairs", nargs="*", default=["cube", "stairs", "castle", "igloo", "wall", "pyramid", "castle", "starfish"])
    ap.add_argument("--machine", default="grbl-gantry")
    ap.add_argument("--chains", type=int, default=0)
    ap.add_argument("--steps-per-mm", type=float, default=800.0, help="$100-$102 (default 800, as grbl_time.py)")
    args = ap.parse_intermixed_args()
    prof = load_profile(args.machine)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "prelude.nc").write_text("\n".join(prelude(prof, args.steps_per_mm)) + "\n")
        for a, b in zip(args.pairs[::2], args.pairs[1::2], strict=True):
            built = build_program([a, b], args.machine, d / "job.gcode")
            code = [c for c in (strip_comment(x).strip() for x in built.text.splitlines()) if c]
            (d / "job.nc").write_text("\n".join(code) + "\n")
            dwell = sum(float(m) for m in re.findall(r"^G4 P([\d.]+)", "\n".join(code), re.M))
            res = subprocess.run([args.grblsim, "-l", "times.txt", "prelude.nc", "job.nc"], cwd=d,
                                 capture_output=True, text=True, check=False)
            if res.returncode:
                raise SystemExit(f"{args.grblsim} failed ({res.returncode}): {res.stderr[-2000:]}")
            out = res.stdout.split()
            total, motion, g4, lock, idle = (float(x) for x in out[:5])
            n_isr = int(out[7])
            starts, ends, per_chain = chains_of(code, prof)
            rows.append(Row(f"{a} -> {b}", built.moves, len(code), built.total_s, dwell, len(ends) * prof.timing.stop_delay_s,
                            total, motion, g4, lock, idle, n_isr))
            if args.chains:
                t_ok = np.loadtxt(d / "times.txt")
                # a chain runs from the answer to the sync line before it (its dwell done) to the
                # answer to the sync line after it (GRBL answers M8/M9/G4 once motion has stopped)
                start = [float(t_ok[s]) if s >= 0 else 0.0 for s in starts]
                sim = [(float(t_ok[e]) if e < len(code) else total) - s for e, s in zip(ends, start, strict=True)]
                diff = np.asarray(sim) - np.asarray(per_chain)
                print(f"{a} -> {b}: {len(ends)} chains; GRBL - pnpcam per chain: median {np.median(diff) * 1e3:.1f} ms, "
                      f"sum {diff.sum():.1f} s")
                for k in np.argsort(-np.abs(diff))[:args.chains]:
                    print(f"  chain ending at line {ends[k] + 1}: GRBL {sim[k]:.3f} s, pnpcam {per_chain[k]:.3f} s, "
                          f"{diff[k] * 1e3:+.1f} ms")
    print("| job | moves | program lines | pnpcam estimate | of it G4 dwells | of it stop delays | pnpcam motion | "
          "GRBL 1.1h (grbl-sim) | GRBL motion | GRBL G4 | GRBL stop lock ($1) | GRBL other | difference |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r.job} | {r.moves} | {r.lines} | {r.est_s:.1f} s | {r.dwell_s:.1f} s | {r.stops_s:.1f} s | "
              f"{r.est_s - r.dwell_s - r.stops_s:.1f} s | {r.total_s:.1f} s | {r.motion_s:.1f} s | {r.g4_s:.1f} s | "
              f"{r.lock_s:.1f} s | {r.idle_s:.1f} s | {(r.est_s / r.total_s - 1) * 100:+.2f} % |")
    print()
    print("| job | GRBL - pnpcam | step timer: OCR1A + 1 cycles a step interrupt | rest of the motion | "
          "stop lock - stop delays | other (waits for lines) |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        motion_est = r.est_s - r.dwell_s - r.stops_s
        top1 = r.n_isr / F_CPU_HZ
        print(f"| {r.job} | {r.total_s - r.est_s:+.1f} s | {top1:+.1f} s ({r.n_isr:,} interrupts) | "
              f"{r.motion_s - motion_est - top1:+.1f} s | {r.lock_s - r.stops_s:+.1f} s | {r.idle_s + r.g4_s - r.dwell_s:+.1f} s |")


if __name__ == "__main__":
    main()
