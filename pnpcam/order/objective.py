"""``--objective time``: of the candidate sequences, the one the machine runs fastest.

Candidates: the strategy's own sequence (``--objective cost``) and the stage-wise re-pairing of
:mod:`pnpcam.order.timepair`.  Each is turned into its toolpath and timed with the profile's
planner model — the same estimate ``build`` prints — and the fastest is kept, so the time
objective is never slower than the strategy's order by that estimate.  Measured: see
docs/benchmarks.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.job import start_position
from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import time_pairing
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import time_toolpath
from pnpcam.toolpath.generate import toolpath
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
    tps = [toolpath(p, prof) for _, p in cands]
    times = [(name, time_toolpath(tp, prof, start_position(prof)).total_s) for (name, _), tp in zip(cands, tps, strict=True)]
    best = min(range(len(cands)), key=lambda i: times[i][1])
    return Choice(cands[best][1], tps[best], cands[best][0], tuple(times), plan.cost)
