"""pnpcam's machine-time estimate against GRBL 1.1's own planner (planner.c on the host).

    python scripts/grbl_time.py GRBLPLAN [SOURCE DEST ...]

GRBLPLAN is a host build of GRBL's ``grbl/planner.c`` (https://github.com/gnea/grbl, unchanged)
with the stub harness in ``scripts/grbl_harness/`` (build: ``sh scripts/grbl_harness/build.sh
GRBL_CHECKOUT``) that stands in for the AVR parts: it reads ``L x y z F`` lines (F in
mm/min, −1 for a rapid) and ``S`` (the machine stops: vacuum switch, dwell), calls
``plan_buffer_line`` for every line as it arrives so GRBL's junction-deviation and look-ahead
code plans the chain, and runs the planned blocks as constant-acceleration trapezoids from the
planned entry speeds (what ``stepper.c`` executes, without its 100 Hz acceleration steps); a
chain longer than the planner's ring (15 blocks of ``BLOCK_BUFFER_SIZE`` 16) is planned as GRBL
plans a streamed one: a line that finds the ring full waits until the oldest block has run,
with the exit speed planned so far.  Prints the total motion time.
This script writes the motion of the default ``grbl-gantry`` program (the toolpath the G-code
is made of), runs GRBLPLAN on it and prints both motion times (dwells and pnpcam's stop delays, ``[timing] stop_delay_s``, excluded).
"""

from __future__ import annotations

import subprocess
import sys

from pnpcam.job import build_job, start_position
from pnpcam.machine.profile import load_profile
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.resources import bundled_sample
from pnpcam.toolpath.ops import FEED, MARK, RAPID
from pnpcam.voxel.io import RasterSpec, read_mesh, voxelize


def main() -> None:
    exe = sys.argv[1]
    pairs = sys.argv[2:] or ["wall", "pyramid", "castle", "starfish", "eiger", "stairs"]
    prof = load_profile("grbl-gantry")
    lim = prof.limits
    print("| job | moves | pnpcam motion time | GRBL planner.c motion time | difference |")
    print("|---|---:|---:|---:|---:|")
    for a, b in zip(pairs[::2], pairs[1::2], strict=True):
        grids = [voxelize(read_mesh(bundled_sample(n)), RasterSpec(pitch_mm=prof.part_mm)) for n in (a, b)]
        job = build_job(plan(make_scene(grids[0], grids[1], SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), "los"), prof)
        tp = job.toolpath
        pos = tp.resolved_positions(start_position(prof))
        x, y, z = start_position(prof)
        out = [f"L {x:.4f} {y:.4f} {z:.4f} -1", "S"]  # to the start position, not counted below
        for k, p, f in zip(tp.kind.tolist(), pos.tolist(), tp.feed_mm_min.tolist(), strict=True):
            if k in (RAPID, FEED):
                out.append(f"L {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {f if k == FEED else -1:g}")
            elif k != MARK:
                out.append("S")
        out.append("S")
        res = subprocess.run([exe, str(lim.max_velocity_mm_s[0]), str(lim.max_velocity_mm_s[2]), str(lim.max_accel_mm_s2[0]),
                              str(lim.max_accel_mm_s2[2]), str(prof.timing.junction_deviation_mm)],
                             input="\n".join(out) + "\n", capture_output=True, text=True, check=True)
        t_grbl = float(res.stdout.split()[0])
        # motion only: the stop delay each chain ends with ([timing] stop_delay_s) is not planner.c's
        ours = float(job.timing.dur_s[(tp.kind == RAPID) | (tp.kind == FEED)].sum()) - job.timing.chains * prof.timing.stop_delay_s
        # the harness's first chain (origin -> start position) is not in pnpcam's toolpath
        res0 = subprocess.run([exe, str(lim.max_velocity_mm_s[0]), str(lim.max_velocity_mm_s[2]), str(lim.max_accel_mm_s2[0]),
                               str(lim.max_accel_mm_s2[2]), str(prof.timing.junction_deviation_mm)],
                              input="\n".join(out[:2]) + "\n", capture_output=True, text=True, check=True)
        t_grbl -= float(res0.stdout.split()[0])
        print(f"| {a} -> {b} | {job.plan.n_moves} | {ours:.1f} s | {t_grbl:.1f} s | {(ours / t_grbl - 1) * 100:+.2f} % |")


if __name__ == "__main__":
    main()
