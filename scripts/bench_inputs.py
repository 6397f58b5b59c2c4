"""Figures for issue 9: how fast and how lean the size guards refuse, and how close
``--voxels N`` (one pitch for the pair) comes to N.

Run: ``python scripts/bench_inputs.py``.  Each guard case runs in its own Python process so
its peak memory is its own; time is measured inside the process from the command's start to
its exit (imports excluded and reported as the baseline memory).
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

CHILD = r"""
import json, resource, sys, time, io, contextlib
import pnpcam.cli, pnpcam.cli.build, trimesh, scipy.fft, scipy.optimize  # baseline imports
import pnpcam.pipeline
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
err = io.StringIO()
t0 = time.perf_counter()
code = 0
with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
    try:
        pnpcam.cli.main(sys.argv[1:], standalone_mode=False)
    except SystemExit as exc:
        code = exc.code
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
msg = [l for l in err.getvalue().splitlines() if l.startswith("pnpcam: error")]
print(json.dumps({"code": code, "s": dt, "base_mb": base / 1024, "peak_mb": peak / 1024,
                  "msg": msg[0] if msg else ""}))
"""


def guard_case(label: str, args: list[str]) -> None:
    out = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True, check=False)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"| {label} | {r['code']} | {r['s']:.3f} | {r['peak_mb'] - r['base_mb']:.0f} | {r['peak_mb']:.0f} | "
          f"{r['msg'][15:110]}… |")


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="pnpcam-bench-"))
    huge = tmp / "huge.stl"
    b = trimesh.creation.box((1e5, 8e4, 5e3))
    b.export(str(huge))
    npy = tmp / "big.npy"
    np.lib.format.open_memmap(npy, mode="w+", dtype=np.bool_, shape=(400, 400, 400)).flush()
    vox = tmp / "big.vox"
    size = b"SIZE" + struct.pack("<ii", 12, 0) + struct.pack("<iii", 2048, 2048, 2048)
    vox.write_bytes(b"VOX " + struct.pack("<i", 150) + b"MAIN" + struct.pack("<ii", 0, len(size)) + size)
    binvox = tmp / "big.binvox"
    binvox.write_bytes(b"#binvox 1\ndim 1000 1000 1000\ntranslate 0 0 0\nscale 1\ndata\n" + b"\x01\xff" * 8)
    print("## guards (exit code, seconds inside the command, MB above the imports, peak MB)\n")
    print("| input | exit | s | +MB | peak MB | message |")
    print("|---|---|---|---|---|---|")
    guard_case("100 m × 80 m × 5 m mesh at the default pitch", ["plan", str(huge), "pyramid", "-q"])
    guard_case("wall -> pyramid --voxels 10,000,000", ["plan", "wall", "pyramid", "--voxels", "10000000", "-q"])
    guard_case("400³ .npy", ["plan", str(npy), "pyramid", "-q"])
    guard_case(".vox SIZE 2048³", ["plan", str(vox), "pyramid", "-q"])
    guard_case(".binvox dim 1000³", ["plan", str(binvox), "pyramid", "-q"])
    guard_case("--pitch 1e-300", ["plan", "wall", "pyramid", "--pitch", "1e-300", "-q"])
    guard_case("wall -> pyramid --voxels 1,000,000 (LOS matrix, coarse trial)",
               ["plan", "wall", "pyramid", "--voxels", "1000000", "-q"])
    guard_case("wall -> pyramid --voxels 100,000 (LOS matrix, exact check after the scene)",
               ["plan", "wall", "pyramid", "--voxels", "100000", "-q"])

    from pnpcam.pipeline import LoadOptions, load_pair

    print("\n## --voxels N, one pitch for the pair (the larger structure's parts vs N)\n")
    print("| pair | N | pitch mm | larger | other | off |")
    print("|---|---|---|---|---|---|")
    for a, c in (("starfish", "castle"), ("wall", "pyramid"), ("eiger", "igloo"), ("stairs", "cube")):
        for n in (500, 2000, 10000):
            ld = load_pair(a, c, LoadOptions(voxels=n))
            big, other = sorted((ld.source.count, ld.destination.count), reverse=True)
            off = 100 * abs(big - n) / n
            print(f"| {a} -> {c} | {n} | {ld.source.pitch_mm:.4g} | {big} | {other} | {off:.2f} % |")


if __name__ == "__main__":
    main()
