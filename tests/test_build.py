from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import MACHINES, profile, sample_job, tiny_job, verify
from test_strategies_props import stable

from pnpcam.cli import main
from pnpcam.errors import ToolpathError
from pnpcam.job import build_job
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.toolpath.generate import check_fits
from pnpcam.verify.simulate import verify_program

GOLDEN = Path(__file__).parent / "golden"
UPDATE = os.environ.get("PNPCAM_UPDATE_GOLDEN") == "1"


@pytest.mark.parametrize("machine", MACHINES)
def test_golden_tiny_job(machine):
    job = tiny_job(machine)
    f = GOLDEN / f"{machine}.gcode"
    if UPDATE:
        f.write_text(job.program.text)
    assert job.program.text == f.read_text(), f"golden differs: PNPCAM_UPDATE_GOLDEN=1 pytest {__file__}"
    assert verify(job, machine).ok
    assert tiny_job(machine).program.text == job.program.text  # deterministic


@pytest.mark.parametrize("machine", MACHINES)
@pytest.mark.parametrize("strategy", ["los", "gss", "rss"])
def test_sample_builds_verify_clean(machine, strategy):
    job = sample_job(machine, "igloo", "pyramid", strategy)
    rep = verify(job, machine)
    assert rep.ok, rep.violations[:3]
    assert rep.picks == rep.places == job.plan.n_moves
    assert rep.final_ok
    # verifier's independent time estimate agrees with the build's
    assert abs(rep.est_time_s - job.timing.total_s) / job.timing.total_s < 0.01


@pytest.mark.parametrize("pair", [("wall", "castle"), ("stairs", "starfish"), ("eiger", "cube")])
def test_more_samples_verify(pair):
    job = sample_job("klipper-gantry", *pair)
    assert verify(job, "klipper-gantry").ok


def test_program_shape_grbl():
    text = tiny_job("grbl-gantry").program.text
    lines = text.splitlines()
    assert "G54" in lines and "M8" in lines and "M9" in lines and lines[-1] == "M2"
    assert "G4 P0.3" in lines and "M106" not in text and "M7" not in lines
    assert any(x.startswith("(move 1/") for x in lines)


def test_dwell_units_per_dialect():
    assert "G4 P400" in tiny_job("marlin-xyz").program.text.splitlines()
    assert "G4 P300" in tiny_job("klipper-gantry").program.text.splitlines()
    assert "G4 P0.25" in tiny_job("linuxcnc-gantry").program.text.splitlines()
    lc = tiny_job("linuxcnc-gantry").program.text
    assert "G10 L2 P1 X-950 Y-750 Z-320" in lc and "M64 P0" in lc


def test_marlin_syncs_before_vacuum():
    lines = tiny_job("marlin-xyz").program.text.splitlines()
    for n, line in enumerate(lines):
        if line.startswith(("M106", "M107")):
            assert lines[n - 1] == "M400"


def test_job_too_big_for_envelope():
    job = sample_job("grbl-gantry", "wall", "pyramid")
    prof = profile("marlin-xyz")
    import dataclasses

    small = dataclasses.replace(prof, envelope_mm=((0, 200), (0, 200), (0, 300)))
    with pytest.raises(ToolpathError, match="envelope"):
        check_fits(small, job.plan)
    low = dataclasses.replace(prof, clearance_mm=100.0)
    with pytest.raises(ToolpathError, match="clearance"):
        check_fits(low, job.plan)


def test_build_cli_writes_program_and_plan(tmp_path: Path):
    out = tmp_path / "job.gcode"
    r = CliRunner().invoke(main, ["build", "pyramid", "igloo", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    assert out.exists() and (tmp_path / "job.plan.json").exists()
    assert "estimated machine time" in r.output and "verified" in r.output
    assert "objective time: kept the" in r.output and "lower bound" in r.output and "× the bound" in r.output
    r = CliRunner().invoke(main, ["verify", str(out)])
    assert r.exit_code == 0 and "safe" in r.output and "lines/s" in r.output


def test_verify_takes_the_machine_from_the_program_header(tmp_path: Path):
    from pnpcam.program_text import built_for

    out = tmp_path / "job.gcode"
    assert CliRunner().invoke(main, ["build", "pyramid", "igloo", "-m", "marlin-xyz", "-o", str(out), "-q"]).exit_code == 0
    assert built_for(out.read_text()) == "marlin-xyz"
    r = CliRunner().invoke(main, ["verify", str(out)])  # no --machine: marlin-xyz from line 1
    assert r.exit_code == 0 and "safe" in r.output
    # checked against another machine: a note, every violation counted, the first 50 listed
    r = CliRunner().invoke(main, ["verify", str(out), "-m", "grbl-gantry"])
    assert r.exit_code == 8
    assert "built for machine marlin-xyz, not grbl-gantry" in r.output
    listed = [ln for ln in r.output.splitlines() if ln.startswith("line ")]
    assert len(listed) == 50 and "--all-violations" in r.output
    r_all = CliRunner().invoke(main, ["verify", str(out), "-m", "grbl-gantry", "--all-violations"])
    n = int(r_all.output.split("pnpcam: error: ")[1].split(":")[1].split()[0])
    assert len([ln for ln in r_all.output.splitlines() if ln.startswith("line ")]) == n > 50
    assert built_for("G21\nG90\n") is None


def test_build_cli_errors_write_nothing(tmp_path: Path):
    out = tmp_path / "job.gcode"
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "-m", "nope", "-o", str(out), "-q"])
    assert r.exit_code == 6 and not out.exists()
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "--pitch", "2", "-o", str(out), "-q"])
    assert r.exit_code == 7 and not out.exists() and "envelope" in r.output
    assert list(tmp_path.iterdir()) == []


def test_verify_rebuilds_worlds_from_meshes(tmp_path: Path):
    out = tmp_path / "job.gcode"
    assert CliRunner().invoke(main, ["build", "castle", "igloo", "-m", "klipper-gantry", "-o", str(out), "-q"]).exit_code == 0
    (tmp_path / "job.plan.json").unlink()
    r = CliRunner().invoke(main, ["verify", str(out), "-m", "klipper-gantry"])
    assert r.exit_code == 3 and "--source" in r.output
    r = CliRunner().invoke(main, ["verify", str(out), "-m", "klipper-gantry", "--source", "castle", "--dest", "igloo", "-q"])
    assert r.exit_code == 0 and "safe" in r.output
    r = CliRunner().invoke(main, ["verify", str(out), "-m", "klipper-gantry", "--source", "castle", "--dest", "wall", "-q",
                                  "--all-violations"])
    assert r.exit_code == 8 and "final world differs" in r.output


def test_build_leaves_nothing_when_verification_fails(tmp_path: Path, monkeypatch):
    import pnpcam.verify.simulate as sim

    real = sim.verify_program

    def broken(text, prof, plan, **kw):  # a program with one bad line, as a post-processor bug would make
        return real(text.replace("M9\n", "", 3), prof, plan, **kw)

    monkeypatch.setattr(sim, "verify_program", broken)
    out = tmp_path / "job.gcode"
    r = CliRunner().invoke(main, ["build", "pyramid", "igloo", "-o", str(out), "-q"])
    assert r.exit_code == 8 and "nothing was written" in r.output
    assert list(tmp_path.iterdir()) == []
    r = CliRunner().invoke(main, ["build", "pyramid", "igloo", "-o", str(out), "-q", "--no-verify"])
    assert r.exit_code == 0 and out.exists()


def test_plan_path_beside_program():
    from pnpcam.app.files import plan_path_for

    assert plan_path_for(Path("out/job.gcode")) == Path("out/job.plan.json")
    assert plan_path_for(Path("my.job.nc")) == Path("my.job.plan.json")
    assert plan_path_for(Path("job")) == Path("job.plan.json")


@pytest.mark.parametrize("pair", [("wall", "pyramid"), ("castle", "starfish"), ("eiger", "stairs")])
def test_adaptive_clearance_is_faster_and_verified(pair):
    fixed = sample_job("grbl-gantry-paper", *pair)
    adaptive = sample_job("grbl-gantry-adaptive", *pair)
    rep = verify(adaptive, "grbl-gantry-adaptive")
    assert rep.ok, rep.violations[:3]
    assert adaptive.timing.total_s < 0.8 * fixed.timing.total_s
    # one part lower than the adaptive height collides somewhere: the height is tight
    lines = adaptive.program.text.splitlines()
    import re

    lowered = [re.sub(r"^(G0 X[-\d.]+( Y[-\d.]+)?) Z([-\d.]+)$", lambda m: f"{m.group(1)} Z{float(m.group(3)) - 10:g}", x)
               if not x.endswith("Z240") else x for x in lines]
    assert not verify(adaptive, "grbl-gantry-adaptive", "\n".join(lowered)).ok


def test_line_numbered_dialect_from_user_dir(tmp_path: Path):
    from pnpcam.job import build_job
    from pnpcam.machine.profile import load_profile
    from pnpcam.resources import data_dir
    from pnpcam.verify.simulate import verify_program

    text = (data_dir("postprocessors") / "grbl.toml").read_text()
    (tmp_path / "grbl-n.toml").write_text(
        text.replace('name = "grbl"', 'name = "grbl-n"').replace("line_numbers = false", "line_numbers = true\nline_number_step = 5"))
    mdir = tmp_path / "m"
    mdir.mkdir()
    (mdir / "numbered.toml").write_text('extends = "grbl-gantry"\n[machine]\nname = "numbered"\ndialect = "grbl-n"\n')
    prof = load_profile("numbered", (mdir,), (tmp_path,))
    job = build_job(tiny_job("grbl-gantry").plan, prof)
    code = [x for x in job.program.text.splitlines() if not x.startswith("(")]
    assert code[0].startswith("N") and all(x.split()[0][0] == "N" for x in code)
    assert int(code[1].split()[0][1:]) - int(code[0].split()[0][1:]) >= 5
    assert verify_program(job.program.text, prof, job.plan).ok


def test_deadlocked_gos_plan_is_refused(worked_scene):
    import dataclasses

    from pnpcam.plan.planner import plan
    from pnpcam.toolpath.generate import toolpath

    p = plan(worked_scene, "gos")
    stuck = dataclasses.replace(p, sequence=dataclasses.replace(p.sequence, feasible=False))
    with pytest.raises(ToolpathError, match="no feasible order"):
        toolpath(stuck, profile("grbl-gantry"))


@pytest.mark.parametrize("machine", ["grbl-gantry", "klipper-gantry"])
def test_machine_time_lower_bound_is_below_the_estimate(machine):
    job = sample_job(machine, "pyramid", "igloo")
    b = job.time_bound
    assert b.exact_assignment and b.fixed_s > 0 and b.carried_s > 0 and b.empty_s > 0
    assert b.total_s <= job.timing.total_s
    assert b.total_s <= verify(job, machine).est_time_s


@settings(max_examples=25, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["los", "opt"]),
       st.sampled_from(["grbl-gantry", "grbl-gantry-adaptive", "klipper-gantry", "linuxcnc-gantry"]))
def test_machine_time_lower_bound_never_exceeds_the_estimate(src, dst, strategy, machine):
    """On random stable scenes, every machine's bound (with the pass heights over the live
    columns and the ramps from rest) stays below the estimate of the program built for the
    plan, and below the verifier's estimate of its text; each part is non-negative."""
    prof = profile(machine)
    p = plan(make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), strategy)
    job = build_job(p, prof)
    b = job.time_bound
    assert min(b.fixed_s, b.carried_s, b.empty_s, b.empty_any_order_s, b.margins_s) >= 0
    assert b.any_order_s <= b.total_s <= job.timing.total_s + 1e-6
    assert b.margins_s <= b.carried_s + b.empty_s
    rep = verify_program(job.program.text, prof, p)
    assert rep.ok, rep.violations[:3]
    assert b.total_s <= rep.est_time_s + 1e-6


def _minimax(h: np.ndarray, s: tuple[int, int], t: tuple[int, int]) -> int:
    """Least over 4-connected paths from s to t of the highest column on the path (Dijkstra)."""
    import heapq

    best = {s: int(h[s])}
    pq = [(int(h[s]), s)]
    while pq:
        v, u = heapq.heappop(pq)
        if u == t:
            return v
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            w = (u[0] + di, u[1] + dj)
            if 0 <= w[0] < h.shape[0] and 0 <= w[1] < h.shape[1] and max(v, int(h[w])) < best.get(w, 1 << 30):
                best[w] = max(v, int(h[w]))
                heapq.heappush(pq, (best[w], w))
    raise AssertionError("unreachable")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=30, max_size=30),
       st.lists(st.tuples(st.integers(0, 5), st.integers(0, 4), st.integers(0, 5), st.integers(0, 4)), min_size=1, max_size=8))
def test_pass_levels_match_a_brute_force_minimax_search(heights, moves):
    """The bisection on connected components gives, move after move (the heights updated by
    each pick and place), the minimax level of a plain Dijkstra over the 4-connected grid
    padded with empty columns."""
    from pnpcam.timing.passheight import pass_levels

    h0 = np.asarray(heights, dtype=np.int64).reshape(6, 5)
    h = np.pad(h0, 1)
    picks, places, want = [], [], []
    for pi, pj, qi, qj in moves:
        if h[pi + 1, pj + 1] == 0 or (pi, pj) == (qi, qj):
            continue
        h[pi + 1, pj + 1] -= 1
        want.append(_minimax(h, (pi + 1, pj + 1), (qi + 1, qj + 1)))
        h[qi + 1, qj + 1] += 1
        picks.append((pi, pj, 0))
        places.append((qi, qj, 0))
    if picks:
        got = pass_levels(h0, np.asarray(picks, dtype=np.int64), np.asarray(places, dtype=np.int64))
        assert got.tolist() == want


def test_overlap_is_faster_than_adaptive_and_the_paper():
    fast = sample_job("grbl-gantry", "pyramid", "igloo")
    adaptive = sample_job("grbl-gantry-adaptive", "pyramid", "igloo")
    paper = sample_job("grbl-gantry-paper", "pyramid", "igloo")
    assert fast.timing.total_s < 0.8 * adaptive.timing.total_s < 0.8 * paper.timing.total_s
    # the last part of every descent is vertical at approach feed: every G1 is a pure Z move
    pos = fast.toolpath.resolved_positions((0.0, 0.0, 240.0))
    feed = np.nonzero(fast.toolpath.kind == 1)[0]
    assert np.allclose(pos[feed, :2], pos[feed - 1, :2])


def test_large_job_bound_is_the_cheapest_predecessor_sum(monkeypatch):
    import pnpcam.timing.bound as tb

    job = sample_job("grbl-gantry", "pyramid", "igloo")
    prof = profile("grbl-gantry")
    exact = tb.machine_time_lower_bound(job.plan, prof)
    monkeypatch.setattr(tb, "ASSIGN_MAX", 0)  # the k-d tree path of jobs over 4,000 moves
    cheap = tb.machine_time_lower_bound(job.plan, prof)
    seq = job.plan.sequence
    o, p, ap = np.asarray(prof.grid_origin_mm), prof.part_mm, prof.approach_mm
    half = np.array([0.5, 0.5, 1.0])
    pick = o + (seq.picks + half) * p + [0, 0, ap]
    seat = o + (seq.places + half) * p + [0, 0, ap]
    c = (np.abs(seat[:, None, :] - pick[None, :, :]) / np.asarray(prof.limits.max_velocity_mm_s)).max(axis=2)
    np.fill_diagonal(c, np.inf)
    assert not cheap.exact_assignment
    assert cheap.empty_any_order_s == pytest.approx(np.sort(c.min(axis=0))[1:].sum())
    assert cheap.empty_any_order_s <= exact.empty_any_order_s <= exact.empty_s
    assert cheap.fixed_s == exact.fixed_s and cheap.empty_s == exact.empty_s and cheap.carried_s == exact.carried_s


@pytest.mark.parametrize("machine", ["grbl-gantry-adaptive", "grbl-gantry-paper"])
def test_every_clearance_mode_keeps_the_side_margin(machine):
    """The verifier holds adaptive and fixed programs to motion.side_margin_mm too (not only
    overlapped ones): the shipped profile's program passes, the same program built as if the
    profile kept no side gap fails it wherever it slides past a taller neighbour."""
    import dataclasses

    prof = profile(machine)
    assert prof.side_margin_mm > 0
    job = sample_job(machine, "castle", "starfish")  # verified on the profile (side margin included)
    flush = dataclasses.replace(prof, side_margin_mm=0.0)
    text = build_job(job.plan, flush).program.text
    rep = verify_program(text, prof, job.plan)
    if prof.clearance_mode == "adaptive":  # travels just above the path: the gap matters
        assert not rep.ok
        assert all("side_margin_mm" in v.reason for v in rep.violations)
    else:  # the fixed plane is above everything: no sideways motion comes near a column
        assert rep.ok and text == job.program.text


def test_every_clearance_mode_the_profile_admits_has_a_builder():
    """The machine profile's ``motion.clearance_mode`` choices are the registry's modes, and an
    unknown mode is refused by name with the choices."""
    import dataclasses

    from pnpcam.machine import profile as profile_mod
    from pnpcam.toolpath.registry import CLEARANCE_MODES, clearance_mode

    src = Path(profile_mod.__file__).read_text()
    assert f"choices={CLEARANCE_MODES!r}" in src.replace('"', "'")
    for name in CLEARANCE_MODES:
        assert callable(clearance_mode(name))
    job = tiny_job("grbl-gantry")
    with pytest.raises(ToolpathError, match=r"unknown motion\.clearance_mode 'sideways'; choose one of fixed, adaptive, overlap"):
        from pnpcam.toolpath.generate import toolpath
        toolpath(job.plan, dataclasses.replace(profile("grbl-gantry"), clearance_mode="sideways"))
