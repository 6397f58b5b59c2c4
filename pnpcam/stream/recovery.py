"""Setting a held part down after a stop (pure): lines pnpcam generates and proves safe.

When a run stops with a part in the gripper and the link still works, the streamer drains the
controller (every accepted line has run) and then sends these lines instead of leaving the part
hanging: a vertical lift from where the tip is to the profile's clearance height (the world is a
height map — every column is filled from the floor up — so straight up from a point of a
verified path is free), travel at that height, a vertical descent over the target cell with the
profile's approach, the vacuum-off lines, the settle dwell and a lift.  The target is the move's
place cell (the move completes) or, when that cannot be proven safe, the pick cell (the move is
undone).  Either way the lines are checked by the dry-run verifier on the live world — the
program's executed prefix followed by the recovery — against the world the choice must produce
(what the prefix itself did is done: only the recovery's lines and the world they leave count).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.post.emit import fmt_num
from pnpcam.verify.simulate import WorldPair, verify_program

Cell = tuple[int, int, int]


@dataclass(frozen=True)
class Recovery:
    """Lines that set the held part down, and where (``"placed"`` or ``"returned"``)."""

    lines: tuple[str, ...]
    where: str
    cell: Cell


def set_down_lines(prof: MachineProfile, tip_xy_mm: tuple[float, float], cell: Cell) -> tuple[str, ...]:
    """Lines from a tip at ``tip_xy_mm`` (commanded XY, work mm, any height under the clearance)
    that set the held part into ``cell`` and lift back to the clearance height."""
    d = prof.dialect
    dec = d.decimals
    off = prof.tool_offset_mm
    p = prof.part_mm
    o = prof.grid_origin_mm

    def f(v: float) -> str:
        return fmt_num(v, dec)

    rapid = f" F{f(prof.rapid_feed_mm_min)}" if d.rapid_needs_feed else ""
    z_up = prof.clearance_mm - off[2]
    x = o[0] + (cell[0] + 0.5) * p - off[0]
    y = o[1] + (cell[1] + 0.5) * p - off[1]
    z_top = o[2] + (cell[2] + 1.0) * p - off[2]  # tip on the part's top face when it sits in the cell
    z_app = z_top + prof.approach_mm
    feed = f" F{f(prof.approach_feed_mm_min)}"
    out = [f"G0 X{f(tip_xy_mm[0])} Y{f(tip_xy_mm[1])} Z{f(z_up)}{rapid}"]
    if prof.travel == "x_then_y":
        out.append(f"G0 X{f(x)} Y{f(tip_xy_mm[1])} Z{f(z_up)}{rapid}")
    out.append(f"G0 X{f(x)} Y{f(y)} Z{f(z_up)}{rapid}")
    out.append(f"G0 X{f(x)} Y{f(y)} Z{f(z_app)}{rapid}")
    out.append(f"G1 X{f(x)} Y{f(y)} Z{f(z_top)}{feed}")
    out += prof.vacuum_lines(False)
    if prof.settle_off_s > 0:
        v = prof.settle_off_s * (1000.0 if d.dwell_units == "ms" else 1.0)
        out.append(f"G4 {d.dwell_word}{fmt_num(v, 0 if d.dwell_units == 'ms' else dec)}")
    out.append(f"G1 X{f(x)} Y{f(y)} Z{f(z_app)}{feed}")
    out.append(f"G0 X{f(x)} Y{f(y)} Z{f(z_up)}{rapid}")
    return tuple(out)


def world_after(initial: np.ndarray, picks: np.ndarray, places: np.ndarray, n: int) -> np.ndarray:
    """``initial`` (bool (NX, NY, NZ)) after the first ``n`` moves (``int64 (m, 3)`` cells)."""
    w = initial.copy()
    for a, b in zip(picks[:n].tolist(), places[:n].tolist(), strict=True):
        w[tuple(a)] = False
        w[tuple(b)] = True
    return w


def plan_recovery(prof: MachineProfile, executed: tuple[str, ...], world_start: np.ndarray,
                  world_placed: np.ndarray, world_returned: np.ndarray, tip_xy_mm: tuple[float, float],
                  pick: Cell, place: Cell, return_first: bool = False) -> Recovery | None:
    """The first of (finish at ``place``, return to ``pick``) whose lines the verifier proves
    safe after ``executed`` (the lines the machine ran since ``world_start``), or None.

    ``world_placed`` / ``world_returned`` are the worlds each choice must produce.  With
    ``return_first`` (the grip is uncertain) the pick cell is tried first: setting the gripper
    down there is right whether or not the part came along.
    """
    choices = [("placed", place, world_placed), ("returned", pick, world_returned)]
    for where, cell, goal in (choices[::-1] if return_first else choices):
        lines = set_down_lines(prof, tip_xy_mm, cell)
        rep = verify_program("\n".join((*executed, *lines)) + "\n", prof, WorldPair(world_start, goal))
        # what already ran is done (a rejected settle dwell there is a fact, not a choice):
        # the set-down lines and the world they leave must be right
        if not [v for v in rep.violations if v.line > len(executed)]:
            return Recovery(lines, where, cell)
    return None
