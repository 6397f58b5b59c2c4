"""pnpcam's machine-time estimate against Klipper's own planner (klippy batch mode).

    python scripts/klipper_time.py KLIPPER_DIR [SOURCE DEST ...]

KLIPPER_DIR is a Klipper checkout (https://github.com/Klipper3d/klipper) with the Linux
micro-controller's data dictionary built (``printf 'CONFIG_MACH_LINUX=y\\n' > .config && make
olddefconfig && make``: ``out/klipper.dict``) and klippy's Python dependencies installed for
the interpreter given by ``$KLIPPY_PYTHON`` (default ``python3``: cffi, greenlet, pyserial,
jinja2, markupsafe).  For each job (default: wall → pyramid, castle → starfish, eiger → stairs)
the script builds the program as a user does (``python -m pnpcam build SOURCE DEST --machine
klipper-gantry -o job.gcode``: default strategy and objective), reads pnpcam's estimate from the
program's header, replaces the homing lines by ``SET_KINEMATIC_POSITION`` at the start position pnpcam's timing
assumes, runs ``klippy.py printer.cfg -i job.gcode -o job.serial -d out/klipper.dict`` (Klipper
plans every move with its own look-ahead and ends with "Exiting (print time …s)"), and prints
both times.  The printer.cfg carries the profile's limits; ``minimum_cruise_ratio`` is run at
0 (off, what pnpcam models) and at Klipper's default 0.5.  Nothing here runs in the tests.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from built_program import build_program

from pnpcam.job import start_position
from pnpcam.machine.profile import load_profile

CFG = """[mcu]
serial: /tmp/klipper_host_mcu
[printer]
kinematics: cartesian
max_velocity: {vxy}
max_accel: {axy}
max_z_velocity: {vz}
max_z_accel: {az}
square_corner_velocity: {scv}
minimum_cruise_ratio: {mcr}
[force_move]
enable_force_move: True
[stepper_x]
step_pin: gpio0
dir_pin: gpio1
enable_pin: !gpio2
microsteps: 16
rotation_distance: 40
endstop_pin: gpio3
position_endstop: 0
position_max: {x1}
[stepper_y]
step_pin: gpio4
dir_pin: gpio5
enable_pin: !gpio6
microsteps: 16
rotation_distance: 40
endstop_pin: gpio7
position_endstop: 0
position_max: {y1}
[stepper_z]
step_pin: gpio8
dir_pin: gpio9
enable_pin: !gpio10
microsteps: 16
rotation_distance: 8
endstop_pin: gpio11
position_endstop: {z1}
position_max: {z1}
homing_positive_dir: true
[output_pin vacuum]
pin: gpio20
"""


def main() -> None:
    kdir = Path(sys.argv[1])
    pairs = sys.argv[2:] or ["wall", "pyramid", "castle", "starfish", "eiger", "stairs"]
    py = os.environ.get("KLIPPY_PYTHON", "python3")
    prof = load_profile("klipper-gantry")
    lim = prof.limits
    print("| job | moves | pnpcam estimate | Klipper, minimum_cruise_ratio 0 | difference | Klipper, 0.5 (default) | difference |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for a, b in zip(pairs[::2], pairs[1::2], strict=True):
        with tempfile.TemporaryDirectory() as tmp:
            built = build_program([a, b], prof.name, Path(tmp) / "built.gcode")
            text, total_s = built.text, built.total_s
            x, y, z = start_position(prof)
            lines = [ln for ln in text.splitlines() if ln not in prof.dialect.home]
            first = next(i for i, ln in enumerate(lines) if ln.startswith("G0"))
            lines.insert(first, f"SET_KINEMATIC_POSITION X={x:g} Y={y:g} Z={z:g}")
            row = [f"{a} -> {b}", str(built.moves), f"{total_s:.1f} s"]
            g = Path(tmp) / "job.gcode"
            g.write_text("\n".join(lines) + "\n")
            for mcr in (0.0, 0.5):
                cfg = Path(tmp) / "printer.cfg"
                cfg.write_text(CFG.format(vxy=lim.max_velocity_mm_s[0], axy=lim.max_accel_mm_s2[0],
                                          vz=lim.max_velocity_mm_s[2], az=lim.max_accel_mm_s2[2],
                                          scv=prof.timing.square_corner_velocity_mm_s, mcr=mcr,
                                          x1=prof.envelope_mm[0][1], y1=prof.envelope_mm[1][1], z1=prof.envelope_mm[2][1]))
                log = Path(tmp) / f"klippy-{mcr}.log"
                subprocess.run([py, str(kdir / "klippy" / "klippy.py"), str(cfg), "-i", str(g), "-o", str(Path(tmp) / "job.serial"),
                                "-d", str(kdir / "out" / "klipper.dict"), "-l", str(log)], check=True, capture_output=True)
                m = re.search(r"Exiting \(print time ([\d.]+)s\)", log.read_text())
                assert m, "klippy did not report a print time"
                t = float(m.group(1))
                row += [f"{t:.1f} s", f"{(total_s / t - 1) * 100:+.2f} %"]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
