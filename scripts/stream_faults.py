"""The stream fault matrix of issue 20: every fault kind on every firmware's fake controller,
followed as an operator follows the printed next command (tests/operator_scenarios.py).

    python scripts/stream_faults.py [--positions 0.1,0.5,0.9] [--firmware grbl] [--kind reset] [-v]

Prints, per firmware and kind, over the positions: scenarios, parts lost or doubled, collisions,
unhomed runs (motion started while the controller's position was lost), hangs, printed commands
that failed, tracebacks; then the totals.  ``-v`` prints the transcript of each scenario that
is not clean.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from operator_scenarios import FIRMWARES, KINDS, Outcome, run_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--positions", default="0.1,0.5,0.9", help="where in the program the fault strikes (0..1)")
    ap.add_argument("--firmware", action="append", choices=FIRMWARES)
    ap.add_argument("--kind", action="append")
    ap.add_argument("-v", action="store_true", help="transcripts of the scenarios that are not clean")
    a = ap.parse_args()
    positions = [float(x) for x in a.positions.split(",")]
    cols = ("scen", "lost/doubled", "collisions", "unhomed", "hangs", "cmd failed", "tracebacks")
    print(f"{'firmware':8} {'kind':15} " + " ".join(f"{c:>12}" for c in cols))
    total = [0] * len(cols)
    bad: list[Outcome] = []
    t0 = time.monotonic()
    for fw in a.firmware or FIRMWARES:
        for kind in KINDS[fw]:
            if a.kind and kind not in a.kind:
                continue
            row = [0] * len(cols)
            for where in positions:
                with tempfile.TemporaryDirectory() as d:
                    o = run_scenario(fw, kind, where, Path(d))
                row[0] += 1
                row[1] += bool(o.parts)
                row[2] += bool(o.collisions)
                row[3] += bool(o.unhomed)
                row[4] += bool(o.hangs)
                row[5] += bool(o.failed)
                row[6] += bool(o.tracebacks)
                if not o.ok:
                    bad.append(o)
            total = [x + y for x, y in zip(total, row, strict=True)]
            print(f"{fw:8} {kind:15} " + " ".join(f"{c:>12}" for c in row), flush=True)
    print(f"{'total':24} " + " ".join(f"{c:>12}" for c in total))
    print(f"{len(bad)} of {total[0]} scenarios not clean; {time.monotonic() - t0:.0f} s")
    if a.v:
        for o in bad:
            print("\n" + o.summary())


if __name__ == "__main__":
    main()
