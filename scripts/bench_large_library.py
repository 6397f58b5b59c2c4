"""LIBRARY CALL benchmark (issue 11), kept as a record: ``planner.sequence`` / ``lower_bound``
in-process on scenes of each mesh rasterized to about N parts on its own (``RasterSpec(voxels=n)``
per mesh) — not the ``pnpcam plan`` command, whose ``--voxels`` sets one pitch for the pair
(``scripts/bench_large.py`` times the command).

    python scripts/bench.py --large-library --baseline b5e9e67 [--sizes 2400,25000,80000,250000] [--cap 900]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks"


LARGE_PAIRS = (("wall", "pyramid"), ("cube", "stairs"), ("castle", "igloo"), ("starfish", "eiger"))
LARGE_RUNS = ("bound", "los", "gss", "rss", "opt")


def _vm(key: str) -> int:
    """``VmRSS`` / ``VmHWM`` of this process, bytes (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {key} in /proc/self/status")


def large_child(pair: str, n: int, runs: list[str], cap_s: float) -> None:
    """One structure pair at one size, in its own process: every run timed, with the peak
    resident memory it added (``VmHWM`` reset through ``/proc/self/clear_refs`` before each
    run).  Prints one JSON line per run.  Imports ``pnpcam`` from ``sys.path`` — the code
    under test or, with ``PYTHONPATH``, a baseline checkout."""
    import hashlib
    import json
    import signal

    import pnpcam.plan.planner as planner
    from pnpcam.plan.scene import SceneOptions, make_scene
    from pnpcam.resources import bundled_sample
    from pnpcam.voxel.io import RasterSpec, read_mesh, voxelize

    a, b = pair.split(",")
    scene = make_scene(voxelize(read_mesh(bundled_sample(a)), RasterSpec(voxels=n)),
                       voxelize(read_mesh(bundled_sample(b)), RasterSpec(voxels=n)), SceneOptions())
    pairs = scene.n_movers + len(scene.stock_initial)

    def alarm(signum: int, frame: object) -> None:
        raise TimeoutError

    signal.signal(signal.SIGALRM, alarm)
    for run in runs:
        Path("/proc/self/clear_refs").write_text("5")
        rss0 = _vm("VmRSS")
        t0 = time.perf_counter()
        out: dict[str, object] = {"pair": pair, "n": n, "pairs": pairs, "run": run}
        signal.setitimer(signal.ITIMER_REAL, cap_s)
        try:
            if run == "bound":
                out["cost"] = planner.lower_bound(scene)
            else:
                seq = planner.sequence(scene, run, 0)
                out["cost"] = seq.cost
                out["stages"] = int(seq.stages.max(initial=0))
                stage_costs = np.bincount(seq.stages, weights=seq.costs).astype(np.int64)
                out["stage_costs_md5"] = hashlib.md5(stage_costs.tobytes()).hexdigest()
                moves = np.concatenate([seq.picks, seq.places], axis=1).astype(np.int64)
                out["moves_md5"] = hashlib.md5(moves.tobytes() + seq.costs.astype(np.int64).tobytes()).hexdigest()
            out["s"] = time.perf_counter() - t0
        except TimeoutError:
            out["s"] = None
            out["capped_s"] = cap_s
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        out["peak_mb"] = (_vm("VmHWM") - rss0) / 2**20
        print(json.dumps(out), flush=True)


def large_sweep(sizes: list[int], baseline: str | None, cap_s: float, results: Path, only: str = "") -> None:
    """LIBRARY CALL (not the command: ``--large`` times that): the resolution sweep on the four
    pairs at ``sizes`` target parts, each mesh rasterized to about that many parts on its own, for the code here and
    (``baseline``: a git revision, extracted with ``git archive``) for that revision, each
    (impl, pair, size) in a fresh ``nice`` process (``only``: just ``base`` or ``new``).  Rows go to ``results`` (JSON lines;
    rows already there are kept and not re-measured), the table to docs/benchmarks/large.md."""
    import json
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    done: list[dict[str, object]] = []
    if results.exists():
        done = [json.loads(x) for x in results.read_text().splitlines() if x.strip()]
    have = {(d["impl"], d["pair"], d["n"], d["run"]) for d in done}
    impls: list[tuple[str, str | None]] = [("new", None)]
    tmp = tempfile.TemporaryDirectory()
    if baseline:
        base_dir = Path(tmp.name) / "base"
        base_dir.mkdir()
        archive = subprocess.run(["git", "-C", str(root), "archive", baseline, "pnpcam"], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base_dir)], input=archive, check=True)
        for data in ("samples", "machines", "postprocessors"):  # found beside the package
            (base_dir / data).symlink_to(root / data)
        impls.insert(0, ("base", str(base_dir)))
    for n in sizes:
        for a, b in LARGE_PAIRS:
            for impl, path in impls:
                if only and impl != only:
                    continue
                runs = [r for r in LARGE_RUNS if (impl, f"{a},{b}", n, r) not in have]
                if not runs:
                    continue
                env = dict(__import__("os").environ)
                if path:
                    env["PYTHONPATH"] = path
                cmd = ["nice", sys.executable, str(Path(__file__).resolve()), "--large-child", f"{a},{b}", str(n),
                       ",".join(runs), str(cap_s)]
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(path if path else root))
                if proc.returncode != 0:
                    print(proc.stderr[-2000:], file=sys.stderr)
                for line in proc.stdout.splitlines():
                    row = json.loads(line)
                    row["impl"] = impl
                    done.append(row)
                    with results.open("a") as fh:
                        fh.write(json.dumps(row) + "\n")
                    s = "capped" if row["s"] is None else f"{row['s']:.2f} s"
                    print(f"{impl:4s} {a}->{b} {n:>7d} {row['run']:5s} {s:>10s} {row['peak_mb']:8.1f} MB  cost {row.get('cost')}",
                          flush=True)
    tmp.cleanup()
    write_large_table(done, sizes)


def write_large_table(rows: list[dict[str, object]], sizes: list[int]) -> None:
    """docs/benchmarks/large.md from the measured rows (time, peak MB, ratio base/new)."""
    import math

    by = {(str(r["impl"]), str(r["pair"]), int(str(r["n"])), str(r["run"])): r for r in rows}
    lines = ["# Large resolution sweep: four pairs up to 250,000 parts (LIBRARY CALL)", "",
             "`python scripts/bench.py --large-library --baseline b5e9e67` (2 cores, shared; every run `nice`d).",
             "Library calls (`planner.sequence` in-process) on per-mesh scenes, not the `pnpcam plan` command.",
             "Per pair and size, the baseline (pnpcam 0.2.0, extracted with `git archive`) and the new",
             "code run one after the other, each in a fresh process; a run's peak MB is the resident",
             "memory it added (VmHWM after resetting it, minus VmRSS before: heap reused from freed",
             "memory is not counted, fresh arrays are). speed-up = base s / new s; cost = : same total",
             "cost; moves: same moves and costs (md5), or the stage costs alone, or neither.", "",
             "| pair | parts | pairs | run | new s | new MB | base s | base MB | speed-up | cost = | moves |",
             "|---|---:|---:|---|---:|---:|---:|---:|---:|---|---|"]
    for a, b in LARGE_PAIRS:
        pair = f"{a},{b}"
        for n in sizes:
            for run in LARGE_RUNS:
                new, base = by.get(("new", pair, n, run)), by.get(("base", pair, n, run))
                if new is None:
                    continue

                def f(r: dict[str, object] | None, key: str, fmt: str) -> str:
                    if r is None:
                        return "—"
                    v = r.get(key)
                    if v is None:
                        return f"> {r.get('capped_s')}" if key == "s" else "—"
                    return format(float(str(v)), fmt)

                ns, bs = new.get("s"), base.get("s") if base else None
                ratio = f"{float(str(bs)) / float(str(ns)):.1f}×" if ns and bs else "—"
                same_cost = "—" if base is None or base.get("cost") is None else ("yes" if base["cost"] == new["cost"] else "no")
                if run == "bound" or base is None or "moves_md5" not in base:
                    same_moves = "—"
                elif base["moves_md5"] == new.get("moves_md5"):
                    same_moves = "same"
                elif base.get("stage_costs_md5") == new.get("stage_costs_md5"):
                    same_moves = "differs (stage costs same)"
                else:
                    same_moves = "differs"
                lines.append(f"| {a} → {b} | {n:,} | {int(str(new['pairs'])):,} | {run} | {f(new, 's', '.2f')} | "
                             f"{f(new, 'peak_mb', '.0f')} | {f(base, 's', '.2f')} | {f(base, 'peak_mb', '.0f')} | {ratio} | "
                             f"{same_cost} | {same_moves} |")
    # growth exponents (log-log least squares over the sizes measured) per pair and run
    lines += ["", "## Growth exponents (log-log slope of time against pairs, over the sizes above)", "",
              "| pair | " + " | ".join(f"{r} new" for r in LARGE_RUNS) + " | " + " | ".join(f"{r} base" for r in LARGE_RUNS) + " |",
              "|---|" + "---:|" * (2 * len(LARGE_RUNS))]
    for a, b in LARGE_PAIRS:
        pair = f"{a},{b}"
        cells = []
        for impl in ("new", "base"):
            for run in LARGE_RUNS:
                pts = [(math.log(int(str(r["pairs"]))), math.log(float(str(r["s"]))))
                       for n in sizes if (r := by.get((impl, pair, n, run))) is not None and r.get("s")]
                if len(pts) < 2:
                    cells.append("—")
                    continue
                mx = sum(p for p, _ in pts) / len(pts)
                my = sum(t for _, t in pts) / len(pts)
                slope = sum((p - mx) * (t - my) for p, t in pts) / sum((p - mx) ** 2 for p, _ in pts)
                cells.append(f"{slope:.2f}")
        lines.append(f"| {a} → {b} | " + " | ".join(cells) + " |")
    lines += large_goals(by, sizes)
    (OUT / "large.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


#: issue 11's goals at 250,000 parts: seconds per run, and growth exponents
GOAL_S = {"bound": 3.0, "opt": 10.0, "los": 20.0, "gss": 10.0, "rss": 2.0}
GOAL_EXP = {"bound": 1.3, "opt": 1.3, "los": 1.5}
GOAL_MB = 1024.0


def large_goals(by: dict[tuple[str, str, int, str], dict[str, object]], sizes: list[int]) -> list[str]:
    """The goal table at the largest size: ranges over the four pairs, met or not."""
    import math

    n = max(sizes)
    out = ["", f"## Goals at {n:,} parts (ranges over the four pairs)", "",
           "| run | new s | base s | speed-up | goal s | met | new peak MB (max) | base peak MB (max) | "
           "exponent new | goal | met |", "|---|---|---|---|---:|---|---:|---:|---|---:|---|"]
    for run in LARGE_RUNS:
        new = [by.get(("new", f"{a},{b}", n, run)) for a, b in LARGE_PAIRS]
        base = [by.get(("base", f"{a},{b}", n, run)) for a, b in LARGE_PAIRS]
        if any(r is None for r in new):
            continue
        ns = [float(str(r["s"])) if r and r.get("s") else math.inf for r in new]
        bs = [float(str(r["s"])) if r and r.get("s") else math.nan for r in base]
        ratios = [b / x for b, x in zip(bs, ns, strict=True) if not math.isnan(b)]
        exps = []
        for a, b in LARGE_PAIRS:
            pts = [(math.log(int(str(r["pairs"]))), math.log(float(str(r["s"]))))
                   for m in sizes if (r := by.get(("new", f"{a},{b}", m, run))) is not None and r.get("s")]
            if len(pts) >= 2:
                mx, my = sum(p for p, _ in pts) / len(pts), sum(t for _, t in pts) / len(pts)
                exps.append(sum((p - mx) * (t - my) for p, t in pts) / sum((p - mx) ** 2 for p, _ in pts))
        peak_new = max(float(str(r["peak_mb"])) for r in new if r)
        peak_base = max((float(str(r["peak_mb"])) for r in base if r), default=math.nan)
        goal_e = GOAL_EXP.get(run)
        out.append(
            f"| {run} | {min(ns):.2f}–{max(ns):.2f} | {min(bs):.2f}–{max(bs):.2f} | "
            f"{min(ratios, default=math.nan):.1f}–{max(ratios, default=math.nan):.1f}× | {GOAL_S[run]:g} | "
            f"{'yes' if max(ns) <= GOAL_S[run] else 'no'} | {peak_new:.0f} "
            f"({'≤' if peak_new <= GOAL_MB else '>'} 1 GB) | {peak_base:.0f} | "
            f"{min(exps, default=math.nan):.2f}–{max(exps, default=math.nan):.2f} | "
            f"{'—' if goal_e is None else goal_e} | "
            f"{'—' if goal_e is None else ('yes' if exps and max(exps) <= goal_e else 'no')} |")
    return out



if __name__ == "__main__":
    if "--large-child" in sys.argv:
        i = sys.argv.index("--large-child")
        large_child(sys.argv[i + 1], int(sys.argv[i + 2]), sys.argv[i + 3].split(","), float(sys.argv[i + 4]))
