"""ruckig timing against an independent closed-form jerk-limited (7-segment) profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, tiny_job

from pnpcam.machine.profile import Limits
from pnpcam.timing.ruckig_timing import segment_duration_s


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
    prof = profile("grbl-gantry")
    job = tiny_job("grbl-gantry")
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
