"""The example in docs/library.md runs as written (so the library guide cannot rot)."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "library.md"


def test_the_library_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], str(DOC), "exec"), {"__name__": "docs_library"})
    out = capsys.readouterr().out
    moves, cost, bound = map(int, re.findall(r"(\d+) moves, cost (\d+), lower bound (\d+)", out)[0])
    assert moves == 407 and cost >= bound > 0
