"""``--objective time``: of the candidate sequences, the one the machine runs fastest.

Candidates: the strategy's own sequence (``--objective cost``), the stage-wise re-pairing of
:mod:`pnpcam.order.timepair` and, for LOS, LOS with its stages chosen by time
(:mod:`pnpcam.order.timestages`).  Each is turned into its toolpath and timed with the profile's
planner model — the same estimate ``build`` prints — and the fastest is kept, so the time
objective is never slower than the strategy's order by that estimate.  With overlapped motion
the candidates are compared with straight travels only (no detours, a fifth of the work, named
so in ``times_s``), and only the kept one is then built in full: its detours reuse the straight
paths and are only taken where they make a travel faster, so the kept program is never slower
than the strategy's order with straight travels (the strategy's own detours are not built:
they would cost a second full toolpath, ~1 s on a 2,400-part job, for a comparison the
straight travels already make).  Measured: see docs/benchmarks.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.job import start_position
from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import time_pairing
from pnpcam.order.timestages import MAX_MOVES, time_stages
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import Timing, time_toolpath
from pnpcam.toolpath.generate import Travel, check_fits, overlap_travels, toolpath, travels_toolpath
from pnpcam.toolpath.ops import Toolpath


@dataclass(frozen=True)
class Choice:
    """The kept plan, its toolpath and that toolpath's timing (made here to compare the
    candidates; ``build`` reuses it), every candidate's estimated machine time ``(name,
    seconds)``, and the Eq. 1 cost of the strategy's own sequence."""

    plan: Plan
    toolpath: Toolpath
    kept: str
    times_s: tuple[tuple[str, float], ...]
    strategy_cost: int
    timing: Timing


def fastest(plan: Plan, prof: MachineProfile, budget: Budget = NO_BUDGET) -> Choice:
    """The candidate sequence of ``plan`` with the least estimated machine time on ``prof`` (pure;
    ``budget`` hears how far it is: candidates made and timed, then the kept one's detours)."""
    cands = [("strategy order", plan)]
    if plan.sequence.feasible:
        budget.tick("objective time: re-pairing stages", 0, 2)
        paired = time_pairing(plan, prof)
        if paired.replay_violation() is None:  # never keep a sequence that breaks top access
            cands.append(("time pairing", paired))
        if plan.strategy == "los" and plan.n_moves <= MAX_MOVES:
            budget.tick("objective time: re-pairing stages", 1, 2)
            staged = time_stages(plan, prof)
            if staged.replay_violation() is None:
                cands.append(("stages by time", staged))
    start = start_position(prof)
    if len(cands) > 1 and prof.clearance_mode == "overlap":
        # compared with straight travels only (a fifth of the work); only the kept sequence is
        # built in full: its detours reuse the straight paths and only ever make a travel faster
        check_fits(prof, plan)
        straight: list[list[Travel]] = []
        quick: list[float] = []
        for k, (_, p) in enumerate(cands):
            budget.tick("objective time: candidates timed", k, len(cands))
            straight.append(overlap_travels(p, prof, detours=False))
            quick.append(time_toolpath(travels_toolpath(p, prof, straight[-1]), prof, start).total_s)
        best = min(range(len(cands)), key=lambda i: quick[i])  # the first on ties
        tp = travels_toolpath(cands[best][1], prof, overlap_travels(cands[best][1], prof, True, straight[best], budget))
        tm = time_toolpath(tp, prof, start)
        quick_times = tuple((f"{name} (straight travels)", t) for (name, _), t in zip(cands, quick, strict=True))
        return Choice(cands[best][1], tp, cands[best][0], (*quick_times, (cands[best][0], tm.total_s)), plan.cost, tm)
    tps = [toolpath(p, prof) for _, p in cands]
    tms = [time_toolpath(tp, prof, start) for tp in tps]
    times = [(name, tm.total_s) for (name, _), tm in zip(cands, tms, strict=True)]
    best = min(range(len(cands)), key=lambda i: times[i][1])
    return Choice(cands[best][1], tps[best], cands[best][0], tuple(times), plan.cost, tms[best])
