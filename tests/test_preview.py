"""The stage sheet (paper Fig. 10): panels, colours, the PNG the CLI writes."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from jobs import tiny_job

from pnpcam.cli import main
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.render.stages import BLUE, GREEN, GREY, RED, panels, sheet


def sample_plan(strategy: str):
    from conftest import sample_grid

    return plan(make_scene(sample_grid("pyramid"), sample_grid("igloo"), SceneOptions()), strategy, seed=1)


def count(p, colour) -> int:
    return int((p.colours == np.array(colour, dtype=np.uint8)).all(axis=1).sum())


def test_panels_follow_the_stages():
    pl = sample_plan("los")
    ps = panels(pl, max_panels=12)
    assert len(ps) == pl.n_stages + 1  # 5 LOS stages fit: one panel each, then the result
    seq = pl.sequence
    for s, p in enumerate(ps[:-1], start=1):
        assert count(p, RED) == int((seq.stages == s).sum())  # red = picked in this stage
        assert p.title.startswith(f"stage {s} of {pl.n_stages}")
    # at the start every part that is not where it belongs (movers, supplied stock) is red or green
    assert count(ps[0], GREEN) + count(ps[0], RED) == pl.n_moves
    done = ps[-1]
    assert len(done.cells) == int(pl.world_final().sum())
    assert count(done, GREY) + count(done, BLUE) == len(done.cells)
    assert count(done, BLUE) == len(pl.stock_final)


def test_many_stages_are_grouped():
    pl = sample_plan("gss")  # one stage per move
    ps = panels(pl, max_panels=6)
    assert len(ps) == 6
    assert sum(count(p, RED) for p in ps[:-1]) == pl.n_moves
    assert ps[0].title.startswith("stages 1-")


def test_sheet_size_and_pixels():
    img = sheet(sample_plan("los"), max_panels=4, cell_px=4)
    arr = np.asarray(img)
    assert img.mode == "RGB" and arr.shape[0] > 50 and arr.shape[1] > 200
    assert ((arr == np.array(RED)).all(axis=2)).any()  # top faces of picked parts, unshaded


def test_preview_cli_writes_the_same_png_twice(tmp_path: Path):
    import json

    from PIL import Image

    from pnpcam.plan.planner import plan_to_dict

    job = tiny_job("grbl-gantry")
    pf = tmp_path / "job.plan.json"
    pf.write_text(json.dumps(plan_to_dict(job.plan)))
    (tmp_path / "job.gcode").write_text(job.program.text)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    r = CliRunner().invoke(main, ["preview", str(pf), "-o", str(a)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["preview", str(tmp_path / "job.gcode"), "-o", str(b)])  # plan beside it
    assert r.exit_code == 0, r.output
    assert a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ia, ib = (Image.open(io.BytesIO(x.read_bytes())).convert("RGB") for x in (a, b))
    assert ia.height == ib.height and ia.size[0] > 0
    # the same picture; only the title strip differs (the program names its machine)
    plain = sheet(job.plan)
    strip = ia.height - plain.height
    box = (0, strip, plain.width, ia.height)
    assert strip > 0 and ia.crop(box).tobytes() == ib.crop(box).tobytes() == plain.tobytes()
    c = tmp_path / "c.png"
    r = CliRunner().invoke(main, ["preview", str(tmp_path / "job.gcode"), "-o", str(c)])
    assert r.exit_code == 0 and c.read_bytes() == b.read_bytes()  # same input, same bytes
    r = CliRunner().invoke(main, ["preview", str(tmp_path / "a.png"), "-o", str(b)])
    assert r.exit_code == 3 and "no plan file" in r.output


def test_without_pillow_the_preview_says_how_to_get_it(tmp_path: Path, monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)  # import PIL now raises ImportError
    pf = tmp_path / "p.plan.json"
    import json

    from pnpcam.plan.planner import plan_to_dict

    pf.write_text(json.dumps(plan_to_dict(tiny_job("grbl-gantry").plan)))
    r = CliRunner().invoke(main, ["preview", str(pf), "-o", str(tmp_path / "x.png")])
    assert r.exit_code == 10 and "pnpcam[preview]" in r.output
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("strategy", ["opt", "rss"])
def test_every_strategy_draws(strategy):
    pl = sample_plan(strategy)
    ps = panels(pl, max_panels=3)
    assert len(ps) == 3 and sum(count(p, RED) for p in ps[:-1]) == pl.n_moves
    arr = np.asarray(sheet(pl, max_panels=3, cell_px=2))
    assert ((arr == np.array(RED)).all(axis=2)).any() and ((arr == np.array(GREY)).all(axis=2)).any()


def overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


@pytest.mark.parametrize("cell_px", [1.0, 2.0, 3.5, 6.0, 40.0])
def test_no_text_overlaps_at_any_cell_size(cell_px):
    from PIL import ImageFont

    from pnpcam.render.stages import layout

    font = ImageFont.load_default()
    for pl in (sample_plan("los"), sample_plan("gss"), tiny_job("grbl-gantry").plan):
        ps = panels(pl, 12)
        lay = layout(pl, ps, font, cell_px)
        w, h = lay.size
        texts = lay.text_boxes()
        boxes = texts + list(lay.views) + [g for g in lay.gauges if g[2] > g[0]]
        for i, a in enumerate(boxes):
            assert 0 <= a[0] <= a[2] <= w and 0 <= a[1] <= a[3] <= h, (cell_px, a, lay.size)
            for b in boxes[i + 1:]:
                assert not overlap(a, b), (cell_px, a, b)
        assert [lb for _, _, lb in lay.legend][:3] == ["picked in these stages", "moves later", "in place"]
        if pl.n_moves < 20 or cell_px == 2.0:  # the drawn sheet is the one laid out
            assert sheet(pl, 12, cell_px).size == lay.size


def test_the_legend_is_in_the_picture():
    from pnpcam.render.stages import LEGEND

    img = sheet(sample_plan("los"), max_panels=4, cell_px=4)
    arr = np.asarray(img)
    band = arr[:30]  # the legend strip on top: a swatch of every colour
    for colour, _ in LEGEND:
        assert (band == np.array(colour)).all(axis=2).sum() >= 25, colour


def test_stock_is_a_gauge_not_a_field_of_parts():
    """A job with far more stock than structure: the views are sized to the structures alone."""
    from PIL import ImageFont

    from pnpcam.plan.stock import StockSpec
    from pnpcam.render.isometric import extent_px
    from pnpcam.render.stages import layout, stock_mask
    from pnpcam.voxel.grid import VoxelGrid

    block = np.ones((8, 8, 6), bool)
    small = np.zeros((8, 8, 6), bool)
    small[2:5, 2:5, :3] = True
    pl = plan(make_scene(VoxelGrid(block, 10.0, "block"), VoxelGrid(small, 10.0, "small"),
                         SceneOptions(align=False, stock=StockSpec(row_cells=40))), "los")
    assert len(pl.stock_final) > 2 * len(pl.destination)  # most of the parts go to the stock
    stock = stock_mask(pl)
    build = np.argwhere((pl.world_initial() | pl.world_final()) & ~stock)
    e = extent_px(build, 6.0)
    lay = layout(pl, panels(pl, 6), ImageFont.load_default(), 6.0)
    vw = lay.views[0][2] - lay.views[0][0]
    assert vw == int(np.ceil(e[2] - e[0])) + 1
    full = extent_px(np.argwhere(pl.world_initial() | pl.world_final()), 6.0)
    assert full[2] - full[0] > vw  # drawing the stock as parts would have been wider
    img = np.asarray(sheet(pl, 6, 6.0))
    g = lay.gauges[-1]
    row = img[(g[1] + g[3]) // 2, g[0]:g[2]]
    assert (row == np.array(BLUE)).all(axis=1).mean() > 0.99  # the finished job: the stock is full


def test_gif_has_the_frames_and_size_of_the_animation(tmp_path: Path):
    import json

    from PIL import Image

    from pnpcam.plan.planner import plan_to_dict
    from pnpcam.render.animation import Animation, frame_moves, frames

    pl = sample_plan("los")
    pf = tmp_path / "p.plan.json"
    pf.write_text(json.dumps(plan_to_dict(pl)))
    g = tmp_path / "job.gif"
    r = CliRunner().invoke(main, ["preview", str(pf), "--gif", str(g), "--frames", "24"])
    assert r.exit_code == 0, r.output
    assert "24 frames, 3.8 s" in r.output
    from pnpcam.cli.preview import picture_title

    expect = frames(pl, Animation(n_frames=24), picture_title("p", pl, (), None))
    with Image.open(g) as im:
        assert im.n_frames == 24 and im.size == expect[0].size and 300 <= im.size[0] <= 520
        durations = []
        for f in range(im.n_frames):
            im.seek(f)
            durations.append(im.info["duration"])
    assert durations == [100] * 23 + [1500]
    # first frame: nothing placed yet (no red); last: the finished structure, nothing green
    body = frames(pl, Animation(n_frames=24))  # the frames below the title strip
    first, last = (np.asarray(x) for x in (body[0], body[-1]))
    assert not (first == np.array(RED)).all(axis=2)[40:].any()
    assert (first == np.array(GREEN)).all(axis=2).sum() > (last == np.array(GREEN)).all(axis=2)[40:].sum()
    assert frame_moves(pl.n_moves, 24)[-1] == pl.n_moves and frame_moves(3, 40) == [0, 1, 2, 3]
    r = CliRunner().invoke(main, ["preview", str(pf)])
    assert r.exit_code == 2 and "--gif" in r.output
