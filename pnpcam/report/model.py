"""What the report shows, computed from a built job (pure).

The 3-D viewer works in cell units: cell ``[i, j, k]`` is the unit cube ``[i, i+1] × [j, j+1] ×
[k, k+1]``; tool-tip positions (work mm) map to ``(tip_mm − grid_origin_mm) / part_mm``.
Arrays go to the page as base64 of little-endian integers (compact and exact).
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

#: path points are stored in hundredths of a cell (int32)
PATH_SCALE = 100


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


def summary(title: str, p: Plan, prof: MachineProfile, tm: Timing, rep: Report | None) -> Summary:
    if rep is None:
        verdict, ok = "not verified", None
    elif rep.ok:
        verdict, ok = f"safe: {rep.picks:,} picks, {rep.places:,} places, every motion checks out", True
    else:
        first = str(rep.violations[0])
        verdict, ok = f"FAILED: {len(rep.violations)} violations (first: {first})", False
    return Summary(title, prof.name, prof.dialect.firmware, p.strategy, len(p.source), len(p.destination),
                   len(p.stock_initial), len(p.stock_final), p.n_moves, p.n_stages, p.cost, p.lower_bound,
                   tm.total_s, None if rep is None else rep.distance_mm / 1000.0, verdict, ok)


def b64(a: npt.NDArray[np.integer]) -> str:
    """Base64 of ``a`` as little-endian int32 (the viewer decodes it with ``Int32Array``)."""
    return base64.b64encode(np.ascontiguousarray(a, dtype="<i4").tobytes()).decode("ascii")


def move_paths(tp: Toolpath, prof: MachineProfile) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Tool-tip polyline of every move in cell units × PATH_SCALE.

    Returns ``(points, start)``: ``int32 (P, 3)`` points, and ``int32 (n_moves + 1,)`` offsets —
    move m's polyline is ``points[start[m]:start[m + 1]]``, beginning where the previous move ended.
    """
    pos = tp.resolved_positions(start_position(prof))
    tip = pos + np.asarray(prof.tool_offset_mm)
    cells = (tip - np.asarray(prof.grid_origin_mm)) / prof.part_mm
    motion = ((tp.kind == RAPID) | (tp.kind == FEED)) & (tp.move >= 0)
    idx = np.nonzero(motion)[0]
    mv = tp.move[idx]
    n = tp.n_moves
    # each move's polyline starts at the end of the op before its first motion op
    first_idx = np.full(n, len(tp), dtype=np.int64)
    np.minimum.at(first_idx, mv, idx)
    starts_pt = cells[np.maximum(first_idx - 1, 0)]
    counts = np.bincount(mv, minlength=n) + 1
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    pts = np.empty((int(offsets[-1]), 3))
    pts[offsets[:-1]] = starts_pt
    body = np.ones(len(pts), dtype=bool)
    body[offsets[:-1]] = False
    pts[body] = cells[idx]  # idx is in program order, so grouped by move
    return np.round(pts * PATH_SCALE).astype(np.int32), offsets


def viewer_data(p: Plan, tp: Toolpath, tm: Timing, prof: MachineProfile) -> dict[str, object]:
    """The viewer's input (JSON-able): grid, cells, moves, paths and the time line."""
    seq = p.sequence
    init = np.concatenate([p.source, p.stock_initial]) if len(p.stock_initial) else p.source
    final = np.concatenate([p.destination, p.stock_final]) if len(p.stock_final) else p.destination
    stock = np.concatenate([p.stock_initial, p.stock_final]) if (len(p.stock_initial) + len(p.stock_final)) \
        else np.zeros((0, 3), dtype=np.int64)
    pts, off = move_paths(tp, prof)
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
    }
