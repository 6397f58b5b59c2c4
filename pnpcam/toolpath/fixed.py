"""Clearance mode ``fixed``: every horizontal travel at ``motion.clearance_mm``.

The per-move template of :mod:`pnpcam.toolpath.template` with every travel at the clearance
plane: the simplest program, safe over any stack the fit check admits.
"""

from __future__ import annotations

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.toolpath.detours import WalkRunner
from pnpcam.toolpath.ops import Toolpath
from pnpcam.toolpath.template import template_toolpath


def toolpath(plan: Plan, prof: MachineProfile, detours: bool = True, walk: WalkRunner | None = None) -> Toolpath:
    """The operations of ``plan`` with every travel at clearance (pure; ``detours`` and
    ``walk`` are the overlap mode's and unused here)."""
    off = np.asarray(prof.tool_offset_mm)
    return template_toolpath(plan, prof, np.full(len(plan.sequence), prof.clearance_mm - off[2]))
