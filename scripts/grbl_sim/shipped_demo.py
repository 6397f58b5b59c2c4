"""A three-line program through grbl-sim as it ships: its times follow the wall clock.

    python scripts/grbl_sim/shipped_demo.py GRBL_SIM_EXE [SPEEDUP ...]

GRBL_SIM_EXE: grbl-sim's own ``grbl_sim.exe`` (https://github.com/grbl/grbl-sim, its Makefile,
built inside a GRBL 1.1h checkout: ``cp -r GRBL/grbl /tmp/b/grbl; cp -r GRBL_SIM
/tmp/b/grbl/grbl-sim; make -C /tmp/b/grbl/grbl-sim CC="gcc -fcommon" main``).  The script runs
it in a fresh folder, streams the settings and then ``G1 X10 F3000 / G4 P1 / G1 X20 F3000`` one
byte every 2 ms (its stdin reader, ``platform_poll_stdin``, polls with ``select`` and then reads
through stdio, so bytes that arrive together are lost to its buffer), once per ``-t`` SPEEDUP
(default 1 1 10 10), and prints what its step log (``-s``, the simulated time of every step
reported at 1 ms) says each part took.  GRBL's documented behaviour: each move is a 0.300 s
trapezoid (10 mm at 50 mm/s, 500 mm/s²), ``G4 P1`` waits 1 s after the motion has stopped, and
the whole takes 1.625 s from the first step to the last (with the 25 ms stepper idle lock of the
first stop); ``scripts/grbl_sim/`` (simulated time) gives 0.6015 s of motion, 1.000 s of G4 and
two 25 ms locks on the same program.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

SETTINGS = "$100=800\n$101=800\n$102=800\n$110=6000\n$111=6000\n$112=1800\n$120=500\n$121=500\n$122=200\n"
PROGRAM = "G1X10F3000\nG4P1\nG1X20F3000\n"


def feed(exe: str, cwd: Path, speedup: str, text: str, wait_s: float) -> None:
    """Run ``exe`` in ``cwd`` at ``-t speedup``, write ``text`` one byte every 2 ms, wait, quit."""
    with subprocess.Popen([exe, "-n", "-t", speedup, "-r", "0.001", "-s", "step.out", "-b", "block.out",
                           "-g", "resp.out"], cwd=cwd, stdin=subprocess.PIPE) as p:
        assert p.stdin is not None
        time.sleep(1.5)  # grbl-sim reads nothing in its first simulated second
        for ch in text.encode():
            p.stdin.write(bytes([ch]))
            p.stdin.flush()
            time.sleep(0.002)
        time.sleep(wait_s)
        p.stdin.write(b"\x06")  # Ctrl-F: grbl-sim's clean exit
        p.stdin.close()
        p.wait(timeout=60)


def main() -> None:
    exe = str(Path(sys.argv[1]).resolve())
    speedups = sys.argv[2:] or ["1", "1", "10", "10"]
    print("| -t | move 1 (0.300 s) | G4 P1 (1.000 s) | move 2 (0.300 s) | first to last step (1.625 s) |")
    print("|---:|---:|---:|---:|---:|")
    for t in speedups:
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            feed(exe, d, "1", SETTINGS, 1.0)
            feed(exe, d, t, PROGRAM, 6.0)
            rows = [(float(f[0]), int(f[1].rstrip(","))) for f in
                    (ln.split() for ln in (d / "step.out").read_text().splitlines() if not ln.startswith("#"))]

        def first(pred: Callable[[int], bool], rows: list[tuple[float, int]] = rows) -> float:
            return next(tt for tt, x in rows if pred(x))

        a, b = first(lambda x: x > 0), first(lambda x: x >= 8000)
        c, e = first(lambda x: x > 8000), first(lambda x: x >= 16000)
        print(f"| {t} | {b - a:.3f} s | {c - b:.3f} s | {e - c:.3f} s | {e - a:.3f} s |")


if __name__ == "__main__":
    main()
