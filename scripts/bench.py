"""Benchmarks: the paper's Table 1 (56 transformations × 4 strategies), the Fig. 9 resolution
sweep, and the build/verify throughput.  Writes Markdown and CSV into docs/benchmarks/.

    python scripts/bench.py            # everything (~3 min on 2 cores)
    python scripts/bench.py --quick    # Table 1 only
    python scripts/bench.py --machine-time   # machine time of the job build chooses, default and --rotate (~5 min)
    python scripts/bench.py --throughput     # build and dry-run speed of the README-size jobs
    python scripts/bench.py --command [--runs 5]  # wall time of the whole `pnpcam build` command
    python scripts/bench.py --side-gap       # machine time against motion.side_margin_mm (~1 min)
    python scripts/bench.py --large [--baseline-pnpcam /tmp/base/.venv/bin/pnpcam] [--voxels 250000]
                                       # `pnpcam plan A B --voxels N -s S`, the installed command, new
                                       # and baseline side by side (scripts/bench_large.py)
    python scripts/bench.py --large-library --baseline b5e9e67 [--sizes 2400,25000,80000,250000]
                                       # LIBRARY CALL: planner.sequence in-process on per-mesh scenes
                                       # (RasterSpec(voxels=n) each, not the command's pair-wide
                                       # --voxels), four pairs (--only base|new; docs/benchmarks/large.jsonl)
"""

from __future__ import annotations

import csv
import dataclasses
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from pnpcam.console import blas_one_thread

blas_one_thread()  # as the pnpcam command starts: BLAS with one thread, so build uses two cores

import numpy as np

from pnpcam.job import build_job
from pnpcam.machine.profile import load_profile
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.model import Sequence
from pnpcam.plan.planner import assemble, columns, sequence
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.plan.strategies import gos
from pnpcam.resources import SAMPLE_NAMES, bundled_sample
from pnpcam.verify.simulate import verify_program
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.io import RasterSpec, read_mesh, voxelize

R = TypeVar("R")
OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks"
#: the three README-size jobs of the machine-time, lateral-gap and command benchmarks
README_JOBS = (("wall", "pyramid"), ("castle", "starfish"), ("eiger", "stairs"))


def sample_grid(name: str) -> VoxelGrid:
    """A bundled sample rasterized at the 10 mm pitch every benchmark here uses."""
    return voxelize(read_mesh(bundled_sample(name)), RasterSpec(pitch_mm=10.0))


def timed(f: Callable[..., R], *a: Any) -> tuple[R, float]:
    """``(f(*a), wall seconds)``."""
    t = time.perf_counter()
    r = f(*a)
    return r, time.perf_counter() - t


def table1() -> None:
    grids = {n: sample_grid(n) for n in SAMPLE_NAMES}
    rows: list[dict[str, Any]] = []
    for a in SAMPLE_NAMES:
        for b in SAMPLE_NAMES:
            if a == b:
                continue
            scene = make_scene(grids[a], grids[b], SceneOptions())
            g, tg = timed(gos, columns(scene))
            row: dict[str, Any] = {"source": a, "destination": b, "pairs": len(g.sequence), "gos_cost": g.lower_bound,
                   "gos_feasible": g.sequence.feasible, "gos_s": tg}
            for s in ("los", "gss", "rss", "opt"):
                seq, ts = timed(sequence, scene, s, 0)
                row[f"{s}_cost"], row[f"{s}_s"] = seq.cost, ts
            rows.append(row)
            print(f"{a:>8s} -> {b:<8s} {row['pairs']:5d} pairs  GOS {row['gos_cost']:6d} ({tg:.3f} s)  "
                  f"LOS {row['los_cost']:6d} ({row['los_s']:.3f} s)  GSS {row['gss_cost']:6d}  RSS {row['rss_cost']:6d}",
                  flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with (OUT / "table1.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    gaps = np.array([r["los_cost"] / r["gos_cost"] - 1 for r in rows]) * 100
    lines = ["# Table 1 reproduction (56 transformations, ~2,400 parts each, 10 mm pitch)", "",
             "Costs in voxel units (Eq. 1); times are sequencing only, one core of this machine.", "",
             "| source | destination | pairs | GOS | LOS | GSS | RSS | OPT | LOS−GOS % | GOS s | LOS s | GSS s | RSS s | OPT s |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r, gp in zip(rows, gaps, strict=True):
        lines.append(f"| {r['source']} | {r['destination']} | {r['pairs']} | {r['gos_cost']} | {r['los_cost']} | "
                     f"{r['gss_cost']} | {r['rss_cost']} | {r['opt_cost']} | {gp:.2f} | {r['gos_s']:.3f} | {r['los_s']:.3f} | "
                     f"{r['gss_s']:.3f} | {r['rss_s']:.3f} | {r['opt_s']:.3f} |")
    order_ok = sum(r["gos_cost"] <= r["los_cost"] <= r["rss_cost"] for r in rows)
    lines += ["", f"LOS − GOS: mean {gaps.mean():.2f} %, max {gaps.max():.2f} % "
              f"({sum(gaps <= 3)} of 56 within 3 %); GOS ≤ LOS ≤ RSS in {order_ok} of 56.",
              f"Max time: GOS {max(r['gos_s'] for r in rows):.3f} s, LOS {max(r['los_s'] for r in rows):.3f} s, "
              f"GSS {max(r['gss_s'] for r in rows):.3f} s, RSS {max(r['rss_s'] for r in rows):.3f} s.",
              f"GOS assignments with a feasible order: {sum(r['gos_feasible'] for r in rows)} of 56.",
              f"OPT = GOS cost in {sum(r['opt_cost'] == r['gos_cost'] for r in rows)} of 56, always feasible; "
              f"max OPT time {max(r['opt_s'] for r in rows):.3f} s."]
    (OUT / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-3:]))


def sweep() -> None:
    src, dst = read_mesh(bundled_sample("starfish")), read_mesh(bundled_sample("castle"))
    times: list[tuple[int, list[float | None]]] = []
    lines = ["# Resolution sweep (paper Fig. 9): starfish -> castle", "",
             "| parts (target) | pairs | GOS cost | GOS s | LOS cost | LOS s | GSS cost | GSS s | RSS cost | RSS s | OPT cost | OPT s |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n in (1000, 2400, 5000, 10000, 25000):
        scene = make_scene(voxelize(src, RasterSpec(voxels=n)), voxelize(dst, RasterSpec(voxels=n)), SceneOptions())
        cols = columns(scene)
        cells = []
        pairs = scene.n_movers + len(scene.stock_initial)
        if pairs <= 6000:
            g, tg = timed(gos, cols)
            cells += [str(g.lower_bound), f"{tg:.3f}"]
        else:
            cells += ["—", "—"]
        for s in ("los", "gss", "rss", "opt"):
            seq, ts = timed(sequence, scene, s, 0)
            cells += [str(seq.cost), f"{ts:.3f}"]
        lines.append(f"| {n} | {pairs} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
        times.append((pairs, [None if c == "—" else float(c) for c in cells[1::2]]))
    lines += ["", "— : skipped (GOS's dense n×n assignment; see docs/algorithms.md).",
              "OPT's cost is the GOS lower bound at every size (computed by the column flow)."]
    (OUT / "sweep.md").write_text("\n".join(lines) + "\n")
    plot_times(times, ("GOS", "LOS", "GSS", "RSS", "OPT"), OUT / "sweep-time.png")


def plot_times(times: list[tuple[int, list[float | None]]], names: tuple[str, ...], out: Path) -> None:
    """Log-log time against pairs per strategy, with a slope-1 (linear) guide (Pillow)."""
    import math

    from pnpcam.render.isometric import pillow

    image, image_draw, image_font = pillow()
    w, h, m = 640, 420, 60
    img = image.new("RGB", (w, h), (255, 255, 255))
    d = image_draw.Draw(img)
    font = image_font.load_default()
    xs = [math.log10(p) for p, _ in times]
    ys = [math.log10(t) for _, ts in times for t in ts if t]
    x0, x1, y0, y1 = min(xs) - 0.05, max(xs) + 0.05, min(ys) - 0.2, max(ys) + 0.2

    def px(p: float, t: float) -> tuple[float, float]:
        return (m + (math.log10(p) - x0) / (x1 - x0) * (w - 2 * m), h - m - (math.log10(t) - y0) / (y1 - y0) * (h - 2 * m))

    d.rectangle([m, m, w - m, h - m], outline=(0, 0, 0))
    for e in range(math.ceil(y0), math.floor(y1) + 1):
        y = px(times[0][0], 10.0**e)[1]
        d.line([m, y, w - m, y], fill=(225, 225, 225))
        d.text((8, y - 6), f"{10.0**e:g} s", fill=(0, 0, 0), font=font)
    for p, _ in times:
        x = px(p, 10.0**y0)[0]
        d.text((x - 14, h - m + 6), f"{p:,}", fill=(0, 0, 0), font=font)
    colours = [(120, 120, 120), (215, 60, 50), (60, 140, 200), (60, 170, 80), (150, 80, 180)]
    for k, (name, col) in enumerate(zip(names, colours, strict=True)):
        pts = [px(p, t) for p, ts in times if (t := ts[k])]
        if len(pts) > 1:
            d.line(pts, fill=col, width=2)
        for x, y in pts:
            d.ellipse([x - 3, y - 3, x + 3, y + 3], fill=col)
        d.text((w - m + 6, m + 14 * k), name, fill=col, font=font)
    p_lo, p_hi = times[0][0], times[-1][0]
    t_lo = times[0][1][1] or 1e-3  # LOS at the smallest size: the linear guide starts there
    d.line([px(p_lo, t_lo), px(p_hi, t_lo * p_hi / p_lo)], fill=(0, 0, 0), width=1)
    d.text((m + 6, m + 6), "time per strategy vs M-V pairs (log-log); black: linear from LOS's first point",
           fill=(0, 0, 0), font=font)
    img.save(out)


def throughput() -> None:
    prof = load_profile("grbl-gantry-paper")
    prof = dataclasses.replace(prof, envelope_mm=((0.0, 3000.0), (0.0, 3000.0), (0.0, 600.0)))
    # 100,000 moves: a 50 × 50 × 40 block shuttled 55 cells along x, column by column
    w, h = 50, 40
    src = np.zeros((105, w, h), bool)
    src[:w] = True
    dst = np.zeros_like(src)
    dst[55:] = True
    from pnpcam.voxel.grid import VoxelGrid

    scene = make_scene(VoxelGrid(src, 10.0, "block").cropped(), VoxelGrid(dst, 10.0, "block2"),
                       SceneOptions(align=False))
    picks, places = [], []
    for i in range(w):
        for j in range(w):
            for k in range(h - 1, -1, -1):
                picks.append((i, j, k))
                places.append((i + 55, j, h - 1 - k))
    p_arr, q_arr = np.array(picks), np.array(places)
    seq = Sequence(p_arr, q_arr, np.arange(1, len(p_arr) + 1), pair_costs(p_arr, q_arr, scene.z_max))
    plan = assemble(scene, "los", 0, seq, None)
    prof = dataclasses.replace(prof, clearance_mm=(h + 2) * 10.0 + 20)
    job, tb = timed(build_job, plan, prof)
    rep, tv = timed(verify_program, job.program.text, prof, plan)
    assert rep.ok, rep.violations[:3]
    sample_scene = make_scene(sample_grid("wall"), sample_grid("pyramid"), SceneOptions())
    from pnpcam.plan.planner import plan as plan_fn

    t0 = time.perf_counter()
    small = plan_fn(sample_scene, "los")
    sj = build_job(small, load_profile("grbl-gantry-paper"))
    t_small = time.perf_counter() - t0
    lines = ["# Build and verify throughput", "",
             "| job | moves | G-code lines | build s (toolpath+timing+bound+post) | verify s | verify lines/s | timed chains |",
             "|---|---:|---:|---:|---:|---:|---:|",
             f"| wall -> pyramid (plan incl. GOS bound + build) | {small.n_moves} | {sj.program.n_lines} | {t_small:.2f} | — | — | {sj.timing.chains} |",
             f"| synthetic 100,000-move shuttle | {plan.n_moves} | {job.program.n_lines} | {tb:.2f} | {tv:.2f} | "
             f"{job.program.n_lines / tv:,.0f} | {job.timing.chains} |"]
    (OUT / "throughput.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def command_time(runs: int) -> None:
    """Wall time of the whole ``pnpcam build A B`` command (start-up, imports, reading and
    rasterizing, planning, the objective, the build, the dry run, the files) on the three
    README-size jobs, ``runs`` times each, on two cores and with ``PNPCAM_WORKERS=1``.

    As a user runs it: with Python's bytecode cache (``pip install .``, as the README installs,
    byte-compiles the package; an editable install writes ``__pycache__`` on the first run), so
    ``PYTHONDONTWRITEBYTECODE`` is dropped from the child's environment and one untimed run
    per job comes first.  With the variable set every run compiles pnpcam's ~80 modules again
    (+0.08-0.1 s)."""
    import re
    import shutil
    import statistics
    import subprocess
    import tempfile

    exe = shutil.which("pnpcam")
    if exe is None:
        raise SystemExit("the pnpcam command is not on PATH: install the project first (README)")
    lines = ["# The `pnpcam build` command's wall time (default machine grbl-gantry, objective time)", "",
             f"{runs} runs each after an untimed one, wall clock of the whole process (`time.perf_counter` round "
             f"`subprocess.run`), with Python's bytecode cache as an installed pnpcam has it; {os.cpu_count()} CPUs.", "",
             "| job | moves | workers | median s | min s | max s |", "|---|---:|---|---:|---:|---:|"]
    base = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "job.gcode")
        for a, b in README_JOBS:
            subprocess.run([exe, "build", a, b, "-o", out, "--quiet"], check=True, capture_output=True, env=base)
            for label, env in (("2 (default)", {}), ("1 (`PNPCAM_WORKERS=1`)", {"PNPCAM_WORKERS": "1"})):
                times = []
                for _ in range(runs):
                    t0 = time.perf_counter()
                    res = subprocess.run([exe, "build", a, b, "-o", out, "--quiet"], check=True, capture_output=True,
                                         text=True, env={**base, **env})
                    times.append(time.perf_counter() - t0)
                found = re.search(r"(\d+) pairs \(moves\)", res.stdout)
                n = found.group(1) if found else "?"
                lines.append(f"| {a} -> {b} | {n} | {label} | {statistics.median(times):.2f} | {min(times):.2f} | {max(times):.2f} |")
                print(lines[-1], flush=True)
    (OUT / "command.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def machine_time() -> None:
    """Estimated machine time of the three README-size jobs as ``build`` chooses them, default and
    ``--rotate``, against 0.2.0's adaptive LOS; every program verified (scripts/bench_machine_time.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_machine_time import machine_time as table

    table(README_JOBS, sample_grid, OUT / "machine-time.md")


def side_gap() -> None:
    """What the lateral gap costs: the default LOS programs of the three README-size jobs built
    with ``motion.side_margin_mm`` = 1 (grbl-gantry), 0.5, 0.1 and 0 mm, against 0.2.0's adaptive
    LOS; every program verified on its own profile, and the 0 mm programs checked again with a
    0.01 mm gap (what they pass flush against)."""
    from pnpcam.machine.profile import TimingModel
    from pnpcam.order.objective import fastest
    from pnpcam.plan.planner import plan as plan_fn

    stop = TimingModel("stop", 0.01, 5.0, "0.2.0 timing")
    adaptive = load_profile("grbl-gantry-adaptive")
    fast = load_profile("grbl-gantry")
    gaps = (1.0, 0.5, 0.1, 0.0)
    lines = ["# Machine time against the lateral gap (`motion.side_margin_mm`), LOS, objective time", "",
             "grbl-gantry with only `side_margin_mm` changed; % against 0.2.0's adaptive LOS (rest at every vertex), "
             "the issue 10 mark is -35 %. Every program verified on its own profile. *flush*: the 0 mm program "
             "verified with a 0.01 mm gap and no clearance above — its segments that pass beside a column lower than "
             "that column's top (the carried part or the gripper face to face with it, 0 mm apart), and the moves "
             "they are in.", "",
             "| job | 0.2.0 adaptive | " + " | ".join(f"gap {g:g} mm" for g in gaps) + " | flush segments (moves) at 0 mm |",
             "|---|---:|" + "---:|" * len(gaps) + "---:|"]
    for a, b in README_JOBS:
        pl = plan_fn(make_scene(sample_grid(a), sample_grid(b), SceneOptions()), "los")
        t0 = build_job(pl, dataclasses.replace(adaptive, timing=stop)).timing.total_s
        cells = []
        flush = ""
        for g in gaps:
            prof = dataclasses.replace(fast, side_margin_mm=g)
            choice = fastest(pl, prof)
            job = build_job(choice.plan, prof, (), choice.toolpath, choice.timing, choice.time_bound)
            assert verify_program(job.program.text, prof, choice.plan).ok
            t = job.timing.total_s
            cells.append(f"{t / 3600:.2f} h ({(t / t0 - 1) * 100:+.1f} %)")
            if g == 0.0:
                # a 0.01 mm gap and no clearance above: what passes beside a column lower than its top
                rep = verify_program(job.program.text, dataclasses.replace(prof, side_margin_mm=0.01, clearance_margin_mm=0.0),
                                     choice.plan)
                flush = f"{len(rep.violations):,} ({len({v.move for v in rep.violations}):,} of {pl.n_moves})"
        lines.append(f"| {a} -> {b} | {t0 / 3600:.2f} h | " + " | ".join(cells) + f" | {flush} |")
        print(lines[-1], flush=True)
    (OUT / "side-gap.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _arg(name: str, default: str) -> str:
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


if __name__ == "__main__":
    if "--machine-time" in sys.argv:
        machine_time()
    elif "--command" in sys.argv:
        command_time(int(_arg("--runs", "5")))
    elif "--side-gap" in sys.argv:
        side_gap()
    elif "--throughput" in sys.argv:
        throughput()
    elif "--help" in sys.argv or "-h" in sys.argv:
        print(__doc__)
    elif "--large" in sys.argv:
        from bench_large import main as command_large

        command_large([a for a in sys.argv[1:] if a != "--large"])
    elif "--large-library" in sys.argv:
        from bench_large_library import large_sweep

        large_sweep([int(x) for x in _arg("--sizes", "2400,25000,80000,250000").split(",")],
                    _arg("--baseline", "") or None, float(_arg("--cap", "900")),
                    Path(_arg("--results", str(OUT / "large.jsonl"))), _arg("--only", ""))
    else:
        table1()
        if "--quick" not in sys.argv:
            sweep()
            throughput()
            machine_time()
