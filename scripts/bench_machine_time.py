"""``python scripts/bench.py --machine-time``: the estimated machine time of the three README-size
jobs as ``build`` chooses them (placement, orientation and strategy by time,
:mod:`pnpcam.order.jobchoice`), against 0.2.0's adaptive LOS, every program verified in the same
run; the lower bound of the kept plan and the lowest bound over every candidate placement and
strategy; and where the kept programs' time goes against their bound (:func:`breakdown`: per
travel kind the estimate, the same path at the velocity limits with no acceleration, and the
bound; the travels furthest from their bound).  Writes docs/benchmarks/machine-time.md.  (Run it through bench.py, which starts BLAS
with one thread as the command does.)"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pnpcam.job import build_job
from pnpcam.machine.profile import load_profile
from pnpcam.order.jobchoice import JobChoice, choose_job, placements
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.timing.bound import _approach_s, machine_time_lower_bound, travel_bounds_s
from pnpcam.toolpath.ops import DWELL, FEED, RAPID, VAC_OFF, VAC_ON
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


def breakdown(label: str, jc: JobChoice) -> tuple[str, list[str]]:
    """Where the kept program's time goes against its plan's bound: a table row per job (s) of the
    dwells and vertical approaches, the carried and the empty travels (each: the estimate, the
    same path with every segment at the velocity limits and no acceleration, and the bound), and
    the five travels furthest above their bound (what they do)."""
    prof = load_profile("grbl-gantry")
    assert jc.choice is not None
    tp, tm, p = jc.choice.toolpath, jc.choice.timing, jc.plan
    n = 2 * p.n_moves
    vac = (tp.kind == VAC_ON) | (tp.kind == VAC_OFF)
    travel = np.cumsum(vac) - vac  # travel k: the ops before the k-th vacuum switch (even: empty, odd: carried)
    pos = tp.resolved_positions((0.0, 0.0, prof.clearance_mm))
    d = np.abs(np.diff(np.vstack([[0.0, 0.0, prof.clearance_mm], pos]), axis=0))
    v = np.asarray(prof.limits.max_velocity_mm_s)
    at_v = np.max(d / v, axis=1)  # the segment at the velocity limits
    feed = tp.feed_mm_min > 0
    at_v[feed] = np.maximum(at_v[feed], np.linalg.norm(d[feed], axis=1) / (tp.feed_mm_min[feed] / 60.0))
    motion = (tp.kind == RAPID) | (tp.kind == FEED)
    est = np.bincount(travel[motion], weights=tm.dur_s[motion], minlength=n)
    vel = np.bincount(travel[motion], weights=at_v[motion], minlength=n)
    carried, empty = travel_bounds_s(p, prof)
    ap = _approach_s(prof.approach_mm, min(prof.approach_feed_mm_min / 60.0, v[2]), prof.limits.max_accel_mm_s2[2])
    bound = np.full(n, np.nan)
    bound[1::2], bound[2::2] = carried + ap, empty + ap
    tb = machine_time_lower_bound(p, prof)
    dwell = float(tm.dur_s[tp.kind == DWELL].sum())
    fixed_b = tb.fixed_s - 2 * p.n_moves * ap  # the dwells (the approaches are in the travels here)
    c, e = slice(1, None, 2), slice(2, None, 2)
    gap = est - bound
    gap[0] = -np.inf  # the first travel comes from the clearance plane: no bound
    row = (f"| {label} | {dwell:.0f} / {fixed_b:.0f} | {est[c].sum():.0f} / {vel[c].sum():.0f} / {np.nansum(bound[c]):.0f} | "
           f"{est[e].sum():.0f} / {vel[e].sum():.0f} / {np.nansum(bound[e]):.0f} | "
           f"{tm.total_s - tb.total_s - est[0]:.0f} | {(est - vel)[1:].sum():.0f} | {(vel - bound)[1:].sum():.0f} |")
    seq, worst = p.sequence, []
    for t in np.argsort(-gap)[:5].tolist():
        m = t // 2
        a_, b_ = (seq.picks[m], seq.places[m]) if t % 2 else (seq.places[m - 1], seq.picks[m])
        k = np.nonzero(motion & (travel == t))[0]
        worst.append(f"{label}: travel {t} ({'carried' if t % 2 else 'empty'} {a_.tolist()} -> {b_.tolist()}): "
                     f"{est[t]:.2f} s against {bound[t]:.2f} s bound ({vel[t]:.2f} s at the velocity limits), "
                     f"{len(k)} segments, Z {d[k, 2].sum():.0f} mm, XY {np.max(d[k, :2], axis=1).sum():.0f} mm")
    return row, worst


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
    split: list[str] = []
    worst: list[str] = []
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
            r, w = breakdown(f"{a} -> {b} {label}", jc)
            split.append(r)
            worst += w
    lines += ["", "Where the time goes (s): estimate / the same path at the velocity limits, no acceleration / "
              "bound; the approaches (the last approach_mm of each descent) are in the travels", "",
              "| job | dwells: estimate / bound | carried travels | empty travels | estimate - bound "
              "(after the first travel) | of it, acceleration (estimate - at velocity limits) | of it, path "
              "(at velocity limits - bound) |", "|---|---:|---:|---:|---:|---:|---:|", *split, "",
              "Travels furthest above their bound:", "", *[f"- {w}" for w in worst]]
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
