"""The house rules, checked from the tree (issue 25): modules with one job (under 600 lines), no
import cycle between pnpcam's modules counting imports inside functions, and every dotted
``pnpcam.…`` name the code's text, the README and docs/ cite resolves.  The streamer
files another change is rewriting (:data:`house.ELSEWHERE`) are held apart, as strict xfails
(those the stream split mends only until it is in the tree, :data:`SPLIT`): once a change meets
the rule, its xfail passes and fails the suite, so its mark is taken off."""

from __future__ import annotations

import re

import house
import pytest

MAX_LINES = 600
#: whether the stream split (issue 20: pnpcam/stream/session.py, window.py, …) is in this tree;
#: before it, the streamer's stale name and the docs' paths to its modules are expected to fail
SPLIT = (house.PACKAGE / "stream" / "window.py").exists()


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
    over = {m: _lines(m) for m in house.modules() if m not in house.ELSEWHERE and _lines(m) > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines (split them by job): {over}"


@pytest.mark.xfail(strict=True, reason="pnpcam/stream/session.py has 606 lines (the stream issue's; the CLI "
                   "files met the rule with the cli package, issue 25 section 2)")
def test_the_streamer_files_stay_under_600_lines():
    over = {m: _lines(m) for m in house.modules() if m in house.ELSEWHERE and _lines(m) > MAX_LINES}
    assert not over, over


def _cycles(elsewhere: bool) -> list[list[tuple[str, str]]]:
    return [c for c in house.cycles(house.import_graph()) if any(a in house.ELSEWHERE for a, _ in c) == elsewhere]


def test_no_import_cycle():
    """No cycle of imports (module level or in functions) between pnpcam's modules."""
    assert not _cycles(False)


def test_no_import_cycle_in_the_streamer():
    assert not _cycles(True)


def _stale(elsewhere: bool) -> list[tuple[str, str]]:
    return [(where, name) for where, name in house.cited_names()
            if (where.split(":")[0].removesuffix(".py").replace("/", ".").removesuffix(".__init__") in house.ELSEWHERE) == elsewhere
            and not house.resolves(name)]


def _paths(elsewhere: bool) -> list[tuple[str, str]]:
    """``(doc, path)`` of every ``pnpcam/….py`` path README.md and docs/*.md give, of the streamer
    and CLI files or of the rest."""
    docs = [house.ROOT / "README.md", *sorted((house.ROOT / "docs").glob("*.md"))]
    return [(f.name, p) for f in docs for p in re.findall(r"\bpnpcam/[\w/]+\.py\b", f.read_text(encoding="utf-8"))
            if (p.removesuffix(".py").replace("/", ".") in house.ELSEWHERE) == elsewhere]


def test_every_cited_pnpcam_name_resolves():
    """Every dotted ``pnpcam.…`` name in a docstring, a comment, README.md or docs/*.md is a module
    or an attribute of one; every ``pnpcam/….py`` path they give exists."""
    assert not _stale(False)
    paths = _paths(False)
    assert paths and not [(f, p) for f, p in paths if not (house.ROOT / p).exists()]


@pytest.mark.xfail(not SPLIT, strict=True, reason="docs/architecture.md describes the stream split (issue 20): "
                   "pnpcam/stream/session.py, grbl.py, marlin.py, klipper.py, reader.py, window.py, tracker.py, stop.py")
def test_every_streamer_file_the_docs_name_exists():
    assert not [(f, p) for f, p in _paths(True) if not (house.ROOT / p).exists()]


@pytest.mark.xfail(not SPLIT, strict=True, reason="pnpcam/stream/streamer.py:3 names pnpcam.stream.window, "
                   "which the stream split (issue 20) adds")
def test_every_pnpcam_name_the_streamer_and_cli_cite_resolves():
    assert not _stale(True)


def test_every_slow_test_named_exists():
    """Every test tests/conftest.py marks ``slow`` is still defined in its file (a renamed test
    would silently join the fast subset)."""
    from conftest import SLOW

    for file, names in SLOW.items():
        path = house.ROOT / "tests" / file
        if file == "test_stream_faults.py" and not SPLIT:
            continue  # the stream split's tests, not in the tree before it
        text = path.read_text(encoding="utf-8")
        for name in names:
            assert re.search(rf"^(?:async )?def {name}\(", text, re.MULTILINE), f"{file}: no test {name}"
