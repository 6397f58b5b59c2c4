"""``PNPCAM_NO_JIT=1`` (the compiled loops run as plain Python, for debugging) plans the same
moves as the compiled kernels: GSS's steps, the flow's path walk of LOS's flow stages and the
nearest-neighbour order, forced on a sample job in a child process without numba's jit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

CHILD = textwrap.dedent('''
    import hashlib, json, sys
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    from conftest import sample_grid
    import pnpcam.plan.order as order
    import pnpcam.plan.strategies as strat
    import pnpcam.plan.transport as transport
    from pnpcam.plan.planner import columns
    from pnpcam.plan.scene import SceneOptions, make_scene

    strat.GSS_JIT_MOVES = -1          # GSS by the kernel
    strat.LOS_FLOW_PAIRS = -1         # every LOS stage by the grid flow ...
    transport.JIT_ARCS = -1           # ... walked by the kernel
    order.SCAN_MAX = 0                # every stage ordered by the kernel
    cols = columns(make_scene(sample_grid("pyramid"), sample_grid("igloo"), SceneOptions()))
    out = {}
    for name in ("gss", "los"):
        seq = getattr(strat, name)(cols)
        moves = np.concatenate([seq.picks, seq.places, seq.stages[:, None]], axis=1).astype(np.int64)
        out[name] = hashlib.md5(moves.tobytes()).hexdigest()
    import pnpcam.plan.kernels as k
    out["jit"] = type(k._decompose_jit).__name__
    print(json.dumps(out))
''')


def _run(no_jit: bool) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PNPCAM_NO_JIT", None)
    if no_jit:
        env["PNPCAM_NO_JIT"] = "1"
    tests = str(Path(__file__).resolve().parent)
    out = subprocess.run([sys.executable, "-c", CHILD, tests], env=env, capture_output=True, text=True, timeout=300,
                         check=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def test_no_jit_plans_the_compiled_kernels_moves():
    plain, compiled = _run(True), _run(False)
    assert plain["jit"] == "function" and compiled["jit"] != "function"  # really uncompiled, really compiled
    assert plain["gss"] == compiled["gss"] and plain["los"] == compiled["los"]
