"""The firmware timing scripts' shared step: a job built as a user builds it, and the estimate
its program's header states (``klipper_time.py``, ``marlin_time.py``, ``linuxcnc_time.py``)."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Built:
    """A built program: its text, pnpcam's estimated machine time (s) and its number of moves."""

    text: str
    total_s: float
    moves: int


def build_program(args: list[str], machine: str, out: Path) -> Built:
    """``python -m pnpcam build ARGS --machine MACHINE -o OUT``; the header read back (a comment
    in the dialect's style: ``; …`` or ``(…``)."""
    subprocess.run([sys.executable, "-m", "pnpcam", "build", *args, "--machine", machine, "-o", str(out)],
                   check=True, capture_output=True)
    return read_program(out.read_text())


def read_program(text: str) -> Built:
    """The estimate and the move count of a program built before."""
    est = re.search(r"^[;(] ?estimated machine time ([\d.]+) s", text, re.M)
    moves = re.search(r"^[;(] ?moves (\d+),", text, re.M)
    if not (est and moves):
        raise SystemExit("the program's header has no estimate: was it built by pnpcam build?")
    return Built(text, float(est.group(1)), int(moves.group(1)))
