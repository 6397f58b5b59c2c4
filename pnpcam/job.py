"""The build stage chain ``Plan -> Toolpath -> Timing -> Program -> Report`` (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.post.emit import Program, emit
from pnpcam.timing.bound import TimeBound, machine_time_lower_bound
from pnpcam.timing.ruckig_timing import Timing, time_toolpath
from pnpcam.toolpath.generate import toolpath
from pnpcam.toolpath.ops import Toolpath


@dataclass(frozen=True)
class Job:
    """A built job: the plan, its toolpath, timing, machine-time lower bound and G-code program."""

    plan: Plan
    toolpath: Toolpath
    timing: Timing
    program: Program
    time_bound: TimeBound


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
        tp, tm = toolpath(plan, prof), None
    if tm is None:
        tm = time_toolpath(tp, prof, start_position(prof))
    if tb is None:
        tb = machine_time_lower_bound(plan, prof)
    head = (*header, f"moves {tp.n_moves}, paper cost {plan.cost}, lower bound {plan.lower_bound}",
            f"estimated machine time {tm.total_s:.1f} s (planner model {prof.timing.planner}), "
            f"lower bound {tb.total_s:.1f} s")
    return Job(plan, tp, tm, emit(tp, prof, head), tb)
