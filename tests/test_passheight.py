"""The pass heights of the machine-time bound: brute-force checks, and against the toolpath."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, sample_job
from overlap_reference import travel_candidates

from pnpcam.timing.bound import _margin_height
from pnpcam.timing.passheight import margin_level, margin_levels


def _corner_minimax(h: np.ndarray, s: tuple[int, int], t: tuple[int, int]) -> int:
    """Brute force: Dijkstra over the grid corners (each the highest of its four columns, the
    grid padded with empty columns, the own columns left out) from a corner of s to one of t,
    and the highest neighbour of either end."""
    hh = np.pad(h, 1)
    a, b = (s[0] + 1, s[1] + 1), (t[0] + 1, t[1] + 1)
    hh[a] = hh[b] = 0
    nx, ny = hh.shape

    def w(c: tuple[int, int]) -> int:
        return max((int(hh[i, j]) for i in (c[0] - 1, c[0]) for j in (c[1] - 1, c[1]) if 0 <= i < nx and 0 <= j < ny), default=0)

    goal = {(b[0] + di, b[1] + dj) for di in (0, 1) for dj in (0, 1)}
    best: dict[tuple[int, int], int] = {}
    pq = [(w(c), c) for c in ((a[0] + di, a[1] + dj) for di in (0, 1) for dj in (0, 1))]
    heapq.heapify(pq)
    while pq:
        v, u = heapq.heappop(pq)
        if u in best:
            continue
        best[u] = v
        if u in goal:
            break
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (u[0] + di, u[1] + dj)
            if 0 <= q[0] <= nx and 0 <= q[1] <= ny and q not in best:
                heapq.heappush(pq, (max(v, w(q)), q))
    around = max(int(hh[a[0] - 1 : a[0] + 2, a[1] - 1 : a[1] + 2].max()), int(hh[b[0] - 1 : b[0] + 2, b[1] - 1 : b[1] + 2].max()))
    return max(v, around)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=30, max_size=30),
       st.lists(st.tuples(st.integers(0, 5), st.integers(0, 4), st.integers(0, 5), st.integers(0, 4)), min_size=1, max_size=8))
def test_margin_levels_match_a_brute_force_corner_search(heights, moves):
    """The incremental walk of margin_levels gives, for both travels of every move, the level of
    a plain Dijkstra over the corners with the heights of that moment (and so does the
    from-scratch margin_level)."""
    h0 = np.asarray(heights, dtype=np.int64).reshape(6, 5)
    h = h0.copy()
    picks, places, want_c, want_e = [], [], [], []
    for pi, pj, qi, qj in moves:
        if h[pi, pj] == 0 or (pi, pj) == (qi, qj):
            continue
        if picks:
            want_e.append(_corner_minimax(h, places[-1][:2], (pi, pj)) if places[-1][:2] != (pi, pj) else 0)
        h[pi, pj] -= 1
        want_c.append(_corner_minimax(h, (pi, pj), (qi, qj)))
        assert margin_level(h, (pi, pj), (qi, qj)) == want_c[-1]
        h[qi, qj] += 1
        picks.append((pi, pj, 0))
        places.append((qi, qj, 0))
    if picks:
        args = (h0, np.asarray(picks, dtype=np.int64), np.asarray(places, dtype=np.int64))
        got_c, got_e, _, _ = margin_levels(*args)
        assert got_c.tolist() == want_c and got_e.tolist() == want_e


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 6), min_size=42, max_size=42), st.integers(0, 6), st.integers(0, 5),
       st.integers(0, 6), st.integers(0, 5), st.booleans())
def test_every_overlapped_path_reaches_the_margin_height(heights, si, sj, ti, tj, carrying):
    """The toolpath's every candidate (straight and detours) of a travel between two columns
    reaches at least the margin height the bound counts (the claim the bound rests on)."""
    prof = profile("grbl-gantry")
    h = np.asarray(heights, dtype=np.int64).reshape(7, 6)
    if (si, sj) == (ti, tj) or (carrying and h[si, sj] == 0):
        return
    p, o, ap = prof.part_mm, prof.grid_origin_mm, prof.approach_mm
    if carrying:
        h[si, sj] -= 1  # the part is off its column
    below = p if carrying else 0.0
    x0, y0 = o[0] + (si + 0.5) * p, o[1] + (sj + 0.5) * p
    x1, y1 = o[0] + (ti + 0.5) * p, o[1] + (tj + 0.5) * p
    a = (x0, y0, o[2] + h[si, sj] * p + below)  # the contact: the tip on the part's or the column's top
    b = (x1, y1, o[2] + h[ti, tj] * p + below + ap)  # the approach point above the other column
    need = float(_margin_height(np.asarray([margin_level(h, (si, sj), (ti, tj))]), prof, below)[0])
    for path in travel_candidates(h, prof, a, b, carrying, ap):
        assert max(q[2] for q in [a, *path]) >= need - 1e-9


@pytest.mark.parametrize("machine", ["grbl-gantry", "klipper-gantry"])
def test_every_candidate_travel_takes_at_least_its_bound(machine):
    """Per travel of a sample job, every candidate path the toolpath considered (not only the
    one kept), timed as its chain by the profile's planner model, takes at least that travel's
    bound plus the approach's."""
    from pnpcam.timing.bound import _approach_s, travel_bounds_s
    from pnpcam.timing.planner import segments_durations_s
    from pnpcam.toolpath.overlap import overlap_travels

    prof = profile(machine)
    job = sample_job(machine, "pyramid", "igloo")
    carried, empty = travel_bounds_s(job.plan, prof)
    fa = prof.approach_feed_mm_min
    approach = _approach_s(prof.approach_mm, min(fa / 60, prof.limits.max_velocity_mm_s[2]), prof.limits.max_accel_mm_s2[2])
    travels = overlap_travels(job.plan, prof, True)
    a, b, feed, rest, need, owner = [], [], [], [], [], []
    for t, (origin, lifted, contact, cands, _) in enumerate(travels[1:], start=1):
        for path in cands:
            pts = [origin, *([lifted] if lifted is not None else []), *path, contact]
            f = [0.0] * (len(pts) - 1)
            f[-1] = fa
            if lifted is not None:
                f[0] = 0.0 if prof.lift == "rapid" else fa
            a += pts[:-1]
            b += pts[1:]
            feed += f
            rest += [True] + [False] * (len(pts) - 2)
            owner += [len(need)] * (len(pts) - 1)
            need.append((carried[t // 2] if t % 2 else empty[t // 2 - 1]) + approach)
    d = segments_durations_s(np.asarray(a), np.asarray(b), np.asarray(feed), np.asarray(rest), prof.timing, prof.limits)
    took = np.bincount(np.asarray(owner), weights=d, minlength=len(need))
    assert len(need) > 2 * job.plan.n_moves - 1
    assert (took >= np.asarray(need) - 1e-9).all()
