"""The summary lines ``plan`` and ``build`` print about a planned job."""

from __future__ import annotations

from pnpcam.pipeline import Loaded
from pnpcam.plan.planner import Plan
from pnpcam.plan.scene import Scene


def summary_lines(scene: Scene, p: Plan, loaded: Loaded, compute_s: float, why: str | None = None) -> list[str]:
    """What was read, the alignment (or ``why`` the placement was chosen), the scene's parts,
    the strategy's moves, stages, cost against the bound, and the compute time."""
    al = scene.alignment
    lines = [f"source {scene.names[0]}: {loaded.source.count} parts {loaded.source.shape}; "
             f"destination {scene.names[1]}: {loaded.destination.count} parts {loaded.destination.shape}"]
    lines += list(loaded.notes)
    if why is not None:
        lines.append(f"alignment: {why}")
    elif al is not None:
        lines.append(f"alignment: shift {list(al.shift)} cells, overlap {al.overlap} parts"
                     + (f" ({al.ties} equally good shifts, tie broken by centring)" if al.ties > 1 else ""))
    else:
        lines.append("alignment: kept given positions (--no-align)")
    lines.append(f"movers {scene.n_movers}, voids {scene.n_voids}, overlapped {scene.n_overlap}; "
                 f"stock {len(scene.stock_initial)} parts supplied, {len(scene.stock_final)} parts received")
    bound = "lower bound unknown" if p.lower_bound is None else (
        f"lower bound {p.lower_bound}, +{(p.cost / p.lower_bound - 1) * 100 if p.lower_bound else 0.0:.2f} %")
    lines.append(f"strategy {p.strategy}: {p.n_moves} pairs (moves) in {p.n_stages} stages, cost {p.cost} "
                 f"({bound}), z_max {p.z_max}, "
                 f"compute {compute_s * 1000:.1f} ms")
    if not p.sequence.feasible:
        lines.append("warning: the GOS assignment has no feasible order (deadlock under top access); "
                     "it is a lower bound only — use opt (the same cost, always feasible) or los")
    return lines
