"""The build stage chain ``Plan -> Toolpath -> Timing -> Program -> Report`` (pure)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from pnpcam.machine.profile import MachineProfile
from pnpcam.parallel import both
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan
from pnpcam.post.emit import Program, emit
from pnpcam.timing.bound import TimeBound, machine_time_lower_bound
from pnpcam.timing.ruckig_timing import Timing, time_toolpath
from pnpcam.toolpath.detours import DetourPaths, DetourWalk
from pnpcam.toolpath.generate import toolpath
from pnpcam.toolpath.ops import Toolpath

T = TypeVar("T")

#: the part of the detour walk's work (its climbing travels) the second core gets when it also
#: computes what goes beside the walk: with the machine-time bound ``build`` puts beside it, the
#: forked child took 0.46 / 0.50 s for 45 % against 0.40 / 0.45 s here for 55 % (wall -> pyramid,
#: castle -> starfish), which 41 % evens out
BESIDE_SHARE = 0.41


@dataclass(frozen=True)
class Job:
    """A built job: the plan, its toolpath, timing, machine-time lower bound and G-code program."""

    plan: Plan
    toolpath: Toolpath
    timing: Timing
    program: Program
    time_bound: TimeBound


class TwoCoreWalk(Generic[T]):
    """Runs an overlap toolpath's detour walk (:class:`~pnpcam.toolpath.detours.DetourWalk`, a
    :data:`~pnpcam.toolpath.detours.WalkRunner`) in two ranges of travels, the later one on a
    second core where there is one (:func:`~pnpcam.parallel.both`), together with ``beside``
    (pure; computed in turn with the rest otherwise): without ``beside`` the walk's work is
    halved, with it the second core gets :data:`BESIDE_SHARE` of it.  The detours are the same,
    in the same order, as one walk (tested).  :meth:`beside_result` is ``beside``'s result
    (computed here if the walk did not run)."""

    def __init__(self, beside: Callable[[], T] | None = None) -> None:
        self._beside = beside
        self._result: tuple[T | None] | None = None

    def __call__(self, walk: DetourWalk, budget: Budget) -> DetourPaths:
        beside = self._beside
        cut = walk.split(0.5 if beside is None else 1.0 - BESIDE_SHARE)

        def tail_and_beside() -> tuple[DetourPaths, T | None]:
            return walk.detours(cut, len(walk.jobs), NO_BUDGET), (beside() if beside is not None else None)

        def head_half() -> DetourPaths:
            return walk.detours(0, cut, budget)

        halves: tuple[tuple[DetourPaths, T | None], DetourPaths] = both(tail_and_beside, head_half)
        (tail, other), head = halves
        self._result = (other,)
        return [*head, *tail]

    def beside_result(self) -> T | None:
        """``beside``'s result (None without one)."""
        if self._result is None:
            self._result = (self._beside() if self._beside is not None else None,)
        return self._result[0]


def start_position(prof: MachineProfile) -> tuple[float, float, float]:
    """Where timing assumes the head starts: the grid origin corner at clearance height."""
    return (prof.grid_origin_mm[0], prof.grid_origin_mm[1], prof.clearance_mm)


def build_job(plan: Plan, prof: MachineProfile, header: tuple[str, ...] = (), tp: Toolpath | None = None,
              tm: Timing | None = None, tb: TimeBound | None = None) -> Job:
    """Toolpaths, timing, machine-time bound and post-processing of ``plan`` for machine ``prof``.

    ``tp``: the toolpath of ``plan`` on ``prof`` when it is already made (``--objective time``
    makes it to compare candidates), else it is made here; ``tm``: its timing from
    :func:`~pnpcam.timing.ruckig_timing.time_toolpath` when that is made too (only with ``tp``);
    ``tb``: ``plan``'s :func:`~pnpcam.timing.bound.machine_time_lower_bound` on ``prof`` when made.
    """
    if tp is None:
        tp, tm = toolpath(plan, prof, walk=TwoCoreWalk()), None
    if tm is None:
        tm = time_toolpath(tp, prof, start_position(prof))
    if tb is None:
        tb = machine_time_lower_bound(plan, prof)
    head = (*header, f"moves {tp.n_moves}, paper cost {plan.cost}, lower bound {plan.lower_bound}",
            f"estimated machine time {tm.total_s:.1f} s (planner model {prof.timing.planner}), "
            f"lower bound {tb.total_s:.1f} s")
    return Job(plan, tp, tm, emit(tp, prof, head), tb)
