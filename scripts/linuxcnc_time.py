"""pnpcam's machine-time estimate against LinuxCNC's own trajectory planner (a headless sim).

    python scripts/linuxcnc_time.py [SOURCE DEST [BUILD OPTIONS ...]]
    python scripts/linuxcnc_time.py --program JOB.ngc   (a linuxcnc-gantry program built before)

Needs LinuxCNC 2.9 (Debian ``linuxcnc-uspace``: ``linuxcnc``, ``milltask``, ``rtapi_app`` and the
``linuxcnc`` / ``hal`` Python modules of ``/usr/bin/python3``).  The script builds the program as
a user does (``python -m pnpcam build SOURCE DEST --machine linuxcnc-gantry -o job.ngc`` plus
BUILD OPTIONS; default ``pyramid igloo --voxels 200``, 46 moves, about 5 min: LinuxCNC runs in
real time, so the full ``pyramid igloo`` takes about 45 min and ``--voxels 30`` 45 s), writes a simulator configuration with the profile's settings (trivkins XYZ,
[TRAJ] MAX_LINEAR_VELOCITY 120 mm/s as the profile assumes, each axis' MAX_VELOCITY and
MAX_ACCELERATION from the profile, default trapezoidal planner, 1 ms servo period, the sim
HAL of LinuxCNC's ``basic_sim.tcl``) and starts ``linuxcnc`` on it with a display of its own: a
small ``linuxcnc``-module script that homes, moves (MDI) to the start position pnpcam's timing
assumes, runs the program in auto mode and waits until the interpreter is idle.  The time is
counted by an ``integ`` HAL component in the servo thread (input 1 while the program runs): it
adds the nominal servo period every cycle, so it is LinuxCNC's own motion time even where the
host's scheduling makes a cycle late; the wall-clock time is printed next to it.  Run it on a
quiet machine: once, under a parallel test run (servo cycles up to 68 ms late), the non-realtime
sim stopped moving at line 1,012 of 7,137 while its task waited for motion; the display now
gives up after 60 s without motion and says where.  Nothing here
runs in the tests.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from built_program import build_program, read_program

from pnpcam.job import start_position
from pnpcam.machine.profile import load_profile

RUNNER = r'''#!/usr/bin/python3
"""The display program of the timing sim: home, go to the start, run the program, time it."""
import json, sys, time
import hal, linuxcnc

prog, x0, y0, z0, wx, wy, wz, out = sys.argv[-8:]  # linuxcnc puts -ini INI first
s, c, e = linuxcnc.stat(), linuxcnc.command(), linuxcnc.error_channel()
hal_comp = hal.component("pnpcam-runner")  # hal.set_p and get_value need a component
hal_comp.ready()
errors = []


def poll():
    s.poll()
    msg = e.poll()
    if msg and msg[0] in (linuxcnc.OPERATOR_ERROR, linuxcnc.NML_ERROR):
        errors.append(msg[1])


def wait(cond, timeout_s):
    t = time.monotonic() + timeout_s
    while time.monotonic() < t:
        poll()
        if cond():
            return True
        time.sleep(0.002)
    return False


def mdi(cmd):
    c.mdi(cmd)
    c.wait_complete(120)


try:
    wait(lambda: s.task_state is not None, 20)
    c.state(linuxcnc.STATE_ESTOP_RESET)
    c.state(linuxcnc.STATE_ON)
    c.mode(linuxcnc.MODE_MANUAL)
    c.wait_complete()
    c.home(-1)
    if not wait(lambda: all(s.homed[:3]), 30):
        raise RuntimeError("the sim did not home")
    c.mode(linuxcnc.MODE_MDI)
    c.wait_complete()
    mdi(f"G21 G90 G10 L2 P1 X{wx} Y{wy} Z{wz}")
    mdi(f"G54 G0 Z{z0}")
    mdi(f"G0 X{x0} Y{y0}")
    c.mode(linuxcnc.MODE_AUTO)
    c.wait_complete()
    c.program_open(prog)
    c.wait_complete()
    hal.set_p("pnpcam-run-f.in", "1")
    hal.set_p("pnpcam-gate.in1", "1")
    t0 = time.monotonic()
    c.auto(linuxcnc.AUTO_RUN, 0)
    wait(lambda: s.interp_state != linuxcnc.INTERP_IDLE, 10)
    last = [None, time.monotonic()]

    def done():
        if s.position != last[0]:
            last[:] = [s.position, time.monotonic()]
        elif time.monotonic() - last[1] > 60:  # no dwell is that long
            raise RuntimeError(f"motion stalled at program line {s.motion_line}")
        return s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0

    wait(done, 24 * 3600)
    wall = time.monotonic() - t0
    hal.set_p("pnpcam-run-f.in", "0")
    hal.set_p("pnpcam-gate.in1", "0")
    time.sleep(0.05)
    sim = float(hal.get_value("pnpcam-timer.out"))
    moving = float(hal.get_value("pnpcam-motion.out"))
    poll()
    json.dump({"sim_s": sim, "moving_s": moving, "wall_s": wall, "errors": errors, "line": s.motion_line}, open(out, "w"))
except Exception as exc:  # report it to the script, then let linuxcnc shut down
    json.dump({"failed": repr(exc), "errors": errors}, open(out, "w"))
'''

INI = """[EMC]
VERSION = 1.1
MACHINE = pnpcam-{name}
[DISPLAY]
DISPLAY = {runner} {prog} {x0} {y0} {z0} {wx} {wy} {wz} {out}
[TASK]
TASK = milltask
CYCLE_TIME = 0.001
[RS274NGC]
PARAMETER_FILE = {tmp}/sim.var
[EMCIO]
EMCIO = io
CYCLE_TIME = 0.100
[EMCMOT]
EMCMOT = motmod
SERVO_PERIOD = 1000000
[HAL]
HALFILE = LIB:basic_sim.tcl
HALFILE = {tmp}/timer.hal
[TRAJ]
COORDINATES = XYZ
LINEAR_UNITS = mm
ANGULAR_UNITS = degree
MAX_LINEAR_VELOCITY = {vtraj}
[KINS]
JOINTS = 3
KINEMATICS = trivkins coordinates=XYZ
{axes}"""

AXIS = """[AXIS_{a}]
MAX_VELOCITY = {v}
MAX_ACCELERATION = {acc}
MIN_LIMIT = {lo}
MAX_LIMIT = {hi}
[JOINT_{j}]
TYPE = LINEAR
MAX_VELOCITY = {v}
MAX_ACCELERATION = {acc}
MIN_LIMIT = {lo}
MAX_LIMIT = {hi}
HOME = 0
HOME_SEARCH_VEL = 0
HOME_SEQUENCE = 0
"""

# pnpcam-timer integrates 1 while the program runs; pnpcam-motion while it runs and the tool
# moves (motion.current-vel > 1e-6 mm/s)
TIMER_HAL = """loadrt integ names=pnpcam-timer,pnpcam-motion
loadrt comp names=pnpcam-moving
loadrt and2 names=pnpcam-gate
loadrt conv_bit_float names=pnpcam-run-f,pnpcam-move-f
addf pnpcam-moving servo-thread
addf pnpcam-gate servo-thread
addf pnpcam-run-f servo-thread
addf pnpcam-move-f servo-thread
addf pnpcam-timer servo-thread
addf pnpcam-motion servo-thread
setp pnpcam-moving.in0 0.000001
net pnpcam-vel motion.current-vel => pnpcam-moving.in1
net pnpcam-is-moving pnpcam-moving.out => pnpcam-gate.in0
net pnpcam-run pnpcam-run-f.out => pnpcam-timer.in
net pnpcam-move pnpcam-gate.out => pnpcam-move-f.in
net pnpcam-move-t pnpcam-move-f.out => pnpcam-motion.in
"""

TRAJ_MAX_VELOCITY_MM_S = 120.0  # machines/linuxcnc-gantry.toml: [TRAJ] MAX_LINEAR_VELOCITY = 120


def main() -> None:
    args = sys.argv[1:] or ["pyramid", "igloo", "--voxels", "200"]
    prof = load_profile("linuxcnc-gantry")
    lim = prof.limits
    wx, wy, wz = prof.work_offset_mm
    x0, y0, z0 = start_position(prof)
    with tempfile.TemporaryDirectory() as tmpd:
        if os.environ.get("LINUXCNC_TIME_KEEP"):  # keep the sim files for a look
            tmpd = tempfile.mkdtemp(prefix="linuxcnc-time-")
        tmp = Path(tmpd)
        prog = tmp / "job.ngc"
        if args[0] == "--program":
            prog.write_text(Path(args[1]).read_text())
            built = read_program(prog.read_text())
        else:
            built = build_program(args, prof.name, prog)
        text = built.text
        runner = tmp / "runner.py"
        runner.write_text(RUNNER)
        runner.chmod(0o755)
        (tmp / "timer.hal").write_text(TIMER_HAL)
        (tmp / "sim.var").write_text("")
        axes = ""
        for j, a in enumerate("XYZ"):
            env = prof.envelope_mm[j]
            off = prof.work_offset_mm[j]
            axes += AXIS.format(a=a, j=j, v=lim.max_velocity_mm_s[j], acc=lim.max_accel_mm_s2[j],
                                lo=min(off + env[0], 0.0) - 10.0, hi=max(off + env[1], 0.0) + 10.0)
        out = tmp / "result.json"
        ini = tmp / "sim.ini"
        ini.write_text(INI.format(name=prof.name, runner=runner, prog=prog, x0=x0, y0=y0, z0=z0, wx=wx, wy=wy, wz=wz,
                                  out=out, tmp=tmp, vtraj=TRAJ_MAX_VELOCITY_MM_S, axes=axes))
        env_vars = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "VIRTUAL_ENV", "PYTHONPATH")}
        env_vars["PATH"] = "/usr/bin:/bin:/usr/sbin:/sbin"
        if os.geteuid() == 0:  # rtapi_app refuses root without a user to drop to
            tmp.chmod(0o755)
            fifo = tmp / "rtapi"
            fifo.mkdir()
            fifo.chmod(0o1777)
            env_vars |= {"RTAPI_UID": "65534", "RTAPI_FIFO_PATH": str(fifo / ".rtapi_fifo")}
        log = tmp / "linuxcnc.log"
        with log.open("w") as fh:
            subprocess.run(["linuxcnc", str(ini)], cwd=tmp, env=env_vars, stdout=fh, stderr=subprocess.STDOUT,
                           stdin=subprocess.DEVNULL, check=False)
        if not out.exists():
            raise SystemExit("linuxcnc did not report a time:\n" + log.read_text()[-3000:])
        res = json.loads(out.read_text())
        if "failed" in res or res["errors"]:
            raise SystemExit(f"the sim run failed: {res}\n" + log.read_text()[-3000:])
    total_s = built.total_s
    dwell_s = sum(float(m) for m in re.findall(r"^G4 P([\d.]+)", text, re.M))
    t, moving = float(res["sim_s"]), float(res["moving_s"])
    print("| job | moves | pnpcam estimate | LinuxCNC, program run | difference | pnpcam motion (estimate − G4 dwells) "
          "| LinuxCNC, tool moving | difference | wall clock |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {' '.join(args)} | {built.moves} | {total_s:.1f} s | {t:.2f} s | {(total_s / t - 1) * 100:+.2f} % "
          f"| {total_s - dwell_s:.1f} s | {moving:.2f} s | {((total_s - dwell_s) / moving - 1) * 100:+.2f} % "
          f"| {res['wall_s']:.1f} s |")

if __name__ == "__main__":
    main()
