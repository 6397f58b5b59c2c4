"""``--objective time``: of the candidate sequences, the one the machine runs fastest.

Candidates: the strategy's own sequence (``--objective cost``) and the stage-wise re-pairing of
:mod:`pnpcam.order.timepair`.  Each is turned into its toolpath and timed with the profile's
planner model — the same estimate ``build`` prints — and the fastest is kept, so the time
objective is never slower than the strategy's order by that estimate.  With overlapped motion
both are first made with straight travels only (no detours, a fifth of the work); when the
re-pairing is not faster so, the strategy's sequence is kept and only its full toolpath is made
(the re-pairing's entry in ``times_s`` is then its straight-travel time, named so).  A full
toolpath reuses the straight paths of its quick one and only adds the detours.  Measured: see
docs/benchmarks.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.job import start_position
from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import time_pairing
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import time_toolpath
from pnpcam.toolpath.generate import check_fits, overlap_travels, toolpath, travels_toolpath
from pnpcam.toolpath.ops import Toolpath


@dataclass(frozen=True)
class Choice:
    """The kept plan and its toolpath, every candidate's estimated machine time ``(name, seconds)``,
    and the Eq. 1 cost of the strategy's own sequence."""

    plan: Plan
    toolpath: Toolpath
    kept: str
    times_s: tuple[tuple[str, float], ...]
    strategy_cost: int


def fastest(plan: Plan, prof: MachineProfile) -> Choice:
    """The candidate sequence of ``plan`` with the least estimated machine time on ``prof`` (pure)."""
    cands = [("strategy order", plan)]
    if plan.sequence.feasible:
        paired = time_pairing(plan, prof)
        if paired.replay_violation() is None:  # never keep a sequence that breaks top access
            cands.append(("time pairing", paired))
    start = start_position(prof)
    if len(cands) > 1 and prof.clearance_mode == "overlap":
        # first with straight travels only (quick); a re-pairing that is not faster so is not
        # built in full, and the strategy's sequence is kept; the full toolpaths reuse the
        # straight paths and add the detours
        check_fits(prof, plan)
        straight = [overlap_travels(p, prof, detours=False) for _, p in cands]
        quick = [time_toolpath(travels_toolpath(p, prof, tr), prof, start).total_s
                 for (_, p), tr in zip(cands, straight, strict=True)]
        keep = [0] if quick[1] >= quick[0] else [0, 1]
        full = [travels_toolpath(cands[i][1], prof, overlap_travels(cands[i][1], prof, True, straight[i])) for i in keep]
        if keep == [0]:
            tp = full[0]
            return Choice(plan, tp, cands[0][0], ((cands[0][0], time_toolpath(tp, prof, start).total_s),
                                                  (f"{cands[1][0]} (straight travels)", quick[1])), plan.cost)
        tps = full
    else:
        tps = [toolpath(p, prof) for _, p in cands]
    times = [(name, time_toolpath(tp, prof, start).total_s) for (name, _), tp in zip(cands, tps, strict=True)]
    best = min(range(len(cands)), key=lambda i: times[i][1])
    return Choice(cands[best][1], tps[best], cands[best][0], tuple(times), plan.cost)
