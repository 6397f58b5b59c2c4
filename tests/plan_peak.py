"""Peak memory of planning, per strategy, as the ``plan`` command plans (sequence, then the
lower bound): run by tests/test_plan_guard.py as a subprocess.

    python tests/plan_peak.py SOURCE DEST VOXELS STRATEGY[,STRATEGY...]

Builds the scene once, then forks one child per strategy (so each pays its own imports, numba
included); a child resets its peak resident set (``/proc/self/clear_refs``), plans and prints
one JSON line: the peak it added (VmHWM − VmRSS before), bytes, and the guard's estimate.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from pnpcam.console import blas_one_thread

blas_one_thread()

from pnpcam.pipeline import LoadOptions, load_scene  # noqa: E402
from pnpcam.plan.memory import PlanSize, estimate  # noqa: E402
from pnpcam.plan.planner import bound_for, columns, sequence  # noqa: E402
from pnpcam.plan.scene import SceneOptions  # noqa: E402


def vm(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(key)


def main() -> None:
    a, b, n, names = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4].split(",")
    _, scene = load_scene(a, b, LoadOptions(voxels=n), SceneOptions())
    size = PlanSize.of(columns(scene))
    for name in names:
        rd, wr = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(rd)
            Path("/proc/self/clear_refs").write_text("5")
            before = vm("VmRSS")
            seq = sequence(scene, name, 0)
            bound_for(scene, name, seq)
            out = {"strategy": name, "peak": vm("VmHWM") - before, "estimate": estimate(name, size).total,
                   "moves": size.moves, "columns": size.columns, "numba": "numba" in sys.modules}
            os.write(wr, json.dumps(out).encode())
            os._exit(0)
        os.close(wr)
        with os.fdopen(rd) as fh:
            line = fh.read()
        _, status = os.waitpid(pid, 0)
        if status != 0 or not line:
            raise SystemExit(f"{name}: child failed ({status})")
        print(line, flush=True)


if __name__ == "__main__":
    main()
