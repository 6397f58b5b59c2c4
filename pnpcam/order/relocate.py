"""A local improvement of a sequence by estimated empty-travel time: moves relocated within their
stage (``--objective time``, a candidate step of :mod:`pnpcam.order.objective`).

The re-pairing and LOS's stages by time order each stage greedily (each next move the one
whose pick the empty gripper reaches soonest from the last seat,
:func:`~pnpcam.order.timepair.time_order`); a greedy tour leaves long jumps at its end.  This
takes such a sequence and, within each stage whose moves are independent (no column picked
twice, none both picked and filled: the stages of LOS and of the re-pairing, and the OPT
rounds that are), moves runs of one to :data:`MAX_RUN` consecutive moves to another place in
the same stage wherever that lowers the estimated empty travel of the whole sequence
(Or-opt: the best such relocation first, until none gains more than :data:`MIN_GAIN_S`, at most
:data:`ROUNDS_PER_MOVE` per move of the stage).  The estimate is the re-pairing's
(:func:`~pnpcam.order.timepair.empty_times_s`, the overlapped toolpath's rules over the
heights with the stage's seats filled and its picks still there), the travel into the stage
from the seat before it and out of it to the next stage's first pick counted with the heights
of the stage each lands in.  The pairs stay the same; the stages stay the same sets, so every
move is placed once and each stage, its moves independent, is executable in any order (the
sequence is replayed again before it is kept: :mod:`pnpcam.order.objective`).  Stages of
dependent moves, stages of more than :data:`MAX_STAGE` moves and the stages past
:data:`MAX_WORK` keep their order (``fastest`` does not try it on plans of more than
:data:`MAX_MOVES` moves: its candidate costs a second straight-travel timing).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import empty_times_s
from pnpcam.plan.model import Sequence
from pnpcam.plan.planner import Plan

#: longest run of consecutive moves relocated at once
MAX_RUN = 3
#: a relocation is made only when it gains more than this (s, estimated)
MIN_GAIN_S = 1e-6
#: at most this many relocations per move of a stage
ROUNDS_PER_MOVE = 2
#: larger stages keep their order: one stage's search takes ~m³ steps (measured: 0.03 s at 186
#: moves, 0.27 s at 400, 6.4 s at 887)
MAX_STAGE = 400
#: plans with more moves are not relocated (``fastest`` does not make the candidate)
MAX_MOVES = 5_000
#: the stages relocated in one plan hold at most this much work (the sum of m³ over them, ~1 s);
#: later stages keep their order
MAX_WORK = 2 * 10**8

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


def independent(p: I64, q: I64) -> bool:
    """Whether a stage's moves (picks ``p``, places ``q``, ``int64 (m, 3)``) are independent: no
    column picked twice or filled twice, and none both picked and filled (then every order of
    them is executable when one is)."""
    cp = {(int(i), int(j)) for i, j in p[:, :2].tolist()}
    cq = {(int(i), int(j)) for i, j in q[:, :2].tolist()}
    return len(cp) == len(p) and len(cq) == len(q) and not (cp & cq)


def relocate_order(cost: F64, entry: F64, leave: F64) -> I64:
    """The order of a stage improved by relocating runs of moves (module docstring).

    Args:
        cost: ``float64 (m, m)``: estimated empty travel from move ``i``'s seat to move ``j``'s
            pick (s).
        entry: ``float64 (m,)``: from the seat before the stage to each move's pick (zeros if none).
        leave: ``float64 (m,)``: from each move's seat to the next stage's first pick (zeros if none).

    Returns ``int64 (m,)``: the moves in their new order, from the given order ``0 .. m - 1``;
    its estimated empty travel (:func:`tour_s`) is never more than the given order's.
    """
    m = len(entry)
    # nodes 0 .. m - 1 the moves, m the start (before the stage), m + 1 the end (after it)
    big = np.zeros((m + 2, m + 2))
    big[:m, :m] = cost
    big[m, :m] = entry
    big[:m, m + 1] = leave
    tour = np.concatenate([[m], np.arange(m), [m + 1]]).astype(np.int64)
    for _ in range(ROUNDS_PER_MOVE * m):
        best = (-MIN_GAIN_S, 0, 0, 0)  # (gain, first, run, insert after position)
        arc = big[tour[:-1], tour[1:]]  # arc k: tour[k] -> tour[k + 1]
        for run in range(1, min(MAX_RUN, m - 1) + 1):
            first = np.arange(1, m + 2 - run)  # the run tour[i : i + run], moves only
            a, b = tour[first], tour[first + run - 1]
            before, after = tour[first - 1], tour[first + run]
            saved = arc[first - 1] + arc[first + run - 1] - big[before, after]
            # inserted between tour[k] and tour[k + 1], for every arc k outside the run and its ends
            added = big[tour[:-1][None, :], a[:, None]] + big[b[:, None], tour[1:][None, :]] - arc[None, :]
            arcs = np.arange(len(arc))[None, :]
            bad = (arcs >= first[:, None] - 1) & (arcs <= first[:, None] + run - 1)
            gain = np.where(bad, -np.inf, saved[:, None] - added)
            r, c = np.unravel_index(int(np.argmax(gain)), gain.shape)
            if gain[r, c] > best[0]:
                best = (float(gain[r, c]), int(first[r]), run, int(c))
        if best[0] <= MIN_GAIN_S:
            break
        _, i, run, k = best
        seg = tour[i : i + run]
        rest = np.concatenate([tour[:i], tour[i + run :]])
        at = k + 1 if k < i else k + 1 - run  # the arc's head in ``rest``
        tour = np.concatenate([rest[:at], seg, rest[at:]])
    return tour[1:-1]


def tour_s(cost: F64, entry: F64, leave: F64, order: I64) -> float:
    """Estimated empty travel of a stage's moves in ``order`` (arrays as :func:`relocate_order`), s."""
    if len(order) == 0:
        return 0.0
    return float(entry[order[0]] + cost[order[:-1], order[1:]].sum() + leave[order[-1]])


def relocated(plan: Plan, prof: MachineProfile) -> Plan:
    """``plan`` with the moves of each independent stage relocated by estimated empty-travel time
    on ``prof`` (module docstring; pure).  The same plan when nothing gains."""
    seq = plan.sequence
    n = len(seq)
    if n < 3 or not seq.feasible:
        return plan
    cuts = np.nonzero(np.diff(seq.stages))[0] + 1
    stages = np.split(np.arange(n), cuts)
    # per stage the heights the empty gripper meets: its seats filled, its picks still there
    h = plan.heights_initial.copy()
    most: list[I64] = []
    for st in stages:
        hm = h.copy()
        np.add.at(hm, (seq.places[st, 0], seq.places[st, 1]), 1)
        most.append(hm)
        np.subtract.at(h, (seq.picks[st, 0], seq.picks[st, 1]), 1)
        np.add.at(h, (seq.places[st, 0], seq.places[st, 1]), 1)
    order = np.arange(n)
    changed = False
    work = 0
    for s, st in enumerate(stages):
        p, q = seq.picks[order[st]], seq.places[order[st]]
        m = len(st)
        if m < 3 or m > MAX_STAGE or work + m**3 > MAX_WORK or not independent(p, q):
            continue
        work += m**3
        cost = empty_times_s(most[s], prof, q, p)
        if s > 0:
            last = seq.places[order[stages[s - 1][-1]]]
            entry = empty_times_s(most[s], prof, last[None, :], p)[0]
        else:
            entry = np.zeros(m)
        if s + 1 < len(stages):
            nxt = seq.picks[order[stages[s + 1][0]]]
            leave = empty_times_s(most[s + 1], prof, q, nxt[None, :])[:, 0]
        else:
            leave = np.zeros(m)
        new = relocate_order(cost, entry, leave)
        if not np.array_equal(new, np.arange(m)):
            order[st] = order[st][new]
            changed = True
    if not changed:
        return plan
    picks, places = seq.picks[order], seq.places[order]
    new_seq = Sequence(picks, places, seq.stages.copy(), seq.costs[order], seq.feasible)
    return dataclasses.replace(plan, sequence=new_seq)
