"""Corner blends (pnpcam.toolpath.blend): the arcs keep every margin the taut path keeps, run at
the speed the planner's junction model gives the arc, and only ever make a program faster."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import profile, sample_job, verify

from pnpcam.errors import ProfileError
from pnpcam.geometry import MARGIN_TOL_MM
from pnpcam.job import build_job, start_position
from pnpcam.machine.profile import profile_from_dict
from pnpcam.timing.planner import _junction_v2, _segment_limits, junction_deviation_mm
from pnpcam.timing.ruckig_timing import time_toolpath
from pnpcam.toolpath.blend import blend_hulls, corner_polygons, virtual_radius_mm
from pnpcam.toolpath.overlap import blends_corners, overlap_travels, with_blends
from pnpcam.toolpath.taut import TautJob, blended_paths, taut_paths


def margin_violations(h: np.ndarray, prof, pts, carrying: bool, n: int = 600) -> list[tuple]:
    """Brute force (an oracle independent of the package's interval arithmetic): points sampled
    along every segment that moves sideways; at each, every column but the travel's two end
    columns that the body's footprint grown by ``side_margin_mm`` overlaps must be
    ``clearance_margin_mm`` below the body (capped at the clearance plane)."""
    p = prof.part_mm
    below = p if carrying else 0.0
    half = (p / 2 if carrying else prof.tool_footprint_mm / 2) + prof.side_margin_mm
    ends = {(math.floor(q[0] / p), math.floor(q[1] / p)) for q in (pts[0], pts[-1])}
    nx, ny = h.shape
    i = np.arange(nx)[None, :, None]
    j = np.arange(ny)[None, None, :]
    own = np.zeros((nx, ny), dtype=bool)
    for ci, cj in ends:
        if 0 <= ci < nx and 0 <= cj < ny:
            own[ci, cj] = True
    need = np.minimum(h * p + prof.clearance_margin_mm, prof.clearance_mm)
    bad = []
    for u, v in itertools.pairwise(pts):
        if abs(u[0] - v[0]) + abs(u[1] - v[1]) <= 1e-9:
            continue  # vertical motion: a lift or a descent between the neighbours
        t = np.linspace(0.0, 1.0, n)[:, None]
        q = np.asarray(u) + t * (np.asarray(v) - np.asarray(u))
        x, y, z = q[:, 0, None, None], q[:, 1, None, None], q[:, 2, None, None]
        mx = (x + half > i * p + MARGIN_TOL_MM) & (x - half < (i + 1) * p - MARGIN_TOL_MM)
        my = (y + half > j * p + MARGIN_TOL_MM) & (y - half < (j + 1) * p - MARGIN_TOL_MM)
        low = (z - below) < need[None] - MARGIN_TOL_MM
        hit = mx & my & low & (h[None] > 0) & ~own[None]
        if hit.any():
            bad.append((u, v))
    return bad


def _unrolled(a, pts):
    """``(s, z)`` of the tip points ``[a, *pts]`` along their horizontal path."""
    s, out = 0.0, [(0.0, a[2])]
    for u, v in itertools.pairwise([a, *pts]):
        s += math.hypot(v[0] - u[0], v[1] - u[1])
        out.append((s, v[2]))
    return out


def _z_at(poly, s):
    """Height of the polyline ``poly`` (``(s, z)``) at ``s``, the highest where it is vertical."""
    best = -math.inf
    for (s0, z0), (s1, z1) in itertools.pairwise(poly):
        if s0 - 1e-9 <= s <= s1 + 1e-9:
            best = max(best, max(z0, z1) if s1 - s0 <= 1e-12 else z0 + (z1 - z0) * (s - s0) / (s1 - s0))
    return best


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=49, max_size=49), st.integers(0, 6), st.integers(0, 6),
       st.integers(0, 6), st.integers(0, 6), st.booleans(), st.booleans(),
       st.sampled_from([2.0, 10.0, 40.0]), st.sampled_from([0.0, 0.25, 0.5, 2.0]))
def test_a_blended_travel_keeps_the_margins_and_the_shape(heights, ai, aj, bi, bj, carrying, path_lift, radius, raise_mm):
    """Over any height map, a blended travel keeps the margins of every column it passes (brute
    force), starts and ends where the taut path does, climbs then descends, stays under the
    clearance plane and at most ``blend_raise_mm`` above the taut path, and with the lift in the
    path is ``approach_mm`` above the contact before its footprint leaves the start column."""
    prof = dataclasses.replace(profile("grbl-gantry"), grid_origin_mm=(0.0, 0.0, 0.0))
    h = np.asarray(heights, dtype=np.int64).reshape(7, 7)
    p, ap = prof.part_mm, prof.approach_mm
    if carrying:
        h[ai, aj] = max(0, h[ai, aj] - 1)
    za = (h[ai, aj] + (1 if carrying else 0)) * p
    a = ((ai + 0.5) * p, (aj + 0.5) * p, za if path_lift else za + ap)
    b = ((bi + 0.5) * p, (bj + 0.5) * p, h[bi, bj] * p + (p if carrying else 0.0) + ap)
    job = TautJob(a, b, carrying, (), ap if path_lift else 0.0, 0)
    look = lambda _, ii, jj: h[ii, jj]  # noqa: E731
    taut = taut_paths(prof, h.shape, [job], look)[0]
    blended = blended_paths(prof, h.shape, [job], look, radius, raise_mm)[0]
    if blended is None:
        return
    assert blended[-1] == b
    pts = [a, *blended]
    assert not margin_violations(h, prof, pts, carrying)
    z = [q[2] for q in pts]
    top = int(np.argmax(z))
    assert all(z[k] <= z[k + 1] + 1e-9 for k in range(top))
    assert all(z[k] >= z[k + 1] - 1e-9 for k in range(top, len(z) - 1))
    assert max(z) <= prof.clearance_mm + 1e-9
    sz_taut = _unrolled(a, taut)
    for s, zz in _unrolled(a, blended):
        assert zz <= _z_at(sz_taut, s) + raise_mm + 1e-6
    if path_lift and (ai, aj) != (bi, bj):
        # where the footprint (the part's, or the empty gripper's) grown by the side margin leaves
        # the start square (docs/machines.md, motion.lift = "path")
        half = (p / 2 if carrying else prof.tool_footprint_mm / 2) + prof.side_margin_mm
        for u, v in itertools.pairwise(pts):
            if max(abs(v[0] - a[0]), abs(v[1] - a[1])) >= p / 2 + half - 1e-9:
                assert v[2] >= a[2] + ap - 1e-9 or u[2] >= a[2] + ap - 1e-9
                break


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.5, 40.0), st.floats(-3.0, 3.0)), min_size=1, max_size=5),
       st.floats(0.0, 30.0), st.floats(0.0, 30.0), st.sampled_from([1.0, 5.0, 40.0]), st.data())
def test_blends_stay_under_the_hull_and_above_every_check(legs, rise, fall, radius, data):
    """Any concave polyline with vertical ends, checks anywhere under it: the blended polyline
    keeps its ends, is concave, never rises above it, and is at or above every check."""
    # a concave path: slopes falling leg by leg, a vertical rise first and a vertical fall last
    slopes = sorted((sl for _, sl in legs), reverse=True)
    pts = [(0.0, 0.0), (0.0, rise + 10.0)]
    for (dx, _), sl in zip(legs, slopes, strict=True):
        s0, z0 = pts[-1]
        pts.append((s0 + dx, z0 + sl * dx))
    pts.append((pts[-1][0], pts[-1][1] - fall - 1.0))
    end_s = pts[-1][0]
    cs = np.asarray(data.draw(st.lists(st.floats(0.0, end_s), min_size=0, max_size=12)), dtype=np.float64)
    under = np.asarray([_z_at(pts, s) for s in cs.tolist()], dtype=np.float64)
    drop = np.asarray(data.draw(st.lists(st.floats(0.0, 5.0), min_size=len(cs), max_size=len(cs))), dtype=np.float64)
    cz = under - drop
    out = blend_hulls([pts], np.zeros(len(cs), dtype=np.intp), cs, cz, radius, 0.01, (100.0, 30.0), (500.0, 200.0))[0]
    if out is None:
        return
    assert out[0] == pts[0] and out[-1] == pts[-1]
    inner = out[1:-1]
    for s, z in inner:
        assert z <= _z_at(pts, s) + 1e-9
    for s, z in zip(cs.tolist(), cz.tolist(), strict=True):
        got = _z_at_open(out, s)
        assert got >= min(z, _z_at_open(pts, s)) - 1e-9, (s, z, got)
    for (s0, z0), (s1, z1), (s2, z2) in zip(out, out[1:], out[2:], strict=False):
        assert (s1 - s0) * (z2 - z0) - (z1 - z0) * (s2 - s0) <= 1e-7  # never bends upward


def _z_at_open(poly, s):
    """Height of ``poly`` at ``s`` as an open interval starting or ending there sees it: the top of
    a vertical first or last leg, else the path's height."""
    if s <= poly[0][0] + 1e-12:
        return max(z for ss, z in poly if ss <= poly[0][0] + 1e-12)
    if s >= poly[-1][0] - 1e-12:
        return max(z for ss, z in poly if ss >= poly[-1][0] - 1e-12)
    return _z_at(poly, s)


def _corner_junctions(radius: float):
    """A vertical rise of 50 mm turning to 50 mm along X on grbl-gantry, blended with an arc of
    at most ``radius``: per junction of its polygon (those between two of its own sides), the
    squared speed the planner model passes it at, the acceleration the axes allow along its
    turn, the squared nominal speed of the slower of its two sides, and the radius of the arc
    the polygon follows there (from its own sides: length ``c`` and turn ``ψ`` give ``c / (2
    tan(ψ/2))``)."""
    prof = profile("grbl-gantry")
    lim = prof.limits
    out = blend_hulls([[(0.0, 0.0), (0.0, 50.0), (50.0, 50.0)]], np.zeros(0, dtype=np.intp), np.zeros(0), np.zeros(0),
                      radius, junction_deviation_mm(prof.timing, prof.limits), (lim.max_velocity_mm_s[0], lim.max_velocity_mm_s[2]),
                      (lim.max_accel_mm_s2[0], lim.max_accel_mm_s2[2]))[0]
    assert out is not None
    pts = np.asarray([(s, 0.0, z) for s, z in out])
    d = np.diff(pts, axis=0)
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    vel, acc = _segment_limits(u, np.zeros(len(u)), prof.timing, lim)
    vj2 = _junction_v2(u, length, vel, acc, prof.timing, lim)[2:-2]  # junctions 2 .. n-2: between two sides
    ju = u[2:-1] - u[1:-2]
    au = np.abs(ju / np.linalg.norm(ju, axis=1)[:, None])
    aj = np.min(np.where(au > 1e-12, np.asarray(lim.max_accel_mm_s2) / np.maximum(au, 1e-300), np.inf), axis=1)
    psi = np.arccos(np.clip(np.einsum("ij,ij->i", u[1:-2], u[2:-1]), -1.0, 1.0))
    side = np.minimum(length[1:-2], length[2:-1])
    rho = side / (2 * np.tan(psi / 2))
    return vj2, aj, np.minimum(vel[1:-2], vel[2:-1]) ** 2, rho


@pytest.mark.parametrize("radius", [0.5, 1.0, 3.0])
def test_a_blend_turns_at_the_speed_its_arc_allows(radius):
    """A blended vertical-to-horizontal corner under GRBL's junction deviation: no junction of its
    polygon passes faster than √(a_j ρ), the speed whose centripetal acceleration on the arc it
    follows (radius ρ, from its own sides), v² / ρ, is the axes' limit along the turn, and each
    passes at least half that where its sides' own speeds allow (the steps as fine as that bound
    lets them be); the sharp corner passes at under 3 mm/s."""
    vj2, aj, cap, rho = _corner_junctions(radius)
    assert len(vj2) >= 1
    assert np.all(rho <= radius / math.tan(math.pi / 4) * 2.5)  # an arc of about the radius asked for
    assert np.all(vj2 <= aj * rho * (1 + 1e-6))
    free = aj * rho < cap
    assert free.any()
    assert np.all(vj2[free] >= 0.25 * (aj * rho)[free])
    prof = profile("grbl-gantry")
    sharp = _junction_v2(np.asarray([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), np.asarray([50.0, 50.0]),
                         np.asarray([30.0, 100.0]), np.asarray([200.0, 500.0]), prof.timing, prof.limits)[1]
    assert math.sqrt(sharp) < 3.0 < math.sqrt(vj2.min())


def test_a_large_blend_is_no_finer_than_its_speed_can_use():
    """An arc of 20 mm at a corner whose vertical leg runs at Z's 30 mm/s: the polygon's steps
    are those of the radius that speed can use (v² / a along the turn, ~3.2 mm), not of 20 mm:
    fewer lines, every junction still within its arc's centripetal limit and above 10 mm/s."""
    vj2, aj, _, rho = _corner_junctions(20.0)
    fine, _, _, _ = _corner_junctions(3.0)
    assert len(vj2) <= len(fine) + 2
    assert np.all(vj2 <= aj * rho * (1 + 1e-6))
    assert math.sqrt(vj2.min()) > 10.0


def test_blends_make_a_verified_program_faster():
    """castle -> igloo LOS on grbl-gantry: with corner blends the program verifies (margins
    included) and its estimate is lower than with sharp corners, by the planner model's own
    choice travel by travel; without ``corner_blend_mm`` nothing is blended."""
    job = sample_job("grbl-gantry", "castle", "igloo")
    prof = profile("grbl-gantry")
    assert blends_corners(prof)
    report = verify(job, "grbl-gantry")
    assert report.ok
    sharp_prof = dataclasses.replace(prof, corner_blend_mm=0.0)
    assert not blends_corners(sharp_prof)
    travels = overlap_travels(job.plan, sharp_prof)
    assert with_blends(job.plan, sharp_prof, travels) is travels
    sharp = build_job(job.plan, sharp_prof)
    assert job.timing.total_s < sharp.timing.total_s * 0.99
    assert job.program.n_lines > sharp.program.n_lines
    tm = time_toolpath(job.toolpath, prof, start_position(prof))
    assert tm.total_s == pytest.approx(job.timing.total_s)


def test_a_stop_planner_gets_no_blends():
    """LinuxCNC under G61 stops at every vertex: a blend would only add stops, so none is made."""
    prof = dataclasses.replace(profile("linuxcnc-gantry"), corner_blend_mm=40.0)
    assert junction_deviation_mm(prof.timing, prof.limits) == 0.0 and not blends_corners(prof)


@pytest.mark.parametrize(("key", "value", "says"), [("corner_blend_mm", -1.0, "corner_blend_mm"),
                                                     ("blend_raise_mm", -0.5, "blend_raise_mm")])
def test_blend_keys_are_checked(key, value, says):
    import tomllib

    from pnpcam.machine.profile import find_file, load_dialect

    path = find_file("machines", "grbl-gantry")
    assert path is not None
    doc = tomllib.loads(path.read_text())
    doc["motion"][key] = value
    with pytest.raises(ProfileError, match=says):
        profile_from_dict(doc, str(path), load_dialect("grbl"), None)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.floats(-300.0, 300.0), st.floats(-300.0, 300.0)), min_size=3, max_size=6),
       st.sampled_from([5.0, 40.0]))
def test_rounded_bends_stay_in_their_corner_and_turn_within_the_arc_limit(xy, radius):
    """A detour's horizontal polyline with its bends rounded (corner_polygons): its ends stay,
    each new point lies in the triangle of one bend and the midpoints of its two legs (within 0.45
    of each leg: two bends' polygons never meet), and every junction between two sides of a
    polygon is passed by GRBL's junction model no faster than the arc its sides follow allows
    (its virtual radius R(ψ) at most the side / (2 tan(ψ/2)))."""
    pts = np.asarray(xy, dtype=np.float64)
    if (np.hypot(*np.diff(pts, axis=0).T) < 1.0).any():
        return
    prof = profile("grbl-gantry")
    lim = prof.limits
    out = corner_polygons([xy], radius, junction_deviation_mm(prof.timing, prof.limits), lim.max_velocity_mm_s[:2], lim.max_accel_mm_s2[:2])[0]
    if out is None:
        return
    line = np.asarray([xy[0], *out, xy[-1]], dtype=np.float64)
    tris = [((pts[i - 1] + pts[i]) / 2, pts[i], (pts[i] + pts[i + 1]) / 2) for i in range(1, len(pts) - 1)]

    def inside(q, tri):
        a, b, c = tri
        d = [(b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]),
             (c[0] - b[0]) * (q[1] - b[1]) - (c[1] - b[1]) * (q[0] - b[0]),
             (a[0] - c[0]) * (q[1] - c[1]) - (a[1] - c[1]) * (q[0] - c[0])]
        scale = 1e-7 * max(1.0, float(np.abs(np.asarray(tri)).max()) ** 2)
        return all(x >= -scale for x in d) or all(x <= scale for x in d)

    for q in out:
        assert any(inside(q, tri) for tri in tris), q
    d = np.diff(line, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    assert length.min() > 1e-9  # no two points meet
    u = d / length[:, None]
    psi = np.arccos(np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0))
    rv = 0.01 * np.cos(psi / 2) / np.maximum(1.0 - np.cos(psi / 2), 1e-300)  # GRBL's virtual radius at $11 = 0.010
    assert np.allclose(rv[psi > 1e-3], virtual_radius_mm(psi[psi > 1e-3], 0.01))
    rho = np.minimum(length[:-1], length[1:]) / np.maximum(2 * np.tan(psi / 2), 1e-300)
    # the polygons' inner junctions, between two of their own (equal) sides; a bend too slight to
    # round stays where it was, as it was
    kept = np.asarray([any(np.allclose(q, b, atol=1e-9) for b in pts[1:-1]) for q in line[1:-1]])
    inner = ~kept & (psi > 1e-6) & np.isclose(length[:-1], length[1:], rtol=1e-6, atol=0.0)
    assert np.all(rv[inner] <= rho[inner] * (1 + 1e-6) + 1e-9)
