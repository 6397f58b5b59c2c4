"""pnpcam.parallel: two pure halves on two cores give what they give one after the other."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile
from test_strategies_props import stable

from pnpcam import parallel
from pnpcam.errors import PlanError
from pnpcam.order.objective import fastest
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene

needs_two = pytest.mark.skipif(parallel.workers() < 2, reason="this process cannot fork safely here "
                               "(one CPU, no fork, or threads already running)")


class _Forks:
    """Counts ``os.fork`` calls in this process (the real fork still runs)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.n = 0
        real = os.fork

        def fork() -> int:
            self.n += 1
            return real()

        monkeypatch.setattr(parallel.os, "fork", fork)


@needs_two
def test_both_runs_the_child_half_in_another_process(monkeypatch):
    forks = _Forks(monkeypatch)
    parent = os.getpid()
    seen: list[int] = []

    def child() -> tuple[int, np.ndarray]:
        seen.append(1)  # lost with the child's memory
        return os.getpid(), np.arange(100_000) * 2  # larger than a pipe's buffer

    (pid, arr), mine = parallel.both(child, lambda: os.getpid())
    assert forks.n == 1 and mine == parent and pid != parent
    assert np.array_equal(arr, np.arange(100_000) * 2)
    assert seen == []  # the child half ran elsewhere


def test_one_worker_runs_the_halves_in_turn(monkeypatch):
    monkeypatch.setenv(parallel.WORKERS_ENV, "1")
    forks = _Forks(monkeypatch)
    order: list[str] = []
    a, b = parallel.both(lambda: order.append("child") or 1, lambda: order.append("here") or 2)
    assert (a, b) == (1, 2) and order == ["child", "here"] and forks.n == 0
    assert parallel.workers() == 1


@needs_two
def test_a_running_thread_keeps_it_in_one_process(monkeypatch):
    forks = _Forks(monkeypatch)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert parallel.workers() == 1
        assert parallel.both(lambda: 3, lambda: 4) == (3, 4)
    finally:
        stop.set()
        t.join()
    assert forks.n == 0


@needs_two
def test_a_failing_child_is_computed_here_and_raises_here(monkeypatch):
    calls: list[int] = []

    def child() -> int:
        calls.append(os.getpid())
        raise PlanError("stage 3 has no accessible void")

    with pytest.raises(PlanError, match="stage 3"):
        parallel.both(child, lambda: 1)
    assert calls == [os.getpid()]  # the child's own call is lost; this one raised


@needs_two
def test_a_child_that_dies_is_computed_here(monkeypatch):
    parent = os.getpid()

    def child() -> str:
        if os.getpid() != parent:
            os._exit(3)  # as if killed
        return "made here"

    assert parallel.both(child, lambda: 2) == ("made here", 2)


@needs_two
def test_an_error_here_reaps_the_child(monkeypatch):
    def here() -> int:
        raise PlanError("here failed")

    with pytest.raises(PlanError, match="here failed"):
        parallel.both(lambda: sum(range(10**7)), here)
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)  # no child left behind


@needs_two
def test_fastest_on_two_cores_is_fastest_on_one(monkeypatch):
    """The objective's candidates and the kept sequence's detour walk, split over two processes,
    give the same choice, times and toolpath as one process (castle -> igloo)."""
    from conftest import sample_grid

    prof = profile("grbl-gantry")
    scene = make_scene(sample_grid("castle"), sample_grid("igloo"), SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    p = plan(scene, "los")
    forks = _Forks(monkeypatch)
    delivered: list[bool] = []
    collect = parallel._collect

    def watched(pid: int, fd: int) -> tuple[object] | None:
        got = collect(pid, fd)
        delivered.append(got is not None)
        return got

    monkeypatch.setattr(parallel, "_collect", watched)
    two = fastest(p, prof)
    # the stages-by-time candidate, then half the detour walk and the bound, then the corner blends
    assert forks.n == 3
    assert delivered == [True, True, True]  # every child's result was used, none recomputed here
    monkeypatch.setenv(parallel.WORKERS_ENV, "1")
    one = fastest(p, prof)
    assert forks.n == 3
    assert two.kept == one.kept and two.times_s == one.times_s
    assert two.time_bound == one.time_bound and two.time_bound is not None
    assert np.array_equal(two.plan.sequence.picks, one.plan.sequence.picks)
    for field in ("kind", "xyz_mm", "feed_mm_min", "dwell_s", "move"):
        assert np.array_equal(getattr(two.toolpath, field), getattr(one.toolpath, field), equal_nan=field == "xyz_mm")


@needs_two
@settings(max_examples=25, deadline=None)
@given(stable("a"), stable("b"), st.sampled_from(["los", "opt", "gss"]))
def test_two_cores_choose_and_build_what_one_does(src, dst, strategy):
    """On random structures and strategies, ``fastest`` on two cores keeps the same candidate
    with the same times, toolpath and bound as on one (the halves: the stages-by-time candidate;
    a part of the detour walk with the bound)."""
    prof = profile("grbl-gantry")
    p = plan(make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm)), strategy)
    two = fastest(p, prof)
    os.environ[parallel.WORKERS_ENV] = "1"
    try:
        one = fastest(p, prof)
    finally:
        del os.environ[parallel.WORKERS_ENV]
    assert (two.kept, two.times_s, two.time_bound) == (one.kept, one.times_s, one.time_bound)
    assert np.array_equal(two.toolpath.xyz_mm, one.toolpath.xyz_mm, equal_nan=True)
    assert np.array_equal(two.toolpath.kind, one.toolpath.kind)


def test_the_command_starts_blas_with_one_thread(monkeypatch):
    import pnpcam.cli
    from pnpcam import console

    for name in console.BLAS_THREADS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "4")  # a user's own setting stays
    seen: dict[str, str | None] = {}
    monkeypatch.setattr(pnpcam.cli, "run", lambda: seen.update({n: os.environ.get(n) for n in console.BLAS_THREADS}))
    console.run()
    assert seen == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "4"}


def test_the_command_writes_the_same_program_on_one_and_two_cores(tmp_path):
    """``python -m pnpcam build`` (the console command: BLAS at one thread, so it forks) and the
    same with ``PNPCAM_WORKERS=1``: the same program and plan, byte for byte."""
    import subprocess
    import sys

    outs = []
    for workers in ("", "1"):
        env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", parallel.WORKERS_ENV)}
        if workers:
            env[parallel.WORKERS_ENV] = workers
        out = tmp_path / f"w{workers or 2}.gcode"
        subprocess.run([sys.executable, "-m", "pnpcam", "build", "castle", "starfish", "--voxels", "400",
                        "-o", str(out), "--quiet"], check=True, capture_output=True, env=env, timeout=120)
        outs.append((out.read_bytes(), out.with_name(out.stem + ".plan.json").read_bytes()))
    assert outs[0] == outs[1]


def test_the_walk_split_in_two_ranges_gives_the_walk_in_one():
    """The detour walk run by the caller in two ranges (``TwoCoreWalk``, with and without a
    computation beside it) gives the travels of the walk in one range, and the beside result."""
    from jobs import sample_job

    from pnpcam.job import TwoCoreWalk
    from pnpcam.toolpath.overlap import overlap_travels

    job = sample_job("grbl-gantry", "castle", "starfish")
    prof = profile("grbl-gantry")
    whole = overlap_travels(job.plan, prof)
    assert any(len(tr.candidates) > 1 for tr in whole)  # detours were made
    halves = TwoCoreWalk()
    assert overlap_travels(job.plan, prof, run=halves) == whole
    beside = TwoCoreWalk(lambda: len(whole))
    assert overlap_travels(job.plan, prof, run=beside) == whole
    assert beside.beside_result() == len(whole) and halves.beside_result() is None
