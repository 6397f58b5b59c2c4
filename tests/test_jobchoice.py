"""The job chosen by time (pnpcam.order.jobchoice): placement, quarter turns, strategy."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile
from test_strategies_props import stable

from pnpcam.cli import main
from pnpcam.job import build_job
from pnpcam.order.jobchoice import MIN_GAIN, choose_job, placements
from pnpcam.plan.align import align, best_shifts
from pnpcam.plan.planner import lower_bound
from pnpcam.plan.scene import SceneOptions, make_scene, turned
from pnpcam.verify.simulate import verify_program

EPS_S = 1e-6


def _compared_s(jc):
    return min(t for _, _, t in jc.times_s)


@settings(max_examples=25, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["grbl-gantry", "grbl-gantry-adaptive"]))
def test_choice_is_never_worse_than_the_paper_and_turns_never_slower(src, dst, machine):
    prof = profile(machine)
    sopts = SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)
    jc = choose_job(src, dst, sopts, prof, ("los", "opt"))
    paper_scene = make_scene(src, dst, sopts)
    # the paper's placement is the paper's alignment, and the kept one's Eq. 1 bound is not above it
    assert jc.paper.alignment == paper_scene.alignment and jc.paper.bound == lower_bound(paper_scene)
    assert jc.placement.bound <= jc.paper.bound
    assert jc.placement == jc.paper or jc.placement.bound < jc.paper.bound * (1 - MIN_GAIN)
    # the kept program is never slower than the paper's placement on the estimates compared
    paper_s = min(t for k, _, t in jc.times_s if jc.timed[k].paper)
    assert jc.choice is not None and jc.choice.timing.total_s <= paper_s + EPS_S
    assert jc.choice.timing.total_s <= _compared_s(jc) + EPS_S
    rot = choose_job(src, dst, sopts, prof, ("los", "opt"), rotate=True)
    assert _compared_s(rot) <= _compared_s(jc) + EPS_S
    assert rot.choice is not None and rot.choice.timing.total_s <= _compared_s(jc) + EPS_S
    for c in (jc, rot):  # every kept program verifies, on its own (possibly turned) scene
        assert c.choice is not None
        job = build_job(c.plan, prof, (), c.choice.toolpath, c.choice.timing, c.choice.time_bound)
        rep = verify_program(job.program.text, prof, c.plan)
        assert rep.ok, rep.violations[:3]
        assert np.array_equal(c.plan.world_initial(), c.scene.world_initial())


@settings(max_examples=40, deadline=None)
@given(stable("a"), stable("b"), st.integers(1, 30))
def test_best_shifts_start_with_the_paper_and_hold_every_tie(src, dst, n):
    shifts = best_shifts(src.occ, dst.occ, n)
    assert shifts[0] == align(src.occ, dst.occ)
    assert len(shifts) >= min(n, (src.shape[0] + dst.shape[0] - 1) * (src.shape[1] + dst.shape[1] - 1))
    ov = [a.overlap for a in shifts]
    assert ov == sorted(ov, reverse=True)
    assert sum(a.overlap == ov[0] for a in shifts) == shifts[0].ties  # every tie of the best is in
    for a in shifts[:5]:  # the overlap recorded is the overlap of the scene made with that shift
        assert make_scene(src, dst, SceneOptions(given=a)).n_overlap == a.overlap


@given(stable("a"), st.integers(0, 7))
def test_turned_grid_keeps_parts_and_four_turns_are_none(g, k):
    t = turned(g, k)
    assert t.count == g.count and turned(t, 4 - k % 4).occ.tobytes() == g.occ.tobytes()
    assert sorted(t.shape[:2]) == sorted(g.shape[:2])


def test_placements_are_sorted_by_bound_and_hold_the_paper():
    from conftest import sample_grid

    src, dst = sample_grid("castle"), sample_grid("igloo")
    pl = placements(src, dst, SceneOptions(pitch_mm=10.0), (0, 2), 8)
    bounds = [p.bound for p, _ in pl]
    assert bounds == sorted(bounds) and sum(p.paper for p, _ in pl) == 1
    assert all(lower_bound(sc) == p.bound for p, sc in pl)


def test_build_records_the_choice_and_align_overlap_keeps_the_paper(tmp_path):
    run = CliRunner().invoke
    out = tmp_path / "j.gcode"
    r = run(main, ["build", "castle", "starfish", "--voxels", "300", "-o", str(out), "-q",
                   "--report", str(tmp_path / "j.html")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "j.plan.json").read_text())
    jc = doc["job_choice"]
    assert jc["strategies"] == ["los", "opt"] and jc["strategy"] == doc["strategy"]
    assert jc["placement"]["eq1_bound"] <= jc["paper_placement"]["eq1_bound"]
    assert jc["why"] in r.output and "strategy by time:" in r.output
    from html import escape

    assert f"<th>placement</th><td>{escape(jc['why'])}</td>" in (tmp_path / "j.html").read_text()
    rr = run(main, ["report", str(out), "-o", str(tmp_path / "again.html"), "--no-verify"])
    assert rr.exit_code == 0, rr.output
    assert escape(jc["why"]) in (tmp_path / "again.html").read_text()
    shift = jc["placement"]["shift"]
    assert f"(placement shift [{shift[0]}, {shift[1]}]" in out.read_text()  # in the program's header
    r2 = run(main, ["build", "castle", "starfish", "--voxels", "300", "-o", str(tmp_path / "p.gcode"), "-q",
                    "--align", "overlap", "-s", "los"])
    assert r2.exit_code == 0, r2.output
    doc2 = json.loads((tmp_path / "p.plan.json").read_text())
    assert doc2["job_choice"]["placement"]["paper"] and doc2["strategy"] == "los"
    assert "--align overlap" in doc2["job_choice"]["why"] and "strategy by time" not in r2.output
    r3 = run(main, ["build", "castle", "starfish", "--voxels", "300", "-o", str(tmp_path / "r.gcode"), "-q",
                    "--rotate", "--no-align"])
    assert r3.exit_code != 0 and "--no-align" in r3.output


def test_compare_says_what_a_turn_would_save():
    r = CliRunner().invoke(main, ["compare", "castle", "starfish", "--voxels", "300", "--strategies", "los", "-q"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("--rotate:"))
    assert "saves" in line or "no quarter turn" in line
