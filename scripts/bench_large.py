"""Large plans timed as the user runs them: ``pnpcam plan A B --voxels N -s S``, the installed
command, as a subprocess — for this version and a baseline (0.2.0) in the same run.

    python scripts/bench.py --large [--voxels 250000] [--pairs castle,igloo/starfish,eiger]
        [--pnpcam PATH] [--baseline-pnpcam PATH] [--cap 600] [--results FILE]

``--pnpcam`` defaults to ``shutil.which("pnpcam")`` (the venv's entry point); the baseline is
another install's entry point, e.g. 0.2.0 in its own venv::

    git worktree add /tmp/base ed2cba2   # "Release 0.2.0"
    python -m venv /tmp/base/.venv && /tmp/base/.venv/bin/pip install -q /tmp/base

Per pair, strategy and version, one run of the command (new and baseline one after the other):

* planner time from what the command prints: ``planner time: sequence X s, lower bound Y s``
  (this version), ``compute X ms`` (0.2.0 prints the sequence's time only);
* wall time of the whole command (start-up, reading, rasterizing, aligning, planning);
* peak memory: the child's ``ru_maxrss`` (``os.wait4``), the whole command's peak resident set;
* the pairs, cost and lower bound it printed (``--voxels`` means one pitch for the pair since
  0.3; 0.2.0 scales each mesh to N parts, so its jobs differ: the pairs column says by how much).

The ``bound`` row is the lower bound the command computes after the sequence (the column flow),
as printed in the ``rss`` run; ``-s gos`` is refused at these sizes (its 16,000-pair limit).
One warm-up run (``--voxels 25000``) per strategy first compiles the numba kernels into their
cache, as a user's first large plan does once per install.  Rows go to ``--results`` (JSON
lines), the table to ``docs/benchmarks/command-large.md``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks"
STRATEGIES = ("opt", "los", "gss", "rss")
#: the scale issue's budgets at 250,000 parts: planner seconds, and peak memory
BUDGET_S = {"bound": 3.0, "opt": 10.0, "los": 20.0, "gss": 10.0, "rss": 2.0}
BUDGET_MB = 1000.0


def load() -> str:
    """``uptime``'s load averages, e.g. ``"1.93, 2.10, 2.05"``."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def run_measured(exe: str, args: list[str], cap_s: float) -> dict[str, object]:
    """Run ``exe args`` in a fresh directory: wall seconds, exit code, output and the child's
    own peak resident set (``os.wait4``'s ``ru_maxrss``, MB); ``capped_s`` after ``cap_s``."""
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        t0 = time.perf_counter()
        proc = subprocess.Popen([exe, *args], cwd=tmp, stdout=fo, stderr=fe, text=True)
        deadline = t0 + cap_s
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                os.wait4(proc.pid, 0)
                proc.returncode = -9
                return {"capped_s": cap_s}
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0)
        fe.seek(0)
        return {"wall_s": wall, "rc": proc.returncode, "peak_mb": ru.ru_maxrss / 1024, "stdout": fo.read(),
                "stderr": fe.read()[-2000:]}


def parse(stdout: str) -> dict[str, object]:
    """Planner time, pairs, cost and bound from ``pnpcam plan``'s summary."""
    out: dict[str, object] = {}
    if m := re.search(r"planner time: sequence ([\d.]+) s, lower bound ([\d.]+) s", stdout):
        out["seq_s"], out["bound_s"] = float(m.group(1)), float(m.group(2))
    elif m := re.search(r"compute ([\d.]+) ms", stdout):
        out["seq_s"] = float(m.group(1)) / 1000
    if m := re.search(r"strategy \w+: (\d+) pairs \(moves\) in (\d+) stages, cost (\d+)", stdout):
        out["pairs"], out["stages"], out["cost"] = int(m.group(1)), int(m.group(2)), int(m.group(3))
    if m := re.search(r"lower bound (\d+)", stdout):
        out["bound"] = int(m.group(1))
    return out


def bench(voxels: int, pairs: list[tuple[str, str]], exes: dict[str, str], cap_s: float, results: Path) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for impl, exe in exes.items():  # warm-up: numba's on-disk cache, as after a user's first large plan
        for s in STRATEGIES:
            run_measured(exe, ["plan", "starfish", "eiger", "--voxels", "25000", "-s", s, "-q"], cap_s)
        print(f"warmed up {impl} ({exe})", flush=True)
    for a, b in pairs:
        for s in STRATEGIES:
            for impl, exe in exes.items():
                args = ["plan", a, b, "--voxels", str(voxels), "-s", s, "-q"]
                before = load()
                r = run_measured(exe, args, cap_s)
                row: dict[str, object] = {"impl": impl, "pair": f"{a},{b}", "voxels": voxels, "strategy": s,
                                          "command": f"pnpcam {' '.join(args)}", "load_before": before,
                                          "load_after": load(), "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
                row.update({k: v for k, v in r.items() if k not in ("stdout", "stderr")})
                row.update(parse(str(r.get("stdout", ""))))
                if r.get("rc") not in (0, None):
                    row["error"] = str(r.get("stderr", "")).strip().splitlines()[-1:] or ["?"]
                rows.append(row)
                with results.open("a") as fh:
                    fh.write(json.dumps(row) + "\n")
                print(json.dumps(row), flush=True)
    return rows


def table(rows: list[dict[str, object]], voxels: int) -> list[str]:
    """The Markdown table: per pair and strategy, new and baseline side by side."""
    by = {(str(r["impl"]), str(r["pair"]), str(r["strategy"])): r for r in rows}
    pairs = list(dict.fromkeys(str(r["pair"]) for r in rows))

    def f(r: dict[str, object] | None, key: str, fmt: str = ".2f") -> str:
        if r is None:
            return "—"
        if "capped_s" in r:
            return f"> {r['capped_s']:g} s" if key in ("seq_s", "wall_s") else "—"
        v = r.get(key)
        return "—" if v is None else format(float(str(v)), fmt)

    lines = ["| pair | run | pairs new / 0.2.0 | planner s new | planner s 0.2.0 | budget s | met | wall s new | "
             "wall s 0.2.0 | peak MB new | peak MB 0.2.0 | load (1 min) |", "|---|---|---|---:|---:|---:|---|---:|---:|---:|---:|---|"]
    for pair in pairs:
        a, b = pair.split(",")
        for run in ("bound", *STRATEGIES):
            src = "rss" if run == "bound" else run
            new, base = by.get(("new", pair, src)), by.get(("base", pair, src))
            key = "bound_s" if run == "bound" else "seq_s"
            t = new.get(key) if new else None
            met = "—" if t is None else ("yes" if float(str(t)) <= BUDGET_S[run] else
                                         f"no (+{float(str(t)) - BUDGET_S[run]:.1f} s)")
            mem_ok = new is not None and float(str(new.get("peak_mb", 1e9))) <= BUDGET_MB
            np_ = f"{new.get('pairs', '—') if new else '—'} / {base.get('pairs', '—') if base else '—'}"
            lines.append(
                f"| {a} → {b} | {run}{' (from the rss run)' if run == 'bound' else ''} | {np_} | {f(new, key)} | "
                f"{'not printed' if run == 'bound' and base is not None else f(base, key)} | {BUDGET_S[run]:g} | "
                f"{met}{'' if mem_ok else ', memory over 1 GB'} | {f(new, 'wall_s')} | {f(base, 'wall_s')} | "
                f"{f(new, 'peak_mb', '.0f')} | {f(base, 'peak_mb', '.0f')} | "
                f"{str(new['load_before']).split(',')[0] if new else '—'} |")
    return lines


def main(argv: list[str]) -> None:
    def arg(name: str, default: str) -> str:
        return argv[argv.index(name) + 1] if name in argv else default

    voxels = int(arg("--voxels", "250000"))
    pairs = [(p.split(",")[0], p.split(",")[1]) for p in arg("--pairs", "castle,igloo/starfish,eiger").split("/")]
    new = arg("--pnpcam", shutil.which("pnpcam") or "")
    if not new:
        raise SystemExit("the pnpcam command is not on PATH: install the project first (README), or give --pnpcam")
    exes = {"new": new}
    if base := arg("--baseline-pnpcam", ""):
        exes["base"] = base
    results = Path(arg("--results", str(OUT / "command-large.jsonl")))
    t0 = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    rows = bench(voxels, pairs, exes, float(arg("--cap", "600")), results)
    versions = {k: subprocess.run([v, "--version"], capture_output=True, text=True).stdout.strip() for k, v in exes.items()}
    lines = [f"# `pnpcam plan A B --voxels {voxels:,} -s S`, the installed command", "",
             f"`python scripts/bench.py --large {' '.join(argv)}` ({t0} – {time.strftime('%H:%M UTC', time.gmtime())}; "
             f"{os.cpu_count()} CPUs shared with other sessions; load before each run in the last column).",
             "Versions: " + "; ".join(f"{k} `{exes[k]}` ({v})" for k, v in versions.items()) + ".", "",
             *table(rows, voxels), "",
             "planner s: the command's own figure (`planner time: sequence …` / 0.2.0's `compute … ms`); wall s: the",
             "whole command; peak MB: its `ru_maxrss`. Raw rows: [command-large.jsonl](command-large.jsonl)."]
    (OUT / "command-large.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])
