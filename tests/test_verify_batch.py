"""The verifier's batched tests (:mod:`pnpcam.verify.batch`): the sweep equals the per-segment
sweep at every moment; the margin check is exact against brute force, kept by every overlapped
path pnpcam makes, and enforced on programs only where the profile promises it."""

from __future__ import annotations

import dataclasses
import itertools
import re

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, tiny_job, verify

from pnpcam.geometry import MARGIN_TOL_MM
from pnpcam.verify.batch import Margins, SegmentLog
from pnpcam.verify.simulate import verify_program
from pnpcam.verify.sweep import sweep_hit
from pnpcam.verify.world import GridGeometry

P = 10.0
coord = st.floats(-5.0, 65.0, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=25, max_size=25),
       st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4), st.sampled_from([-1, 1]), coord, coord, st.floats(0, 60),
                          coord, coord, st.floats(0, 60), st.booleans()), min_size=1, max_size=12),
       st.sampled_from([0.0, 5.0]))
def test_batched_sweep_equals_the_sweep_of_each_moment(heights, steps, gripper_half):
    """Segments between world changes, all tested at the end, hit exactly the columns
    :func:`sweep_hit` finds against the live heights, in program order."""
    top = np.asarray(heights, dtype=np.int64).reshape(5, 5)
    geom = GridGeometry(P, (0.0, 0.0, 0.0), 0.5, gripper_half)
    log = SegmentLog(top.copy())
    live = top.copy()
    expect = []
    for line, (i, j, d, ax, ay, az, bx, by, bz, carrying) in enumerate(steps, start=1):
        a, b = (ax, ay, az), (bx, by, bz)
        log.motion(line, None, a, b, carrying, True, False)
        hit = sweep_hit(live, geom, a, b, carrying)
        if hit is not None:
            expect.append((line, hit))
        if 0 <= live[i, j] + d <= 6:
            log.change((i, j), d)
            live[i, j] += d
    assert [(h.line, h.cell) for h in log.hits(geom)] == expect


def brute_miss(top: np.ndarray, own: set[tuple[int, int]], a, b, carrying: bool, half: float, m: Margins,
               slack: float, n: int = 3000) -> bool:
    """Sample the segment at ``n`` points: a miss is a column (not ``own``, not empty) whose square
    the footprint of half-width ``half + m.side_mm + slack`` overlaps while the tip is lower than
    the column's requirement plus ``slack`` (a positive slack finds every miss the check can report,
    a negative one only misses the check must report: a tip exactly at the requirement is clear)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    w = half + m.side_mm + slack
    below = P if carrying else 0.0
    nx, ny = top.shape
    i = np.arange(nx)[None, :, None]
    j = np.arange(ny)[None, None, :]
    x, y, z = pts[:, 0, None, None], pts[:, 1, None, None], pts[:, 2, None, None]
    mx = (x + w > i * P) & (x - w < (i + 1) * P)
    my = (y + w > j * P) & (y - w < (j + 1) * P)
    req = np.minimum(top[None] * P + below + m.clear_mm, m.cap_mm)
    bad = mx & my & (z < req + slack) & (top[None] > 0)
    for c in own:
        bad[:, c[0], c[1]] = False
    return bool(bad.any())



@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=36, max_size=36), coord, coord, st.floats(0, 70), coord, coord,
       st.floats(0, 70), st.booleans(), st.sampled_from([0.0, 1.0, 2.5]), st.sampled_from([0.0, 4.0]),
       st.integers(0, 5), st.integers(0, 5))
def test_margin_check_matches_brute_force(heights, ax, ay, az, bx, by, bz, carrying, side, clear, oi, oj):
    top = np.asarray(heights, dtype=np.int64).reshape(6, 6)
    a, b = (ax, ay, az), (bx, by, bz)
    geom = GridGeometry(P, (0.0, 0.0, 0.0), 0.5, 5.0)
    m = Margins(side, clear, 60.0)
    log = SegmentLog(top)
    log.change((oi, oj), 0)  # the column the travel starts from (a change of nothing)
    log.motion(7, 1, a, b, carrying, False, True)
    misses = log.misses(geom, m)
    exact = bool(misses)
    if exact:
        assert misses[0].line == 7 and misses[0].move == 1 and misses[0].column != (oi, oj)
    length = float(np.linalg.norm(np.subtract(b[:2], a[:2])))
    if length < 1e-9:
        assert not exact  # vertical motion is exempt
        return
    eps = max(0.02, float(np.linalg.norm(np.subtract(b, a))) / 3000)
    half = P / 2 if carrying else 5.0
    own = {(oi, oj)}
    if brute_miss(top, own, a, b, carrying, half, m, -eps):
        assert exact, "brute force (shrunk footprint, lowered requirement) misses the margins but the check does not"
    if exact:
        assert brute_miss(top, own, a, b, carrying, half, m, +eps), "the check reports a miss brute force does not find"


def test_the_heights_and_own_columns_of_each_moment():
    """A segment is judged against the heights of its own moment, and the columns of the vacuum
    switches before and after it are exempt."""
    top = np.zeros((4, 1), dtype=np.int64)
    top[1, 0] = 2
    geom = GridGeometry(P, (0.0, 0.0, 0.0), 0.5, 5.0)
    m = Margins(1.0, 4.0, 100.0)
    low = ((5.0, 5.0, 22.0), (35.0, 5.0, 22.0))  # the empty gripper 2 mm above column 1's top
    log = SegmentLog(top.copy())
    log.change((0, 0), 0)  # a vacuum switch over column 0
    log.motion(1, None, *low, False, False, True)  # column 1 two high, 2 mm under the tip: a miss
    log.change((3, 0), +1)  # a part set on column 3
    log.motion(2, None, *low, False, False, True)  # this travel joins columns 3 and 1: both exempt
    log.change((1, 0), -1)  # a part taken from column 1
    log.change((0, 0), 0)
    log.motion(3, None, *low, False, False, True)  # columns 1 and 3 one high, 12 mm under the tip: clear
    log.motion(4, None, (5.0, 5.0, 12.0), (35.0, 5.0, 12.0), False, False, True)  # 2 mm over column 1 (first), then column 3
    got = [(x.line, x.column, x.height, round(x.gap_mm, 3)) for x in log.misses(geom, m)]
    assert got == [(1, (1, 0), 2, 2.0), (4, (1, 0), 1, 2.0)]


def _carried_travel_lines(text: str) -> list[int]:
    """Indices of sideways G0 lines while a part is held."""
    out, held, prev = [], False, None
    for k, ln in enumerate(text.splitlines()):
        if ln == "M8":
            held = True
        elif ln == "M9":
            held = False
        mm = re.match(r"G0 X(\S+) Y(\S+) Z(\S+)$", ln)
        if mm:
            xy = (mm.group(1), mm.group(2))
            if held and prev is not None and xy != prev:
                out.append(k)
            prev = xy
    return out


def test_a_program_that_skims_a_column_is_refused_where_the_profile_keeps_margins():
    job = tiny_job("grbl-gantry")
    prof = profile("grbl-gantry")
    assert verify(job, "grbl-gantry").ok
    lines = job.program.text.splitlines()
    found = None
    for k in _carried_travel_lines(job.program.text):
        x, y, z = re.match(r"G0 X(\S+) Y(\S+) Z(\S+)$", lines[k]).groups()  # type: ignore[union-attr]
        lowered = [*lines[:k], f"G0 X{x} Y{y} Z{float(z) - 2.0:g}", *lines[k + 1:]]
        rep = verify_program("\n".join(lowered) + "\n", prof, job.plan)
        if rep.violations:
            found = (k, lowered, rep)
            break
    assert found is not None, "no carried travel point is at its margin"
    k, lowered, rep = found
    v = rep.violations[0]
    assert v.line in (k + 1, k + 2) and v.move is not None
    assert "within motion.side_margin_mm = 1 mm" in v.reason and "clearance_margin_mm = 4 mm" in v.reason
    assert all("margin" in x.reason for x in rep.violations)  # 2 mm lower still misses every part
    # every clearance mode keeps the margins: fixed and adaptive profiles refuse it too
    for mode in ("fixed", "adaptive"):
        other = verify_program("\n".join(lowered) + "\n", dataclasses.replace(prof, clearance_mode=mode), job.plan)
        assert [(x.line, x.reason) for x in other.violations] == [(x.line, x.reason) for x in rep.violations]
    # with no margins asked for (0 mm beside and above), the same program only has to miss the parts
    bare = dataclasses.replace(prof, side_margin_mm=0.0, clearance_margin_mm=0.0)
    assert verify_program("\n".join(lowered) + "\n", bare, job.plan).ok


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=49, max_size=49), st.integers(0, 6), st.integers(0, 6),
       st.integers(0, 6), st.integers(0, 6), st.booleans(), st.booleans())
def test_every_overlap_candidate_keeps_the_margins(heights, ai, aj, bi, bj, carrying, path_lift):
    """Every candidate path the overlapped toolpath makes passes the verifier's margin check."""
    from overlap_reference import travel_candidates

    prof = dataclasses.replace(profile("grbl-gantry"), grid_origin_mm=(0.0, 0.0, 0.0))
    h = np.asarray(heights, dtype=np.int64).reshape(7, 7)
    p, ap = prof.part_mm, prof.approach_mm
    h[ai, aj] = max(0, h[ai, aj] - (1 if carrying else 0))
    za = (h[ai, aj] + (1 if carrying else 0)) * p
    a = ((ai + 0.5) * p, (aj + 0.5) * p, za if path_lift else za + ap)
    b = ((bi + 0.5) * p, (bj + 0.5) * p, h[bi, bj] * p + (p if carrying else 0.0) + ap)
    geom = GridGeometry(p, (0.0, 0.0, 0.0), prof.pick_tolerance_mm, prof.tool_footprint_mm / 2)
    m = Margins(prof.side_margin_mm, prof.clearance_margin_mm, prof.clearance_mm)
    for path in travel_candidates(h, prof, a, b, carrying, ap if path_lift else 0.0):
        log = SegmentLog(h)
        log.change((ai, aj), 0)
        for u, v in itertools.pairwise([a, *path]):
            log.motion(1, None, u, v, carrying, False, True)
        log.change((bi, bj), 0)
        assert log.misses(geom, m) == [], path
    assert MARGIN_TOL_MM < 0.01


class _Worlds:
    def __init__(self, start: np.ndarray, goal: np.ndarray) -> None:
        self.start, self.goal = start, goal

    def world_initial(self) -> np.ndarray:
        return self.start

    def world_final(self) -> np.ndarray:
        return self.goal


def test_a_column_with_a_gap_drops_by_the_gap_when_its_top_is_taken():
    """The heights the batched sweep replays follow the world: taking the roof of a hollow column
    lowers it to the part under the gap, so the gripper may then pass just above that part."""
    start = np.zeros((3, 2, 4), dtype=bool)
    start[0, 0, [0, 2]] = True  # a gap at layer 1
    start[1, 1, :] = True  # a tall column beside the path (the sweep has something to test)
    goal = start.copy()
    goal[0, 0, 2] = False
    goal[2, 0, 0] = True
    program = "\n".join(["M9", "G0 X45 Y45 Z240", "G0 X45 Y45 Z30", "M8", "G4 P0.3", "G0 X45 Y45 Z50",
                         "G0 X65 Y45 Z20", "G1 X65 Y45 Z10 F600", "M9", "G4 P0.2", "G0 X65 Y45 Z15",
                         "G0 X45 Y45 Z15", "G0 X45 Y45 Z240"]) + "\n"
    # the sweep alone: a hand-written program that keeps no margins (every clearance mode checks them)
    prof = dataclasses.replace(profile("grbl-gantry-paper"), side_margin_mm=0.0, clearance_margin_mm=0.0)
    assert verify_program(program, prof, _Worlds(start, goal)).ok
    low = program.replace("G0 X45 Y45 Z15", "G0 X45 Y45 Z9")  # now it meets the part under the gap
    rep = verify_program(low, prof, _Worlds(start, goal))
    assert [(v.line, v.reason) for v in rep.violations][:1] == [(12, "gripper sweeps through occupied cell [0, 0, 0]")]
