"""Pick sensing figures (issue 23): the wall time the vacuum switch adds to each pick, and to a
whole job, against the machine time.

Streams a sample job (``pyramid`` -> ``igloo``) through ``pnpcam stream`` to the fake controller
of the tests (pty, in this process), once with the plain profile and once with its sensing twin
(``grbl-gantry`` / ``grbl-gantry-sensor``, ``marlin-xyz`` / ``marlin-xyz-sensor``), every grip
holding.  The fake runs motion and dwells at ``--scale`` real s per machine s (1 = real time;
the default 0.01 keeps a run of the 407-move job near half a minute).  Per move, the wall time from one vacuum-on to the
next is taken from the fake's own clock; the table gives the median over the job of the
difference sensing on - off, paired by move, over ``--repeat`` interleaved runs.

The added time is a round trip on the link and the streamer's work (and, on Marlin, the stop
before the descent onto the place): it does not scale with ``--scale``.  So the whole-job
overhead is that added time per pick times the picks, against the job's machine time in real
time (the estimate of ``build``).  On Marlin and Klipper the descent onto each place waits for
the switch, so the machine comes to rest above the place: that machine time is taken from the
profile's timing model (the toolpath timed with a rest there, against as built).

Run: ``python scripts/bench_sense.py`` (about two minutes). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from click.testing import CliRunner
from fake_controllers import FakeController
from jobs import sample_job

from pnpcam.cli import main
from pnpcam.plan.planner import plan_to_dict

PAIRS = {"grbl": ("grbl-gantry", "grbl-gantry-sensor"), "marlin": ("marlin-xyz", "marlin-xyz-sensor")}


def the_job(machine: str, tiny: bool):  # type: ignore[no-untyped-def]
    from jobs import tiny_job

    return tiny_job(machine) if tiny else sample_job(machine, "pyramid", "igloo")


def run(kind: str, machine: str, scale: float, d: Path, tiny: bool = False) -> list[float]:
    """Wall time (s) from each vacuum-on to the next one, over one streamed job."""
    job = the_job(machine, tiny)
    prog = d / f"{machine}.gcode"
    prog.write_text(job.program.text)
    (d / f"{machine}.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    for old in d.glob("*.stream.json"):
        old.unlink()
    fake = FakeController(kind, time_scale=scale)
    fake.start()
    try:
        r = CliRunner().invoke(main, ["stream", str(prog), "--port", fake.path, "--machine", machine,
                                      "--startup-wait", "0", "--timeout", "30", "--no-preflight", "-q"])
        if r.exit_code != 0:
            raise SystemExit(r.output)
        ons = [e.t_s for e in fake.executed if e.kind == "vacuum_on"]
    finally:
        fake.close()
    return [b - a for a, b in itertools.pairwise(ons)]


def rest_before_place_s(machine: str) -> float:
    """Machine time the stop before the descent onto each place adds (Marlin, Klipper: the
    streamer holds the descent until the switch was read), from the profile's timing model: the
    job's toolpath timed as built and with a rest (a zero dwell, where the planner's chains end)
    before the last motion of each place."""
    import dataclasses

    import numpy as np

    from pnpcam.job import start_position
    from pnpcam.machine.profile import load_profile
    from pnpcam.timing.ruckig_timing import time_toolpath
    from pnpcam.toolpath.ops import DWELL, FEED, RAPID, VAC_OFF

    prof = load_profile(machine)
    job = sample_job(machine, "pyramid", "igloo")
    tp = job.toolpath
    at = [max(t for t in range(i) if tp.kind[t] in (RAPID, FEED)) for i in np.flatnonzero(tp.kind == VAC_OFF)]
    idx = np.array(at)
    nan3 = np.full((len(idx), 3), np.nan)
    rest = dataclasses.replace(
        tp, kind=np.insert(tp.kind, idx, DWELL).astype(np.int8), xyz_mm=np.insert(tp.xyz_mm, idx, nan3, axis=0),
        feed_mm_min=np.insert(tp.feed_mm_min, idx, 0.0), dwell_s=np.insert(tp.dwell_s, idx, 0.0),
        move=np.insert(tp.move, idx, tp.move[idx]).astype(np.int32))
    start = start_position(prof)
    return time_toolpath(rest, prof, start).total_s - time_toolpath(tp, prof, start).total_s


def main_() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--scale", type=float, default=0.01)
    ap.add_argument("--kinds", default="grbl,marlin")
    ap.add_argument("--tiny", action="store_true", help="the tests' 2-move job (for --scale 1: real-time dwells)")
    a = ap.parse_args()
    print("| firmware | picks | machine time (est.) | added wall time per pick (median) | whole job overhead | "
          "rest before the place, per pick (of the machine time) |")
    print("|---|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as td:
        d = Path(td)
        for kind in a.kinds.split(","):
            plain, sensing = PAIRS[kind]
            added: list[float] = []
            for _ in range(a.repeat):
                off = run(kind, plain, a.scale, d, a.tiny)
                on = run(kind, sensing, a.scale, d, a.tiny)
                added += [y - x for x, y in zip(off, on, strict=True)]
            med = statistics.median(added)
            job = the_job(sensing, a.tiny)
            n, total = job.plan.n_moves, job.timing.total_s
            rest = rest_before_place_s(sensing) if kind != "grbl" and not a.tiny else 0.0
            print(f"| {kind} ({sensing}) | {n} | {total:.0f} s | {med * 1000:.1f} ms | "
                  f"{med * n / total * 100:.2f} % | {rest / n * 1000:.0f} ms ({rest / total * 100:.2f} %) |")


if __name__ == "__main__":
    main_()
