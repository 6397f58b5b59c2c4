"""The setup sheet (pure): what the operator puts where before pressing start.

Everything in millimetres in the program's work coordinates of the tool tip: cell ``[i, j, k]``
is the cube from ``grid.origin_mm + (i, j, k) · part_mm`` to ``… + (i+1, j+1, k+1) · part_mm``;
a part stands on its cell's bottom face, and the cup meets it at the centre of its top face.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pnpcam.machine.profile import MachineProfile
from pnpcam.machine.requirements import Requirement, controller_requirements, firmware_family
from pnpcam.plan.model import Plan

Range = tuple[float, float]


@dataclass(frozen=True)
class InputFile:
    """One structure the plan was made from (the plan JSON's ``inputs``)."""

    role: str  # "source" or "destination"
    file: str
    kind: str  # "mesh", "voxels", …
    size_mm: tuple[float, float, float] | None
    scale: float | None
    parts: int | None


@dataclass(frozen=True)
class Spot:
    """A part's place on the bed: its cell, the centre of its footprint (x, y) and the height
    of its bottom face (z), mm in work coordinates."""

    cell: tuple[int, int, int]
    x_mm: float
    y_mm: float
    z_mm: float


@dataclass(frozen=True)
class SetupSheet:
    """See the module doc.  ``footprint_*``: ``((x_lo, x_hi), (y_lo, y_hi))`` mm of the parts at
    the start (structure and stock) and at the end; ``work_zero``: where G54's zero must be, in
    words; ``requirements``: the controller settings the program assumes."""

    inputs: tuple[InputFile, ...]
    part_mm: float
    grid_origin_mm: tuple[float, float, float]
    grid_shape: tuple[int, int, int]
    envelope_mm: tuple[Range, Range, Range]
    footprint_start_mm: tuple[Range, Range] | None
    footprint_end_mm: tuple[Range, Range] | None
    stock_in: tuple[Spot, ...]
    stock_out: tuple[Spot, ...]
    work_zero: str
    requirements: tuple[Requirement, ...]
    columns_start: tuple[tuple[int, int], ...] = ()  # (i, j) of every column the source stands on
    columns_end: tuple[tuple[int, int], ...] = ()  # … and the destination
    placement: str | None = None  # where the destination sits and why (the plan JSON's job_choice)


def _f(v: float) -> str:
    return f"{v:.2f}".rstrip("0").rstrip(".")


def spots(cells: npt.NDArray[np.int64], prof: MachineProfile) -> tuple[Spot, ...]:
    """The :class:`Spot` of every cell of ``int64 (n, 3)`` ``cells``, in their order."""
    o, s = np.asarray(prof.grid_origin_mm), prof.part_mm
    xyz = o + (cells + np.array([0.5, 0.5, 0.0])) * s
    return tuple(Spot((int(c[0]), int(c[1]), int(c[2])), float(p[0]), float(p[1]), float(p[2]))
                 for c, p in zip(cells.tolist(), xyz.tolist(), strict=True))


def footprint(cells: npt.NDArray[np.int64], prof: MachineProfile) -> tuple[Range, Range] | None:
    """``((x_lo, x_hi), (y_lo, y_hi))`` mm covered by ``int64 (n, 3)`` ``cells``; None if none."""
    if len(cells) == 0:
        return None
    o, s = prof.grid_origin_mm, prof.part_mm
    lo, hi = cells.min(axis=0), cells.max(axis=0) + 1
    return ((o[0] + lo[0] * s, o[0] + hi[0] * s), (o[1] + lo[1] * s, o[1] + hi[1] * s))


def work_zero(prof: MachineProfile) -> str:
    """Where the program's work zero must be, and how to set it, in one or two sentences."""
    gx, gy, gz = prof.grid_origin_mm
    grid = (f"the grid's corner (cell [0, 0, 0]'s front-left bottom corner) is then at X{_f(gx)} Y{_f(gy)} "
            f"Z{_f(gz)}")
    ox, oy, oz = prof.tool_offset_mm
    tip = "" if (ox, oy, oz) == (0.0, 0.0, 0.0) else (
        f" (the program moves the controlled point; the cup's tip is X{_f(ox)} Y{_f(oy)} Z{_f(oz)} mm from it)")
    d = prof.dialect
    if prof.work_offset == "set" and d.work_offset_set:
        x, y, z = prof.work_offset_mm
        return (f"The program sets {d.work_offset_select or 'the work offset'} itself "
                f"({' '.join(d.work_offset_set)} X{_f(x)} Y{_f(y)} Z{_f(z)}): work zero is machine position "
                f"X{_f(x)} Y{_f(y)} Z{_f(z)}. Check that the tool tip is there when it touches the bed at the "
                f"point that is work X0 Y0 Z0; {grid}{tip}.")
    if d.work_offset_select and prof.work_offset in ("user", "set"):
        how = " (GRBL and LinuxCNC: G10 L20 P1 X0 Y0 Z0)" if firmware_family(prof) in ("grbl", "linuxcnc") else ""
        return (f"Set {d.work_offset_select} before the start: jog until the tool tip touches the bed at the "
                f"point that is to be work X0 Y0 Z0 and set that position as zero{how}; {grid}{tip}.")
    return (f"No work offset is selected: the program runs in the controller's own coordinates after homing, "
            f"so X0 Y0 Z0 must be where the tool tip touches the bed; {grid}{tip}.")


def _input(d: dict[str, Any]) -> InputFile:
    size = d.get("size_mm")
    return InputFile(str(d.get("role", "")), str(d.get("file", "")), str(d.get("kind", "")),
                     None if not isinstance(size, list) or len(size) != 3 else (float(size[0]), float(size[1]),
                                                                                 float(size[2])),
                     None if d.get("scale") is None else float(d["scale"]),
                     None if d.get("parts") is None else int(d["parts"]))


def setup_sheet(p: Plan, prof: MachineProfile, inputs: tuple[dict[str, Any], ...] = (),
                placement: str | None = None) -> SetupSheet:
    """The setup sheet of plan ``p`` on ``prof``; ``inputs``: the plan JSON's ``inputs`` records
    (empty when the plan file has none); ``placement``: its ``job_choice.why``."""
    start = np.concatenate([p.source, p.stock_initial]) if len(p.stock_initial) else p.source
    end = np.concatenate([p.destination, p.stock_final]) if len(p.stock_final) else p.destination
    return SetupSheet(
        inputs=tuple(_input(d) for d in inputs if isinstance(d, dict)),
        part_mm=prof.part_mm, grid_origin_mm=prof.grid_origin_mm, grid_shape=p.grid_shape,
        envelope_mm=prof.envelope_mm,
        footprint_start_mm=footprint(start, prof), footprint_end_mm=footprint(end, prof),
        stock_in=spots(p.stock_initial, prof), stock_out=spots(p.stock_final, prof),
        work_zero=work_zero(prof), requirements=controller_requirements(prof),
        columns_start=_columns(p.source), columns_end=_columns(p.destination), placement=placement)


def _columns(cells: npt.NDArray[np.int64]) -> tuple[tuple[int, int], ...]:
    """The distinct ``(i, j)`` columns of ``int64 (n, 3)`` cells, sorted."""
    if len(cells) == 0:
        return ()
    u = np.unique(cells[:, :2], axis=0)
    return tuple((int(a), int(b)) for a, b in u.tolist())
