"""The relocation step (pnpcam.order.relocate): it keeps the planner's invariants (every part
placed once, the same pairs and stages, top access and support) and never lengthens the
estimated empty travel it is judged by."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile
from test_strategies_props import stable

from pnpcam.job import build_job
from pnpcam.order.relocate import independent, relocate_order, relocated, tour_s
from pnpcam.order.timepair import time_pairing
from pnpcam.order.timestages import time_stages
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.verify.simulate import verify_program


def _rows(a: np.ndarray) -> list[tuple[int, ...]]:
    return sorted(map(tuple, a.tolist()))


@st.composite
def _stage(draw):
    m = draw(st.integers(1, 9))
    vals = st.floats(0.0, 10.0, allow_nan=False)
    cost = np.array(draw(st.lists(vals, min_size=m * m, max_size=m * m))).reshape(m, m)
    entry = np.array(draw(st.lists(vals, min_size=m, max_size=m)))
    leave = np.array(draw(st.lists(vals, min_size=m, max_size=m)))
    return cost, entry, leave


@settings(max_examples=200, deadline=None)
@given(_stage())
def test_relocation_is_a_permutation_that_never_lengthens_the_tour(stage):
    cost, entry, leave = stage
    m = len(entry)
    order = relocate_order(cost, entry, leave)
    assert sorted(order.tolist()) == list(range(m))
    assert tour_s(cost, entry, leave, order) <= tour_s(cost, entry, leave, np.arange(m)) + 1e-9


def test_relocation_moves_a_far_move_next_to_its_neighbours():
    """Four moves on a line, one visited out of place: the relocated tour visits them in line."""
    xs = np.array([0.0, 3.0, 1.0, 2.0])  # seat == pick position of each move; visiting 0, 3, 1, 2 doubles back
    cost = np.abs(xs[:, None] - xs[None, :])
    order = relocate_order(cost, np.abs(xs), np.zeros(4))
    assert xs[order].tolist() == [0.0, 1.0, 2.0, 3.0]


@settings(max_examples=40, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["los-stages", "los-paired", "opt-paired"]))
def test_relocated_keeps_the_planners_invariants(src, dst, which):
    """Every part placed once, the same pairs in the same stages, each pick on top and each
    place supported when it comes (replayed), the destination reached, and a verified program."""
    prof = profile("grbl-gantry")
    strategy, step = which.split("-")
    p = plan(make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), strategy)
    base = time_stages(p, prof) if step == "stages" else time_pairing(p, prof)
    q = relocated(base, prof)
    a, b = base.sequence, q.sequence
    assert q.replay_violation() is None
    assert np.array_equal(a.stages, b.stages)
    pairs = lambda s, k: sorted(zip(map(tuple, s.picks[s.stages == k].tolist()),  # noqa: E731
                                    map(tuple, s.places[s.stages == k].tolist()), strict=True))
    for k in np.unique(a.stages):
        assert pairs(a, k) == pairs(b, k)
        if not independent(a.picks[a.stages == k], a.places[a.stages == k]):  # dependent stages keep their order
            assert np.array_equal(a.picks[a.stages == k], b.picks[b.stages == k])
    assert _rows(b.picks) == _rows(a.picks) and _rows(b.places) == _rows(a.places)
    assert len({tuple(x) for x in b.places.tolist()}) == len(b.places)  # each void filled once
    assert np.array_equal(b.costs, pair_costs(b.picks, b.places, q.z_max))
    assert np.array_equal(q.world_final(), p.world_final())
    job = build_job(q, prof)
    assert verify_program(job.program.text, prof, q).ok


def test_stages_past_the_caps_keep_their_order(monkeypatch):
    """Stages above MAX_STAGE moves, and stages past the work cap, are left as they are."""
    from jobs import sample_job

    import pnpcam.order.relocate as relocate

    prof = profile("grbl-gantry")
    base = time_stages(sample_job("grbl-gantry", "eiger", "stairs").plan, prof)
    assert relocated(base, prof) is not base  # the sample job has stages worth relocating
    monkeypatch.setattr(relocate, "MAX_STAGE", 2)
    assert relocated(base, prof) is base
    monkeypatch.setattr(relocate, "MAX_STAGE", 400)
    monkeypatch.setattr(relocate, "MAX_WORK", 0)
    assert relocated(base, prof) is base
