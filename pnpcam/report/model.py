"""What the report shows, computed from a built job (pure).

The 3-D viewer works in work millimetres of the tool tip: cell ``[i, j, k]`` is the cube from
``grid_origin_mm + (i, j, k) · part_mm`` (the page scales the cells itself); the tool-tip path
is in hundredths of a millimetre.  With the program's text, the path drawn is the one the file
commands, traced line by line by the dry run's interpreter
(:func:`~pnpcam.verify.simulate.trace_program`), so a program that differs from its plan looks
different; without it, the plan's toolpath.  Arrays go to the page as base64 of little-endian
integers (compact and exact).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pnpcam.errors import ToolpathError
from pnpcam.job import start_position
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import Timing
from pnpcam.toolpath.ops import FEED, RAPID, Toolpath
from pnpcam.verify.simulate import Report

#: path points are stored in hundredths of a millimetre (int32)
PATH_SCALE = 100
#: violations marked in the 3-D view (the rest are counted in the summary)
MAX_MARKED = 500


def machine_time_s(p: Plan, prof: MachineProfile, objective: str = "cost") -> tuple[float, float] | str:
    """``(estimated machine time, its lower bound)`` in s of ``p`` on ``prof`` (toolpath and
    timing as ``build``; with ``objective = "time"`` of the sequence ``build --objective time``
    keeps, else of the strategy's own), or a short reason when the plan cannot run there (GOS
    deadlock, job does not fit)."""
    from pnpcam.job import build_job

    if not p.sequence.feasible:
        return "no feasible order"
    try:
        if objective == "time":
            from pnpcam.order.objective import fastest

            choice = fastest(p, prof)
            job = build_job(choice.plan, prof, (), choice.toolpath, choice.timing, choice.time_bound)
        else:
            job = build_job(p, prof)
    except ToolpathError:  # parts of another size, or the job is larger than the machine
        return f"does not fit {prof.name}"
    return job.timing.total_s, job.time_bound.total_s


@dataclass(frozen=True)
class Summary:
    """The figures at the top of the report."""

    title: str
    machine: str
    firmware: str
    strategy: str
    source_parts: int
    destination_parts: int
    stock_supplied: int
    stock_received: int
    moves: int
    stages: int
    cost: int
    lower_bound: int | None
    machine_time_s: float
    travel_m: float | None
    verdict: str
    verified_ok: bool | None
    part_mm: float = 0.0
    timing_model: str = ""
    time_bound_s: float | None = None
    first_violation_line: int | None = None
    sense: str = ""  # what the vacuum switch does (MachineProfile.sense_text), "" without one


def timing_model_text(prof: MachineProfile) -> str:
    """How the machine time was estimated, in words (the profile's ``[timing]``)."""
    t = prof.timing
    if t.planner == "junction_deviation":
        return f"the firmware's junction-deviation planner, δ {t.junction_deviation_mm:g} mm"
    if t.planner == "square_corner":
        return f"Klipper's square-corner planner, {t.square_corner_velocity_mm_s:g} mm/s"
    return "rest at every vertex, " + ("jerk-limited (ruckig)" if t.stop_segments == "jerk_limited"
                                       else "constant acceleration")


def summary(title: str, p: Plan, prof: MachineProfile, tm: Timing, rep: Report | None,
            time_bound_s: float | None = None) -> Summary:
    """The figures at the top of the page; ``time_bound_s``: the machine-time lower bound."""
    if rep is None:
        verdict, ok = "not verified", None
    elif rep.ok:
        verdict, ok = f"safe: {rep.picks:,} picks, {rep.places:,} places, every motion checks out", True
    else:
        first = rep.violations[0]
        verdict, ok = f"FAILED: {len(rep.violations)} violations, first {first}", False
    return Summary(title, prof.name, prof.dialect.firmware, p.strategy, len(p.source), len(p.destination),
                   len(p.stock_initial), len(p.stock_final), p.n_moves, p.n_stages, p.cost, p.lower_bound,
                   tm.total_s, None if rep is None else rep.distance_mm / 1000.0, verdict, ok,
                   prof.part_mm, timing_model_text(prof), time_bound_s,
                   rep.violations[0].line if rep is not None and rep.violations else None, prof.sense_text())


def b64(a: npt.NDArray[np.integer]) -> str:
    """Base64 of ``a`` as little-endian int32 (the viewer decodes it with ``Int32Array``)."""
    return base64.b64encode(np.ascontiguousarray(a, dtype="<i4").tobytes()).decode("ascii")


def move_paths(tp: Toolpath, prof: MachineProfile) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Tool-tip polyline of every move of the plan's toolpath, work mm × PATH_SCALE.

    Returns ``(points, start)``: ``int32 (P, 3)`` points, and ``int32 (n_moves + 1,)`` offsets —
    move m's polyline is ``points[start[m]:start[m + 1]]``, beginning where the previous move ended.
    """
    pos = tp.resolved_positions(start_position(prof))
    tip = pos + np.asarray(prof.tool_offset_mm)  # work mm
    motion = ((tp.kind == RAPID) | (tp.kind == FEED)) & (tp.move >= 0)
    idx = np.nonzero(motion)[0]
    mv = tp.move[idx]
    n = tp.n_moves
    # each move's polyline starts at the end of the op before its first motion op
    first_idx = np.full(n, len(tp), dtype=np.int64)
    np.minimum.at(first_idx, mv, idx)
    starts_pt = tip[np.maximum(first_idx - 1, 0)]
    counts = np.bincount(mv, minlength=n) + 1
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    pts = np.empty((int(offsets[-1]), 3))
    pts[offsets[:-1]] = starts_pt
    body = np.ones(len(pts), dtype=bool)
    body[offsets[:-1]] = False
    pts[body] = tip[idx]  # idx is in program order, so grouped by move
    return np.round(pts * PATH_SCALE).astype(np.int32), offsets


@dataclass(frozen=True)
class ProgramPaths:
    """What a program file commands, move by move (:func:`program_paths`).

    ``points``: ``int32 (P, 3)`` tool-tip positions, work mm × PATH_SCALE; ``start``: ``int32
    (n_moves + 1,)`` offsets (move m's polyline is ``points[start[m]:start[m + 1]]``, beginning
    where the tip was before its first line); ``first_line``: ``int32 (n_moves + 1,)`` the 1-based
    file line of each move's boundary comment, the last entry one past the file's last line;
    ``tip_mm``: ``float64 (n_lines, 3)`` the tip after each line (NaN where unknown).
    """

    points: npt.NDArray[np.int32]
    start: npt.NDArray[np.int32]
    first_line: npt.NDArray[np.int32]
    tip_mm: npt.NDArray[np.float64]
    has_head: npt.NDArray[np.bool_]  # ``(n_moves,)``: the polyline begins with the tip before the move

    def joined(self) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
        """``(points, start)`` as the page stores them: without the first point of moves 2…n,
        which is the last point before them (the viewer puts it back: ``path_joined``), so a
        large job's page carries each point once."""
        drop = self.start[1:-1][self.has_head[1:]]
        keep = np.ones(len(self.points), dtype=bool)
        keep[drop] = False
        removed = np.zeros(len(self.start), dtype=np.int64)
        removed[2:] = np.cumsum(self.has_head[1:])
        return self.points[keep], (self.start - removed).astype(np.int32)


def program_paths(text: str, prof: MachineProfile, n_moves: int,
                  tip_mm: npt.NDArray[np.float64] | None = None) -> ProgramPaths | None:
    """The tool-tip path ``text`` itself commands (the dry run's trace, not the plan), grouped
    by its ``move K/M`` boundary comments; None when the file does not have ``n_moves`` of them
    in order (not a pnpcam program of this plan).  ``tip_mm``: the trace when the dry run made
    it already (``verify_program(…, trace=True).tip_mm``), else it is made here."""
    from pnpcam.program_text import move_marker
    from pnpcam.verify.simulate import trace_program

    lines = text.splitlines()
    marks: list[int] = []
    for n, raw in enumerate(lines):
        if "move " in raw:
            mk = move_marker(raw)
            if mk is not None and mk[0] == len(marks) + 1:
                marks.append(n)
    if len(marks) != n_moves:
        return None
    tip = trace_program(text, prof)[0] if tip_mm is None or len(tip_mm) != len(lines) else tip_mm
    known: npt.NDArray[np.bool_] = np.asarray(np.isfinite(tip).all(axis=1))
    prev = np.vstack([np.full((1, 3), np.nan), tip[:-1]])
    moved = known & ~np.asarray(np.isclose(tip, prev, atol=1e-9, rtol=0.0).all(axis=1))
    first = np.asarray([*marks, len(lines)], dtype=np.int64)
    # each move's polyline starts where the tip was before the move's first line
    last_known = np.maximum.accumulate(np.where(known, np.arange(len(tip)), -1))
    before = np.where(first[:-1] > 0, last_known[np.maximum(first[:-1] - 1, 0)], -1)
    idx = np.flatnonzero(moved)
    mv = np.searchsorted(first, idx, side="right") - 1
    keep = (mv >= 0) & (mv < n_moves)
    idx, mv = idx[keep], mv[keep]
    has_start = before >= 0
    counts = np.bincount(mv, minlength=n_moves) + has_start
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    allp = np.empty((int(offsets[-1]), 3))
    heads = offsets[:-1][has_start]
    allp[heads] = tip[before[has_start]]
    body = np.ones(len(allp), dtype=bool)
    body[heads] = False
    allp[body] = tip[idx]  # idx is in file order, so grouped by move
    return ProgramPaths(np.round(allp * PATH_SCALE).astype(np.int32), offsets,
                        (first + 1).astype(np.int32), tip, has_start)


def violation_marks(rep: Report | None, paths: ProgramPaths | None) -> dict[str, object]:
    """The first :data:`MAX_MARKED` violations for the view: their file lines, moves (1-based,
    0 when outside every move), reasons and where the tip was (work mm × PATH_SCALE; the
    previous known position on a line that does not move)."""
    vs = () if rep is None else rep.violations[:MAX_MARKED]
    at = np.zeros((len(vs), 3), dtype=np.int64)
    if paths is not None and len(vs):
        tip = paths.tip_mm
        known = np.isfinite(tip).all(axis=1)
        last = np.maximum.accumulate(np.where(known, np.arange(len(tip)), -1))
        for i, v in enumerate(vs):
            k = int(last[min(max(v.line - 1, 0), len(tip) - 1)]) if len(tip) else -1
            if k >= 0:
                at[i] = np.round(tip[k] * PATH_SCALE)
    return {"viol_lines": b64(np.asarray([v.line for v in vs], dtype=np.int64)),
            "viol_moves": b64(np.asarray([v.move or 0 for v in vs], dtype=np.int64)),
            "viol_at": b64(at.reshape(-1)),
            "viol_reasons": [v.reason for v in vs],
            "n_violations": 0 if rep is None else len(rep.violations)}


def viewer_data(p: Plan, tp: Toolpath, tm: Timing, prof: MachineProfile, program: str | None = None,
                rep: Report | None = None) -> dict[str, object]:
    """The viewer's input (JSON-able): grid, cells, moves, paths and the time line.  With the
    ``program`` text, the path is the one the file commands (:func:`program_paths`), each move
    knows its file lines, and ``rep``'s violations are marked where they happen."""
    seq = p.sequence
    init = np.concatenate([p.source, p.stock_initial]) if len(p.stock_initial) else p.source
    final = np.concatenate([p.destination, p.stock_final]) if len(p.stock_final) else p.destination
    stock = np.concatenate([p.stock_initial, p.stock_final]) if (len(p.stock_initial) + len(p.stock_final)) \
        else np.zeros((0, 3), dtype=np.int64)
    paths = None if program is None else program_paths(program, prof, p.n_moves,
                                                       None if rep is None else rep.tip_mm)
    if paths is None:
        pts, off = move_paths(tp, prof)
        first_line = np.zeros(0, dtype=np.int32)
    else:
        (pts, off), first_line = paths.joined(), paths.first_line
    cum = np.round(np.cumsum(tm.move_dur_s) * 10).astype(np.int64)  # tenths of a second
    return {
        "shape": list(p.grid_shape),
        "initial": b64(init.reshape(-1)),
        "final": b64(final.reshape(-1)),
        "stock": b64(stock.reshape(-1)),
        "picks": b64(seq.picks.reshape(-1)),
        "places": b64(seq.places.reshape(-1)),
        "stages": b64(seq.stages),
        "path": b64(pts.reshape(-1)),
        "path_start": b64(off),
        "path_scale": PATH_SCALE,
        "cum_tenths_s": b64(cum),
        "n_moves": int(p.n_moves),
        "part_mm": prof.part_mm,
        "origin_mm": list(prof.grid_origin_mm),
        "envelope_mm": [list(r) for r in prof.envelope_mm],
        "path_source": "program" if paths is not None else "plan",
        "path_joined": paths is not None,
        "first_line": b64(first_line),
        **violation_marks(rep, paths),
    }
