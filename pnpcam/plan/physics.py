"""The physical model of a vacuum gripper with top access (paper §3.4).

* pick: only an occupied cell with nothing above it;
* place: only an empty cell with nothing above it that rests on the floor (k = 0) or on a
  part (cell k − 1 occupied).

:func:`validate` replays any sequence on any world and reports the first violation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam.voxel.grid import BoolGrid, IntArray


@dataclass(frozen=True)
class Violation:
    """The first move that breaks the physical model.

    Attributes:
        move: 0-based index of the move (``-1`` for a final-state mismatch).
        cell: the offending ``[i, j, k]``.
        reason: plain-language explanation.
    """

    move: int
    cell: tuple[int, int, int]
    reason: str

    def __str__(self) -> str:
        where = f"move {self.move + 1}" if self.move >= 0 else "final state"
        return f"{where}: cell {list(self.cell)}: {self.reason}"


def pick_problem(world: BoolGrid, c: tuple[int, int, int]) -> str | None:
    """Why ``c`` cannot be picked from ``world`` now, or None if it can."""
    i, j, k = c
    nx, ny, nz = world.shape
    if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
        return "pick outside the grid"
    if not world[i, j, k]:
        return "pick from an empty cell"
    if world[i, j, k + 1 :].any():
        above = k + 1 + int(np.argmax(world[i, j, k + 1 :]))
        return f"pick from under a part (cell {[i, j, above]} is above it)"
    return None


@dataclass(frozen=True)
class PlaceFault:
    """Why a part cannot be placed into a cell: ``why``, one phrase; ``lands``: the released part
    still ends up in that cell (placed onto air it is free to drop there; into an occupied cell,
    under a part or off the grid it cannot)."""

    why: str
    lands: bool


def place_fault(world: BoolGrid, c: tuple[int, int, int]) -> PlaceFault | None:
    """Why a part cannot be placed into ``c`` now, as data, or None if it can."""
    i, j, k = c
    nx, ny, nz = world.shape
    if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
        return PlaceFault("place outside the grid", False)
    if world[i, j, k]:
        return PlaceFault("place into an occupied cell", False)
    if world[i, j, k + 1 :].any():
        return PlaceFault("place under a part (no top access)", False)
    if k > 0 and not world[i, j, k - 1]:
        return PlaceFault("place onto air (nothing below)", True)
    return None


def place_problem(world: BoolGrid, c: tuple[int, int, int]) -> str | None:
    """Why a part cannot be placed into ``c`` now (:func:`place_fault`'s phrase), or None if it can."""
    fault = place_fault(world, c)
    return None if fault is None else fault.why


def validate(
    world_initial: BoolGrid,
    picks: IntArray,
    places: IntArray,
    world_final: BoolGrid | None = None,
) -> Violation | None:
    """Replay ``picks[n] -> places[n]`` (``int64 (n, 3)`` each) from ``world_initial``.

    Returns the first violation, or a final-state violation if ``world_final`` is given and
    differs from the replayed world; None when the sequence is physically valid.
    """
    world = world_initial.copy()
    for n, (p, q) in enumerate(zip(picks.tolist(), places.tolist(), strict=True)):
        pc = (int(p[0]), int(p[1]), int(p[2]))
        why = pick_problem(world, pc)
        if why:
            return Violation(n, pc, why)
        world[pc] = False
        qc = (int(q[0]), int(q[1]), int(q[2]))
        why = place_problem(world, qc)
        if why:
            return Violation(n, qc, why)
        world[qc] = True
    if world_final is not None and not np.array_equal(world, world_final):
        diff = np.argwhere(world != world_final)
        c = tuple(int(x) for x in diff[0])
        state = "filled" if world[c] else "empty"
        return Violation(-1, (c[0], c[1], c[2]), f"cell is {state} but should not be ({len(diff)} cells differ)")
    return None
