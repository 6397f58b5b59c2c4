"""``--objective time``: of the candidate sequences, the one the machine runs fastest.

Candidates: the strategy's own sequence (``--objective cost``), the stage-wise re-pairing of
:mod:`pnpcam.order.timepair` and, for LOS, LOS with its stages chosen by time
(:mod:`pnpcam.order.timestages`) and that sequence with its moves relocated within their stages
by estimated empty travel (:mod:`pnpcam.order.relocate`, a local improvement of its greedy
order; named ``stages by time, relocated``).  Each is turned into its toolpath and timed with the profile's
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

import functools
from dataclasses import dataclass

from pnpcam.job import TwoCoreWalk, start_position
from pnpcam.machine.profile import MachineProfile
from pnpcam.order.relocate import MAX_MOVES as RELOCATE_MAX_MOVES
from pnpcam.order.relocate import relocated
from pnpcam.order.timepair import time_pairing
from pnpcam.order.timestages import MAX_MOVES, time_stages
from pnpcam.parallel import both
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan
from pnpcam.timing.bound import TimeBound, machine_time_lower_bound
from pnpcam.timing.ruckig_timing import Timing, time_toolpath
from pnpcam.toolpath.generate import check_fits, toolpath
from pnpcam.toolpath.ops import Toolpath
from pnpcam.toolpath.overlap import Travel, overlap_travels, travels_toolpath, with_blends


@dataclass(frozen=True)
class Choice:
    """The kept plan, its toolpath and that toolpath's timing (made here to compare the
    candidates; ``build`` reuses it), every candidate's estimated machine time ``(name,
    seconds)``, the Eq. 1 cost of the strategy's own sequence, and the kept plan's machine-time
    lower bound when it was made here (overlapped motion: beside the detour walk)."""

    plan: Plan
    toolpath: Toolpath
    kept: str
    times_s: tuple[tuple[str, float], ...]
    strategy_cost: int
    timing: Timing
    time_bound: TimeBound | None = None


#: :func:`fastest_of` also builds in full each other plan's best candidate whose straight-travel
#: estimate is within this fraction of the best's (detours gain 1-3 %)
NEAR = 0.03

#: a sequence's straight travels and its estimated machine time with them (s)
Quick = tuple[list[Travel], float]
#: a candidate: its name, its plan and, once timed with straight travels, :data:`Quick`
Candidate = tuple[str, Plan, Quick | None]


def _candidates(plan: Plan, prof: MachineProfile, budget: Budget, quick_always: bool) -> list[Candidate]:
    """``plan``'s candidate sequences (its own order, the time pairing, for LOS the stages by time),
    timed with straight travels when the motion overlaps and they are to be compared
    (``quick_always``, or more than one of them).  The stages-by-time candidate is made and
    timed on a second core where there is one (:func:`pnpcam.parallel.both`), the others here."""
    overlap = prof.clearance_mode == "overlap"
    staging = plan.sequence.feasible and plan.strategy == "los" and plan.n_moves <= MAX_MOVES
    start = start_position(prof)

    def quick(p: Plan) -> Quick:
        """``p``'s straight travels and its machine time with them (overlapped motion)."""
        travels = overlap_travels(p, prof, detours=False)
        return travels, time_toolpath(travels_toolpath(p, prof, travels), prof, start).total_s

    def staged() -> list[Candidate]:
        """The stages-by-time candidate (if tried and executable) and the same with its moves
        relocated within their stages (:mod:`pnpcam.order.relocate`, when that changes it),
        timed with straight travels if the motion overlaps."""
        if not staging:
            return []
        s = time_stages(plan, prof)
        if s.replay_violation() is not None:
            return []
        out: list[Candidate] = [("stages by time", s, quick(s) if overlap else None)]
        r = relocated(s, prof) if plan.n_moves <= RELOCATE_MAX_MOVES else s
        if r is not s and r.replay_violation() is None:
            out.append(("stages by time, relocated", r, quick(r) if overlap else None))
        return out

    def the_rest() -> list[Candidate]:
        """The strategy order and the re-pairing, timed with straight travels if the motion
        overlaps and there is more than one candidate."""
        out: list[Candidate] = [("strategy order", plan, None)]
        if plan.sequence.feasible:
            budget.tick("objective time: re-pairing stages", 0, 2)
            paired = time_pairing(plan, prof)
            if paired.replay_violation() is None:  # never keep a sequence that breaks top access
                out.append(("time pairing", paired, None))
        if overlap and (len(out) > 1 or staging or quick_always) and plan.sequence.feasible:
            check_fits(prof, plan)
            for k, (name, p, _) in enumerate(out):
                budget.tick("objective time: candidates timed", k, len(out) + int(staging))
                out[k] = (name, p, quick(p))
        return out

    theirs, mine = both(staged, the_rest)
    return mine + theirs


def fastest(plan: Plan, prof: MachineProfile, budget: Budget = NO_BUDGET) -> Choice:
    """The candidate sequence of ``plan`` with the least estimated machine time on ``prof`` (pure;
    ``budget`` hears how far it is: candidates made and timed, then the kept one's detours)."""
    return fastest_of([("", plan)], prof, budget)[1]


def quick_best_s(plan: Plan, prof: MachineProfile) -> float:
    """The least estimated machine time of ``plan``'s candidate sequences, with straight travels
    when the motion overlaps (no detour walk; what :func:`fastest_of` compares), s."""
    cands = _candidates(plan, prof, NO_BUDGET, True)
    if prof.clearance_mode == "overlap" and all(q is not None for _, _, q in cands):
        return min(q[1] for _, _, q in cands if q is not None)
    start = start_position(prof)
    return min(time_toolpath(toolpath(p, prof, walk=TwoCoreWalk()), prof, start).total_s for _, p, _ in cands)


def fastest_of(plans: list[tuple[str, Plan]], prof: MachineProfile, budget: Budget = NO_BUDGET
               ) -> tuple[int, Choice, tuple[float, ...]]:
    """Of the candidate sequences of every plan of ``plans`` (``(label, plan)``; the label, if not
    empty, heads its candidates' names in ``times_s``), the one with the least estimated machine
    time on ``prof`` (pure): ``(index of its plan, the choice, per plan its best candidate's time
    as compared)``; the first on ties.  With overlapped motion they are compared with straight
    travels and only the kept one is built in full (its detours), as :func:`fastest` does for
    one plan."""
    start = start_position(prof)
    overlap = prof.clearance_mode == "overlap"
    cands: list[tuple[int, str, Plan, Quick | None]] = []
    for i, (label, p) in enumerate(plans):
        for name, q, quick in _candidates(p, prof, budget, len(plans) > 1):
            cands.append((i, f"{label}: {name}" if label else name, q, quick))
    if len(cands) > 1 and overlap:
        # compared with straight travels only (a fifth of the work); only the kept sequence is
        # built in full: its detours reuse the straight paths and only ever make a travel faster
        timed = [(i, name, p, q) for i, name, p, q in cands if q is not None]
        assert len(timed) == len(cands)  # more than one candidate, overlapped motion: all were timed
        best = min(range(len(timed)), key=lambda k: timed[k][3][1])  # the first on ties
        # each plan's best candidate within NEAR of the best is built in full (its detours may
        # close the gap); of a single plan only the best is
        firsts = [min((k for k in range(len(timed)) if timed[k][0] == j), key=lambda k: timed[k][3][1])
                  for j in range(len(plans))]
        near = [best] + [k for k in firsts if k != best and timed[k][3][1] <= timed[best][3][1] * (1 + NEAR)]
        built: list[tuple[float, int, Toolpath, Timing, TimeBound]] = []
        for k in near:
            _, _, kept, (straight, _) = timed[k]
            # the kept plan's machine-time bound beside the second half of its detour walk
            walk = TwoCoreWalk(functools.partial(machine_time_lower_bound, kept, prof))
            travels = with_blends(kept, prof, overlap_travels(kept, prof, True, straight, budget, run=walk))
            tb = walk.beside_result()
            assert tb is not None
            tp = travels_toolpath(kept, prof, travels)
            tm = time_toolpath(tp, prof, start)
            built.append((tm.total_s, k, tp, tm, tb))
        _, k, tp, tm, tb = min(built, key=lambda b: b[0])  # the first on ties
        i, name, kept, _ = timed[k]
        quick_times = tuple((f"{n} (straight travels)", q[1]) for _, n, _, q in timed)
        full = tuple((timed[b[1]][1], b[0]) for b in built)
        per_plan = tuple(min(q[1] for j, _, _, q in timed if j == m) for m in range(len(plans)))
        return i, Choice(kept, tp, name, (*quick_times, *full), plans[i][1].cost, tm, tb), per_plan
    tps = [toolpath(p, prof, walk=TwoCoreWalk()) for _, _, p, _ in cands]
    tms = [time_toolpath(tp, prof, start) for tp in tps]
    times = [(name, tm.total_s) for (_, name, _, _), tm in zip(cands, tms, strict=True)]
    best = min(range(len(cands)), key=lambda k: times[k][1])
    i = cands[best][0]
    per_plan = tuple(min(t for (j, _, _, _), (_, t) in zip(cands, times, strict=True) if j == k) for k in range(len(plans)))
    return i, Choice(cands[best][2], tps[best], cands[best][1], tuple(times), plans[i][1].cost, tms[best]), per_plan
