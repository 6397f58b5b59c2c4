"""``python scripts/bench.py --machine-time``: the estimated machine time of the three README-size
jobs as ``build`` chooses them (placement, orientation and strategy by time,
:mod:`pnpcam.order.jobchoice`), against 0.2.0's adaptive LOS, every program verified in the same
run; the lower bound of the kept plan and the lowest bound over every candidate placement and
strategy.  Writes docs/benchmarks/machine-time.md.  (Run it through bench.py, which starts BLAS
with one thread as the command does.)"""

from __future__ import annotations

import time
from pathlib import Path

from pnpcam.job import build_job
from pnpcam.machine.profile import load_profile
from pnpcam.order.jobchoice import JobChoice, choose_job, placements
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.timing.bound import machine_time_lower_bound
from pnpcam.verify.simulate import verify_program
from pnpcam.voxel.grid import VoxelGrid

#: 0.2.0's adaptive LOS machine time (h) of the README jobs, as 0.2.0 estimated it (docs/benchmarks.md)
BASELINE_H = {("wall", "pyramid"): 6.27, ("castle", "starfish"): 3.92, ("eiger", "stairs"): 3.96}


def _lowest_bound_s(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, rotate: bool) -> tuple[float, str]:
    """The least machine-time lower bound over every placement ``build`` scores (with ``rotate``
    the turned ones too) planned with LOS and with OPT, and where it is (the kept plan's own
    bound is taken in by :func:`_row`)."""
    prof = load_profile("grbl-gantry")
    best = (float("inf"), "")
    for pl, sc in placements(source, dest, sopts, (0, 1, 2, 3) if rotate else (0,)):
        for st in ("los", "opt"):
            b = machine_time_lower_bound(plan(sc, st), prof).total_s
            if b < best[0]:
                best = (b, f"{st.upper()} shift {list(pl.alignment.shift)}" + (f" {90 * pl.turn}°" if pl.turn else ""))
    return best


def _row(a: str, b: str, jc: JobChoice, secs: float, lowest: tuple[float, str]) -> str:
    prof = load_profile("grbl-gantry")
    assert jc.choice is not None
    job = build_job(jc.plan, prof, (), jc.choice.toolpath, jc.choice.timing, jc.choice.time_bound)
    rep = verify_program(job.program.text, prof, jc.plan)
    assert rep.ok, rep.violations[:3]
    t = job.timing.total_s
    bound = job.time_bound.total_s
    if bound < lowest[0]:  # the kept sequence (a re-pairing, stages by time) is a candidate too
        lowest = (bound, "the kept plan")
    base = BASELINE_H[(a, b)] * 3600
    pl = jc.placement
    where = ("paper's" if pl.paper else f"{list(pl.alignment.shift)}") + (f", {90 * pl.turn}°" if pl.turn else "")
    return (f"| {where} | {jc.plan.strategy.upper()} ({jc.choice.kept.split(': ')[-1]}) | {jc.plan.n_moves} | "
            f"**{t / 3600:.3f} h** | {(t / base - 1) * 100:+.1f} % | {bound / 3600:.3f} h | {t / bound:.3f} | "
            f"{lowest[0] / 3600:.3f} h ({lowest[1]}) | {t / lowest[0]:.3f} | yes ({rep.picks} picks) | {secs:.2f} |")


def machine_time(jobs: tuple[tuple[str, str], ...], grid: object, out: Path) -> None:
    """The table of the module docstring (``grid``: the sample loader of bench.py)."""
    prof = load_profile("grbl-gantry")
    adaptive = load_profile("grbl-gantry-adaptive")
    sopts = SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)
    lines = ["# Estimated machine time: the job chosen by time (grbl-gantry: X/Y 100 mm/s 500 mm/s², "
             "Z 30 mm/s 200 mm/s², margins 4 mm up, 1 mm beside)", "",
             "| job | build | 0.2.0 adaptive LOS | adaptive LOS now (1 mm side gap kept) | placement | strategy (kept sequence) "
             "| moves | estimate | vs 0.2.0 | lower bound of the kept plan | estimate / bound | lowest bound, all "
             "candidates | estimate / lowest | verified | choose + build s |",
             "|---|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for a, b in jobs:
        s, d = grid(a), grid(b)  # type: ignore[operator]
        paper_los = plan(make_scene(s, d, SceneOptions(stock=adaptive.stock, pitch_mm=adaptive.part_mm)), "los")
        ad = build_job(paper_los, adaptive)
        assert verify_program(ad.program.text, adaptive, paper_los).ok
        for label, rotate in (("default", False), ("`--rotate`", True)):
            t0 = time.perf_counter()
            jc = choose_job(s, d, sopts, prof, ("los", "opt"), True, rotate)
            secs = time.perf_counter() - t0
            lowest = _lowest_bound_s(s, d, sopts, rotate)
            lines.append(f"| {a} -> {b} | {label} | {BASELINE_H[(a, b)]:.2f} h | {ad.timing.total_s / 3600:.2f} h "
                         + _row(a, b, jc, secs, lowest))
            print(lines[-1], flush=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
