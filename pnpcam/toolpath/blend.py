"""Corner blends: a taut path's corners replaced by short arcs the firmware's planner runs through.

A taut path (:mod:`pnpcam.toolpath.taut`) bends at the corners of the columns it passes over.
Under a junction-deviation planner (GRBL ``$11``, Marlin, Klipper's square corner velocity) a
sharp bend is nearly a stop: at GRBL's default ``$11 = 0.010`` mm a vertical lift turning to a
horizontal travel passes its corner at ~2.6 mm/s, and a path has 5–10 such corners.

A blended path is the taut path over the requirements raised by ``grow_mm`` (every column but
the start and end ones) with each corner replaced by a polygon about a circular arc tangent to
both legs: circumscribed, its first and last vertices on the legs at most ``radius_mm`` tan(turn/2)
from the corner and its sides tangent to the arc, so it lies between the arc and the corner
and each of its ``k`` junctions turns by ``turn / k`` (:func:`_polygon`).  At a junction of
deflection ``φ`` the planner's virtual circle has radius ``R(φ) = δ cos(φ/2) / (1 − cos(φ/2))``
(grbl ``planner.c``, :func:`virtual_radius_mm`) and the planner passes it at up to
``√(a_j R(φ))``; ``k`` is the most junctions whose ``R`` is at most the arc's radius ``r`` (at
least 2), so no junction between two sides is passed faster than ``√(a_j r)``, whose
centripetal acceleration on the arc, ``v² / r``, is the axes' limit ``a_j`` along the turn: the
polygon is never run faster than the machine can turn the arc it stands for (a finer polygon
would be: the planner would pass each of its smaller junctions faster).  The same polygons
round a detour's horizontal bends (:func:`corner_polygons`).

Everything is in the unrolled vertical plane of the travel, ``(s, z)`` (``s``: horizontal mm
along the travel's polyline), where the safety of a path is exact: it must be at or above each
column's requirement on the open interval ``(s_in, s_out)`` over which its footprint overlaps
the column.  A taut path is concave and so is the blended one, so its least height on an
interval is at one of the interval's ends: each blend is checked at the ends of every interval
(and the lift point), and a blend that dips below a requirement there (less
:data:`HEADROOM_MM`) is made smaller (:data:`LADDER`) until it does not, or is left a sharp
corner.  The verifier still checks every segment of the program with its exact sweep.

All hulls of a batch are blended at once (flat arrays; a build blends ~10,000 travels).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

#: corners turning less than this (rad) are left sharp (the planner runs through them nearly at speed)
MIN_TURN_RAD = math.radians(4.0)
#: a blend whose tangent length would fall below this (mm) is left a sharp corner
MIN_TANGENT_MM = 0.05
#: a blend that dips below a requirement is tried smaller, its tangent length times LADDER, up to
#: RUNGS times (0.75 ** 24 = 0.001) before its corner is left sharp (0.5 was 29 s, 0.3 %, slower
#: on castle -> starfish; 0.85 no faster)
LADDER = 0.75
RUNGS = 24
#: headroom (mm) every blend keeps above the requirements it spans: the program's coordinates
#: are written to 0.001 mm
HEADROOM_MM = 0.002
#: most of a leg between two corners either corner's polygon may take: less than half, so two
#: polygons never meet (their junctions there would add up to one sharper than either)
SHARE = 0.45
#: most polygon steps of one blend
MAX_STEPS = 24
#: most polygon steps of one rounded horizontal bend (:func:`corner_polygons`): a detour's taut
#: path has a vertex at each (24 gave castle -> starfish 8,920 s against 8,953 s, for 0.3 s more
#: of build on wall -> pyramid)
XY_MAX_STEPS = 12

Hull = list[tuple[float, float]]


def virtual_radius_mm(turn_rad: npt.NDArray[np.float64] | float, deviation_mm: float) -> npt.NDArray[np.float64]:
    """The radius (mm) of the junction-deviation planner's virtual circle at a junction turning by
    ``turn_rad``: ``δ cos(φ/2) / (1 − cos(φ/2))`` (grbl ``planner.c`` ``plan_buffer_line``, with
    ``sin(θ/2) = cos(φ/2)``); the planner passes the junction at up to ``√(a_j R)``."""
    c = np.cos(np.asarray(turn_rad, dtype=np.float64) / 2)
    with np.errstate(divide="ignore"):
        return np.asarray(deviation_mm * c / (1.0 - c), dtype=np.float64)


def blend_hulls(hulls: list[Hull | None], check_job: npt.NDArray[np.intp], check_s: npt.NDArray[np.float64],
                check_z: npt.NDArray[np.float64], radius_mm: float, deviation_mm: float,
                vel_sz: tuple[float, float] = (math.inf, math.inf), acc_sz: tuple[float, float] = (1.0, 1.0)
                ) -> list[Hull | None]:
    """The blended version of each concave polyline of ``hulls`` (``(s, z)`` mm from ``s = 0`` to
    the travel's length, a vertical first or last leg allowed; None: none), or None where no
    corner of it could be blended.

    ``check_job``, ``check_s``, ``check_z``: ``(c,)`` arrays: the path of hull ``check_job[k]``
    must be at least ``check_z[k]`` at ``check_s[k]`` (the ends of every requirement interval and
    the lift point); each hull is.  ``radius_mm``: the largest arc; ``deviation_mm``: the
    planner's junction deviation (> 0); ``vel_sz``, ``acc_sz``: the velocity (mm/s) and
    acceleration (mm/s²) limits along ``s`` (the slower of X and Y) and Z.  A polygon's steps are
    no finer than the speed its legs allow can use: its virtual radius is at most ``v² / a``
    for the lower of the legs' nominal speeds ``v`` and the acceleration ``a`` along the turn.
    """
    n = len(hulls)
    out: list[Hull | None] = [None] * n
    have = [j for j, h in enumerate(hulls) if h is not None and len(h) >= 3]
    if not have or radius_mm <= 0 or deviation_mm <= 0:
        return out
    count = np.asarray([len(hulls[j]) for j in have], dtype=np.intp)  # type: ignore[arg-type]
    flat = np.asarray([q for j in have for q in hulls[j]], dtype=np.float64).reshape(-1, 2)  # type: ignore[union-attr]
    job = np.repeat(np.asarray(have, dtype=np.intp), count)
    first = np.cumsum(count) - count
    pos = np.arange(len(flat)) - np.repeat(first, count)
    v = np.nonzero((pos > 0) & (pos < np.repeat(count, count) - 1))[0]  # the corners: inner vertices
    u1, u2, turn, l_in, l_out, ok = _corners(flat, v)
    share_in = np.where(pos[v] == 1, l_in, l_in * SHARE)  # a first or last leg is one corner's alone
    share_out = np.where(pos[v + 1] == np.repeat(count, count)[v] - 1, l_out, l_out * SHARE)
    t = _tangents(turn, ok, radius_mm, share_in, share_out)
    r_use = _usable_radius(u1, u2, vel_sz, acc_sz)
    # the checks a blend can reach, in the flat order (job, then s): within the span its largest
    # tangent length gives it (a check on the boundary of two spans, both's)
    corner_job = job[v]
    width = float(max(flat[:, 0].max(initial=0.0), check_s.max(initial=0.0))) + 1.0
    key_lo = corner_job * width + (flat[v, 0] - t * u1[:, 0])
    key_hi = corner_job * width + (flat[v, 0] + t * u2[:, 0])
    kc = check_job * width + check_s
    c0 = np.searchsorted(key_lo, kc + 1e-9, side="right") - 1
    pair_k: list[npt.NDArray[np.intp]] = []
    pair_c: list[npt.NDArray[np.intp]] = []
    for c in (c0, c0 - 1):
        cc = np.maximum(c, 0)
        on = np.nonzero((c >= 0) & (t[cc] > 0) & (kc <= key_hi[cc] + 1e-9) & (kc >= key_lo[cc] - 1e-9))[0]
        pair_k.append(on)
        pair_c.append(c[on])
    pk, pc = np.concatenate(pair_k), np.concatenate(pair_c)
    if len(pk):
        hull_z = _heights(flat, job, check_job[pk], check_s[pk], width)
        floor = np.minimum(check_z[pk] + HEADROOM_MM, hull_z - 1e-9)  # a blend only lowers the path
        t = _largest_safe(flat[v], u1, u2, turn, t, r_use, deviation_mm, pc, check_s[pk], floor)
    for _ in range(2):  # the blends made, checked exactly (the ladder's check is conservative)
        pts, pjob = _blended(flat, job, v, u1, u2, turn, t, deviation_mm, r_use)
        if not len(pk):
            break
        bad = _heights(pts, pjob, check_job[pk], check_s[pk], width) < floor
        if not bad.any():
            break
        t = np.where(np.isin(corner_job, check_job[pk][bad]), 0.0, t)  # cannot be: leave those travels sharp
    blended = np.zeros(n, dtype=bool)
    blended[corner_job[t > 0]] = True
    cut = np.searchsorted(pjob, np.arange(n + 1)).tolist()
    ps, pz = pts[:, 0].tolist(), pts[:, 1].tolist()
    for j in np.nonzero(blended)[0].tolist():
        out[j] = list(zip(ps[cut[j] : cut[j + 1]], pz[cut[j] : cut[j + 1]], strict=True))
    return out


def _largest_safe(corner: npt.NDArray[np.float64], u1: npt.NDArray[np.float64], u2: npt.NDArray[np.float64],
                  turn: npt.NDArray[np.float64], t: npt.NDArray[np.float64], r_use: npt.NDArray[np.float64],
                  deviation_mm: float, pc: npt.NDArray[np.intp], ps: npt.NDArray[np.float64],
                  floor: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Each corner's tangent length: the largest of ``t, 0.75 t, 0.75² t, …`` (:data:`LADDER`, :data:`RUNGS`; down to
    :data:`MIN_TANGENT_MM`; else 0, a sharp corner) whose polygon stays at or above ``floor`` at
    every check ``ps`` of that corner (``pc``) and has at least two junctions.  Conservative: the
    polygon lies outside its arc's circle, and its height at a check is taken as the circle's
    (the centre's height where the circle does not reach), at its two ends as the end's."""
    m = np.arange(RUNGS + 1)
    used = np.unique(pc)  # the corners with checks: each one's polygon at every rung, once
    slot = np.searchsorted(used, pc)
    k_c, r_c = _polygon(turn[used][:, None], t[used][:, None] * LADDER ** m[None, :], r_use[used][:, None], deviation_mm)
    k, r = k_c[slot], r_c[slot]  # (pairs, rungs)
    tm = t[pc][:, None] * LADDER ** m[None, :]
    phi = turn[pc][:, None]
    a1, a2 = u1[pc], u2[pc]
    nrm = a2 - np.einsum("ij,ij->i", a2, a1)[:, None] * a1
    nrm /= np.maximum(np.hypot(nrm[:, 0], nrm[:, 1]), 1e-300)[:, None]
    vx, vz = corner[pc, 0][:, None], corner[pc, 1][:, None]
    ax, az = vx - tm * a1[:, 0:1], vz - tm * a1[:, 1:2]  # the polygon's first vertex, on the leg in ...
    bx, bz = vx + tm * a2[:, 0:1], vz + tm * a2[:, 1:2]  # ... and its last, on the leg out
    back = r * np.tan(phi / 2)  # the arc's tangent points lie this far from the corner
    cx, cz = vx - back * a1[:, 0:1] + r * nrm[:, 0:1], vz - back * a1[:, 1:2] + r * nrm[:, 1:2]  # its centre
    s = ps[:, None]
    inside = (s >= ax - 1e-9) & (s <= bx + 1e-9)
    z = cz + np.sqrt(np.maximum(r**2 - (s - cx) ** 2, 0.0))
    z = np.where(s <= ax + 1e-9, np.maximum(z, az), np.where(s >= bx - 1e-9, np.maximum(z, bz), z))  # at the ends, exact
    unsafe = (inside & (z < floor[:, None])) | (tm < MIN_TANGENT_MM) | (k < 2)
    bad = np.zeros((len(t), len(m)), dtype=bool)
    np.logical_or.at(bad, pc, unsafe)
    bad |= (t[:, None] * LADDER ** m[None, :]) < MIN_TANGENT_MM
    ok = ~bad
    first_ok = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
    return np.where(first_ok >= 0, t * LADDER ** np.maximum(first_ok, 0), 0.0)


def _along(u: npt.NDArray[np.float64], lim_sz: tuple[float, float]) -> npt.NDArray[np.float64]:
    """The largest value along each direction ``u`` (``(k, 2)`` unit, ``(s, z)``) that neither
    axis' limit ``lim_sz`` exceeds (grbl ``limit_value_by_axis_maximum``)."""
    au = np.abs(u)
    with np.errstate(divide="ignore"):
        return np.asarray(np.minimum(np.where(au[:, 0] > 1e-12, lim_sz[0] / np.maximum(au[:, 0], 1e-300), np.inf),
                                     np.where(au[:, 1] > 1e-12, lim_sz[1] / np.maximum(au[:, 1], 1e-300), np.inf)),
                          dtype=np.float64)


def _blended(flat: npt.NDArray[np.float64], job: npt.NDArray[np.intp], v: npt.NDArray[np.intp],
             u1: npt.NDArray[np.float64], u2: npt.NDArray[np.float64], turn: npt.NDArray[np.float64],
             t: npt.NDArray[np.float64], deviation_mm: float, r_use: npt.NDArray[np.float64]
             ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    """The blended polylines, flat: ``(points (p, 2), their job (p,))``: every vertex of ``flat``
    kept but the corners ``v`` with a tangent length ``t > 0``, each replaced by the ``k``
    vertices of its polygon (:func:`_polygon`): circumscribed about an arc tangent to both legs,
    its first and last vertices on the legs ``t`` from the corner and its sides tangent to the
    arc, so each of its ``k`` junctions turns by ``turn / k`` and the polygon lies between the
    arc and the corner."""
    k, r = _polygon(turn, t, r_use, deviation_mm)
    k = np.where(t > 0, k, 0)
    pts, src, arc = _emit(flat, v, u1, u2, turn, k, r)
    pjob = job[src]
    # a polygon starting or ending where its leg does (the whole first or last leg taken)
    # repeats that point: the path's own point is kept
    poly = np.zeros(len(pts), dtype=bool)
    poly[arc] = True
    same = (pjob[1:] == pjob[:-1]) & (np.abs(pts[1:] - pts[:-1]).max(axis=1) <= 1e-9)  # pairs (i, i + 1)
    drop = np.zeros(len(pts), dtype=bool)
    drop[1:] |= same & poly[1:]
    drop[:-1] |= same & ~poly[1:] & poly[:-1]
    return pts[~drop], pjob[~drop]


def _polygon(turn: npt.NDArray[np.float64], t: npt.NDArray[np.float64], r_use: npt.NDArray[np.float64],
             deviation_mm: float, max_steps: int = MAX_STEPS) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """The polygon of a blend of ``turn`` (rad) with tangent length ``t`` (mm: it starts and ends
    ``t`` from the corner on the legs): ``(k, r)``, its number of junctions and the radius of the
    arc it is circumscribed about.  With ``k`` equal junctions its first and last vertices lie
    ``t`` from the corner when ``r = t / (tan(turn/2) - tan(turn/2k))``; ``k`` is the most (at
    most ``max_steps``) whose junction's virtual radius (:func:`virtual_radius_mm`) is at most that
    ``r``, and no finer than the corner's speed can use (``r_use``) past two; 0 where not even
    two fit (no blend).  Shapes broadcast."""
    ks = np.arange(2, max_steps + 1, dtype=np.float64)
    phi = np.asarray(turn, dtype=np.float64)[..., None]
    half = phi / (2 * ks)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.asarray(t, dtype=np.float64)[..., None] / (np.tan(phi / 2) - np.tan(half))
    rv = virtual_radius_mm(2 * half, deviation_mm)  # at each junction
    fits = (rv <= r) & ((ks == 2) | (rv <= np.asarray(r_use, dtype=np.float64)[..., None])) & (r > 0)
    best = np.where(fits.any(axis=-1), fits.shape[-1] - 1 - np.argmax(fits[..., ::-1], axis=-1), -1)
    k = np.where(best >= 0, best + 2, 0).astype(np.intp)
    r_k = np.take_along_axis(r, np.maximum(best, 0)[..., None], axis=-1)[..., 0]
    return k, np.where(k > 0, r_k, 0.0)


def _corners(flat: npt.NDArray[np.float64], v: npt.NDArray[np.intp]) -> tuple[
        npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64],
        npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """At each corner ``v`` of the flat polylines ``flat`` (``(p, 2)``; a corner's neighbours in
    ``flat`` are its legs' other ends): the unit directions of its legs in and out (``(c, 2)``),
    its turn (rad), the legs' lengths (mm) and whether both have any."""
    d_in, d_out = flat[v] - flat[v - 1], flat[v + 1] - flat[v]
    l_in, l_out = np.hypot(d_in[:, 0], d_in[:, 1]), np.hypot(d_out[:, 0], d_out[:, 1])
    ok = (l_in > 1e-9) & (l_out > 1e-9)
    u1 = d_in / np.where(ok, l_in, 1.0)[:, None]
    u2 = d_out / np.where(ok, l_out, 1.0)[:, None]
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", u1, u2), -1.0, 1.0))
    return u1, u2, turn, l_in, l_out, ok


def _tangents(turn: npt.NDArray[np.float64], ok: npt.NDArray[np.bool_], radius_mm: float,
              room_in: npt.NDArray[np.float64], room_out: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Each corner's largest tangent length (mm): an arc of ``radius_mm`` within the room on
    its legs; 0 where it turns too little (:data:`MIN_TURN_RAD`), back on itself or the length
    would be too short (:data:`MIN_TANGENT_MM`)."""
    t = np.minimum.reduce([radius_mm * np.tan(turn / 2), room_in, room_out])
    return np.asarray(np.where(ok & (turn >= MIN_TURN_RAD) & (turn < math.pi - 1e-6) & (t >= MIN_TANGENT_MM), t, 0.0),
                      dtype=np.float64)


def _usable_radius(u1: npt.NDArray[np.float64], u2: npt.NDArray[np.float64], vel: tuple[float, float],
                   acc: tuple[float, float]) -> npt.NDArray[np.float64]:
    """The largest virtual radius each corner's speed can use: ``v² / a`` for the slower leg's
    nominal speed ``v`` and the acceleration ``a`` along the turn (both axes' limits ``vel``,
    ``acc`` of the plane)."""
    v_nom = np.minimum(_along(u1, vel), _along(u2, vel))
    ju = u2 - u1
    ju /= np.maximum(np.hypot(ju[:, 0], ju[:, 1]), 1e-300)[:, None]
    return np.asarray(v_nom**2 / _along(ju, acc), dtype=np.float64)


def _emit(flat: npt.NDArray[np.float64], v: npt.NDArray[np.intp], u1: npt.NDArray[np.float64],
          u2: npt.NDArray[np.float64], turn: npt.NDArray[np.float64], k: npt.NDArray[np.intp],
          r: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """``flat`` with each corner ``v`` of ``k >= 2`` junctions replaced by its polygon's ``k``
    vertices (about the arc of radius ``r`` tangent to both legs, :func:`_polygon`): the points,
    the index in ``flat`` each comes from, and which points are polygon vertices."""
    on = k >= 2
    emit = np.ones(len(flat), dtype=np.intp)
    emit[v] = np.where(on, k, 1)
    src = np.repeat(np.arange(len(flat)), emit)  # the vertex each emitted point comes from
    pts = flat[src].copy()
    cidx = np.full(len(flat), -1, dtype=np.intp)
    cidx[v] = np.arange(len(v))
    ci = cidx[src]
    arc = np.nonzero(ci >= 0)[0]
    arc = arc[on[ci[arc]]]
    if len(arc):
        c = ci[arc]
        j = arc - np.searchsorted(src, src[arc])  # 0 .. k - 1 along the polygon
        half = turn[c] / (2 * k[c])
        beta = (2 * j + 1) * half  # the arc's angle at the middle of the polygon's side j
        nrm = u2[c] - np.einsum("ij,ij->i", u2[c], u1[c])[:, None] * u1[c]  # toward the arc's centre
        nrm /= np.maximum(np.hypot(nrm[:, 0], nrm[:, 1]), 1e-300)[:, None]
        centre = flat[v[c]] - (r[c] * np.tan(turn[c] / 2))[:, None] * u1[c] + r[c][:, None] * nrm
        pts[arc] = centre + (r[c] / np.cos(half))[:, None] * (np.sin(beta)[:, None] * u1[c] - np.cos(beta)[:, None] * nrm)
    return pts, src, arc


def _heights(pts: npt.NDArray[np.float64], pjob: npt.NDArray[np.intp], cj: npt.NDArray[np.intp],
             cs: npt.NDArray[np.float64], width: float) -> npt.NDArray[np.float64]:
    """Heights at ``cs`` of the polylines ``pts`` (flat, job ``pjob``, each sorted along s) of jobs
    ``cj``: on each polyline's non-vertical part, the top of a vertical first or last leg at its
    ``s`` (as the open intervals there see it)."""
    key = pjob * width + pts[:, 0]
    kc = cj * width + cs
    first = np.searchsorted(pjob, cj, side="left")
    end = np.searchsorted(pjob, cj, side="right") - 1
    # the last point of the vertical first leg, the first point of the vertical last leg
    start_top = np.searchsorted(key, cj * width + pts[first, 0], side="right") - 1
    end_top = np.searchsorted(key, cj * width + pts[end, 0], side="left")
    i = np.searchsorted(key, kc, side="right")
    i = np.clip(i, start_top + 1, end_top)
    s0, s1 = pts[i - 1, 0], pts[i, 0]
    z0, z1 = pts[i - 1, 1], pts[i, 1]
    f = np.clip((cs - s0) / np.where(s1 > s0, s1 - s0, 1.0), 0.0, 1.0)
    return np.asarray(z0 + f * (z1 - z0), dtype=np.float64)


def corner_polygons(polylines: list[list[tuple[float, float]]], radius_mm: float, deviation_mm: float,
                    vel: tuple[float, ...], acc: tuple[float, ...]) -> list[tuple[tuple[float, float], ...] | None]:
    """Each horizontal polyline of ``polylines`` (``(x, y)`` mm, its ends kept) with every bend
    replaced by the vertices of its polygon (:func:`_polygon`: about an arc of at most
    ``radius_mm`` tangent to both legs, within :data:`SHARE` of each leg, at most :data:`XY_MAX_STEPS` junctions): its inner points, or None
    where no bend can be rounded.  ``vel``, ``acc``: the X and Y limits (mm/s, mm/s²).  All
    bends of all polylines at once."""
    n = len(polylines)
    out: list[tuple[tuple[float, float], ...] | None] = [None] * n
    if radius_mm <= 0 or deviation_mm <= 0 or not n:
        return out
    count = np.asarray([len(q) for q in polylines], dtype=np.intp)
    flat = np.asarray([p for q in polylines for p in q], dtype=np.float64).reshape(-1, 2)
    line = np.repeat(np.arange(n), count)
    pos = np.arange(len(flat)) - np.repeat(np.cumsum(count) - count, count)
    w = np.nonzero((pos > 0) & (pos < np.repeat(count, count) - 1))[0]  # the bends
    u1, u2, turn, l_in, l_out, ok = _corners(flat, w)
    t = _tangents(turn, ok, radius_mm, l_in * SHARE, l_out * SHARE)
    k, r = _polygon(turn, t, _usable_radius(u1, u2, (vel[0], vel[1]), (acc[0], acc[1])), deviation_mm, XY_MAX_STEPS)
    k = np.where(t > 0, k, 0)
    on = k >= 2
    pts, src, _ = _emit(flat, w, u1, u2, turn, k, r)
    owner = line[src]
    inner = (pos[src] > 0) & (pos[src] < np.repeat(count, count)[src] - 1)  # not the polylines' ends
    rounded = np.zeros(n, dtype=bool)
    rounded[line[w[on]]] = True
    keep = inner & rounded[owner]
    cut = np.searchsorted(owner[keep], np.arange(n + 1)).tolist()
    xs, ys = pts[keep, 0].tolist(), pts[keep, 1].tolist()
    for q in np.nonzero(rounded)[0].tolist():
        out[q] = tuple(zip(xs[cut[q] : cut[q + 1]], ys[cut[q] : cut[q + 1]], strict=True))
    return out
