"""The clearance-mode registry: every ``motion.clearance_mode`` by name, in one table.

Each entry maps ``(plan, profile, detours, walk) -> Toolpath`` (pure; the plan is feasible and
fits the machine): :mod:`pnpcam.toolpath.fixed`, :mod:`pnpcam.toolpath.adaptive`,
:mod:`pnpcam.toolpath.overlap`, one module each.  ``detours`` and ``walk`` only matter to the
overlap mode (:func:`pnpcam.toolpath.overlap.toolpath`).  :func:`clearance_mode` is the one
place an unknown name is refused (the machine profile's schema refuses it first; a test keeps
its choices equal to :data:`CLEARANCE_MODES`).
"""

from __future__ import annotations

from collections.abc import Callable

from pnpcam.errors import ToolpathError
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.toolpath import adaptive, fixed, overlap
from pnpcam.toolpath.detours import WalkRunner
from pnpcam.toolpath.ops import Toolpath

Builder = Callable[[Plan, MachineProfile, bool, WalkRunner | None], Toolpath]

REGISTRY: dict[str, Builder] = {
    "fixed": fixed.toolpath,
    "adaptive": adaptive.toolpath,
    "overlap": overlap.toolpath,
}

#: clearance mode names, in the order the machine profile's schema lists them
CLEARANCE_MODES: tuple[str, ...] = tuple(REGISTRY)


def clearance_mode(name: str) -> Builder:
    """The toolpath builder of clearance mode ``name``; ToolpathError naming the choices for an unknown one."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ToolpathError(f"unknown motion.clearance_mode {name!r}; choose one of {', '.join(CLEARANCE_MODES)}") from None
