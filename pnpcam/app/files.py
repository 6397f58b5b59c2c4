"""Reading what the jobs read besides structures: a program, a plan JSON and its records; and
the plan JSON text a job writes.  Reads through the file system (resource loading); prints and
writes nothing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pnpcam.app.structures import DEFAULT_MACHINE
from pnpcam.errors import InputError, PlanError
from pnpcam.machine.profile import MachineProfile
from pnpcam.pipeline import Loaded
from pnpcam.plan.planner import Plan, plan_to_dict


def plan_path_for(program: Path) -> Path:
    """``job.gcode`` -> ``job.plan.json`` (``a.b.nc`` -> ``a.b.plan.json``), beside the program."""
    return program.with_name((program.stem if program.suffix else program.name) + ".plan.json")


def read_program(program: Path) -> str:
    """The text of the G-code file ``program``, or an InputError naming it."""
    try:
        return program.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{program}: cannot be read ({exc})") from exc


def read_plan(path: Path, what_to_do: str, prof: MachineProfile | None = None) -> Plan:
    """The plan in ``path`` (``pnpcam.plan/1`` JSON), or an InputError/PlanError naming it
    (``what_to_do`` ends the message of a missing or unreadable file).

    With a machine profile ``prof``, the plan's parts must be the machine's ``grid.part_mm``.
    """
    from pnpcam.plan.planner import plan_from_dict

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no plan file (build writes NAME.plan.json beside the program); "
                         f"{what_to_do}") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read the plan ({exc}); {what_to_do}") from exc
    p = plan_from_dict(doc, str(path))
    if prof is not None and abs(p.pitch_mm - prof.part_mm) > 1e-9 * max(1.0, prof.part_mm):
        raise PlanError(
            f"{path}: key 'pitch_mm' is {p.pitch_mm:g} mm but machine {prof.name} handles {prof.part_mm:g} mm "
            f"parts ({prof.source}: grid.part_mm); rebuild the plan with `pnpcam build SOURCE DEST "
            f"--machine {prof.name}`"
        )
    return p


def plan_inputs(path: Path) -> tuple[dict[str, Any], ...]:
    """The ``inputs`` records of the plan JSON at ``path`` (already read once by ``read_plan``,
    which has checked it); empty when it has none."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ()
    raw = doc.get("inputs") if isinstance(doc, dict) else None
    return tuple(d for d in raw if isinstance(d, dict)) if isinstance(raw, list) else ()


def plan_placement(path: Path) -> str | None:
    """The ``job_choice.why`` of the plan JSON at ``path`` (where the destination sits and why),
    or None when it has none."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    jc = doc.get("job_choice") if isinstance(doc, dict) else None
    why = jc.get("why") if isinstance(jc, dict) else None
    return why if isinstance(why, str) else None


def machine_for(program: Path, text: str, machine: str | None) -> tuple[str, str | None]:
    """The profile to check, report or stream ``program`` (whose text is ``text``) with, and a
    line for the user: ``machine`` if given (a note when the header names another), else the one
    the header names, else :data:`pnpcam.app.structures.DEFAULT_MACHINE` (a warning)."""
    from pnpcam.program_text import built_for

    named = built_for(text)
    if machine is None:
        if named is None:
            return DEFAULT_MACHINE, (
                f"warning: {program} names no machine (its first line is not a pnpcam header); assuming "
                f"the default machine {DEFAULT_MACHINE}: give --machine NAME for the one it is for")
        return named, None
    if named is not None and named not in (machine, Path(machine).stem):
        return machine, f"note: {program} was built for machine {named}, not {machine}"
    return machine, None


def inputs_doc(loaded: Loaded) -> list[dict[str, Any]]:
    """The plan JSON's ``inputs``: what was read and how it was scaled and repaired."""
    return [r.to_dict() for r in loaded.inputs]


def plan_doc(p: Plan, loaded: Loaded, job_choice: dict[str, Any] | None = None) -> dict[str, Any]:
    """The plan JSON with its ``inputs`` record (files, scale, pitch, repairs) and, from
    ``build``, its ``job_choice`` (placement, strategy and why: :mod:`pnpcam.order.jobchoice`)."""
    doc = plan_to_dict(p)
    doc["inputs"] = inputs_doc(loaded)
    if job_choice is not None:
        doc["job_choice"] = job_choice
    return doc


def dump_json(doc: dict[str, Any]) -> str:
    """Compact deterministic JSON: one move per line for readable diffs."""
    moves = doc.get("moves", [])
    head = {k: v for k, v in doc.items() if k != "moves"}
    body = json.dumps(head, separators=(",", ":"))[:-1]
    lines = [json.dumps(m, separators=(",", ":")) for m in moves]
    return body + ',"moves":[\n' + ",\n".join(lines) + "\n]}\n"
