"""Plan -> Toolpath: every move as a fixed, clearance-safe template of operations.

:func:`toolpath` checks that the plan is feasible and fits the machine, then builds it by the
profile's ``motion.clearance_mode`` through the registry (:mod:`pnpcam.toolpath.registry`):
``fixed`` and ``adaptive`` by the per-move template (:mod:`pnpcam.toolpath.template`: MARK,
travel, approach, vacuum, settle, lift, twice a move), ``overlap`` by taut 3-D travels and
detours over the live column heights (:mod:`pnpcam.toolpath.overlap`).
"""

from __future__ import annotations

from pnpcam.errors import ToolpathError
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.toolpath.detours import WalkRunner
from pnpcam.toolpath.ops import Toolpath
from pnpcam.toolpath.registry import clearance_mode


def check_fits(prof: MachineProfile, plan: Plan) -> None:
    """Raise ToolpathError if the job does not fit the machine (before anything is written)."""
    check_grid_fits(prof, plan.grid_shape, plan.pitch_mm)


def check_grid_fits(prof: MachineProfile, grid_shape: tuple[int, int, int], pitch_mm: float) -> None:
    """Raise ToolpathError if a common grid of ``grid_shape`` cells does not fit ``prof``."""
    if abs(pitch_mm - prof.part_mm) > 1e-9:
        raise ToolpathError(
            f"the plan's parts are {pitch_mm:g} mm but machine {prof.name} handles {prof.part_mm:g} mm "
            f"parts ({prof.source}: grid.part_mm); plan with --pitch {prof.part_mm:g}"
        )
    nx, ny, nz = grid_shape
    p = prof.part_mm
    o = prof.grid_origin_mm
    (x0, x1), (y0, y1), (_z0, z1) = prof.envelope_mm
    lo = (o[0], o[1])
    hi = (o[0] + nx * p, o[1] + ny * p)
    if lo[0] < x0 or hi[0] > x1 or lo[1] < y0 or hi[1] > y1:
        raise ToolpathError(
            f"the job (structures + stock) spans X {lo[0]:g}..{hi[0]:g}, Y {lo[1]:g}..{hi[1]:g} mm but machine "
            f"{prof.name} reaches X {x0:g}..{x1:g}, Y {y0:g}..{y1:g} ({prof.source}: envelope); "
            "use a smaller model (--voxels), move grid.origin_mm, or change the stock side"
        )
    top = o[2] + nz * p
    need = top + p  # a carried part hangs one part below the tip
    if prof.clearance_mm - prof.tool_offset_mm[2] < need:
        raise ToolpathError(
            f"clearance {prof.clearance_mm:g} mm is below the tallest stack ({top:g} mm) plus a carried part "
            f"({p:g} mm); raise motion.clearance_mm in {prof.source} to at least {need:g}"
        )
    if need > z1:
        raise ToolpathError(f"the job needs Z {need:g} mm but machine {prof.name} reaches {z1:g} mm")


def toolpath(plan: Plan, prof: MachineProfile, detours: bool = True, walk: WalkRunner | None = None) -> Toolpath:
    """The operations of ``plan`` on machine ``prof`` (pure).  Raises ToolpathError.

    ``detours=False``: overlapped travels take the straight taut path only (a quicker toolpath,
    used to compare sequences before building the kept one in full); ``walk``: how the overlap
    mode's detour walk is run (:func:`pnpcam.toolpath.overlap.overlap_travels`; in this process
    by default)."""
    if not plan.sequence.feasible:
        raise ToolpathError("the plan's moves have no feasible order (GOS deadlock); plan with opt (the same cost, always feasible) or los")
    check_fits(prof, plan)
    return clearance_mode(prof.clearance_mode)(plan, prof, detours, walk)
