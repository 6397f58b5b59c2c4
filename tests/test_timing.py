"""ruckig timing against an independent closed-form jerk-limited (7-segment) profile."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, tiny_job

from pnpcam.job import build_job
from pnpcam.machine.profile import Limits, TimingModel
from pnpcam.timing.planner import segment_duration_s


def scurve_time(d: float, v: float, a: float, j: float) -> float:
    """Rest-to-rest minimum time of a 1-D move under |v|, |a|, |j| limits (textbook S-curve)."""

    def accel_phase(vp: float) -> tuple[float, float]:
        t = vp / a + a / j if vp * j >= a * a else 2 * math.sqrt(vp / j)
        return t, vp * t / 2  # duration and distance of reaching vp from rest

    ta, da = accel_phase(v)
    if 2 * da <= d:
        return 2 * ta + (d - 2 * da) / v
    vp = (-a / j + math.sqrt((a / j) ** 2 + 4 * d / a)) * a / 2
    if vp * j < a * a:
        vp = (d * d * j / 4) ** (1 / 3)
    return 2 * accel_phase(vp)[0]


@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 800), st.floats(5, 300), st.floats(50, 5000), st.floats(500, 100000))
def test_single_axis_matches_closed_form(d, v, a, j):
    lim = Limits((v, v, v), (a, a, a), (j, j, j))
    t = segment_duration_s((d, 0, 0), lim)
    ref = scurve_time(d, v, a, j)
    assert abs(t - ref) <= 0.05 * ref + 1e-6


def test_job_total_within_five_percent_of_independent_integration():
    prof = dataclasses.replace(profile("grbl-gantry-paper"), timing=TimingModel("stop", 0.01, 5.0, ""))
    job = build_job(tiny_job("grbl-gantry-paper").plan, prof)
    lim = prof.limits
    pos = job.toolpath.resolved_positions((prof.grid_origin_mm[0], prof.grid_origin_mm[1], prof.clearance_mm))
    prev = np.vstack([[prof.grid_origin_mm[0], prof.grid_origin_mm[1], prof.clearance_mm], pos[:-1]])
    ref = 0.0
    for k, p0, p1, f, dw in zip(job.toolpath.kind, prev, pos, job.toolpath.feed_mm_min, job.toolpath.dwell_s, strict=True):
        if k == 4:
            ref += dw
        if k not in (0, 1):
            continue
        disp = np.abs(p1 - p0)
        axes = np.nonzero(disp > 1e-9)[0]
        if len(axes) == 0:
            continue
        assert len(axes) == 1  # the x-then-y template only makes single-axis segments
        ax = int(axes[0])
        v = lim.max_velocity_mm_s[ax] if k == 0 else min(lim.max_velocity_mm_s[ax], f / 60)
        ref += scurve_time(float(disp[ax]), v, lim.max_accel_mm_s2[ax], lim.max_jerk_mm_s3[ax])
    print(f"ruckig {job.timing.total_s:.3f} s, closed form {ref:.3f} s")
    assert abs(job.timing.total_s - ref) / ref < 0.05


def test_ruckig_trajectory_integrates_to_the_displacement():
    from ruckig import InputParameter, Ruckig, Trajectory

    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [123.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [100.0], [500.0], [20000.0]
    traj = Trajectory(1)
    Ruckig(1).calculate(inp, traj)
    ts = np.linspace(0, traj.duration, 4001)
    vel = np.array([traj.at_time(t)[1][0] for t in ts])
    assert np.trapezoid(vel, ts) == pytest.approx(123.0, rel=1e-3)
    lim = Limits((100, 100, 100), (500, 500, 500), (20000, 20000, 20000))
    assert segment_duration_s((123, 0, 0), lim) == pytest.approx(traj.duration)


def test_diagonal_is_not_faster_than_either_axis():
    lim = Limits((100, 100, 30), (500, 500, 200), (50000, 50000, 20000))
    t = segment_duration_s((300, 100, 0), lim)
    assert t >= segment_duration_s((300, 0, 0), lim) - 1e-9


# ------------------------------------------------------------ firmware junction models

JD = TimingModel("junction_deviation", 0.01, 5.0, "")
SCV = TimingModel("square_corner", 0.01, 5.0, "")
LIM = Limits((100.0, 100.0, 30.0), (500.0, 500.0, 200.0), (1e6, 1e6, 1e6))


def trapezoid_s(length: float, v: float, a: float, v0: float = 0.0, v1: float = 0.0) -> float:
    """Constant-acceleration time over ``length`` from ``v0`` to ``v1`` with cruise ``v``."""
    d_acc, d_dec = (v * v - v0 * v0) / (2 * a), (v * v - v1 * v1) / (2 * a)
    if d_acc + d_dec <= length:
        return (v - v0) / a + (v - v1) / a + (length - d_acc - d_dec) / v
    vp = math.sqrt((2 * a * length + v0 * v0 + v1 * v1) / 2)
    return (vp - v0) / a + (vp - v1) / a


def chain(pts, feeds=None, model=JD):
    from pnpcam.timing.planner import chain_durations_s

    pts = np.asarray(pts, dtype=float)
    f = np.zeros(len(pts) - 1) if feeds is None else np.asarray(feeds, dtype=float)
    return chain_durations_s(pts, f, model, LIM)


@pytest.mark.parametrize("length", [2.0, 10.0, 300.0])
def test_single_segment_is_a_trapezoid(length):
    assert chain([(0, 0, 0), (length, 0, 0)]).sum() == pytest.approx(trapezoid_s(length, 100.0, 500.0))
    # a Z segment: Z's limits; a feed move: the feed is the cruise speed
    assert chain([(0, 0, 0), (0, 0, length)]).sum() == pytest.approx(trapezoid_s(length, 30.0, 200.0))
    assert chain([(0, 0, 0), (length, 0, 0)], [600.0]).sum() == pytest.approx(trapezoid_s(length, 10.0, 500.0))


def test_colinear_segments_run_through_at_full_speed():
    assert chain([(0, 0, 0), (40, 0, 0), (100, 0, 0)]).sum() == pytest.approx(trapezoid_s(100.0, 100.0, 500.0))


def test_reversal_stops():
    assert chain([(0, 0, 0), (50, 0, 0), (0, 0, 0)]).sum() == pytest.approx(2 * trapezoid_s(50.0, 100.0, 500.0))


def test_grbl_square_corner_junction_speed():
    # 90° X then Y: cos θ = 0, sin(θ/2) = √½; along the junction vector (−1, 1)/√2 each axis may
    # take a/√½, so a_j = 500·√2 (grbl planner.c)
    s = math.sqrt(0.5)
    vj = math.sqrt(500 * math.sqrt(2) * 0.01 * s / (1 - s))
    ref = trapezoid_s(200.0, 100.0, 500.0, 0.0, vj) + trapezoid_s(200.0, 100.0, 500.0, vj, 0.0)
    assert chain([(0, 0, 0), (200, 0, 0), (200, 200, 0)]).sum() == pytest.approx(ref)


def test_klipper_square_corner_runs_at_square_corner_velocity():
    # klippy: at 90° the junction speed is square_corner_velocity itself
    ref = trapezoid_s(200.0, 100.0, 500.0, 0.0, 5.0) + trapezoid_s(200.0, 100.0, 500.0, 5.0, 0.0)
    assert chain([(0, 0, 0), (200, 0, 0), (200, 200, 0)], model=SCV).sum() == pytest.approx(ref)


def test_a_shallow_bend_is_faster_than_stopping():
    pts = [(0, 0, 0), (0, 0, 20), (60, 0, 50), (120, 0, 50)]
    stop = sum(trapezoid_s(float(np.linalg.norm(np.subtract(b, a))), *_lim(a, b)) for a, b in itertools.pairwise(pts))
    t = chain(pts).sum()
    assert t < stop
    assert t > sum(float(np.abs(np.subtract(b, a)[2])) / 30 for a, b in itertools.pairwise(pts))  # Z alone


def _lim(a, b):
    u = np.abs(np.subtract(b, a)) / np.linalg.norm(np.subtract(b, a))
    v = min(lim / x for lim, x in zip(LIM.max_velocity_mm_s, u, strict=True) if x > 1e-12)
    acc = min(lim / x for lim, x in zip(LIM.max_accel_mm_s2, u, strict=True) if x > 1e-12)
    return v, acc


# ------------------------------------------------------------ stop model without jerk control

TRAP = TimingModel("stop", 0.01, 5.0, "", stop_segments="trapezoid")
LCNC = Limits((120.0, 120.0, 40.0), (800.0, 800.0, 300.0), (10000.0, 10000.0, 5000.0))


@pytest.mark.parametrize(("disp", "feed", "cap", "want_s"), [
    ((100.0, 0.0, 0.0), 0.0, 0.0, 100 / 120 + 120 / 800),  # cruise: L/v + v/a (LinuxCNC's sim: 0.98 s)
    ((5.0, 0.0, 0.0), 0.0, 0.0, 2 * math.sqrt(5 / 800)),  # too short to cruise: a triangle
    ((0.0, 0.0, 30.0), 600.0, 0.0, 30 / 10 + 10 / 300),  # a feed move under its feed rate
    # a diagonal rapid: the axes would allow 120·√2 mm/s; [TRAJ] MAX_LINEAR_VELOCITY holds it at 120
    ((100.0, 100.0, 0.0), 0.0, 120.0, math.hypot(100, 100) / 120 + 120 / (800 * math.sqrt(2))),
    ((100.0, 100.0, 0.0), 0.0, 0.0, math.hypot(100, 100) / (120 * math.sqrt(2)) + 120 / 800),
])
def test_stop_trapezoid_is_the_closed_form_rest_to_rest_time(disp, feed, cap, want_s):
    from pnpcam.timing.planner import segments_durations_s

    model = dataclasses.replace(TRAP, max_path_velocity_mm_s=cap)
    got = segments_durations_s(np.zeros((1, 3)), np.array([disp]), np.array([feed]), np.array([True]), model, LCNC)
    assert got[0] == pytest.approx(want_s, rel=1e-12)
    # ruckig's jerk-limited profile of the same move is never faster
    jerk = segments_durations_s(np.zeros((1, 3)), np.array([disp]), np.array([feed]), np.array([True]),
                                dataclasses.replace(model, stop_segments="jerk_limited"), LCNC)
    assert jerk[0] >= got[0] - 1e-9


# ------------------------------------------------------------ Marlin's departures from GRBL

MARLIN = dataclasses.replace(JD, junction_acceleration="block", rapid_path_mm_min=6000.0)


@pytest.mark.parametrize(("model", "a_j"), [(JD, 200 * math.sqrt(2)), (MARLIN, 200.0)])
def test_junction_acceleration_from_the_axes_or_from_the_next_block(model, a_j):
    # X then Z at 90°: along the junction vector (−1, 0, 1)/√2 the axes allow min(500, 200)·√2
    # (GRBL); Marlin starts from the next block's own acceleration, Z's 200 mm/s²
    s = math.sqrt(0.5)
    vj = math.sqrt(a_j * 0.01 * s / (1 - s))
    ref = trapezoid_s(200.0, 100.0, 500.0, 0.0, vj) + trapezoid_s(50.0, 30.0, 200.0, vj, 0.0)
    assert chain([(0, 0, 0), (200, 0, 0), (200, 0, 50)], model=model).sum() == pytest.approx(ref)


def test_a_rapid_runs_at_the_rapid_feed_where_g0_takes_f():
    # a diagonal rapid: the axes allow 100·√2 mm/s; Marlin's G0 runs at the line's F (100 mm/s)
    length = math.hypot(100.0, 100.0)
    assert chain([(0, 0, 0), (100, 100, 0)]).sum() == pytest.approx(trapezoid_s(length, 100 * math.sqrt(2), 500 * math.sqrt(2)))
    assert chain([(0, 0, 0), (100, 100, 0)], model=MARLIN).sum() == pytest.approx(
        trapezoid_s(length, 100.0, 500 * math.sqrt(2)))
    # a feed move keeps its own F
    assert chain([(0, 0, 0), (100, 0, 0)], feeds=[1200.0], model=MARLIN).sum() == pytest.approx(
        trapezoid_s(100.0, 20.0, 500.0))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.one_of(st.just(0.0), st.floats(0.0, 1e4)), st.floats(1e-6, 1e4)), min_size=1, max_size=120),
       st.booleans())
def test_look_ahead_in_lockstep_is_the_vertex_by_vertex_pass(rows, ends_at_rest):
    """The planner's backward and forward passes over all runs between vertices at rest at once
    give, to the last bit, the vertex-by-vertex loop: any squared speed limits (zeros inside
    too), any reach, runs short and longer than the lockstep bound (then the loop itself)."""
    from pnpcam.timing.planner import _look_ahead, _look_ahead_loop

    vj2 = np.array([r[0] for r in rows] + [0.0 if ends_at_rest else 7.5])
    reach = np.array([r[1] for r in rows][: len(rows)])
    if ends_at_rest:
        vj2[0] = 0.0
    got, want = _look_ahead(vj2, reach), _look_ahead_loop(vj2, reach)
    assert got.tobytes() == want.tobytes()


@settings(max_examples=5, deadline=None)
@given(st.floats(0.001, 0.5))
def test_stop_delay_ends_every_chain_in_the_build_and_the_verifier(delay_s):
    """``[timing] stop_delay_s`` (GRBL's ``$1`` stepper idle lock): each chain's last segment
    holds it once, the total grows by chains × delay, and the verifier's estimate of the same
    program text grows by as much."""
    from pnpcam.toolpath.ops import FEED, RAPID
    from pnpcam.verify.simulate import verify_program

    base = profile("grbl-gantry")
    plain = dataclasses.replace(base, timing=dataclasses.replace(base.timing, stop_delay_s=0.0))
    late = dataclasses.replace(base, timing=dataclasses.replace(base.timing, stop_delay_s=delay_s))
    p = tiny_job("grbl-gantry").plan
    a, b = build_job(p, plain), build_job(p, late)
    assert b.program.text.splitlines()[6:] == a.program.text.splitlines()[6:]  # the same motion
    assert a.timing.chains == b.timing.chains > 0
    assert b.timing.total_s == pytest.approx(a.timing.total_s + b.timing.chains * delay_s, abs=1e-9)
    extra = b.timing.dur_s - a.timing.dur_s
    motion = (b.toolpath.kind == RAPID) | (b.toolpath.kind == FEED)
    assert np.all(np.isclose(extra[~motion], 0.0))
    assert np.isclose(extra, delay_s).sum() == b.timing.chains  # once per chain ...
    last = np.nonzero(motion)[0][-1]
    assert extra[last] == pytest.approx(delay_s)  # ... the program's last segment ends one
    est_a = verify_program(a.program.text, plain, p).est_time_s
    est_b = verify_program(b.program.text, late, p).est_time_s
    assert est_b - est_a == pytest.approx(b.timing.chains * delay_s, rel=1e-6)
