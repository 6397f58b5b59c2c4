"""Planner invariants on random buildable structures (Hypothesis)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pnpcam.plan.cost import pair_costs
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.grid import VoxelGrid


@st.composite
def stable(draw, name: str) -> VoxelGrid:
    nx, ny = draw(st.integers(1, 5)), draw(st.integers(1, 4))
    h = np.array(draw(st.lists(st.integers(0, 4), min_size=nx * ny, max_size=nx * ny))).reshape(nx, ny)
    if h.sum() == 0:
        h[0, 0] = 1
    occ = np.arange(4)[None, None, :] < h[:, :, None]
    return VoxelGrid(occ, 10.0, name).cropped()


@settings(max_examples=60, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["+x", "-x", "+y", "-y"]), st.integers(1, 2), st.booleans(),
       st.integers(0, 2**16))
def test_every_strategy_replays_and_gos_is_a_lower_bound(src, dst, side, layers, align, seed):
    scene = make_scene(src, dst, SceneOptions(align=align, stock=StockSpec(side=side, layers=layers)))
    results = {s: plan(scene, s, seed) for s in ("gos", "los", "gss", "rss", "opt")}
    bound = results["gos"].lower_bound
    # the column-flow bound used by every other strategy equals GOS's assignment cost
    assert all(p.lower_bound == bound for p in results.values())
    # OPT reaches the bound with a feasible order
    assert results["opt"].cost == bound
    for name, p in results.items():
        seq = p.sequence
        assert np.array_equal(seq.costs, pair_costs(seq.picks, seq.places, p.z_max))
        assert p.cost == int(seq.costs.sum())
        assert len(seq) == scene.n_movers + len(scene.stock_initial)
        if name != "gos" or seq.feasible:
            assert p.replay_violation() is None, name
            assert p.cost >= bound
    assert results["gos"].cost == bound


@settings(max_examples=40, deadline=None)
@given(stable("a"), stable("b"))
def test_gos_infeasible_assignments_really_deadlock(src, dst):
    p = plan(make_scene(src, dst, SceneOptions()), "gos")
    if not p.sequence.feasible:
        # the pairs in any order break top access: try the given order
        assert p.replay_violation() is not None


@settings(max_examples=25, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["los", "gss", "rss", "opt", "gos"]),
       st.sampled_from(["grbl-gantry", "grbl-gantry-adaptive", "marlin-xyz", "linuxcnc-gantry", "linuxcnc-gantry-sensor",
                        "klipper-gantry"]))
def test_every_built_program_verifies(src, dst, strategy, machine):
    from jobs import profile

    from pnpcam.job import build_job
    from pnpcam.verify.simulate import verify_program

    prof = profile(machine)
    scene = make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    p = plan(scene, strategy, 1)
    if not p.sequence.feasible:
        return  # a GOS deadlock is refused by the toolpath stage (tested elsewhere)
    job = build_job(p, prof)
    rep = verify_program(job.program.text, prof, p)
    assert rep.ok, rep.violations[:3]
    assert rep.picks == rep.places == p.n_moves


def rebuild_reference(cols, choose):
    """A selection strategy by the book: rebuild the accessible lists every step and move the
    pair ``choose(movers, voids)`` returns (indices into the canonical lists)."""
    from pnpcam.plan.strategies import accessible

    h = cols.h0.copy()
    out = []
    while True:
        am, av = accessible(h, cols.hf)
        if len(am) == 0:
            return out
        r, c = choose(am, av)
        out.append((tuple(am[r]), tuple(av[c])))
        h[am[r, 0], am[r, 1]] -= 1
        h[av[c, 0], av[c, 1]] += 1


def gss_reference(cols):
    """GSS: the first minimum of the accessible matrix, row-major (np.argmin)."""
    from pnpcam.plan.cost import cost_matrix

    return rebuild_reference(
        cols, lambda am, av: divmod(int(np.argmin(cost_matrix(am, av, cols.z_max))), len(av)))


@settings(max_examples=80, deadline=None)
@given(stable("a"), stable("b"), st.booleans())
def test_incremental_gss_equals_the_reference(src, dst, align):
    from pnpcam.plan.planner import columns
    from pnpcam.plan.strategies import gss

    cols = columns(make_scene(src, dst, SceneOptions(align=align)))
    seq = gss(cols)
    assert list(zip(map(tuple, seq.picks.tolist()), map(tuple, seq.places.tolist()), strict=True)) == [
        (tuple(a), tuple(b)) for a, b in gss_reference(cols)]


@settings(max_examples=80, deadline=None)
@given(stable("a"), stable("b"), st.booleans())
def test_gss_grid_transform_path_equals_the_reference(src, dst, align):
    """The same comparison with the grid-transform re-search forced at every column finish."""
    import pnpcam.plan.strategies as strat
    from pnpcam.plan.planner import columns

    cols = columns(make_scene(src, dst, SceneOptions(align=align)))
    old, strat.GSS_TRANSFORM_FACTOR = strat.GSS_TRANSFORM_FACTOR, -1
    try:
        seq = strat.gss(cols)
    finally:
        strat.GSS_TRANSFORM_FACTOR = old
    assert list(zip(map(tuple, seq.picks.tolist()), map(tuple, seq.places.tolist()), strict=True)) == [
        (tuple(a), tuple(b)) for a, b in gss_reference(cols)]


@settings(max_examples=80, deadline=None)
@given(stable("a"), stable("b"), st.booleans(), st.sampled_from([-1, 16, 10**9]))
def test_compiled_gss_equals_the_reference(src, dst, align, factor):
    """The numba kernel (used above GSS_JIT_MOVES moves) with the grid transform always, by
    default or never."""
    import pnpcam.plan.strategies as strat
    from pnpcam.plan.planner import columns

    cols = columns(make_scene(src, dst, SceneOptions(align=align)))
    old = strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES
    strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES = factor, -1
    try:
        seq = strat.gss(cols)
    finally:
        strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES = old
    assert list(zip(map(tuple, seq.picks.tolist()), map(tuple, seq.places.tolist()), strict=True)) == [
        (tuple(a), tuple(b)) for a, b in gss_reference(cols)]
    assert np.array_equal(seq.costs, pair_costs(seq.picks, seq.places, cols.z_max))


def test_incremental_gss_equals_the_reference_on_samples():
    from conftest import sample_grid

    import pnpcam.plan.strategies as strat
    from pnpcam.plan.planner import columns
    from pnpcam.plan.strategies import gss

    for a, b in (("pyramid", "igloo"), ("cube", "stairs")):
        cols = columns(make_scene(sample_grid(a), sample_grid(b), SceneOptions()))
        ref = gss_reference(cols)
        # default, always / never transform; numpy and the compiled kernel
        for factor, jit in itertools.product((strat.GSS_TRANSFORM_FACTOR, -1, 10**9), (10**9, -1)):
            old = strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES
            strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES = factor, jit
            try:
                seq = gss(cols)
            finally:
                strat.GSS_TRANSFORM_FACTOR, strat.GSS_JIT_MOVES = old
            assert [tuple(x) for x in seq.picks.tolist()] == [p for p, _ in ref]
            assert [tuple(x) for x in seq.places.tolist()] == [q for _, q in ref]


def rss_reference(cols, seed):
    """RSS: one uniformly random mover and one void per step, drawn in that order."""
    rng = np.random.default_rng(seed)
    return rebuild_reference(cols, lambda am, av: (int(rng.integers(len(am))), int(rng.integers(len(av)))))


@settings(max_examples=80, deadline=None)
@given(stable("a"), stable("b"), st.booleans(), st.integers(0, 2**16))
def test_incremental_rss_equals_the_reference(src, dst, align, seed):
    from pnpcam.plan.planner import columns
    from pnpcam.plan.strategies import rss

    cols = columns(make_scene(src, dst, SceneOptions(align=align, stock=StockSpec(layers=2))))
    seq = rss(cols, seed)
    assert list(zip(map(tuple, seq.picks.tolist()), map(tuple, seq.places.tolist()), strict=True)) == rss_reference(cols, seed)


def test_incremental_rss_equals_the_reference_on_a_sample():
    from conftest import sample_grid

    from pnpcam.plan.planner import columns
    from pnpcam.plan.strategies import rss

    cols = columns(make_scene(sample_grid("cube"), sample_grid("stairs"), SceneOptions()))
    seq = rss(cols, 7)
    ref = rss_reference(cols, 7)
    assert [tuple(x) for x in seq.picks.tolist()] == [p for p, _ in ref]
    assert [tuple(x) for x in seq.places.tolist()] == [q for _, q in ref]
