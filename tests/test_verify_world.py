"""The verifier's world model and exact 3-D sweep, against brute force; issue-9 verifier gaps."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, sample_job, tiny_job, verify

from pnpcam.errors import DialectError
from pnpcam.machine.profile import load_profile
from pnpcam.post.dialect import dialect_from_dict
from pnpcam.verify.simulate import trace_program
from pnpcam.verify.sweep import sweep_hit
from pnpcam.verify.world import GridGeometry, HeightWorld

GEOM = GridGeometry(10.0, (0.0, 0.0, 0.0), 0.5)


def brute_hit(top: np.ndarray, a, b, carrying: bool, grow: float, n: int = 4000, geom: GridGeometry = GEOM) -> bool:
    """Sample the segment at ``n`` points; a hit is the moving body (the carried cube, or the
    empty gripper's footprint reaching up) grown by ``grow`` (shrunk when negative) meeting a
    column's box shrunk by the tolerance."""
    p, tol = geom.part_mm, geom.tol_mm
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    half = max(0.0, (p / 2 if carrying else geom.gripper_half_mm) + grow)
    below = (p if carrying else 0.0) + grow
    nx, ny = top.shape
    i = np.arange(nx)[None, :, None]
    j = np.arange(ny)[None, None, :]
    x, y, z = pts[:, 0, None, None], pts[:, 1, None, None], pts[:, 2, None, None]
    mx = (x + half > i * p + tol) & (x - half < (i + 1) * p - tol)
    my = (y + half > j * p + tol) & (y - half < (j + 1) * p - tol)
    mz = z - below < top[None] * p - tol
    return bool((mx & my & mz & (top[None] > 0)).any())


coord = st.floats(-5.0, 65.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=36, max_size=36), coord, coord, st.floats(0, 60), coord, coord,
       st.floats(0, 60), st.booleans(), st.booleans(), st.sampled_from([0.0, 2.0, 5.0]))
def test_sweep_matches_brute_force(heights, ax, ay, az, bx, by, bz, carrying, snap, gripper_half):
    top = np.asarray(heights, dtype=np.int64).reshape(6, 6)
    a, b = (ax, ay, az), (bx, by, bz)
    if snap:  # grid-aligned ends: vertical moves, moves along a row, corner contacts
        a = tuple(round(v / 5) * 5.0 for v in a)
        b = (a[0], a[1], b[2]) if b[2] > 30 else tuple(round(v / 5) * 5.0 for v in b)
    geom = GridGeometry(10.0, (0.0, 0.0, 0.0), 0.5, gripper_half)
    exact = sweep_hit(top, geom, a, b, carrying) is not None
    length = float(np.linalg.norm(np.subtract(b, a)))
    eps = max(0.02, length / 4000)  # the sampling step: an exact hit is found by a body grown by it
    if brute_hit(top, a, b, carrying, -eps, geom=geom):
        assert exact, "brute force (shrunk body) hits but the exact sweep does not"
    if exact:
        assert brute_hit(top, a, b, carrying, +eps, geom=geom), "the exact sweep hits but brute force (grown body) does not"


def test_sweep_reports_the_first_column_entered():
    top = np.zeros((6, 6), dtype=np.int64)
    top[2, 0] = 3
    top[4, 0] = 3
    assert sweep_hit(top, GEOM, (5.0, 5.0, 20.0), (55.0, 5.0, 20.0), False) == (2, 0, 2)
    assert sweep_hit(top, GEOM, (55.0, 5.0, 20.0), (5.0, 5.0, 20.0), False) == (4, 0, 2)
    # a 3-D climb that clears the first stack only near its far edge
    assert sweep_hit(top, GEOM, (5.0, 5.0, 20.0), (35.0, 5.0, 50.0), True) == (2, 0, 2)
    assert sweep_hit(top, GEOM, (5.0, 5.0, 40.5), (35.0, 5.0, 50.0), True) is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4), st.booleans()), min_size=1, max_size=60))
def test_world_heights_updated_incrementally(ops):
    rng = np.random.default_rng(0)
    occ = rng.random((5, 5, 6)) < 0.4
    w = HeightWorld(occ, GEOM)
    for i, j, put in ops:
        h = int(w.top[i, j])
        if put and h < 6:
            w.put((i, j, h))
        elif not put and h > 0:
            w.take((i, j, h - 1))
        ref = np.where(w.occ.any(axis=2), 6 - np.argmax(w.occ[:, :, ::-1], axis=2), 0)
        assert np.array_equal(w.top, ref)
        assert w.top_max == int(ref.max())


# --------------------------------------------------------------- issue 9: verifier gaps


def test_klipper_without_homing_is_refused():
    kj = sample_job("klipper-gantry", "pyramid", "igloo")  # the profile homes at start
    kl = [x for x in kj.program.text.splitlines() if x not in ("G28 Z", "G28 X Y")]
    rep = verify(kj, "klipper-gantry", "\n".join(kl))
    first_motion = next(i for i, x in enumerate(kl) if x.startswith("G0")) + 1
    assert rep.violations[0].line == first_motion and "before homing" in rep.violations[0].reason
    assert len([v for v in rep.violations if "homing" in v.reason]) == 1


def test_vacuum_state_is_unknown_until_the_program_sets_it():
    job = tiny_job("grbl-gantry")
    lines = job.program.text.splitlines()
    first_off = lines.index("M9")
    del lines[first_off]  # the program never switches the vacuum off before moving
    rep = verify(job, "grbl-gantry", "\n".join(lines))
    assert rep.violations and "vacuum state is set" in rep.violations[0].reason
    assert rep.violations[0].line == next(i for i, x in enumerate(lines) if x.startswith("G0")) + 1


def test_missing_first_vacuum_on_is_reported_at_the_first_place():
    job = sample_job("grbl-gantry", "pyramid", "igloo")
    lines = job.program.text.splitlines()
    first_on = lines.index("M8")
    del lines[first_on]
    rep = verify(job, "grbl-gantry", "\n".join(lines))
    first_place_off = next(i for i in range(first_on, len(lines)) if lines[i] == "M9") + 1
    v = [x for x in rep.violations if "nothing held" in x.reason]
    assert v and v[0].line == first_place_off and v[0].move == 1
    assert rep.violations[0].move == 1  # not thousands of lines later


def test_dialect_preamble_in_relative_or_inch_mode_is_a_dialect_error():
    import tomllib

    from pnpcam.resources import data_dir

    doc = tomllib.loads((data_dir("postprocessors") / "grbl.toml").read_text())
    for code, what in (("G91", "relative"), ("G20", "inches")):
        doc["program"]["preamble"] = ["G21", "G90", code]
        with pytest.raises(DialectError, match=f"'program.preamble' line '{code}' sets {code} \\({what}"):
            dialect_from_dict(doc, "grbl.toml")


def test_trace_program_positions_and_held():
    job = tiny_job("grbl-gantry")
    prof = profile("grbl-gantry")
    text = job.program.text
    pos, held = trace_program(text, prof)
    lines = text.splitlines()
    assert pos.shape == (len(lines), 3) and held.shape == (len(lines),)
    assert np.isnan(pos[0]).all()  # nothing commanded yet
    on = [i for i, x in enumerate(lines) if x == "M8"]
    off = [i for i, x in enumerate(lines) if x == "M9"][1:]  # the first one is the start-of-job off
    assert len(on) == len(off) == job.plan.n_moves
    for a, b in zip(on, off, strict=True):
        assert held[a:b].all() and not held[b]
    # the tip at every vacuum on is on top of the picked cell
    picks = job.plan.sequence.picks
    p = prof.part_mm
    o = np.asarray(prof.grid_origin_mm)
    expect = o + (picks + np.array([0.5, 0.5, 1.0])) * p
    assert np.allclose(pos[on], expect)


# --------------------------------------------------------------- overlapped 3-D travel


@settings(max_examples=120, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=49, max_size=49), st.integers(0, 6), st.integers(0, 6),
       st.integers(0, 6), st.integers(0, 6), st.booleans(), st.booleans())
def test_overlap_travel_is_clear_and_taut(heights, ai, aj, bi, bj, carrying, path_lift):
    """Every candidate path over any height map — the straight taut path and each detour (L-shaped,
    beside the midpoint, round the columns along grid lines), with the lift separate or part of
    the path: every segment clears it (exact sweep), it climbs then descends (concave along its
    unrolled length: never bends upward), never goes above the clearance plane, and with the
    lift in the path it is ``approach_mm`` above the contact before it leaves the start column."""
    import dataclasses

    from overlap_reference import travel_candidates

    prof = dataclasses.replace(profile("grbl-gantry"), grid_origin_mm=(0.0, 0.0, 0.0))
    h = np.asarray(heights, dtype=np.int64).reshape(7, 7)
    p, ap = prof.part_mm, prof.approach_mm
    lift = p if carrying else 0.0  # a carried part hangs one part below the tip
    h[ai, aj] = max(0, h[ai, aj] - (1 if carrying else 0))
    za = (h[ai, aj] + (1 if carrying else 0)) * p
    a = ((ai + 0.5) * p, (aj + 0.5) * p, za if path_lift else za + ap)
    b = ((bi + 0.5) * p, (bj + 0.5) * p, h[bi, bj] * p + lift + ap)
    geom = GridGeometry(p, (0.0, 0.0, 0.0), prof.pick_tolerance_mm)
    for path in travel_candidates(h, prof, a, b, carrying, ap if path_lift else 0.0):
        pts = [a, *path]
        assert pts[-1] == b
        for u, v in itertools.pairwise(pts):
            assert sweep_hit(h, geom, u, v, carrying) is None, (u, v)
            assert v[2] <= prof.clearance_mm + 1e-9
        z = [q[2] for q in pts]
        top = int(np.argmax(z))
        assert all(z[i] <= z[i + 1] + 1e-9 for i in range(top)) and all(z[i] >= z[i + 1] - 1e-9 for i in range(top, len(z) - 1))
        if path_lift and (ai, aj) != (bi, bj):
            half = (p / 2 if carrying else 0.0) + prof.side_margin_mm
            for u, v in itertools.pairwise(pts):  # where the footprint leaves the start square
                if max(abs(v[0] - a[0]), abs(v[1] - a[1])) >= p / 2 + half - 1e-9:
                    assert v[2] >= a[2] + ap - 1e-9 or u[2] >= a[2] + ap - 1e-9
                    break


def test_dialect_in_relative_mode_exits_6_naming_it(tmp_path):
    from click.testing import CliRunner

    from pnpcam.cli import main
    from pnpcam.resources import data_dir

    text = (data_dir("postprocessors") / "grbl.toml").read_text()
    (tmp_path / "grbl.toml").write_text(text.replace('preamble = ["G21", "G90", "G94", "G17"]',
                                                     'preamble = ["G21", "G91", "G94", "G17"]'))
    r = CliRunner().invoke(main, ["build", "pyramid", "igloo", "--dialects-dir", str(tmp_path), "-o",
                                  str(tmp_path / "job.gcode"), "-q"])
    assert r.exit_code == 6, r.output
    assert "grbl.toml" in r.output and "G91" in r.output and "relative" in r.output
    assert "pnpcam bug" not in r.output


def test_the_empty_gripper_is_a_body_not_a_point(tmp_path):
    """Between two tall columns there is only the 2 x 0.5 mm the tolerance leaves: a point passes,
    a real gripper does not.  The verifier's empty gripper has the profile's tool.footprint_mm
    (default: a part's width)."""
    top = np.zeros((6, 6), dtype=np.int64)
    top[1, 1] = top[2, 1] = 4  # two tall columns side by side: x 10..20 and 20..30, y 10..20
    between = ((20.0, 0.0, 10.0), (20.0, 40.0, 10.0))  # along the grid line x = 20, between them
    point = GridGeometry(10.0, (0.0, 0.0, 0.0), 0.5, 0.0)
    body = GridGeometry(10.0, (0.0, 0.0, 0.0), 0.5, 5.0)
    assert sweep_hit(top, point, (25.0, 0.0, 10.0), (25.0, 40.0, 10.0), False) is not None  # over one: hit
    assert sweep_hit(top, point, *between, False) is None  # the point slips between them
    assert sweep_hit(top, body, *between, False) is not None  # the gripper's body does not
    # and a gripper as wide as a part still reaches down into a gap a part fits
    top[:] = 0
    top[1, 2] = top[3, 2] = top[2, 1] = top[2, 3] = 4
    top[2, 2] = 1
    assert sweep_hit(top, body, (25.0, 25.0, 60.0), (25.0, 25.0, 10.0), False) is None
    # profiles: default footprint a part's width; never wider
    from pnpcam.errors import ProfileError

    assert load_profile("grbl-gantry").tool_footprint_mm == load_profile("grbl-gantry").part_mm
    (tmp_path / "wide.toml").write_text('extends = "grbl-gantry"\n[machine]\nname = "wide"\n'
                                        '[tool]\nfootprint_mm = 12.0\n')
    with pytest.raises(ProfileError, match=r"tool\.footprint_mm.*wider than a part"):
        load_profile("wide", (tmp_path,))
@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=16, max_size=16),
       st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3), st.sampled_from([-1, 1])), min_size=1, max_size=12),
       st.data())
def test_height_log_is_the_replayed_heights(heights, changes, data):
    """HeightLog.at gives, for every moment t and column, the heights after every change of the
    travels before t (the walk's live heights), for all queries at once."""
    from pnpcam.geometry import HeightLog

    h0 = np.asarray(heights, dtype=np.int64).reshape(4, 4)
    changed = np.asarray([c[:2] for c in changes], dtype=np.intp)
    delta = np.asarray([c[2] for c in changes], dtype=np.int64)
    log = HeightLog(h0, changed, delta)
    t = np.asarray(data.draw(st.lists(st.integers(0, len(changes)), min_size=1, max_size=20)), dtype=np.intp)
    ii = np.asarray(data.draw(st.lists(st.integers(0, 3), min_size=len(t), max_size=len(t))), dtype=np.intp)
    jj = np.asarray(data.draw(st.lists(st.integers(0, 3), min_size=len(t), max_size=len(t))), dtype=np.intp)
    want = []
    for tk, ik, jk in zip(t.tolist(), ii.tolist(), jj.tolist(), strict=True):
        h = h0.copy()
        for (ci, cj), d in zip(changed[:tk].tolist(), delta[:tk].tolist(), strict=True):
            h[ci, cj] += d
        want.append(h[ik, jk])
    assert log.at(t, ii, jj).tolist() == want


def test_overlap_travels_at_once_are_the_per_travel_candidates():
    """The batched walk (all straight paths, then all detours, over the HeightLog) gives exactly
    the candidates travel_candidates makes travel by travel over the live heights."""
    from overlap_reference import travel_candidates

    from pnpcam.toolpath.overlap import overlap_travels
    from pnpcam.voxel.grid import column_heights

    job = sample_job("grbl-gantry", "pyramid", "igloo")
    prof = profile("grbl-gantry")
    travels = overlap_travels(job.plan, prof)
    h = column_heights(job.plan.world_initial()).astype(np.int64)
    seq = job.plan.sequence
    here = None
    ap = prof.approach_mm
    for t, (origin, lifted, contact, cands, vias) in enumerate(travels):
        assert len(vias) == len(cands) and vias[0] == ()
        m, carrying = divmod(t, 2)
        a = origin if lifted is None else lifted
        if t > 0:
            assert prof.lift == "path" and a == here
        lift = ap if t > 0 else 0.0
        assert cands == travel_candidates(h, prof, a, (contact[0], contact[1], contact[2] + ap), bool(carrying), lift)
        here = contact
        cell = seq.places[m] if carrying else seq.picks[m]
        h[cell[0], cell[1]] += 1 if carrying else -1


def _taut_reference(h, prof, job):
    """One job's taut path the plain way (the per-job code the batched taut_paths replaced): every
    column of each leg's bounding block clipped on its own, the corners above the chord, the
    upper hull of :func:`overlap_reference.upper_hull`, vertical ends, back onto the legs."""
    import bisect
    import math

    from overlap_reference import upper_hull

    from pnpcam.geometry import clip_to_columns

    p, o, zc = prof.part_mm, prof.grid_origin_mm, prof.clearance_mm
    a, b = job.a, job.b
    half = (p / 2 if job.carrying else prof.tool_footprint_mm / 2) + prof.side_margin_mm
    xy = [(a[0], a[1]), *job.via, (b[0], b[1])]
    s_in, s_out, req, start = [], [], [], []
    s0, bends = 0.0, []
    col = lambda q: (math.floor((q[0] - o[0]) / p), math.floor((q[1] - o[1]) / p))  # noqa: E731
    for u, v in itertools.pairwise(xy):
        seg = math.hypot(v[0] - u[0], v[1] - u[1])
        for i in range(max(0, math.floor((min(u[0], v[0]) - half - o[0]) / p)), min(h.shape[0] - 1, math.floor((max(u[0], v[0]) + half - o[0]) / p)) + 1):
            for j in range(max(0, math.floor((min(u[1], v[1]) - half - o[1]) / p)), min(h.shape[1] - 1, math.floor((max(u[1], v[1]) + half - o[1]) / p)) + 1):
                t0, t1 = clip_to_columns(u, v, np.array([i]), np.array([j]), o, p, half)
                if (t0[0] < t1[0]) if seg > 0 else (t0[0] <= t1[0]):
                    r = o[2] + h[i, j] * p + (p if job.carrying else 0.0)
                    own = (i, j) in (col(a), col(b))
                    req.append(min(r if own else r + prof.clearance_margin_mm, zc))
                    s_in.append(t0[0] * seg + s0)
                    s_out.append(t1[0] * seg + s0)
                    start.append((i, j) == col(a))
        s0 += seg
        bends.append(s0)
    bends.pop()
    length = s0
    s_all, r_all = s_in + s_out, req + req
    leave = [s for s, st_ in zip(s_out, start, strict=True) if st_]
    if job.lift_mm > 0 and leave:
        s_all.append(min(leave))
        r_all.append(a[2] + job.lift_mm)
    if length == 0:
        top = max(r_all, default=-math.inf)
        return ([(a[0], a[1], top)] if top > max(a[2], b[2]) else []) + [b]
    up = [(s, r) for s, r in zip(s_all, r_all, strict=True) if r > a[2] + (b[2] - a[2]) * (s / length) + 1e-9]
    if not up:
        hull = [(0.0, a[2]), (length, b[2])]
    else:
        hull = upper_hull(np.array([0.0, length, *(s for s, _ in up)]), np.array([a[2], b[2], *(r for _, r in up)]))
        if hull[0] != (0.0, a[2]):
            hull.insert(0, (0.0, a[2]))
        if hull[-1] != (length, b[2]):
            hull.append((length, b[2]))
    if not bends:
        ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
        return [*((a[0] + ux * s, a[1] + uy * s, z) for s, z in hull[1:-1]), b]

    def at(s):
        k = min(max(bisect.bisect_right([q[0] for q in hull], s) - 1, 0), len(hull) - 2)
        (sa, za), (sb, zb) = hull[k], hull[k + 1]
        return za if sb <= sa else za + (zb - za) * (s - sa) / (sb - sa)

    inner = sorted([(s, z) for s, z in hull[1:-1] if all(abs(s - w) > 1e-9 for w in bends)] + [(w, at(w)) for w in bends])
    knots = [0.0, *bends, length]
    pts = []
    for s, z in inner:
        k = min(max(bisect.bisect_right(knots, s) - 1, 0), len(xy) - 2)
        f = (s - knots[k]) / (knots[k + 1] - knots[k]) if knots[k + 1] > knots[k] else 0.0
        pts.append((xy[k][0] + f * (xy[k + 1][0] - xy[k][0]), xy[k][1] + f * (xy[k + 1][1] - xy[k][1]), z))
    return [*pts, b]


xy_mm = st.one_of(st.integers(0, 12).map(lambda k: k * 5.0), st.floats(0.0, 60.0, allow_nan=False))


@settings(max_examples=120, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=36, max_size=36),
       st.lists(st.tuples(xy_mm, xy_mm, st.floats(0.0, 60.0), xy_mm, xy_mm, st.floats(0.0, 60.0), st.booleans(),
                          st.lists(st.tuples(xy_mm, xy_mm), max_size=3), st.sampled_from([0.0, 5.0])),
                min_size=1, max_size=6))
def test_taut_paths_at_once_are_each_jobs_own(heights, specs):
    """taut_paths of many jobs at once (separable slab clip, every job's hull candidates in one
    pass) gives exactly, to the last bit, the path each job gets on its own the plain way: any
    heights, ends on or off the column centres, detour waypoints, same-column jobs, lifts."""
    import dataclasses

    from pnpcam.toolpath.taut import TautJob, taut_paths

    prof = dataclasses.replace(profile("grbl-gantry"), grid_origin_mm=(0.0, 0.0, 0.0))
    h = np.asarray(heights, dtype=np.int64).reshape(6, 6)
    jobs = [TautJob((ax, ay, az), (bx, by, bz), carrying, tuple(via), lift, k)
            for k, (ax, ay, az, bx, by, bz, carrying, via, lift) in enumerate(specs)]
    got = taut_paths(prof, h.shape, jobs, lambda _, ii, jj: h[ii, jj])
    assert got == [_taut_reference(h, prof, job) for job in jobs]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=20, max_size=20),
       st.lists(st.tuples(st.integers(0, 3), st.integers(0, 4), st.sampled_from([-1, 1]), st.integers(0, 5)),
                min_size=1, max_size=15))
def test_corner_map_follows_the_walk(heights, changes):
    """CornerMap, changed one column at a time, has the corner heights made afresh from the live
    heights, and its kept components and free-corner graphs at every level are the ones made
    afresh."""
    from scipy import ndimage

    from pnpcam.toolpath.routes import CornerMap, _corner_heights, _free_graph, _round_any

    h = np.asarray(heights, dtype=np.int64).reshape(4, 5)
    cm = CornerMap(h)
    for i, j, d, level in changes:
        if h[i, j] + d < 0:
            continue
        cm.labels(level)  # kept from before the change unless the change reaches its level
        cm.graph(level)
        cm.blocked(level)
        h[i, j] += d
        cm.change(i, j, d)
        assert (cm.h == h).all() and (cm.r == _corner_heights(h)).all()
        for lv in range(6):
            assert (cm.labels(lv) == ndimage.label(_corner_heights(h) <= lv)[0]).all()
            assert (cm.graph(lv) != _free_graph(_corner_heights(h) <= lv)).nnz == 0
            assert (cm.blocked(lv) == _round_any(_corner_heights(h) > lv)).all()


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 7), st.integers(1, 7), st.data())
def test_free_graph_is_the_grid_graph_without_blocked_steps(cx, cy, data):
    """The free-corner graph has exactly the unit steps between 4-neighbouring free corners, each
    row's neighbours ascending (the CSR dijkstra reads)."""
    from pnpcam.toolpath.routes import _free_graph

    free = np.asarray(data.draw(st.lists(st.booleans(), min_size=cx * cy, max_size=cx * cy))).reshape(cx, cy)
    g = _free_graph(free)
    want = set()
    for i, j in itertools.product(range(cx), range(cy)):
        for di, dj in ((-1, 0), (0, -1), (0, 1), (1, 0)):
            if 0 <= i + di < cx and 0 <= j + dj < cy and free[i, j] and free[i + di, j + dj]:
                want.add((i * cy + j, (i + di) * cy + j + dj))
    rows = np.repeat(np.arange(cx * cy), np.diff(g.indptr))
    assert set(zip(rows.tolist(), g.indices.tolist(), strict=True)) == want and (g.data == 1).all()
    assert all((np.diff(g.indices[g.indptr[k]:g.indptr[k + 1]]) > 0).all() for k in range(cx * cy))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=64, max_size=64), st.integers(0, 7), st.integers(0, 7),
       st.integers(0, 7), st.integers(0, 7), st.integers(1, 6), st.integers(0, 12))
def test_bounded_route_search_is_the_full_one(heights, ai, aj, bi, bj, below, radius):
    """The grid route's first Dijkstra stops at a radius (then, if the end is not reached, the
    full search runs): any radius gives the route the full search gives."""
    import dataclasses
    from unittest import mock

    from pnpcam.toolpath import routes
    from pnpcam.toolpath.routes import route_corners

    prof = dataclasses.replace(profile("grbl-gantry"), grid_origin_mm=(0.0, 0.0, 0.0))
    h = np.asarray(heights, dtype=np.int64).reshape(8, 8)
    p = prof.part_mm
    a, b = ((ai + 0.5) * p, (aj + 0.5) * p, 0.0), ((bi + 0.5) * p, (bj + 0.5) * p, 0.0)
    with mock.patch.object(routes, "_search_radius", lambda near: 10**9):
        full = route_corners(h, prof, a, b, below)
    with mock.patch.object(routes, "_search_radius", lambda near: radius):
        bounded = route_corners(h, prof, a, b, below)
    assert (full is None) == (bounded is None)
    if full is not None and bounded is not None:
        assert full.pts == bounded.pts and (full.blocked == bounded.blocked).all()


_num = st.one_of(st.integers(-999, 999).map(str), st.floats(-999, 999, allow_nan=False).map(lambda v: f"{v:.3f}"),
                 st.sampled_from(["1.", ".5", "+2", "-0", "007", "1e3", "--1", ""]))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["G0", "G1", "G00", "g0", "G2", "G1 G0", "M8"]), _num, _num, _num, st.one_of(st.none(), _num),
       st.sampled_from(["", " ", "  ", " (c)", ";x"]), st.sampled_from(["grbl-gantry", "marlin-xyz", "klipper-gantry"]))
def test_plain_motion_lines_decode_as_the_general_path(code, x, y, z, f, tail, machine):
    """The verifier's fast path for ``G0 X.. Y.. Z..`` / ``G1 ... F..`` lines gives the same
    :class:`Decoded` as the general reader, and declines every other line."""
    from pnpcam.errors import VerifyError
    from pnpcam.verify.decode import decode, decode_plain
    from pnpcam.verify.interp import Interpreter
    from pnpcam.verify.parser import parse_line

    cx = Interpreter(profile(machine)).cx
    raw = f"{code} X{x} Y{y} Z{z}" + ("" if f is None else f" F{f}") + tail
    fast = decode_plain(raw, cx)
    try:
        general = decode(parse_line(raw, 1), cx)
    except VerifyError:
        assert fast is None
        return
    if fast is not None:
        assert fast == general
    elif (code in ("G0", "G1") and not tail and all(v not in ("", "1e3", "--1") for v in (x, y, z, f or "0"))
          and (f is None or float(f) > 0)):  # F ≤ 0 is refused: the general path says why
        raise AssertionError(f"a plain motion line took the general path: {raw!r}")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.sampled_from([0.0, -0.0, 1.5, 2.0, 1e-12, 7.25]) | st.floats(0, 50),
                          st.sampled_from([0.0, -0.0, 3.0, 3.0 + 1e-13]) | st.floats(-5, 50)), max_size=60))
def test_points_sorted_by_packed_ranks_are_the_lexsort(points):
    """The one unstable sort of packed dense ranks orders the taut-path corners exactly as
    np.lexsort((z, s, g)) does (points equal in all three are the same point, so their order
    does not matter), and the dense rank is np.unique's inverse: ties, signed zeros, near ties."""
    from pnpcam.toolpath.taut import _by_group_s_z, _dense_rank

    g = np.array([p[0] for p in points], dtype=np.intp)
    s = np.array([p[1] for p in points], dtype=np.float64)
    z = np.array([p[2] for p in points], dtype=np.float64)
    order, z_rank = _by_group_s_z(g, s, z)
    want = np.lexsort((z, s, g))
    assert np.array_equal(g[order], g[want]) and np.array_equal(s[order], s[want]) and np.array_equal(z[order], z[want])
    assert np.array_equal(z_rank, np.unique(z, return_inverse=True)[1].reshape(-1))
    assert np.array_equal(_dense_rank(s), np.unique(s, return_inverse=True)[1].reshape(-1))


def test_batches_of_the_overlapped_toolpath_give_the_same_travels(monkeypatch):
    """Taut paths, grid routes pulled taut and the walk's pulls, taken in batches as small as one
    job (the memory caps of large jobs), give exactly the travels of one batch."""
    import pnpcam.toolpath.detours as det
    import pnpcam.toolpath.overlap as ov
    import pnpcam.toolpath.routes as rt
    import pnpcam.toolpath.taut as tt

    job = sample_job("grbl-gantry", "castle", "starfish")
    prof = profile("grbl-gantry")
    whole = ov.overlap_travels(job.plan, prof)
    assert any(len(c) > 1 for *_, c in whole)  # detours were made
    calls = {"taut": 0, "pull": 0}
    taut, pull = tt._taut_batch, rt._pull_batch

    def count(name, f):
        def inner(*a, **k):
            calls[name] += 1
            return f(*a, **k)
        return inner

    monkeypatch.setattr(tt, "_taut_batch", count("taut", taut))
    monkeypatch.setattr(rt, "_pull_batch", count("pull", pull))
    monkeypatch.setattr(tt, "TAUT_BATCH_CELLS", 20_000)
    monkeypatch.setattr(rt, "PULL_BATCH", 2_000)
    monkeypatch.setattr(det, "PULL_EVERY", 7)
    assert ov.overlap_travels(job.plan, prof) == whole
    assert calls["taut"] > 10 and calls["pull"] > 10
