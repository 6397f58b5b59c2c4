"""The fast planners against pnpcam 0.2.0's (tests/plan_reference.py), on Hypothesis
structures: same values everywhere, same moves wherever the method is the same."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plan_reference import column_flow as highs_flow
from plan_reference import los as los_reference
from plan_reference import nearest_neighbour_order as nn_reference
from plan_reference import opt as opt_reference
from scipy.optimize import linear_sum_assignment
from test_strategies_props import stable

import pnpcam.plan.strategies as strat
from pnpcam.errors import PlanError
from pnpcam.plan.cost import cost_matrix
from pnpcam.plan.flow import ColumnFlow, column_flow, flow_lower_bound, opt
from pnpcam.plan.model import Budget
from pnpcam.plan.order import nearest_neighbour_order
from pnpcam.plan.planner import columns, plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec


def moves(seq):
    return seq.picks.tolist(), seq.places.tolist(), seq.stages.tolist(), seq.costs.tolist()


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), min_size=1, max_size=60),
       st.lists(st.tuples(st.integers(-3, 10), st.integers(-3, 10)), min_size=60, max_size=60),
       st.one_of(st.none(), st.tuples(st.integers(-12, 20), st.integers(-12, 20))), st.integers(0, 6),
       st.sampled_from([0, 10]))
def test_nearest_neighbour_order_equals_the_quadratic_scan(picks, places, start, ring_limit, scan_max):
    """Duplicated pick columns, starts outside the grid, every ring limit (0 = always scan
    the moves left), the bucket path forced (scan_max 0) or not."""
    import pnpcam.plan.order as order

    p = np.array(picks, dtype=np.int64)
    q = np.array(places[: len(p)], dtype=np.int64)
    s = None if start is None else np.array(start, dtype=np.int64)
    old = order.RING_LIMIT, order.SCAN_MAX
    order.RING_LIMIT, order.SCAN_MAX = ring_limit, scan_max
    try:
        got = nearest_neighbour_order(p, q, s)
    finally:
        order.RING_LIMIT, order.SCAN_MAX = old
    assert got.tolist() == nn_reference(p, q, s).tolist()


def scenes(src, dst, side, layers, align):
    return make_scene(src, dst, SceneOptions(align=align, stock=StockSpec(side=side, layers=layers)))


@settings(max_examples=80, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["+x", "-x", "+y", "-y"]), st.integers(1, 2), st.booleans())
def test_network_simplex_flow_equals_the_highs_lp_and_opt_equals_0_2_0(src, dst, side, layers, align):
    cols = columns(scenes(src, dst, side, layers, align))
    fl = column_flow(cols)
    a, b, amount = highs_flow(cols)
    assert fl.xy_cost == int((np.abs(a - b).sum(axis=1) * amount).sum())  # the same optimum
    assert int(fl.amount.sum()) == cols.n_moves
    ref = opt_reference(cols)
    # on the LP's flow, OPT's rounds (vectorized, O(n log n) order) give 0.2.0's moves exactly
    assert moves(opt(cols, ColumnFlow(a, b, amount))) == moves(ref)
    mine = opt(cols, fl)
    assert mine.cost == ref.cost == flow_lower_bound(cols) == flow_lower_bound(cols, fl)


@settings(max_examples=60, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["+x", "-y"]), st.integers(1, 2), st.booleans())
def test_los_equals_0_2_0_and_flow_stages_are_optimal(src, dst, side, layers, align):
    cols = columns(scenes(src, dst, side, layers, align))
    assert moves(strat.los(cols)) == moves(los_reference(cols))  # dense stages: the same moves
    old, strat.LOS_FLOW_PAIRS = strat.LOS_FLOW_PAIRS, -1  # every stage by the grid flow
    try:
        seq = strat.los(cols)
    finally:
        strat.LOS_FLOW_PAIRS = old
    # replay stage by stage: each stage's cost is the dense assignment optimum of its start state
    h = cols.h0.copy()
    for s in range(1, int(seq.stages.max(initial=0)) + 1):
        am, av = strat.accessible(h, cols.hf)
        c = cost_matrix(am, av, cols.z_max)
        r, k = linear_sum_assignment(c)
        here = seq.stages == s
        assert int(seq.costs[here].sum()) == int(c[r, k].sum())
        assert here.sum() == min(len(am), len(av))
        for (i, j, z), (x, y, w) in zip(seq.picks[here].tolist(), seq.places[here].tolist(), strict=True):
            assert z == h[i, j] - 1 and w == h[x, y]  # accessible at the stage's start
        np.subtract.at(h, (seq.picks[here, 0], seq.picks[here, 1]), 1)
        np.add.at(h, (seq.places[here, 0], seq.places[here, 1]), 1)
    assert np.array_equal(h, cols.hf)


def test_los_flow_stage_equals_the_dense_optimum_on_samples():
    """Large stages of real samples by both methods: the same stage costs."""
    from conftest import sample_grid

    cols = columns(make_scene(sample_grid("wall"), sample_grid("pyramid"), SceneOptions()))
    am, av = strat.accessible(cols.h0, cols.hf)
    c = cost_matrix(am, av, cols.z_max)
    r0, k0 = strat.stage_pairs(am, av, cols.z_max)
    old, strat.LOS_FLOW_PAIRS = strat.LOS_FLOW_PAIRS, -1
    try:
        r1, k1 = strat.stage_pairs(am, av, cols.z_max)
    finally:
        strat.LOS_FLOW_PAIRS = old
    assert len(r1) == len(r0) == min(len(am), len(av)) and len(set(k1.tolist())) == len(k1)
    assert int(c[r0, k0].sum()) == int(c[r1, k1].sum())


def test_plan_solves_the_column_flow_once(monkeypatch):
    from conftest import sample_grid

    import pnpcam.plan.flow as flow_mod
    import pnpcam.plan.planner as planner

    scene = make_scene(sample_grid("cube"), sample_grid("stairs"), SceneOptions())
    calls = []
    real = flow_mod.solve

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(flow_mod, "solve", counting)
    for name in ("opt", "gss", "rss"):
        calls.clear()
        p = planner.plan(scene, name)
        assert len(calls) == 1, name
        assert p.lower_bound == plan(scene, "opt").cost


def test_budget_stops_with_a_clear_message():
    from conftest import sample_grid

    scene = make_scene(sample_grid("wall"), sample_grid("pyramid"), SceneOptions())
    budget = Budget(max_s=1e-9)
    with pytest.raises(PlanError, match=r"planning stopped after .* \(limit --max-seconds 1e-09\) at los stages 1 of"):
        plan(scene, "los", budget=budget)
    seen = []
    plan(scene, "gss", budget=Budget(progress=lambda what, done, total: seen.append((what, done, total)), every_s=0.0))
    assert seen and all(w == "gss moves" and 0 <= d < t for w, d, t in seen)
    with pytest.raises(PlanError, match="must be > 0 s"):
        Budget(max_s=0)


@settings(max_examples=60, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["+x", "-x", "+y", "-y"]), st.integers(1, 2), st.booleans())
def test_compiled_flow_decomposition_equals_the_python_walk(src, dst, side, layers, align):
    """The numba path walk (used above transport.JIT_ARCS arcs or JIT_STEPS part-steps) gives the Python walk's pairs."""
    import pnpcam.plan.transport as transport

    cols = columns(scenes(src, dst, side, layers, align))
    nx, ny = cols.h0.shape
    supply = (cols.h0 - cols.hf).reshape(-1).astype(np.int64)
    if not supply.any():
        return
    g = transport.grid_graph(nx, ny)
    f = transport.solve(g, supply)
    got = [transport.decompose(f, g.tails, g.heads, supply)]
    old = transport.JIT_ARCS, transport.JIT_STEPS
    try:
        for limit in (-1, 10**9):  # compiled, then Python
            transport.JIT_ARCS = transport.JIT_STEPS = limit
            got.append(transport.decompose(f, g.tails, g.heads, supply))
    finally:
        transport.JIT_ARCS, transport.JIT_STEPS = old
    assert all(a.tolist() == b.tolist() for r in got[1:] for a, b in zip(r, got[0], strict=True))
    s, v, amount = got[1]
    assert int((amount * (np.abs(s // ny - v // ny) + np.abs(s % ny - v % ny))).sum()) == int(f.sum())


def test_compiled_nearest_neighbour_order_on_a_large_stage():
    """Above SCAN_MAX the compiled bucket/ring kernel runs (default ring limit): the same
    order as the O(n²) scan on 3,000 moves with shared pick columns, far and near places."""
    rng = np.random.default_rng(11)
    p = rng.integers(0, 60, (3000, 3))
    q = np.concatenate([rng.integers(0, 60, (1500, 3)), rng.integers(200, 260, (1500, 3))])
    for start in (None, np.array([-40, 300, 0])):
        assert nearest_neighbour_order(p, q, start).tolist() == nn_reference(p, q, start).tolist()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 40))
def test_los_flow_stage_is_optimal_with_either_side_longer(seed, n_m, n_v):
    """The grid flow of a stage (shorter side shipped whole, the longer side's columns drained
    through per-layer nodes) against the dense assignment, movers or voids the longer side."""
    rng = np.random.default_rng(seed)
    cells = rng.choice(12 * 12, size=n_m + n_v, replace=False)  # one accessible cell per column
    xy = np.stack(np.divmod(cells, 12), axis=1)
    z = rng.integers(0, 6, size=n_m + n_v)
    am = np.column_stack([xy[:n_m], z[:n_m]]).astype(np.int64)
    av = np.column_stack([xy[n_m:], z[n_m:]]).astype(np.int64)
    c = cost_matrix(am, av, 7)
    r0, k0 = linear_sum_assignment(c)
    old, strat.LOS_FLOW_PAIRS = strat.LOS_FLOW_PAIRS, -1
    try:
        r1, k1 = strat.stage_pairs(am, av, 7)
    finally:
        strat.LOS_FLOW_PAIRS = old
    assert len(r1) == min(n_m, n_v) and len(set(r1.tolist())) == len(r1) and len(set(k1.tolist())) == len(k1)
    assert int(c[r1, k1].sum()) == int(c[r0, k0].sum())
