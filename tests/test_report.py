"""The HTML report: its data (paths, summary), its self-containedness, the CLI, and the page in a
real headless chromium (skipped where chromium is not installed)."""

from __future__ import annotations

import base64
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from browser import CHROMIUM, Browser
from click.testing import CliRunner
from jobs import profile, sample_job, tiny_job, verify

from pnpcam.app.reporting import report_text
from pnpcam.cli import main
from pnpcam.plan.planner import plan_to_dict
from pnpcam.report.model import PATH_SCALE, machine_time_s, move_paths, viewer_data

MACHINE = "grbl-gantry"


def i32(s: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), dtype="<i4")


def payload(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="pnpcam-data">(.*?)</script>', html, re.S)
    assert m
    return json.loads(m.group(1).replace("<\\/", "</"))


def test_move_paths_go_from_the_last_place_over_the_pick_to_the_place():
    job = tiny_job(MACHINE)
    prof = profile(MACHINE)
    pts, start = move_paths(job.toolpath, prof)
    p = job.plan
    assert len(start) == p.n_moves + 1 and start[0] == 0 and start[-1] == len(pts)
    cells = (pts / PATH_SCALE - np.asarray(prof.grid_origin_mm)) / prof.part_mm  # work mm -> cells
    for m in range(p.n_moves):
        poly = cells[start[m]:start[m + 1]]
        if m > 0:  # each polyline starts where the previous one ended
            assert np.allclose(poly[0], cells[start[m] - 1])
        pick_top = p.sequence.picks[m] + [0.5, 0.5, 1.0]
        place_top = p.sequence.places[m] + [0.5, 0.5, 1.0]
        i = np.flatnonzero(np.abs(poly - pick_top).max(axis=1) < 1e-6)
        j = np.flatnonzero(np.abs(poly - place_top).max(axis=1) < 1e-6)
        assert len(i) and len(j) and i[0] < j[0], m  # the tip touches the part's top, then its seat
        assert np.allclose(poly[-1, :2], place_top[:2])  # and ends above the seat
        assert poly[:, 2].max() * prof.part_mm + prof.grid_origin_mm[2] <= prof.clearance_mm + 1e-6  # never above
    # the program file's own path (the dry run's trace) is the same polyline, less repeated points
    from pnpcam.report.model import program_paths

    fp = program_paths(job.program.text, prof, p.n_moves)
    assert fp is not None and len(fp.start) == p.n_moves + 1
    for m in range(p.n_moves):
        a = pts[start[m]:start[m + 1]]
        keep = np.ones(len(a), dtype=bool)
        keep[1:] = np.abs(np.diff(a, axis=0)).max(axis=1) > 0
        want = a[keep][1:] if m == 0 else a[keep]  # before move 1 the file has set Z only: no start point
        assert np.abs(fp.points[fp.start[m]:fp.start[m + 1]] - want).max() <= 1, m


def test_viewer_data_and_summary():
    job = sample_job(MACHINE, "pyramid", "igloo")
    prof = profile(MACHINE)
    d = viewer_data(job.plan, job.toolpath, job.timing, prof)
    seq = job.plan.sequence
    assert d["n_moves"] == job.plan.n_moves and d["shape"] == list(job.plan.grid_shape)
    assert (i32(d["picks"]).reshape(-1, 3) == seq.picks).all()
    assert (i32(d["places"]).reshape(-1, 3) == seq.places).all()
    cum = i32(d["cum_tenths_s"])
    assert np.all(np.diff(cum) >= 0) and abs(cum[-1] / 10 - job.timing.total_s) < 1.0  # homing-free time line
    html = report_text("pyramid -> igloo", job.plan, job.toolpath, job.timing, prof, verify(job, MACHINE))
    doc = payload(html)
    s = doc["summary"]
    assert s["moves"] == job.plan.n_moves and s["cost"] == job.plan.cost and s["lower_bound"] == job.plan.lower_bound
    assert s["verified_ok"] is True and s["machine"] == MACHINE
    for text in (f"{job.plan.n_moves:,} in {job.plan.n_stages:,} stages", f"{job.plan.cost:,}", "safe: ",
                 "estimated machine time", 'src="data:image/png;base64,'):
        assert text in html, text


def test_the_page_needs_nothing_from_outside():
    job = tiny_job(MACHINE)
    html = report_text("tiny", job.plan, job.toolpath, job.timing, profile(MACHINE), None)
    # no element loads anything by URL: every src/href is a data: URI or a fragment
    markup = re.sub(r"<script\b[^>]*>.*?</script>", "", html, flags=re.S)
    assert markup.count("<img") == 1  # the stage sheet, a data: URI
    assert not re.search(r"<(?:script|link|iframe)\b[^>]*\b(?:src|href)=", html)
    for attr in re.findall(r'\b(?:src|href)\s*=\s*"([^"]*)"', markup):
        assert attr.startswith(("data:", "#")), attr
    assert "default-src 'none'" in html  # and the CSP forbids fetching anyway
    assert html == report_text("tiny", job.plan, job.toolpath, job.timing, profile(MACHINE), None)  # same bytes
    assert payload(html)["summary"]["verdict"] == "not verified"


def test_machine_time_per_strategy_matches_build():
    job = tiny_job(MACHINE)
    t = machine_time_s(job.plan, profile(MACHINE))
    assert isinstance(t, tuple) and t[0] == pytest.approx(job.timing.total_s) and 0 < t[1] <= t[0]


def test_report_and_build_report_cli(tmp_path: Path):
    job = tiny_job(MACHINE)
    g = tmp_path / "job.gcode"
    g.write_text(job.program.text)
    (tmp_path / "job.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    r = CliRunner().invoke(main, ["report", str(g)])
    assert r.exit_code == 0, r.output
    assert "verified safe" in r.output and (tmp_path / "job.html").exists()
    bad = tmp_path / "bad.gcode"  # no vacuum release: the verdict says so, the page is still written
    off = profile(MACHINE).vacuum_lines(False)[-1]
    assert f"\n{off}\n" in job.program.text
    bad.write_text(job.program.text.replace(f"\n{off}\n", "\n"))
    (tmp_path / "bad.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    r = CliRunner().invoke(main, ["report", str(bad), "-o", str(tmp_path / "bad.html")])
    assert r.exit_code == 0 and "VIOLATIONS" in r.output, r.output
    assert payload((tmp_path / "bad.html").read_text())["summary"]["verified_ok"] is False
    (tmp_path / "lone.gcode").write_text(job.program.text)
    r = CliRunner().invoke(main, ["report", str(tmp_path / "lone.gcode")])
    assert r.exit_code == 3 and "no plan file" in r.output
    out = tmp_path / "b.gcode"
    r = CliRunner().invoke(main, ["build", "pyramid", "igloo", "-q", "-o", str(out), "--report", str(tmp_path / "b.html")])
    assert r.exit_code == 0, r.output
    assert payload((tmp_path / "b.html").read_text())["summary"]["verified_ok"] is True


def test_compare_labels_compute_time_and_estimates_machine_time():
    r = CliRunner().invoke(main, ["compare", "pyramid", "igloo", "-q", "--strategies", "los,gos,opt"])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert "compute s" in lines[1] and "machine time (est.)" in lines[1] and "time s" not in lines[1]
    rows = {ln.split()[0]: ln for ln in lines[2:5]}
    assert "no feasible order" in rows["gos"]
    for s in ("los", "opt"):
        assert re.search(r"\d+:\d\d:\d\d \(\d+\.\d s\) +\d+:\d\d:\d\d \(\d+\.\d s\) +\d\.\d\d$", rows[s]), rows[s]
    los = sample_job(MACHINE, "pyramid", "igloo", "los")
    assert f"({los.timing.total_s:.1f} s)" in rows["los"]  # the same estimate as build


@pytest.mark.skipif(CHROMIUM is None, reason="needs chromium (Debian: apt-get install chromium)")
def test_report_in_headless_chromium(tmp_path: Path):
    from PIL import Image

    job = tiny_job(MACHINE)  # small, so the browser's time goes to plotly.js, not the job
    page = tmp_path / "job.html"
    page.write_text(report_text("tiny", job.plan, job.toolpath, job.timing, profile(MACHINE),
                                verify(job, MACHINE)), encoding="utf-8")
    b = Browser()
    try:
        b.goto(page)
        n = job.plan.n_moves
        assert b.wait_for("document.body?.getAttribute('data-rendered')") == str(n)  # opens at the last move
        b.pump(0.3)
        a = b.screenshot("#view")
        b.evaluate("(() => { const s = document.getElementById('move'); s.value = '1';"
                   " s.dispatchEvent(new Event('input')); return true; })()")
        b.wait_for("document.body?.getAttribute('data-rendered') === '1'")
        b.pump(0.3)
        c = b.screenshot("#view")
        label = b.evaluate("document.getElementById('move-label').textContent")
        b.evaluate("document.getElementById('prev').click() || true")  # the ◀ button: one move back
        b.wait_for("document.body?.getAttribute('data-rendered') === '0'")
        label0 = b.evaluate("document.getElementById('move-label').textContent")
        problems = [p for p in b.console_problems() if not p.startswith("log warning: Canvas2D")]
        requests = b.requests()
        ntraces = b.evaluate("document.getElementById('view').data.length")
        faces = b.evaluate("document.getElementById('view').data[0].i.length")
    finally:
        b.close()
    assert problems == []
    assert all(u == page.resolve().as_uri() or u.startswith("data:") for u in requests), requests
    assert label.startswith(f"after move 1 of {n} · stage 1")
    assert label0.startswith(f"before move 1 of {n}")
    assert ntraces == 6 and faces >= 2 * 5 * 4  # at least the top and sides of a few parts
    ia, ic = (np.asarray(Image.open(io.BytesIO(x)).convert("RGB")).astype(int) for x in (a, c))
    assert ia.shape == ic.shape and ia.shape[0] > 500
    changed = (np.abs(ia - ic).sum(axis=2) > 30).mean()
    assert changed > 0.002, changed  # the slider changed the picture


def test_machine_time_says_why_a_plan_cannot_run():
    import dataclasses

    job = tiny_job(MACHINE)
    small = dataclasses.replace(profile(MACHINE), envelope_mm=((0.0, 5.0), (0.0, 5.0), (0.0, 300.0)))
    assert machine_time_s(job.plan, small) == f"does not fit {MACHINE}"
