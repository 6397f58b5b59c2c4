from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from pnpcam import __version__
from pnpcam.cli import main
from pnpcam.plan.planner import plan_from_dict


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_version():
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output


def test_plan_samples_writes_replayable_json(tmp_path: Path):
    out = tmp_path / "p.json"
    r = run("plan", "pyramid", "igloo", "-q", "-o", str(out))
    assert r.exit_code == 0, r.output
    assert "lower bound" in r.output and "stages" in r.output
    doc = json.loads(out.read_text())
    for key in ("format", "strategy", "pitch_mm", "z_max", "source", "destination", "stock_initial",
                "stock_final", "moves", "cost", "lower_bound"):
        assert key in doc
    assert doc["format"] == "pnpcam.plan/1"
    assert doc["cost"] == sum(m["cost"] for m in doc["moves"])
    p = plan_from_dict(doc)
    assert p.replay_violation() is None
    # determinism: same inputs, same bytes
    out2 = tmp_path / "p2.json"
    run("plan", "pyramid", "igloo", "-q", "-o", str(out2))
    assert out.read_bytes() == out2.read_bytes()


def test_plan_bad_inputs(tmp_path: Path):
    assert run("plan", "wall", "no-such-thing", "-q").exit_code == 3
    f = tmp_path / "t.npy"
    occ = np.zeros((3, 1, 3), bool)
    occ[0, 0, :] = occ[2, 0, :] = occ[1, 0, 2] = True
    np.save(f, occ)
    r = run("plan", "wall", str(f), "-q")
    assert r.exit_code == 4 and "--fill-overhangs" in r.output
    r = run("plan", "wall", str(f), "-q", "--fill-overhangs")
    assert r.exit_code == 0 and "added 2 parts" in r.output
    assert run("plan", "wall", "cube", "--pitch", "10", "--voxels", "100", "-q").exit_code == 3
    assert run("plan", "wall", "cube", "--strategy", "nope").exit_code == 2
    r = run("plan", "wall", "cube", "--strategy", "rss", "--seed", "-1")
    assert r.exit_code == 2 and "--seed" in r.output


def test_corrupt_plan_file_rejected():
    import pytest

    from pnpcam.errors import PlanError

    with pytest.raises(PlanError, match="format"):
        plan_from_dict({"format": "x"})
    with pytest.raises(PlanError, match="missing key"):
        plan_from_dict({"format": "pnpcam.plan/1"})
    doc = {"format": "pnpcam.plan/1", "strategy": "los", "pitch_mm": 10, "z_max": 2, "lower_bound": 0,
           "source": [[0, 0, 0]], "destination": [[1, 0, 0]], "stock_initial": [], "stock_final": [],
           "moves": [{"pick": [0, 0, 0], "place": [1, 0, 1]}]}
    with pytest.raises(PlanError, match="onto air"):
        plan_from_dict(doc)


def test_compare_prints_every_strategy_against_the_bound():
    r = run("compare", "pyramid", "igloo", "-q")
    assert r.exit_code == 0, r.output
    rows = {ln.split()[0]: ln.split() for ln in r.output.splitlines()[2:7]}  # then the loading notes
    assert list(rows) == ["gos", "los", "gss", "rss", "opt"]
    bound = int(r.output.split("lower bound ")[1].split()[0])
    assert int(rows["gos"][1]) == int(rows["opt"][1]) == bound  # both optimal
    assert rows["gos"][4] == "NO" and rows["opt"][4] == "yes"  # GOS's pairs deadlock here, OPT's never
    assert all(int(rows[s][1]) >= bound for s in ("los", "gss", "rss"))
    r = run("compare", "pyramid", "igloo", "-q", "--strategies", "los,nope")
    assert r.exit_code == 2 and "nope" in r.output


def test_compare_with_a_machine_prints_machine_time_and_its_bound():
    r = run("compare", "pyramid", "igloo", "-q", "--strategies", "los,opt", "-m", "grbl-gantry")
    assert r.exit_code == 0, r.output
    assert "machine" in r.output.splitlines()[1] and "ratio" in r.output.splitlines()[1]
    for ln in r.output.splitlines()[2:4]:
        t, tb = (float(x) for x in re.findall(r"\((\d+\.\d) s\)", ln))
        ratio = float(ln.split()[-1])
        assert t >= tb > 0 and ratio == pytest.approx(t / tb, abs=0.01) and ratio >= 1.0


def test_compare_by_time_prints_the_machine_time_build_gives(tmp_path):
    """``compare --objective time`` prints, per strategy, the estimate ``build`` (whose default
    objective is time) prints for the same job; it is never above the strategy's own."""
    times = {}
    for objective in ("cost", "time"):
        r = run("compare", "pyramid", "igloo", "-q", "--strategies", "los", "--objective", objective)
        assert r.exit_code == 0, r.output
        times[objective] = float(re.findall(r"\((\d+\.\d) s\)", r.output.splitlines()[2])[0])
        assert ("build --objective time keeps" in r.output) == (objective == "time")
    b = run("build", "pyramid", "igloo", "-q", "-o", str(tmp_path / "j.gcode"))
    assert b.exit_code == 0, b.output
    built = float(re.search(r"estimated machine time \S+ \((\d+\.\d) s\)", b.output).group(1))  # type: ignore[union-attr]
    assert times["time"] == built <= times["cost"]


def test_max_seconds_stops_planning_with_a_clear_message():
    r = CliRunner().invoke(main, ["plan", "wall", "pyramid", "-q", "--max-seconds", "1e-9"])
    assert r.exit_code != 0 and r.exit_code != 2
    assert "planning stopped after" in r.output and "--max-seconds" in r.output and "los stages 1 of" in r.output
    r = run("compare", "pyramid", "igloo", "-q", "--strategies", "los,opt", "--max-seconds", "1e-9")
    assert r.exit_code not in (0, 2) and "planning stopped after" in r.output
    r = run("plan", "pyramid", "igloo", "-q", "--max-seconds", "0")
    assert r.exit_code == 2
