"""pnpcam's machine-time estimate against Marlin 2's own planner (planner.cpp on the host).

    python scripts/marlin_time.py MARLINPLAN [SOURCE DEST ...]

MARLINPLAN is a host build of Marlin's ``src/module/planner.cpp``
(https://github.com/MarlinFirmware/Marlin, unchanged, default Configuration.h but for the board)
with the stub harness in ``scripts/marlin_harness/`` (build: ``sh scripts/marlin_harness/build.sh
MARLIN_CHECKOUT``).  For each job (default: wall → pyramid, castle → starfish, eiger → stairs)
the script builds the program as a user does (``python -m pnpcam build SOURCE DEST --machine
marlin-xyz -o job.gcode``), reads pnpcam's estimate from the program's header, and reads the
program itself: every G0/G1 becomes one ``Planner::buffer_line`` call (F in mm/min, modal, G0
and G1 alike as in Marlin without VARIABLE_G0_FEEDRATE), M400 and G4 a
``Planner::synchronize()``, G4's P/S its dwell; M106/M107 take no time (the dialect puts M400
before them).  The harness runs Marlin's junction deviation and look-ahead on every chain and
times the blocks from the trapezoids Marlin planned (in steps, as ``stepper.cpp`` runs them).
Marlin's settings are Configuration.h's defaults (what M502 loads: 80/80/400/500 steps/mm,
M204 T3000, M205 B20000, SLOWDOWN's 20 ms minimum segment time) with the profile's limits
(M203, M201, M205 J) for X, Y and Z; the run is done with M205 B0 (no slowdown: what pnpcam
models), with the default B20000, and, as a diagnostic, with M205 B0 and every G0 at F1e7 (so
only the axes' M203 limits bound a rapid, which is what pnpcam's junction-deviation model
assumes; the program's own G0 F is a path-speed limit in Marlin).  Marlin's
S_CURVE_ACCELERATION (off by default, and off in this profile) keeps each block's
acceleration time, so it would not change these figures.  Nothing here runs in the tests.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

from built_program import build_program

from pnpcam.job import start_position
from pnpcam.machine.profile import load_profile

MIN_SEGMENT_TIME_US = 20000       # Marlin Configuration_adv.h DEFAULT_MINSEGMENTTIME
WORD = re.compile(r"([A-Z])(-?[\d.]+)")


def harness_input(text: str, start: tuple[float, float, float], g0_feed_mm_min: float | None = None) -> tuple[str, float]:
    """The harness's ``L x y z F`` / ``S`` lines for a Marlin program, and its dwells in s.

    ``g0_feed_mm_min``: if given, every G0 runs at this feed instead of the program's (a
    diagnostic: a huge value leaves only the axes' limits, what pnpcam assumes for a rapid).
    """
    pos = dict(zip("XYZ", start, strict=True))
    feed = 0.0
    out: list[str] = []
    dwell_s = 0.0
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if not line:
            continue
        code, *rest = line.split()
        words = {k: float(v) for k, v in WORD.findall(" ".join(rest))}
        if code in ("G0", "G1"):
            for k in "XYZ":
                pos[k] = words.get(k, pos[k])
            feed = words.get("F", feed)
            f = g0_feed_mm_min if code == "G0" and g0_feed_mm_min is not None else feed
            out.append(f"L {pos['X']:.4f} {pos['Y']:.4f} {pos['Z']:.4f} {f:g}")
        elif code == "G4":
            dwell_s += words.get("P", 0.0) / 1000.0 + words.get("S", 0.0)
            out.append("S")
        elif code == "M400":
            out.append("S")
        elif code not in ("G90", "M106", "M107"):
            raise SystemExit(f"line {n}: {raw!r}: this script does not model {code}")
    return "\n".join(out) + "\nS\n", dwell_s


def main() -> None:
    exe = sys.argv[1]
    pairs = sys.argv[2:] or ["wall", "pyramid", "castle", "starfish", "eiger", "stairs"]
    prof = load_profile("marlin-xyz")
    lim = prof.limits
    start = start_position(prof)
    print("| job | moves | pnpcam estimate | Marlin planner.cpp, M205 B0 | difference "
          "| Marlin, M205 B20000 (default, SLOWDOWN) | difference | Marlin, G0 at the axes' limits (diagnostic) | difference |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for a, b in zip(pairs[::2], pairs[1::2], strict=True):
        with tempfile.TemporaryDirectory() as tmp:
            built = build_program([a, b], prof.name, Path(tmp) / "job.gcode")
        text, total_s = built.text, built.total_s
        row = [f"{a} -> {b}", str(built.moves), f"{total_s:.1f} s"]
        notes = []
        for seg_us, g0_feed in ((0, None), (MIN_SEGMENT_TIME_US, None), (0, 1e7)):
            lines, dwell_s = harness_input(text, start, g0_feed)
            args = [lim.max_velocity_mm_s[0], lim.max_velocity_mm_s[2], lim.max_accel_mm_s2[0], lim.max_accel_mm_s2[2],
                    prof.timing.junction_deviation_mm, seg_us, *start]
            res = subprocess.run([exe, *map(str, args)], input=lines, capture_output=True, text=True, check=True)
            motion_s, blocks, delay_ms = res.stdout.split()
            t = float(motion_s) + dwell_s + int(delay_ms) / 1000.0
            row += [f"{t:.1f} s", f"{(total_s / t - 1) * 100:+.2f} %"]
            notes.append(f"B{seg_us}{' G0 F1e7' if g0_feed else ''}: {blocks} blocks, motion {float(motion_s):.1f} s, first-move delays {delay_ms} ms")
        print("| " + " | ".join(row) + " |")
        print(f"  ({a} -> {b}: dwells {dwell_s:.1f} s; " + "; ".join(notes) + ")", file=sys.stderr)


if __name__ == "__main__":
    main()
