"""Mutation tests: one fault at a time in a clean program, each caught at the right line."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jobs import sample_job, verify

from pnpcam.errors import VerifyError
from pnpcam.verify.parser import parse_line


@pytest.fixture(scope="module")
def job():
    return sample_job("grbl-gantry-paper", "pyramid", "igloo")  # fixed clearance: Z240 traverses


def lines_of(job) -> list[str]:
    return job.program.text.splitlines()


def move_range(lines: list[str], m: int) -> tuple[int, int]:
    start = next(i for i, x in enumerate(lines) if x.startswith(f"(move {m}/"))
    end = next((i for i, x in enumerate(lines) if x.startswith(f"(move {m + 1}/")), len(lines))
    return start, end


def run(job, lines: list[str]):
    return verify(job, "grbl-gantry-paper", "\n".join(lines) + "\n")


def test_clean(job):
    assert run(job, lines_of(job)).ok


def test_lowered_traverse_hits_a_stack(job):
    lines = lines_of(job)
    # pick a move whose place traverse crosses stacks; lower its clearance-height traverse lines
    for m in range(1, job.plan.n_moves + 1):
        s, e = move_range(lines, m)
        body = lines[s:e]
        idx = [i for i, x in enumerate(body) if x.endswith("Z240") and x.startswith("G0 X")]
        if len(idx) >= 4:
            break
    changed = [s + idx[3], s + idx[4]]  # the x and y legs of the loaded traverse
    for n in changed:
        lines[n] = re.sub(r"Z240$", "Z15", lines[n])
    rep = run(job, lines)
    assert not rep.ok
    first = rep.violations[0]
    assert first.line in {changed[0] + 1, changed[1] + 1, changed[1] + 2}
    assert "sweeps through occupied cell" in first.reason and first.move == m


def test_swapped_moves_pick_from_under(job):
    lines = lines_of(job)
    # find two moves from the same column, upper first; swap them
    picks = job.plan.sequence.picks.tolist()
    for a in range(len(picks)):
        b = next((b for b in range(a + 1, len(picks)) if picks[b][:2] == picks[a][:2]), None)
        if b is not None:
            break
    assert b is not None
    sa, _ = move_range(lines, a + 1)
    sb, eb = move_range(lines, b + 1)
    # run the lower pick (move b) before the upper one (move a)
    swapped = lines[:sa] + lines[sb:eb] + lines[sa:sb] + lines[eb:]
    rep = run(job, swapped)
    assert not rep.ok
    first = rep.violations[0]
    # the gripper descending onto the lower part first hits the part above it
    assert first.move == b + 1
    assert "gripper sweeps through occupied cell" in first.reason or "pick from under a part" in first.reason


def test_dropped_vacuum_off(job):
    lines = lines_of(job)
    s, e = move_range(lines, 5)
    n = next(i for i in range(s, e) if lines[i] == "M9")
    del lines[n]
    rep = run(job, lines)
    assert not rep.ok
    # reported where it was lost: the lift off the place cell, still holding the part (issue 21)
    first = rep.violations[0]
    assert first.move == 5 and "no vacuum off (M9) follows" in first.reason
    assert first.line == n + 2 and lines[n + 1].startswith("G1")  # after the settle dwell, the lift
    # and the consequences stay listed: the part hangs into the next pick, already carrying
    assert any("already carrying" in v.reason and v.move == 6 for v in rep.violations)


@pytest.mark.parametrize("machine", ["grbl-gantry-paper", "grbl-gantry"])
def test_vacuum_on_moved_before_its_descent(machine):
    """M8 moved to any earlier line of its move (before the descent, before the travel, right
    after the move's marker, where the tip still rests on the part just placed): the first
    violation listed is the moved line itself (issue 21)."""
    mjob = sample_job(machine, "pyramid", "igloo")
    lines = lines_of(mjob)
    for m in (5, 6):
        s, e = move_range(lines, m)
        on = next(i for i in range(s, e) if lines[i] == "M8")
        for to in range(s + 1, on):
            mutated = [*lines[:to], "M8", *lines[to:on], *lines[on + 1 :]]
            rep = verify(mjob, machine, "\n".join(mutated) + "\n")
            assert not rep.ok
            first = rep.violations[0]
            assert first.line == to + 1 and "vacuum on" in first.reason, (m, to, rep.violations[:3])


def test_negative_feed_is_its_own_error(job):
    lines = lines_of(job)
    n = next(i for i, x in enumerate(lines) if x.startswith("G1 ") and " F" in x)
    lines[n] = re.sub(r"F[\d.]+", "F-600", lines[n])
    rep = run(job, lines)
    first = rep.violations[0]
    assert first.line == n + 1 and "F-600: a feed rate must be positive" in first.reason
    assert not any("before any feed rate" in v.reason for v in rep.violations)


def test_pick_from_empty_cell(job):
    lines = lines_of(job)
    s, e = move_range(lines, 3)
    # move the whole pick sequence one cell in +x to where there is nothing
    xs = [i for i in range(s, e) if lines[i].startswith(("G0 X", "G1 X"))][:6]
    x0 = re.search(r"X([-\d.]+)", lines[xs[1]]).group(1)
    for i in xs:
        lines[i] = lines[i].replace(f"X{x0} ", f"X{float(x0) + 500:g} ")
    rep = run(job, lines)
    assert not rep.ok
    assert rep.violations[0].move == 3 and "vacuum on" in rep.violations[0].reason


def test_leave_envelope(job):
    lines = lines_of(job)
    n = next(i for i, x in enumerate(lines) if x.startswith("G0 X"))
    lines.insert(n + 1, "G0 X900 Y45 Z240")
    rep = run(job, lines)
    assert rep.violations[0].line == n + 2 and "envelope" in rep.violations[0].reason


def test_place_floating_part(job):
    lines = lines_of(job)
    m = next(i for i, q in enumerate(job.plan.sequence.places.tolist()) if q[2] == 0) + 1
    s, e = move_range(lines, m)
    seat = [i for i in range(s, e) if lines[i].startswith(("G0", "G1"))][-4:-1]
    for i in seat:  # raise the seat by 3 parts: the part would be placed on air
        z = float(re.search(r"Z([-\d.]+)", lines[i]).group(1))
        lines[i] = re.sub(r"Z[-\d.]+", f"Z{z + 30:g}", lines[i])
    rep = run(job, lines)
    assert not rep.ok
    v = [x for x in rep.violations if x.move == m]
    assert v and "onto air" in v[0].reason


def test_dwell_units_changed(job):
    lines = lines_of(job)
    n = lines.index("G4 P0.3")
    lines[n] = "G4 P300"  # milliseconds written for a firmware that reads seconds
    rep = run(job, lines)
    assert rep.violations[0].line == n + 1 and "implausible" in rep.violations[0].reason
    lines[n] = "G4 P0.0003"
    rep = run(job, lines)
    assert rep.violations[0].line == n + 2 and "too early" in rep.violations[0].reason


def test_feed_move_without_a_feed_rate(job):
    lines = lines_of(job)
    n = next(i for i, x in enumerate(lines) if x.startswith("G1 "))
    lines[n] = re.sub(r" F[\d.]+", "", lines[n])  # the first G1, before any F: GRBL error:22
    rep = run(job, lines)
    assert rep.violations[0].line == n + 1 and "feed rate" in rep.violations[0].reason
    # Marlin runs G1 at its default feed rate: not a violation there
    mj = sample_job("marlin-xyz", "pyramid", "igloo")
    ml = mj.program.text.splitlines()
    k = next(i for i, x in enumerate(ml) if x.startswith("G1 "))
    ml[: k + 1] = [re.sub(r" F[\d.]+", "", x) for x in ml[: k + 1]]  # no F at all up to the first G1
    assert not any("feed rate" in v.reason for v in verify(mj, "marlin-xyz", "\n".join(ml)).violations)
    # the same text for a firmware that requires F is refused at that line
    gl = [re.sub(r" F[\d.]+", "", x) for x in lines_of(job)[: n + 1]]
    assert any("feed rate" in v.reason for v in run(job, gl + lines_of(job)[n + 1 :]).violations)


@pytest.mark.parametrize(("line", "why"), [
    ("G0 G1 Z240 F600", "both in the motion group"),
    ("G90 G91", "both in the distance group"),
    ("G0 Z240 Z240", "word Z appears twice"),
    ("G0 Z240 F600 F700", "word F appears twice"),
])
def test_lines_the_firmware_refuses(job, line, why):
    """GRBL error:21/25; LinuxCNC's rs274 refuses the same lines ("Two g codes used from same
    modal group", "Multiple x words on one line")."""
    lines = lines_of(job)
    n = lines.index("G0 Z240")
    lines.insert(n + 1, line)
    rep = run(job, lines)
    assert rep.violations and rep.violations[0].line == n + 2 and why in rep.violations[0].reason


def test_marlin_runs_one_command_per_line():
    mj = sample_job("marlin-xyz", "pyramid", "igloo")
    ml = mj.program.text.splitlines()
    n = ml.index("G90")
    ml[n] = "G90 G0 Z240 F12000"  # Marlin would run G90 with "G0 Z240 F12000" as its parameters
    rep = verify(mj, "marlin-xyz", "\n".join(ml))
    assert rep.violations[0].line == n + 1 and "runs only the first" in rep.violations[0].reason


def test_homing_only_before_the_job():
    kj = sample_job("klipper-gantry", "pyramid", "igloo")  # the profile homes at the start
    kl = kj.program.text.splitlines()
    assert kl.index("G28 Z") < kl.index("G28 X Y") < next(i for i, x in enumerate(kl) if "move 1/" in x)
    assert verify(kj, "klipper-gantry", kj.program.text).ok
    m2 = next(i for i, x in enumerate(kl) if "move 2/" in x)
    kl.insert(m2 + 1, "G28 X Y")  # homing in the middle of the job
    rep = verify(kj, "klipper-gantry", "\n".join(kl))
    assert rep.violations[0].line == m2 + 2 and "homing during the job" in rep.violations[0].reason


def test_sensor_wait_only_while_holding_a_part():
    sj = sample_job("linuxcnc-gantry-sensor", "pyramid", "igloo")
    sl = sj.program.text.splitlines()
    n = sl.index("M66 P0 L3 Q2")
    off = next(i for i in range(n, len(sl)) if sl[i] == "M65 P0")
    sl.insert(off + 1, sl.pop(n))  # the wait moved after the vacuum off
    rep = verify(sj, "linuxcnc-gantry-sensor", "\n".join(sl))
    assert rep.violations and "while no part is held" in rep.violations[0].reason
    assert rep.violations[0].line == sl.index("M66 P0 L3 Q2") + 1


def test_unsupported_codes(job):
    lines = lines_of(job)
    lines.insert(12, "M7")
    lines.insert(13, "G28")
    rep = run(job, lines)
    assert "M7 is not accepted" in rep.violations[0].reason and rep.violations[0].line == 13
    assert "cannot be simulated" in rep.violations[1].reason


def test_marlin_needs_m400():
    mj = sample_job("marlin-xyz", "pyramid", "igloo")
    lines = mj.program.text.splitlines()
    n = next(i for i, x in enumerate(lines) if x.startswith("M106") and i > 10)
    del lines[n - 1]
    rep = verify(mj, "marlin-xyz", "\n".join(lines))
    assert rep.violations[0].line == n and "M400" in rep.violations[0].reason


def test_line_numbers_and_checksums_tolerated(job):
    lines = lines_of(job)
    numbered = []
    for i, x in enumerate(lines):
        if x.startswith("("):
            numbered.append(x)
            continue
        body = f"N{i} {x}"
        cs = 0
        for ch in body:
            cs ^= ord(ch)
        numbered.append(f"{body}*{cs}")
    assert run(job, numbered).ok


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80))
def test_parser_never_crashes(text):
    try:
        parse_line(text, 7)
    except VerifyError as exc:
        assert str(exc).startswith("line 7:")


@settings(max_examples=30, deadline=None)
@given(st.lists(st.text(alphabet="GMXYZFPN0123456789.- ;()SET_PIN=", max_size=30), max_size=20))
def test_verifier_never_crashes_on_junk(junk_lines):
    job = sample_job("klipper-gantry", "pyramid", "igloo")
    rep = verify(job, "klipper-gantry", "\n".join(junk_lines))
    assert not rep.ok  # junk never reaches the destination


def test_modal_motion_words_without_g_code(job):
    """"X.. Y.. Z.." alone continues the last G0/G1: dropping G0 from a safe line stays safe."""
    lines = lines_of(job)
    n = next(i for i, x in enumerate(lines) if x.startswith("G0 X") and i > 15)
    lines[n] = lines[n][3:]
    assert run(job, lines).ok
    lines[n] = "G2 " + lines[n]  # an arc cannot be proven safe
    rep = run(job, lines)
    assert rep.violations[0].line == n + 1 and "cannot be simulated" in rep.violations[0].reason


def test_relative_and_inch_modes_are_followed(job):
    lines = lines_of(job)
    n = next(i for i, x in enumerate(lines) if x.startswith("G0 X") and x.endswith("Z240") and i > 15)
    z_next = float(re.search(r"Z([-\d.]+)", lines[n + 1]).group(1))
    assert lines[n + 1].startswith("G0 X")
    # replace the descent by the same move in relative millimetres, then in inches
    rel = [*lines[: n + 1], "G91", f"G0 Z{z_next - 240:g}", "G90", *lines[n + 2 :]]
    assert run(job, rel).ok
    inch = [*lines[: n + 1], "G20", f"G0 Z{z_next / 25.4:.6f}", "G21", *lines[n + 2 :]]
    assert run(job, inch).ok
    wrong = [*lines[: n + 1], "G91", f"G0 Z{z_next:g}", "G90", *lines[n + 2 :]]  # forgot it is relative
    assert not run(job, wrong).ok
