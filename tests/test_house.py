"""The house rules, checked from the tree (issue 25): modules with one job (under 600 lines), no
import cycle between pnpcam's modules counting imports inside functions, and every dotted
``pnpcam.…`` name the code's text, the README and docs/ cite resolves.  The streamer
files (issue 20's split) and the CLI (issue 25's cli package) meet them too."""

from __future__ import annotations

import re

import house

MAX_LINES = 600


def _lines(name: str) -> int:
    return len(house.modules()[name].read_text(encoding="utf-8").splitlines())


def test_the_tree_is_read():
    """The readers see what is there: the modules, a known import edge, a cycle in a made-up graph."""
    mods = house.modules()
    assert "pnpcam.toolpath.taut" in mods and "pnpcam.stream.preflight" in mods
    assert "pnpcam.toolpath.taut" in house.import_graph()["pnpcam.toolpath.routes"]
    assert "pnpcam.toolpath.generate" in house.import_graph()["pnpcam.app.reporting"]  # an import inside a function
    assert house.cycles({"a": frozenset({"b"}), "b": frozenset({"a", "c"}), "c": frozenset()}) == [[("a", "b"), ("b", "a")]]
    assert house.resolves("pnpcam.toolpath.taut.TautJob") and not house.resolves("pnpcam.toolpath.taut.NoSuch")


def test_modules_stay_under_600_lines():
    over = {m: _lines(m) for m in house.modules() if _lines(m) > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines (split them by job): {over}"


def test_no_import_cycle():
    """No cycle of imports (module level or in functions) between pnpcam's modules."""
    assert not house.cycles(house.import_graph())


def test_every_cited_pnpcam_name_resolves():
    """Every dotted ``pnpcam.…`` name in a docstring, a comment, README.md or docs/*.md is a module
    or an attribute of one; every ``pnpcam/….py`` path they give exists."""
    assert not [(where, name) for where, name in house.cited_names() if not house.resolves(name)]
    docs = [house.ROOT / "README.md", *sorted((house.ROOT / "docs").glob("*.md"))]
    paths = [(f.name, p) for f in docs for p in re.findall(r"\bpnpcam/[\w/]+\.py\b", f.read_text(encoding="utf-8"))]
    assert paths and not [(f, p) for f, p in paths if not (house.ROOT / p).exists()]


def test_every_slow_test_named_exists():
    """Every test tests/conftest.py marks ``slow`` is still defined in its file (a renamed test
    would silently join the fast subset)."""
    from conftest import SLOW

    for file, names in SLOW.items():
        path = house.ROOT / "tests" / file
        text = path.read_text(encoding="utf-8")
        for name in names:
            assert re.search(rf"^(?:async )?def {name}\(", text, re.MULTILINE), f"{file}: no test {name}"
