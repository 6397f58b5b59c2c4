"""--objective time: the re-pairing keeps top access and support, and is never slower."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, sample_job
from test_strategies_props import stable

from pnpcam.job import build_job
from pnpcam.order.objective import fastest
from pnpcam.order.timepair import time_pairing
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.verify.simulate import verify_program


def _rows(a: np.ndarray) -> list[tuple[int, ...]]:
    return sorted(map(tuple, a.tolist()))


@settings(max_examples=40, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["los", "opt", "gss"]))
def test_time_pairing_never_breaks_top_access_or_support(src, dst, strategy):
    prof = profile("grbl-gantry")
    p = plan(make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), strategy)
    q = time_pairing(p, prof)
    assert q.replay_violation() is None  # every pick on top, every place supported, in order
    a, b = p.sequence, q.sequence
    assert np.array_equal(a.stages, b.stages)
    for s in np.unique(a.stages):  # the same parts leave and the same voids fill, stage by stage
        assert _rows(a.picks[a.stages == s]) == _rows(b.picks[b.stages == s])
        assert _rows(a.places[a.stages == s]) == _rows(b.places[b.stages == s])
    assert np.array_equal(b.costs, pair_costs(b.picks, b.places, q.z_max))
    assert np.array_equal(q.world_final(), p.world_final())
    job = build_job(q, prof)
    assert verify_program(job.program.text, prof, q).ok


@settings(max_examples=40, deadline=None)
@given(stable("a"), stable("b"))
def test_stages_by_time_are_los_stages(src, dst):
    """Each stage pairs the accessible movers and voids of its moment (as many pairs as the
    shorter side, one part per column), the whole is executable and ends in the destination,
    and the first stage — the same accessible sets as the strategy's — costs no more estimated
    carried time than LOS's own first stage."""
    from pnpcam.order.timepair import carried_time_s
    from pnpcam.order.timestages import time_stages
    from pnpcam.plan.strategies import accessible
    from pnpcam.voxel.grid import column_heights

    prof = profile("grbl-gantry")
    p = plan(make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), "los")
    q = time_stages(p, prof)
    assert q.replay_violation() is None
    assert np.array_equal(q.world_final(), p.world_final())
    s = q.sequence
    assert np.array_equal(s.costs, pair_costs(s.picks, s.places, q.z_max))
    h = column_heights(q.world_initial()).astype(np.int64)
    hf = column_heights(q.world_final()).astype(np.int64)
    for k in np.unique(s.stages):
        am, av = accessible(h, hf)
        pk, pl = s.picks[s.stages == k], s.places[s.stages == k]
        assert len(pk) == min(len(am), len(av))
        assert set(_rows(pk)) <= set(_rows(am)) and set(_rows(pl)) <= set(_rows(av))
        if k == 1 and len(pk):
            without = h.copy()
            without[am[:, 0], am[:, 1]] -= 1
            est = carried_time_s(without, prof, am, av)
            row = {tuple(x): i for i, x in enumerate(am.tolist())}
            col = {tuple(x): i for i, x in enumerate(av.tolist())}
            first = p.sequence.stages == 1
            mine, theirs = ([est[[row[tuple(x)] for x in a.tolist()], [col[tuple(x)] for x in b.tolist()]].sum()
                             for a, b in ((pk, pl), (p.sequence.picks[first], p.sequence.places[first]))])
            assert mine <= theirs + 1e-6
        np.subtract.at(h, (pk[:, 0], pk[:, 1]), 1)
        np.add.at(h, (pl[:, 0], pl[:, 1]), 1)
    assert verify_program(build_job(q, prof).program.text, prof, q).ok


def test_stages_by_time_on_big_stages_fall_back_to_the_strategy_rules(monkeypatch):
    """Stages over the size limits are paired by Eq. 1 and ordered by nearest neighbour, as LOS
    does: with both limits at their least, the stages are LOS's own."""
    import pnpcam.order.timestages as ts

    p = sample_job("grbl-gantry", "pyramid", "igloo").plan
    monkeypatch.setattr(ts, "MAX_CELLS", 0)
    monkeypatch.setattr(ts, "MAX_STAGE", 0)
    q = ts.time_stages(p, profile("grbl-gantry"))
    assert np.array_equal(q.sequence.picks, p.sequence.picks) and np.array_equal(q.sequence.places, p.sequence.places)
    assert np.array_equal(q.sequence.stages, p.sequence.stages)


@pytest.mark.parametrize("pair", [("eiger", "stairs"), ("pyramid", "igloo")])
def test_time_objective_is_never_slower_than_the_strategy(pair):
    prof = profile("grbl-gantry")
    p = sample_job("grbl-gantry", *pair).plan
    c = fastest(p, prof)
    times = dict(c.times_s)
    assert c.plan.replay_violation() is None
    # compared with straight travels; the kept one's detours only make it faster
    straight = {k.removesuffix(" (straight travels)"): v for k, v in times.items() if k.endswith("(straight travels)")}
    assert straight[c.kept] == min(straight.values()) <= straight["strategy order"]
    assert times[c.kept] <= straight[c.kept] + 1e-6
    job = build_job(c.plan, prof)
    assert job.timing.total_s == pytest.approx(times[c.kept])
    assert verify_program(job.program.text, prof, c.plan).ok
    assert c.strategy_cost == p.cost


def test_time_order_goes_round_a_wall_the_nearest_neighbour_order_ignores():
    """Two picks equally near the last seat (L1), one behind a tall wall: the nearest-neighbour
    order takes the first (lowest index), the time order the one the empty gripper reaches
    without climbing; and the carried estimate of a pair over the wall exceeds one beside it."""
    from pnpcam.order.timepair import carried_time_s, time_order
    from pnpcam.plan.order import nearest_neighbour_order

    prof = profile("grbl-gantry")
    h = np.zeros((8, 8), dtype=np.int64)
    h[2, 0:3] = 6  # a wall between the seat at (0, 0) and pick 0
    picks = np.array([[4, 0, 0], [0, 4, 0]], dtype=np.int64)
    places = np.array([[7, 7, 0], [7, 6, 0]], dtype=np.int64)
    h[4, 0] = h[0, 4] = 1
    h[7, 7] = h[7, 6] = 1
    h[0, 0] = 1
    last = np.array([0, 0, 0], dtype=np.int64)
    assert nearest_neighbour_order(picks, places, last).tolist() == [0, 1]
    assert time_order(h, prof, picks, places, last).tolist() == [1, 0]
    h = np.zeros((8, 8), dtype=np.int64)
    h[2, 0:2] = 6  # the picks are off their columns
    rows = np.array([[0, 0, 0], [0, 6, 0]], dtype=np.int64)
    c = carried_time_s(h, prof, rows, rows + np.array([4, 0, 0]))
    assert c[0, 0] > c[1, 1] > 0  # over the wall, beside it


@st.composite
def _stage(draw):
    """Random heights, a stage's picks and places (cells inside the grid), a last seat or none,
    and live heights or none."""
    nx, ny = draw(st.integers(1, 7)), draw(st.integers(1, 7))
    h = np.array(draw(st.lists(st.integers(0, 6), min_size=nx * ny, max_size=nx * ny)), dtype=np.int64).reshape(nx, ny)
    cell = st.tuples(st.integers(0, nx - 1), st.integers(0, ny - 1), st.integers(0, 6))
    m = draw(st.integers(1, 9))
    picks = np.array(draw(st.lists(cell, min_size=m, max_size=m)), dtype=np.int64)
    places = np.array(draw(st.lists(cell, min_size=m, max_size=m)), dtype=np.int64)
    last = np.array(draw(cell), dtype=np.int64) if draw(st.booleans()) else None
    live = h.copy() if draw(st.booleans()) else None
    return h, picks, places, last, live


@settings(max_examples=150, deadline=None)
@given(_stage(), st.sampled_from(["grbl-gantry", "marlin-xyz"]))
def test_time_order_from_the_stage_matrix_is_the_step_by_step_order(stage, machine):
    """The greedy order looked up in the per-stage matrix of estimates is the order of estimating
    every step's candidates as they come (the code before, tests/order_reference.py), ties and
    dependent stages included; and the line levels sampled one sample at a time are those of
    all samples at once."""
    from order_reference import line_level
    from order_reference import time_order as time_order_reference

    from pnpcam.order.timepair import _line_level, time_order
    from pnpcam.timing.passheight import corner_levels

    h, picks, places, last, live = stage
    prof = profile(machine)
    got = time_order(h, prof, picks, places, last, live)
    want = time_order_reference(h, prof, picks, places, last, live)
    assert (got is None) == (want is None)
    if got is not None:
        assert got.tolist() == want.tolist()
    c = corner_levels(h)
    assert np.array_equal(_line_level(c, picks[:, None, :2], places[None, :, :2]),
                          line_level(c, picks[:, None, :2], places[None, :, :2]))


def test_fastest_reports_how_far_it_is():
    """The objective's progress: the candidates as they are timed, then the kept one's detour
    walk, in order, without changing the choice."""
    from pnpcam.plan.model import Budget

    prof = profile("grbl-gantry")
    p = sample_job("grbl-gantry", "pyramid", "igloo").plan
    seen: list[tuple[str, int, int]] = []
    c = fastest(p, prof, Budget(None, lambda what, done, total: seen.append((what, done, total)), every_s=0.0))
    assert c.times_s == fastest(p, prof).times_s
    timed = [d for w, d, _ in seen if w == "objective time: candidates timed"]
    walk = [(d, t) for w, d, t in seen if w == "detours: travels"]
    assert timed == list(range(len(timed))) and len(timed) >= 2
    assert walk and walk[0][0] == 0 and walk[-1][0] == walk[-1][1] == 2 * p.n_moves
    assert all(d <= t == 2 * p.n_moves for d, t in walk)
    whats = [w for w, _, _ in seen]
    assert whats[0] == "objective time: re-pairing stages" and whats.index("detours: travels") > whats.index(
        "objective time: candidates timed")
