"""What a fake controller executed, as G-code the dry-run verifier can replay (shared by the
streamer's recovery, fault, sensing and operator tests)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fake_controllers import Event

from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.stream.recovery import world_after
from pnpcam.verify.simulate import WorldPair, verify_program


def executed_gcode(events: Sequence[Event], prof: MachineProfile, skip_preamble_off: bool = False) -> str:
    """G-code of what the machine executed: motion as it really ended, dwells, the vacuum as
    switched (with the dialect's sync lines, e.g. Marlin's ``M400``), homing as the dialect
    writes it.  It starts with the vacuum off, as the fakes start and reset; with
    ``skip_preamble_off`` the events before the first motion or vacuum-on are left out (the
    preamble's vacuum-off of a gripper the operator emptied by hand)."""
    on, off = prof.vacuum_lines(True), prof.vacuum_lines(False)
    out = [*off]
    evs = list(events)
    if skip_preamble_off:
        while evs and evs[0].kind not in ("vacuum_on", "motion"):
            evs = evs[1:]
    for e in evs:
        if e.kind in ("motion", "dwell"):
            out.append(e.line)
        elif e.kind == "vacuum_on":
            out += on
        elif e.kind == "vacuum_off":
            out += off
        elif e.kind == "home":
            out += [e.line] if e.line in prof.dialect.home else list(prof.dialect.home)
    return "\n".join(out) + "\n"


def collision_free(events: Sequence[Event], job: Any, machine: str, moves_from: int, moves_to: int,
                   exact: bool) -> None:
    """The executed ``events`` sweep through no part on the world after ``moves_from`` moves of
    ``job``'s plan; with ``exact`` they end in the world after ``moves_to`` moves, as verified."""
    prof = load_profile(machine)
    s = job.plan.sequence
    w0 = world_after(job.plan.world_initial(), s.picks, s.places, moves_from)
    w1 = world_after(job.plan.world_initial(), s.picks, s.places, moves_to)
    rep = verify_program(executed_gcode(events, prof), prof, WorldPair(w0, w1))
    hits = [str(v) for v in rep.violations if "sweeps" in v.reason or "envelope" in v.reason]
    assert not hits, hits
    if exact:
        assert rep.ok, [str(v) for v in rep.violations]
