"""Guard lines (pnpcam.stream.guards) and the verifier's rejection hazards.

The property behind them: GRBL answers a rejected line with error:N and runs the lines behind
it (grbl/grbl#817), Marlin and Klipper run the commands queued behind an unknown one.  So every
single rejection among the lines that can be in flight together must leave a safe machine.
Checked here by brute force: each sent line in turn is dropped and the lines that could be in
flight behind it are dry-run by the verifier on the live world.
"""

from __future__ import annotations

import pytest
from jobs import guarded, profile, sample_job, tiny_job

from pnpcam.machine.profile import MachineProfile
from pnpcam.stream.facts import facts
from pnpcam.stream.guards import guard
from pnpcam.stream.prepare import Outgoing, prepare
from pnpcam.verify.simulate import WorldPair, _motion_guard, verify_program

#: what would hurt the machine or the structure (anything else — a final world that differs, a
#: vacuum-off with nothing held — is the expected trace of a line that did not run)
DANGER = ("sweeps through", "envelope", "vacuum on over", "vacuum on at", "vacuum off into", "vacuum off at",
          "would drop", "vacuum on while already carrying", "vacuum switched without")


def in_flight(lines: tuple[str, ...], r: int, prof: MachineProfile) -> int:
    """How many lines after ``r`` can be unanswered together with it."""
    s = prof.serial
    if s.protocol != "char-count":
        return s.max_in_flight - 1
    used, k = len(lines[r]) + 1, 0
    while r + k + 1 < len(lines) and used + len(lines[r + k + 1]) + 1 <= s.rx_buffer_bytes - 1:
        k += 1
        used += len(lines[r + k]) + 1
    return k


def dangers(lines: tuple[str, ...], prof: MachineProfile, world) -> dict[int, list[str]]:
    """Index of each line whose rejection alone (the lines in flight behind it still run) is
    unsafe -> the verifier's complaints about the lines behind it."""
    found: dict[int, list[str]] = {}
    for r in range(len(lines)):
        behind = lines[r + 1 : r + 1 + in_flight(lines, r, prof)]
        rep = verify_program("\n".join((*lines[:r], *behind)) + "\n", prof, WorldPair(world, world))
        settle_ok = lines[r].split()[0] in ("G4",)  # a rejected dwell only shortens a wait
        bad = [str(v) for v in rep.violations if v.line > r and any(d in v.reason for d in DANGER)
               and not (settle_ok and "too early" in v.reason)]
        if bad:
            found[r] = bad
    return found


def _prefix(text: str, moves: int) -> str:
    """The program up to (not including) move ``moves + 1``."""
    cut = text.find(f"move {moves + 1}/")
    return text if cut < 0 else text[: text.rfind("\n", 0, cut) + 1]


CASES = [("grbl-gantry", None), ("marlin-xyz", None), ("klipper-gantry", None),
         ("grbl-gantry", ("pyramid", "igloo", 8))]


@pytest.mark.parametrize(("machine", "sample"), CASES)
def test_any_single_rejection_is_safe_with_the_guards(machine, sample):
    prof = profile(machine)
    job = tiny_job(machine) if sample is None else sample_job(machine, sample[0], sample[1])
    text = job.program.text if sample is None else _prefix(job.program.text, sample[2])
    world = job.plan.world_initial()
    rep = verify_program(text, prof, job.plan, hazards=True)
    plain = prepare(text)
    # without guards, single rejections are unsafe, and each such line is a hazard the verifier names
    unsafe = dangers(plain.text, prof, world)
    if prof.serial.protocol != "char-count" and prof.serial.max_in_flight == 1:
        # one line at a time: nothing runs behind a rejected line, and no guard is sent
        assert unsafe == {} and guarded(job.program.text, prof, job.plan).out == plain
        return
    assert unsafe, "the test has no teeth: no rejection is unsafe even without guards"
    hazards = {h.line for h in rep.hazards}
    assert {plain.file_line[r] for r in unsafe} <= hazards, {
        plain.file_line[r]: v for r, v in unsafe.items() if plain.file_line[r] not in hazards}
    # with the guards every single rejection is safe
    g = guarded(job.program.text, prof, job.plan)
    sent = g.out.text[: len(g.out.text) if sample is None else
                      max(i for i, n in enumerate(g.out.file_line) if n <= len(text.splitlines())) + 1]
    assert not g.unguarded
    assert dangers(sent, prof, world) == {}
    # and the guarded lines are the same program: verified, same time, same motion
    rep_g = verify_program("\n".join(g.out.text) + "\n", prof, job.plan)
    rep_full = verify_program(job.program.text, prof, job.plan)
    assert rep_g.ok and rep_g.est_time_s == pytest.approx(rep_full.est_time_s, rel=1e-12)
    assert rep_g.distance_mm == pytest.approx(rep_full.distance_mm, rel=1e-12)


def test_motion_guard_repeats_the_motion_word_the_changed_axes_and_the_feed():
    assert _motion_guard("G1 X205 Y125 Z50 F600", (205.0, 125.0, 54.0), (205.0, 125.0, 50.0), True) == "G1 Z50 F600"
    assert _motion_guard("G0 X1 Y2 Z3", None, (1.0, 2.0, 3.0), True) == "G0 X1 Y2 Z3"  # start unknown: all axes
    assert _motion_guard("G0 X1 Y2 Z3", (0.0, 0.0, 0.0), (1.0, 2.0, 3.0), False) is None  # relative: no guard
    assert _motion_guard("G1 X1 M8", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), True) is None  # another code on the line


def test_a_repeated_vacuum_line_is_a_no_op_but_a_stray_one_is_not():
    job = tiny_job("grbl-gantry")
    prof = profile("grbl-gantry")
    lines = job.program.text.splitlines()
    i = lines.index("M9", 10)  # the first release
    twice = "\n".join((*lines[: i + 1], "M9", *lines[i + 1 :])) + "\n"
    assert verify_program(twice, prof, job.plan).ok
    stray = "\n".join((*lines[: i + 2], "M9", *lines[i + 2 :])) + "\n"  # after the dwell: not a guard
    assert any("nothing held" in v.reason for v in verify_program(stray, prof, job.plan).violations)


def test_guard_inserts_after_its_line_and_keeps_barriers_only_where_there_is_none():
    out = Outgoing(("G90", "G0 X1 Y1 Z9", "G91", "G0 Z1", "M8", "G4 P0.3", "M9"), (1, 2, 3, 4, 5, 6, 7),
                   (0, 1, 1, 1, 1, 1, 2), 2)
    g = guard(out, {1: "G0 X1 Y1 Z9", 3: None, 4: "M8"})
    assert g.out.text == ("G90", "G0 X1 Y1 Z9", "G0 X1 Y1 Z9", "G91", "G0 Z1", "M8", "M8", "G4 P0.3", "M9")
    assert g.is_guard == (False, False, True, False, False, False, True, False, False)
    assert g.out.file_line[2] == 2 and g.out.move[6] == 1
    assert g.unguarded == {4}  # the relative move (index 4 in the guarded lines)
    f = facts(g.out, profile("grbl-gantry"), unguarded=g.unguarded)
    assert [i for i, b in enumerate(f.barrier) if b] == [5]  # only the line after the unguarded hazard
    # a fence on the first vacuum line of each move: one move's part uncertain at a time
    assert [i for i, x in enumerate(f.fence) if x] == [5, 8]
