"""The report as the operator's setup sheet: stock positions in mm, the work zero, the controller
settings the program assumes (held against the stream's pre-flight), the path the file itself
commands, violations marked, G-code lines per move; and the preview pictures' header strip.
The page itself is opened in headless chromium where it is installed."""

from __future__ import annotations

import dataclasses
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from browser import CHROMIUM, Browser
from click.testing import CliRunner
from jobs import profile, sample_job, tiny_job, verify
from test_report import payload

import pnpcam.stream.preflight as pf
from pnpcam.app.reporting import report_text
from pnpcam.cli import main
from pnpcam.machine.requirements import controller_requirements
from pnpcam.plan.planner import plan_to_dict
from pnpcam.report.model import PATH_SCALE, program_paths
from pnpcam.report.setup import setup_sheet, spots

MACHINE = "grbl-gantry"


def i32(s: str) -> np.ndarray:
    import base64

    return np.frombuffer(base64.b64decode(s), dtype="<i4")


def _number(value: str) -> float:
    m = re.search(r"[-+]?\d+(?:\.\d+)?", value)
    assert m, value
    return float(m.group(0))


# ---------------------------------------------------------------------------- requirements vs pre-flight


def test_grbl_requirements_are_what_preflight_accepts_and_no_less():
    """A GRBL whose settings are exactly the listed minimums passes the stream's pre-flight; one
    unit below any listed rate, acceleration or travel fails it, naming that setting."""
    from test_preflight import grbl

    prof = profile(MACHINE)
    ext = pf.program_extent(tiny_job(MACHINE).program.text)
    req = {r.setting: r for r in controller_requirements(prof)}
    numeric = {int(k[1:]): _number(r.value) for k, r in req.items() if k[1:].isdigit() and r.value.startswith("≥")}
    assert set(numeric) == {110, 111, 112, 120, 121, 122, 130, 131, 132}
    assert pf.check(grbl(settings=numeric), prof, ext) == ()
    for n, v in numeric.items():
        lowered = {**numeric, n: v - 1.0}
        found = [f.setting for f in pf.check(grbl(settings=lowered), prof, ext) if f.fatal]
        if n >= 130:  # a shorter travel only matters where the program goes near the end of it
            assert found in ([], [f"${n}"]), (n, found)
        else:
            assert found == [f"${n}"], (n, found)


def test_marlin_requirements_are_what_preflight_accepts_and_no_less():
    prof = profile("marlin-xyz")
    ext = pf.program_extent(tiny_job("marlin-xyz").program.text)
    req = controller_requirements(prof)
    words = {code: {r.setting.split()[1]: _number(r.value) for r in req if r.setting.startswith(code + " ")}
             for code in ("M203", "M201", "M204")}
    m211 = "echo:  M211 S1 ; ON\necho:  Min:  X0.00 Y0.00 Z0.00   Max:  X800.00 Y800.00 Z400.00\nok\n"

    def m503(w: dict[str, dict[str, float]]) -> str:
        return "".join(f"echo:  {c} " + " ".join(f"{a}{v:.3f}" for a, v in w[c].items()) + "\n" for c in w) + "ok\n"

    assert [f for f in pf.check(pf.parse_marlin(m503(words), m211), prof, ext) if f.fatal] == []
    for code in ("M203", "M201"):
        for ax in ("X", "Y", "Z"):
            low = {c: dict(v) for c, v in words.items()}
            low[code][ax] -= 1.0
            found = [f.setting for f in pf.check(pf.parse_marlin(m503(low), m211), prof, ext) if f.fatal]
            assert found == [f"{code} {ax}"], (code, ax, found)


@pytest.mark.parametrize("machine", ["klipper-gantry", "linuxcnc-gantry"])
def test_other_firmwares_list_their_limits(machine: str):
    prof = profile(machine)
    req = controller_requirements(prof)
    text = " ".join(f"{r.setting} {r.value}" for r in req)
    v, a = prof.limits.max_velocity_mm_s, prof.limits.max_accel_mm_s2
    for value in (v[2], a[2]):
        assert f"{value:g}" in text, (value, text)
    assert ("[printer]" if machine.startswith("klipper") else "[AXIS_X]") in text


# ---------------------------------------------------------------------------- the setup sheet


def test_setup_sheet_puts_each_stock_part_at_its_cell_in_mm():
    job = sample_job(MACHINE, "wall", "pyramid")  # the wall lacks 36 parts: they come from the stock
    prof = profile(MACHINE)
    p = job.plan
    sh = setup_sheet(p, prof)
    assert len(sh.stock_in) == len(p.stock_initial) == 36 and sh.stock_out == ()
    for sp, c in zip(sh.stock_in, p.stock_initial.tolist(), strict=True):
        assert sp.cell == tuple(c)
        # the cup meets the part at the centre of its top face: the program's pick there
        assert sp.x_mm == pytest.approx(prof.grid_origin_mm[0] + (c[0] + 0.5) * prof.part_mm)
        assert sp.y_mm == pytest.approx(prof.grid_origin_mm[1] + (c[1] + 0.5) * prof.part_mm)
        assert sp.z_mm == pytest.approx(prof.grid_origin_mm[2] + c[2] * prof.part_mm)
    # every stock part is picked by the program at exactly that X, Y (the dry run's trace)
    fp = program_paths(job.program.text, prof, p.n_moves)
    assert fp is not None
    picks = {tuple(c): m for m, c in enumerate(p.sequence.picks.tolist())}
    for sp in sh.stock_in:
        m = picks[sp.cell]
        pts = fp.points[fp.start[m]:fp.start[m + 1]] / PATH_SCALE
        top = sp.z_mm + prof.part_mm
        assert np.any(np.abs(pts - [sp.x_mm, sp.y_mm, top]).max(axis=1) < 1e-6), sp
    assert "G54" in sh.work_zero and "X40 Y40 Z0" in sh.work_zero and "G10 L20 P1" in sh.work_zero
    (fx, fy) = sh.footprint_start_mm
    assert fx[0] >= prof.envelope_mm[0][0] and fx[1] <= prof.envelope_mm[0][1] and fy[1] <= prof.envelope_mm[1][1]


def test_work_zero_of_each_offset_mode():
    prof = profile(MACHINE)
    assert "Set G54 before the start" in setup_sheet(tiny_job(MACHINE).plan, prof).work_zero
    sensor = profile("linuxcnc-gantry-sensor")  # sets G54 itself from a machine position
    text = setup_sheet(tiny_job("linuxcnc-gantry-sensor").plan, sensor).work_zero
    assert "sets G54 itself" in text and "G10 L2 P1 X-950 Y-750 Z-320" in text
    klipper = profile("klipper-gantry")
    assert "No work offset" in setup_sheet(tiny_job("klipper-gantry").plan, klipper).work_zero
    offset = dataclasses.replace(prof, tool_offset_mm=(0.0, 0.0, 12.5))
    assert "tip is X0 Y0 Z12.5 mm from it" in setup_sheet(tiny_job(MACHINE).plan, offset).work_zero


def test_page_lists_inputs_stock_in_mm_settings_and_lines(tmp_path: Path):
    out = tmp_path / "b.gcode"
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "-q", "-o", str(out), "--report", str(tmp_path / "b.html")])
    assert r.exit_code == 0, r.output
    html = (tmp_path / "b.html").read_text()
    doc = payload(html)
    assert "wall (mesh, 300 × 50 × 160 mm, scale 1, 2,400 parts)" in html
    assert "10 mm cubes" in html and "junction-deviation" in html and "machine-time lower bound" in html
    assert "ruckig" not in doc["summary"]["timing_model"]
    prof = profile(MACHINE)
    p = sample_job(MACHINE, "wall", "pyramid").plan
    first = spots(p.stock_initial[:1], prof)[0]
    assert f"<td>[{first.cell[0]}, {first.cell[1]}, {first.cell[2]}]</td><td>{first.x_mm:g}</td><td>{first.y_mm:g}</td>" in html
    assert "<code>$110</code></td><td>≥ 6000 mm/min" in html and 'id="bed-map"' in html
    # each move's first line is its boundary comment in the file
    lines = out.read_text().splitlines()
    fl = i32(doc["first_line"])
    assert len(fl) == doc["n_moves"] + 1 and fl[-1] == len(lines) + 1
    for m in (0, 1, doc["n_moves"] - 1):
        assert lines[fl[m] - 1].startswith(f"(move {m + 1}/"), lines[fl[m] - 1]


# ---------------------------------------------------------------------------- what the file does


def _lowered(text: str, move: int) -> tuple[str, int]:
    """``text`` with the Z of the first travel line of ``move`` (1-based) lowered to 1 mm: the
    kind of hand edit the dry run catches, and the plan's path does not show.  Returns the text
    and the 1-based line changed."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"(move {move}/"))
    i = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("G0 X"))
    lines[i] = re.sub(r"Z[-\d.]+", "Z1", lines[i])
    return "\n".join(lines) + "\n", i + 1


def test_the_page_stores_each_point_once_and_the_viewer_gets_every_polyline_back():
    job = sample_job(MACHINE, "wall", "pyramid")
    fp = program_paths(job.program.text, profile(MACHINE), job.plan.n_moves)
    assert fp is not None
    pts, start = fp.joined()
    assert len(pts) == len(fp.points) - int(fp.has_head[1:].sum()) and start[-1] == len(pts)
    for m in range(job.plan.n_moves):  # what viewer.js does with path_joined
        a = start[m] - 1 if m > 0 and start[m] > 0 else start[m]
        assert np.array_equal(pts[a:start[m + 1]], fp.points[fp.start[m]:fp.start[m + 1]]), m


def test_the_view_draws_the_file_and_marks_where_it_fails():
    job = tiny_job(MACHINE)
    prof = profile(MACHINE)
    bad, line = _lowered(job.program.text, 2)
    good_page = payload(report_text("t", job.plan, job.toolpath, job.timing, prof, verify(job, MACHINE),
                                    job.program.text))
    rep = verify(job, MACHINE, bad)
    assert not rep.ok
    bad_page = payload(report_text("t", job.plan, job.toolpath, job.timing, prof, rep, bad))
    assert bad_page["path_source"] == "program" and bad_page["n_violations"] == len(rep.violations)
    gs, bs = i32(good_page["path_start"]), i32(bad_page["path_start"])
    gp, bp = i32(good_page["path"]).reshape(-1, 3), i32(bad_page["path"]).reshape(-1, 3)
    # move 1 is drawn the same; move 2 differs, with a point at Z 1 mm
    assert np.array_equal(gp[gs[0]:gs[1]], bp[bs[0]:bs[1]])
    m2 = bp[bs[1]:bs[2]]
    assert not np.array_equal(gp[gs[1]:gs[2]], m2) and (m2[:, 2] == 1 * PATH_SCALE).any()
    assert i32(bad_page["viol_lines"])[0] == rep.violations[0].line and bad_page["summary"]["first_violation_line"] \
        == rep.violations[0].line
    assert bad_page["summary"]["verdict"].startswith(f"FAILED: {len(rep.violations)} violations, first line ")
    at = i32(bad_page["viol_at"]).reshape(-1, 3)[0]
    assert np.all(np.isfinite(at)) and at[2] <= 10 * PATH_SCALE  # marked down where the tip went, not at clearance
    assert line >= i32(bad_page["first_line"])[1]  # the edit is inside move 2's lines


@pytest.mark.skipif(CHROMIUM is None, reason="needs chromium (Debian: apt-get install chromium)")
def test_setup_sheet_and_line_links_in_headless_chromium(tmp_path: Path):
    from PIL import Image

    job = sample_job(MACHINE, "wall", "pyramid")
    prof = profile(MACHINE)
    text = job.program.text
    bad, bad_line = _lowered(text, 3)
    rep_bad = verify(job, MACHINE, bad)
    pages = {}
    for name, t, rep in (("good", text, verify(job, MACHINE)), ("bad", bad, rep_bad)):
        pages[name] = tmp_path / f"{name}.html"
        pages[name].write_text(report_text(name, job.plan, job.toolpath, job.timing, prof, rep, t), encoding="utf-8")
    fl = i32(payload(pages["good"].read_text())["first_line"])
    target = int(fl[40]) + 3  # a line inside move 41
    b = Browser()
    try:
        b.goto(pages["good"])
        b.wait_for("document.body?.getAttribute('data-rendered')")
        stock = b.evaluate("document.getElementById('stock-in').textContent")
        zero = b.evaluate("document.getElementById('work-zero').textContent")
        b.evaluate(f"(() => {{ window.location.hash = 'line={target}'; return true; }})()")
        assert b.wait_for("document.body.getAttribute('data-rendered') === '41'")
        label = b.evaluate("document.getElementById('move-label').textContent")
        b.evaluate("(() => { window.location.hash = 'move=3'; return true; })()")
        b.wait_for("document.body.getAttribute('data-rendered') === '3'")
        b.pump(0.3)
        good_shot = b.screenshot("#view")
        good_low = b.evaluate("Math.min(...document.getElementById('view').data.find(t => t.name === 'path').z)")
        problems = [p for p in b.console_problems() if not p.startswith("log warning: Canvas2D")]
        requests = b.requests()
        b.goto(pages["bad"])  # a failed program opens at its first violation's move
        first_bad = rep_bad.violations[0].move
        assert b.wait_for(f"document.body?.getAttribute('data-rendered') === '{first_bad}'")
        b.pump(0.3)
        bad_shot = b.screenshot("#view")
        bad_low = b.evaluate("Math.min(...document.getElementById('view').data.find(t => t.name === 'path').z)")
        marks = b.evaluate("document.getElementById('view').data.find(t => t.name === 'violations').x.length")
        button = b.evaluate("document.getElementById('first-bad').hidden")
        problems += [p for p in b.console_problems() if not p.startswith("log warning: Canvas2D")]
        requests += b.requests()
    finally:
        b.close()
    p0 = spots(job.plan.stock_initial[:1], prof)[0]
    assert f"[{p0.cell[0]}, {p0.cell[1]}, {p0.cell[2]}]{p0.x_mm:g}{p0.y_mm:g}" in stock.replace(" ", "").replace(
        f"[{p0.cell[0]},{p0.cell[1]},{p0.cell[2]}]", f"[{p0.cell[0]}, {p0.cell[1]}, {p0.cell[2]}]")
    assert "G54" in zero and "G10 L20 P1 X0 Y0 Z0" in zero
    assert label.startswith("after move 41 of ") and f"G-code lines {fl[40]}–{fl[41] - 1}" in label
    assert first_bad == 3 and bad_line >= fl[2] and marks == min(len(rep_bad.violations), 500) and button is False
    ia, ib = (np.asarray(Image.open(io.BytesIO(x)).convert("RGB")).astype(int) for x in (good_shot, bad_shot))
    assert ia.shape == ib.shape
    assert (np.abs(ia - ib).sum(axis=2) > 30).sum() > 40  # move 3 of the edited file looks different
    assert bad_low == 1.0 and good_low > 1.0  # its path goes down to the lowered Z
    assert problems == []
    assert all(u.startswith(("file://", "data:")) for u in requests), requests


# ---------------------------------------------------------------------------- pictures


def test_preview_pictures_have_a_title_strip_and_the_stage_in_each_frame(tmp_path: Path):
    from PIL import Image

    from pnpcam.render.animation import Animation, frames
    from pnpcam.render.header import with_header
    from pnpcam.render.stages import sheet

    p = tiny_job(MACHINE).plan
    plain = Image.new("RGB", (600, 50), (255, 255, 255))
    a, b = with_header(plain, ""), with_header(plain, "job: a -> b · LOS · 2 moves")
    assert a.size == b.size and a.height > plain.height
    strip = slice(0, a.height - plain.height)
    ta, tb = np.asarray(a)[strip, :120], np.asarray(b)[strip, :120]
    assert (ta == 255).all() and (tb < 128).any()  # the title is drawn at the top left
    assert (np.asarray(a)[strip, -60:] < 128).any()  # and the axes at the right
    s1, s2 = sheet(p, title="x"), sheet(p, title="x")
    assert s1.tobytes() == s2.tobytes()  # deterministic
    fs = frames(p, Animation(n_frames=3), "title")
    assert len({f.size for f in fs}) == 1
    g = tmp_path / "job.gcode"
    job = tiny_job(MACHINE)
    g.write_text(job.program.text)
    (tmp_path / "job.plan.json").write_text(json.dumps({**plan_to_dict(p), "inputs": [
        {"role": "source", "file": "a.stl"}, {"role": "destination", "file": "b.stl"}]}))
    r = CliRunner().invoke(main, ["preview", str(g), "-o", str(tmp_path / "s.png"), "--gif", str(tmp_path / "s.gif")])
    assert r.exit_code == 0, r.output
    from pnpcam.app.files import plan_inputs
    from pnpcam.cli.preview import picture_title

    title = picture_title("job.gcode", p, plan_inputs(tmp_path / "job.plan.json"), MACHINE)
    assert title == f"job.gcode: a.stl -> b.stl · LOS · {p.n_moves} moves in {p.n_stages} stages · machine {MACHINE}"
