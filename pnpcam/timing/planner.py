"""Firmware planner models: the duration of every segment of a chain of straight lines.

A chain starts and ends at rest (see :mod:`pnpcam.timing.chain`).  Three models, chosen by the
profile's ``[timing] planner`` (``docs/machines.md``):

``stop``
    The machine stops at every vertex; each segment is a rest-to-rest, time-optimal,
    jerk-limited profile computed by ruckig (Berscheid & Kröger, RSS 2021) with the per-axis
    velocity, acceleration and jerk limits — or, with ``stop_segments = "trapezoid"``, a
    constant-acceleration trapezoid at the speed and acceleration no axis exceeds (a planner
    without jerk control: LinuxCNC 2.9's trajectory planner, measured in its own simulator,
    docs/benchmarks.md).  This is LinuxCNC under ``G61`` (exact path: it stops at every corner
    that is not colinear) and any firmware without look-ahead.

Every model caps a move's path speed at ``max_path_velocity_mm_s`` where the profile gives it
(LinuxCNC's ``[TRAJ] MAX_LINEAR_VELOCITY`` holds rapids too: a diagonal rapid is not the
axes' combined speed).

``junction_deviation``
    GRBL 1.1 and Marlin 2 (``CLASSIC_JERK`` off): constant-acceleration trapezoids planned over
    the chain with look-ahead.  The speed through a vertex is limited by the junction
    deviation ``δ`` (GRBL ``$11``, Marlin ``JUNCTION_DEVIATION_MM``):
    ``v² = a_j · δ · sin(θ/2) / (1 − sin(θ/2))`` with ``cos θ = −u₁·u₂`` and ``a_j`` the
    acceleration allowed along ``u₂ − u₁`` (grbl ``planner.c`` ``plan_buffer_line``) — with
    ``junction_acceleration = "block"`` also at most the next block's own acceleration
    (Marlin ``planner.cpp``: ``limit_value_by_axis_maximum(block->acceleration, …)``) — and by
    both segments' nominal speeds.  With ``rapids_at_feed`` a rapid's path speed is the
    profile's rapid feed (Marlin's G0 runs at the program's F, which pnpcam writes on every G0).  A segment's nominal speed and acceleration are the largest
    that no axis exceeds (grbl ``limit_value_by_axis_maximum``); a feed move's speed is also
    limited by its feed rate.

``square_corner``
    Klipper: the same trapezoid look-ahead, with ``δ = scv² (√2 − 1) / max_accel`` from
    ``square_corner_velocity`` (klippy ``toolhead.py``) and the junction also limited by the
    "approximated centripetal velocity" ``½ · L · a · tan(θ/2)`` of both segments
    (``Move.calc_junction``).  Speeds and accelerations are toolhead limits on the whole
    move (X's limits), scaled for Z by ``L / |dz|`` (``CartKinematics.check_move``).  Not
    modelled: ``minimum_cruise_ratio`` smoothing (it only lowers the peak of short moves).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from pnpcam.errors import TimingError
from pnpcam.machine.profile import Limits, TimingModel


def chain_durations_s(pts_mm: npt.NDArray[np.float64], feeds_mm_min: npt.NDArray[np.float64],
                      model: TimingModel, limits: Limits) -> npt.NDArray[np.float64]:
    """Duration of each segment of the chain ``pts[0] -> pts[1] -> …``, starting and ending at rest.

    Args:
        pts_mm: ``float64 (k + 1, 3)`` vertices (work mm).
        feeds_mm_min: ``float64 (k,)`` feed of each segment, 0 for a rapid.
        model: the profile's planner model; limits: per-axis limits.

    Returns:
        ``float64 (k,)`` seconds.
    """
    k = len(pts_mm) - 1
    rest = np.zeros(k, dtype=bool)
    if k:
        rest[0] = True
    return segments_durations_s(pts_mm[:-1], pts_mm[1:], feeds_mm_min, rest, model, limits)


def segments_durations_s(a_mm: npt.NDArray[np.float64], b_mm: npt.NDArray[np.float64],
                         feeds_mm_min: npt.NDArray[np.float64], rest_before: npt.NDArray[np.bool_],
                         model: TimingModel, limits: Limits) -> npt.NDArray[np.float64]:
    """Durations of many chains at once: segments ``a[i] -> b[i]`` in order, ``(m, 3)`` mm.

    ``rest_before[i]``: the machine is at rest before segment ``i`` (a chain starts there; the
    previous chain ends at rest).  Returns ``float64 (m,)`` seconds.
    """
    d = b_mm - a_mm
    m = len(d)
    if model.rapid_path_mm_min > 0:  # the firmware runs G0 at the program's F (Marlin)
        feeds_mm_min = np.where(feeds_mm_min > 0, feeds_mm_min, model.rapid_path_mm_min)
    if model.max_path_velocity_mm_s > 0:  # the firmware's path speed cap, as a feed
        cap = model.max_path_velocity_mm_s * 60.0
        feeds_mm_min = np.where(feeds_mm_min > 0, np.minimum(feeds_mm_min, cap), cap)
    if model.planner == "stop" and model.stop_segments == "trapezoid":
        length = np.linalg.norm(d, axis=1)
        out = np.zeros(m)
        on = length > 1e-9  # a zero-length move takes no time
        lk = length[on]
        vel, acc = _segment_limits(d[on] / lk[:, None], feeds_mm_min[on], model, limits)
        out[on] = _trapezoids(lk, vel, acc, np.zeros(len(lk) + 1))  # rest at every vertex
        return out
    if model.planner == "stop":
        key = np.column_stack([np.round(np.abs(d), 6), feeds_mm_min]) if m else np.zeros((0, 4))
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        sol = np.array([segment_duration_s((float(x[0]), float(x[1]), float(x[2])), limits, float(x[3])) for x in uniq])
        return sol[inv.reshape(-1)] if m else np.zeros(0)
    length = np.linalg.norm(d, axis=1)
    keep = length > 1e-9
    out = np.zeros(m)
    if not keep.any():
        return out
    # a chain break on a dropped (zero-length) segment moves to the next kept one
    brk = np.cumsum(rest_before)
    idx = np.nonzero(keep)[0]
    rb = np.ones(len(idx), dtype=bool)
    rb[1:] = brk[idx[1:]] != brk[idx[:-1]]
    lk, fk = length[idx], feeds_mm_min[idx]
    u = d[idx] / lk[:, None]
    vel, acc = _segment_limits(u, fk, model, limits)
    vj2 = _junction_v2(u, lk, vel, acc, model, limits)  # (n + 1,): between kept segments
    vj2[:-1][rb] = 0.0  # rest at every chain start ...
    vj2[1:][np.append(rb[1:], True)] = 0.0  # ... and at every chain end
    out[idx] = _trapezoids(lk, vel, acc, vj2)
    return out


def _segment_limits(u: npt.NDArray[np.float64], feed: npt.NDArray[np.float64], model: TimingModel,
                    limits: Limits) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    vmax = np.asarray(limits.max_velocity_mm_s)
    amax = np.asarray(limits.max_accel_mm_s2)
    au = np.abs(u)
    with np.errstate(divide="ignore"):
        if model.planner == "square_corner":
            zr = np.where(au[:, 2] > 1e-12, 1.0 / np.maximum(au[:, 2], 1e-300), np.inf)
            vel = np.minimum(vmax[0], vmax[2] * zr)
            acc = np.minimum(amax[0], amax[2] * zr)
        else:
            vel = np.min(np.where(au > 1e-12, vmax / np.maximum(au, 1e-300), np.inf), axis=1)
            acc = np.min(np.where(au > 1e-12, amax / np.maximum(au, 1e-300), np.inf), axis=1)
    vel = np.where(feed > 0, np.minimum(vel, feed / 60.0), vel)
    return vel, acc


def _junction_v2(u: npt.NDArray[np.float64], length: npt.NDArray[np.float64], vel: npt.NDArray[np.float64],
                 acc: npt.NDArray[np.float64], model: TimingModel, limits: Limits) -> npt.NDArray[np.float64]:
    """Squared speed limit at each vertex, ``(k + 1,)``: 0 at both ends (rest)."""
    k = len(u)
    vj2 = np.zeros(k + 1)
    if k < 2:
        return vj2
    p, c = u[:-1], u[1:]
    cos_t = -np.einsum("ij,ij->i", p, c)
    cap = np.minimum(vel[:-1], vel[1:]) ** 2
    sin_d2 = np.sqrt(np.clip(0.5 * (1.0 - cos_t), 0.0, 1.0))
    bend = (cos_t >= -0.999999) & (cos_t <= 0.999999)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_jd = np.where(bend, sin_d2 / np.where(bend, 1.0 - sin_d2, 1.0), 0.0)
        if model.planner == "square_corner":
            jd = junction_deviation_mm(model, limits)
            tan_d2 = sin_d2 / np.sqrt(np.maximum(0.5 * (1.0 + cos_t), 1e-300))
            v2 = np.minimum.reduce([r_jd * jd * acc[1:], r_jd * jd * acc[:-1],
                                    0.5 * length[1:] * acc[1:] * tan_d2, 0.5 * length[:-1] * acc[:-1] * tan_d2])
        else:
            amax = np.asarray(limits.max_accel_mm_s2)
            ju = c - p
            ju = np.abs(ju / np.maximum(np.linalg.norm(ju, axis=1), 1e-300)[:, None])
            aj = np.min(np.where(ju > 1e-12, amax / np.maximum(ju, 1e-300), np.inf), axis=1)
            if model.junction_acceleration == "block":  # Marlin: from the next block's own
                aj = np.minimum(aj, acc[1:])
            v2 = aj * model.junction_deviation_mm * r_jd
    # a reversal stops (grbl MINIMUM_JUNCTION_SPEED = 0); straight on runs at the nominal speeds
    vj2[1:-1] = np.where(cos_t < -0.999999, cap, np.where(cos_t > 0.999999, 0.0, np.minimum(v2, cap)))
    return vj2


def junction_deviation_mm(model: TimingModel, limits: Limits) -> float:
    """The junction deviation (mm) the planner model turns corners with: GRBL's and Marlin's own
    (``junction_deviation``), Klipper's from its square corner velocity (``square_corner``:
    ``scv² (√2 − 1) / max_accel``, klippy ``toolhead.py``); 0 for the ``stop`` model, which
    stops at every corner."""
    if model.planner == "junction_deviation":
        return model.junction_deviation_mm
    if model.planner == "square_corner":
        return model.square_corner_velocity_mm_s ** 2 * (math.sqrt(2.0) - 1.0) / float(limits.max_accel_mm_s2[0])
    return 0.0


def _trapezoids(length: npt.NDArray[np.float64], vel: npt.NDArray[np.float64], acc: npt.NDArray[np.float64],
                vj2: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Look-ahead (backward then forward pass) and the time of each trapezoid."""
    v2 = _look_ahead(vj2, 2.0 * acc * length)
    ve, vx = np.sqrt(v2[:-1]), np.sqrt(v2[1:])
    vn = np.maximum(vel, np.maximum(ve, vx))
    d_acc = (vn**2 - ve**2) / (2 * acc)
    d_dec = (vn**2 - vx**2) / (2 * acc)
    cruise = length - d_acc - d_dec
    full = cruise >= 0
    t_full = (vn - ve) / acc + (vn - vx) / acc + np.where(full, cruise, 0.0) / vn
    vp = np.sqrt(np.maximum((2 * acc * length + ve**2 + vx**2) / 2, 0.0))
    t_tri = (vp - ve) / acc + (vp - vx) / acc
    return np.asarray(np.where(full, t_full, t_tri), dtype=np.float64)


#: runs of moving vertices longer than this are passed vertex by vertex (:func:`_look_ahead`)
LOCKSTEP_MAX_RUN = 48


def _look_ahead(vj2: npt.NDArray[np.float64], reach: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The planner's two passes over the squared vertex speed limits ``vj2`` (``(k + 1,)``, all
    ``>= 0``) of ``k`` segments with ``reach = 2 a L`` each: backward, every vertex ``i`` at most
    ``v2[i + 1] + reach[i]`` (able to slow down to the next), then forward, every vertex ``i + 1``
    at most ``v2[i] + reach[i]``.

    A vertex at rest (0) stays at rest and cuts the dependence, so the runs of vertices between
    two at rest are passed at once, all the runs' ``d``-th vertices from the far end in one step:
    the same sums and minima as the vertex-by-vertex loop (kept for very long runs,
    :data:`LOCKSTEP_MAX_RUN`, and the reference of the tests)."""
    k = len(reach)
    rest = vj2 == 0.0
    idx = np.arange(k + 1)
    # backward: each vertex's distance to the next vertex at rest (or the last one) on its right
    barrier = rest.copy()
    barrier[-1] = True
    nxt = np.minimum.accumulate(np.where(barrier, idx, k)[::-1])[::-1]
    dist_b = nxt - idx
    barrier = rest.copy()
    barrier[0] = True
    prv = np.maximum.accumulate(np.where(barrier, idx, 0))
    dist_f = idx - prv
    if max(int(dist_b.max(initial=0)), int(dist_f.max(initial=0))) > LOCKSTEP_MAX_RUN:
        return _look_ahead_loop(vj2, reach)
    v2 = vj2.copy()
    order = np.argsort(dist_b, kind="stable")
    cuts = np.searchsorted(dist_b[order], np.arange(1, int(dist_b.max(initial=0)) + 2))
    for d in range(1, len(cuts)):
        i = order[cuts[d - 1] : cuts[d]]
        v2[i] = np.minimum(v2[i], v2[i + 1] + reach[i])
    order = np.argsort(dist_f, kind="stable")
    cuts = np.searchsorted(dist_f[order], np.arange(1, int(dist_f.max(initial=0)) + 2))
    for d in range(1, len(cuts)):
        j = order[cuts[d - 1] : cuts[d]]
        v2[j] = np.minimum(v2[j], v2[j - 1] + reach[j - 1])
    return v2


def _look_ahead_loop(vj2: npt.NDArray[np.float64], reach: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`_look_ahead` vertex by vertex."""
    k = len(reach)
    v2l = vj2.tolist()
    rl = reach.tolist()
    for i in range(k - 1, -1, -1):  # backward: able to slow down to the next entry speed
        v2l[i] = min(v2l[i], v2l[i + 1] + rl[i])
    for i in range(k):  # forward: able to reach the exit speed from the entry speed
        v2l[i + 1] = min(v2l[i + 1], v2l[i] + rl[i])
    return np.asarray(v2l, dtype=np.float64)


@lru_cache(maxsize=65536)
def segment_duration_s(disp_mm: tuple[float, float, float], limits: Limits, feed_mm_min: float = 0.0) -> float:
    """Time-optimal jerk-limited rest-to-rest duration of one straight segment (ruckig).

    Args:
        disp_mm: displacement ``(dx, dy, dz)`` mm (the sign does not matter).
        limits: per-axis limits.
        feed_mm_min: path speed limit (mm/min) for feed moves; 0 for rapids (axis limits only).
    """
    from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

    d = np.asarray(disp_mm, dtype=np.float64)
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return 0.0
    u = np.abs(d) / length
    vmax = np.asarray(limits.max_velocity_mm_s, dtype=np.float64).copy()
    if feed_mm_min > 0:
        vmax = np.minimum(vmax, np.maximum(u * feed_mm_min / 60.0, 1e-9))
    axes = np.nonzero(np.abs(d) > 1e-12)[0]  # only moving axes take part
    n = len(axes)
    otg = Ruckig(n)
    inp = InputParameter(n)
    inp.current_position = [0.0] * n
    inp.target_position = [float(d[a]) for a in axes]
    inp.max_velocity = [float(vmax[a]) for a in axes]
    inp.max_acceleration = [float(limits.max_accel_mm_s2[a]) for a in axes]
    inp.max_jerk = [float(limits.max_jerk_mm_s3[a]) for a in axes]
    if n > 1:
        inp.synchronization = Synchronization.Phase
    traj = Trajectory(n)
    res = otg.calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise TimingError(f"ruckig could not time segment {list(d)} mm ({res})")
    return float(traj.duration)
