"""The vacuum switch while streaming (issue 23), through the CLI against the fake controllers
with a grip model (:class:`fake_controllers.Grip`): a pick that fails k times and then holds, an
empty cell (every retry fails), a part that drops at a chosen line of its carry, a switch that
never reports.  Each is streamed to the end by following the printed next command (putting the
part back in its stock cell where the report asks), and the executed motion of every run is
replayed through the dry-run verifier: no collision; in the end every part placed exactly once,
and never a vacuum-off with no part away from where the vacuum went on (no part placed on air).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner
from fake_controllers import FakeController, Grip
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jobs import tiny_job
from replay import collision_free

from pnpcam.cli import main
from pnpcam.machine.profile import load_profile
from pnpcam.plan.planner import plan_to_dict
from pnpcam.stream.facts import facts
from pnpcam.stream.journal import journal_path, read_journal
from pnpcam.stream.prepare import prepare

SENSING = {"grbl": "grbl-gantry-sensor", "marlin": "marlin-xyz-sensor", "klipper": "klipper-gantry-sensor"}


def files(tmp_path: Path, machine: str):
    job = tiny_job(machine)
    prog = tmp_path / f"{machine}.gcode"
    prog.write_text(job.program.text)
    (tmp_path / f"{machine}.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    return prog, job


def stream(prog: Path, fake: FakeController, machine: str, *extra: str):
    args = ["stream", str(prog), "--port", fake.path, "--machine", machine, "--startup-wait", "0",
            "--timeout", "3", "--no-preflight", "-q", *extra]
    return CliRunner().invoke(main, args)


def _near(a, b) -> bool:
    return max(abs(x - y) for x, y in zip(a, b, strict=True)) < 0.5


def _seats(job, machine: str) -> list:
    """The tip positions (work mm) of the program's place vacuum-offs."""
    prof = load_profile(machine)
    out = prepare(job.program.text)
    fx = facts(out, prof)
    return [fx.pos_mm[i] for i, k in enumerate(fx.kind) if k == "vac_off" and i > 0 and fx.held[i - 1]]


def placed(fake: FakeController, job, machine: str) -> int:
    """Parts set down: released at a place, or dropped at the end of the descent onto its seat."""
    seats = _seats(job, machine)
    return fake.parts_placed + sum(1 for d in fake.drops if any(_near(d, p) for p in seats))


def air_places(fake: FakeController, job, machine: str) -> int:
    """Vacuum-offs with no part in the gripper at a place of the plan: a part placed on air (a
    part that dropped at the end of its descent, on its seat, lies where it belongs)."""
    seats = _seats(job, machine)
    near = _near
    return sum(1 for here, held in fake.releases if not held and any(near(here, p) for p in seats)
               and not any(near(here, d) for d in fake.drops))


def next_command(output: str) -> list[str]:
    """The extra options of the report's next command (``--resume``, ``--held-part …``)."""
    m = re.search(r"next:.*?`pnpcam stream ([^`]*)`", output, re.S)
    assert m, output
    words = m.group(1).split()
    return [w for w in words if w.startswith("--resume") or w.startswith("--held-part")] + (
        [words[words.index("--held-part") + 1]] if "--held-part" in words else [])


#: the verifier refuses to resume the tiny job from move 2 on marlin-xyz and klipper-gantry (the
#: lift off move 1's place within motion.side_margin_mm of its column): not this feature's
RESUME_REFUSED = "the resumed program from move"


def run_to_end(prog: Path, job, fake: FakeController, machine: str, refill=None, max_runs: int = 8,
               refused_ok: bool = False, journals: list | None = None):
    """Stream, follow each printed next command until the job is done; return the outputs.
    ``refill(fake)`` is what the operator does between runs (put a part back, fix the cell)."""
    outputs = []
    r = stream(prog, fake, machine)
    outputs.append(r.output)
    moves = 0
    start = 0
    for _ in range(max_runs):
        j = read_journal(journal_path(prog))
        if journals is not None:
            journals.append(j)
        events = list(fake.executed)[start:]
        collision_free(events, job, machine, moves, j.moves_done, exact=False)
        start = len(fake.executed)
        if r.exit_code == 0:
            assert j.state == "done"
            return outputs
        if refused_ok and r.exit_code == 8 and RESUME_REFUSED in r.output:
            return outputs
        assert r.exit_code == 9, r.output
        if refill is not None:
            refill(fake)
        moves = j.moves_done
        r = stream(prog, fake, machine, *next_command(r.output))
        outputs.append(r.output)
    raise AssertionError(f"not done after {max_runs} runs: {outputs}")


@pytest.mark.parametrize("kind", ["grbl", "marlin", "klipper"])
def test_a_pick_that_fails_twice_is_retried_and_the_job_ends(tmp_path: Path, kind: str):
    machine = SENSING[kind]
    prog, job = files(tmp_path, machine)
    fake = FakeController(kind, grip=Grip(fails=lambda n: n <= 2), time_scale=0.0002)
    fake.start()
    try:
        r = stream(prog, fake, machine)
        assert r.exit_code == 0, r.output
        assert "2 pick retries" in r.output
        assert air_places(fake, job, machine) == 0 and fake.parts_placed == job.plan.n_moves
        assert fake.vacuum_ons == job.plan.n_moves + 2
        collision_free(list(fake.executed), job, machine, 0, job.plan.n_moves, exact=True)
    finally:
        fake.close()


@pytest.mark.parametrize("kind", ["grbl", "marlin", "klipper"])
def test_an_empty_cell_stops_after_the_retries_and_resume_retries_that_pick(tmp_path: Path, kind: str):
    machine = SENSING[kind]
    prog, job = files(tmp_path, machine)
    fake = FakeController(kind, grip=Grip(fails=lambda n: True), time_scale=0.0002)
    fake.start()
    pick = [int(v) for v in job.plan.sequence.picks[0]]

    def refill(f: FakeController) -> None:  # the operator puts a part into the empty cell
        f.grip.fails = lambda n: False

    try:
        journals: list = []
        outputs = run_to_end(prog, job, fake, machine, refill, journals=journals)
        assert len(outputs) == 2
        first = journals[0]  # the journal records the stop: no part held, vacuum off, move 1 to do
        assert first.state == "stopped" and first.ended is not None and first.ended.reason == "pick-failed"
        assert f"pick of move 1 at {pick} failed 3 times" in first.ended.detail
        assert first.moves_done == 0 and first.held_part is None and first.vacuum == "off"
        assert "stopped: pick-failed" in outputs[0], outputs[0]
        assert f"pick of move 1 at {pick} failed 3 times: the cell may be empty or the part stuck" in outputs[0]
        assert "once the cell holds a part" in outputs[0] and "--resume" in outputs[0].split("next:")[1]
        assert journals[-1].state == "done" and journals[-1].moves_done == job.plan.n_moves
        assert air_places(fake, job, machine) == 0 and fake.parts_placed == job.plan.n_moves
        assert fake.vacuum_ons == 3 + job.plan.n_moves  # three tries, then each pick once
        assert "0 pick retries" in outputs[1]
    finally:
        fake.close()


@pytest.mark.parametrize("kind", ["grbl", "marlin", "klipper"])
def test_a_part_lost_in_the_carry_stops_at_once_and_is_never_placed(tmp_path: Path, kind: str):
    machine = SENSING[kind]
    prog, job = files(tmp_path, machine)
    seen = []

    def drop(n: int, line: str) -> bool:  # the second motion of the first carry
        seen.append(n)
        return len(seen) == 2

    extra: tuple[str, ...] = ()
    if kind == "grbl":  # polled: a carry long enough in real time for a few status reports
        mdir = tmp_path / "machines"
        mdir.mkdir()
        (mdir / "grbl-poll.toml").write_text(f'extends = "{machine}"\n[machine]\nname = "grbl-poll"\n'
                                             '[vacuum.sense]\npoll_s = 0.05\n')
        extra = ("--machines-dir", str(mdir))
    fake = FakeController(kind, grip=Grip(drop_when=drop), time_scale=0.0002 if kind != "grbl" else 0.2)
    fake.start()
    try:
        r = stream(prog, fake, machine, *extra)
        assert r.exit_code == 9, r.output
        assert "stopped: part-lost" in r.output and "may lie on the structure below" in r.output, r.output
        assert fake.drops and air_places(fake, job, machine) == 0 and fake.parts_placed == 0
        assert not fake.vacuum
        j = read_journal(journal_path(prog))
        assert j.moves_done == 0 and j.held_part is not None and j.held_part.move == 1
        collision_free(list(fake.executed), job, machine, 0, 0, exact=False)
        # the operator puts the part back into its stock cell and says so (the next command)
        n0 = len(fake.executed)
        fake.time_scale = 0.0002
        r = stream(prog, fake, machine, *extra, *next_command(r.output))
        assert r.exit_code == 0, r.output
        collision_free(list(fake.executed)[n0:], job, machine, 0, job.plan.n_moves, exact=True)
        assert air_places(fake, job, machine) == 0 and fake.parts_placed == job.plan.n_moves
    finally:
        fake.close()


@pytest.mark.parametrize("kind", ["grbl", "marlin", "klipper"])
def test_a_switch_that_never_reports_stops_with_nothing_placed_on_air(tmp_path: Path, kind: str):
    machine = SENSING[kind]
    prog, job = files(tmp_path, machine)
    fake = FakeController(kind, grip=Grip(silent=True), time_scale=0.0002)
    fake.start()
    try:
        r = stream(prog, fake, machine)
        assert r.exit_code == 9, r.output
        # GRBL: a probe input never active is a pick that never holds; Marlin, Klipper: no answer line
        assert ("stopped: pick-failed" if kind == "grbl" else "stopped: no-sensor") in r.output, r.output
        assert air_places(fake, job, machine) == 0 and fake.parts_placed == 0 and not fake.vacuum
        j = read_journal(journal_path(prog))
        assert j.moves_done == 0
        collision_free(list(fake.executed), job, machine, 0, 0, exact=True)
    finally:
        fake.close()


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["grbl", "marlin", "klipper"]),
       fails=st.lists(st.booleans(), min_size=0, max_size=10),
       drop=st.one_of(st.none(), st.integers(1, 8)))
def test_random_failures_over_a_whole_job_end_with_every_part_placed_once(kind: str, fails: list[bool],
                                                                           drop: int | None) -> None:
    """Random failed picks (vacuum-on n fails when ``fails[n-1]``) and, on the firmwares whose
    switch is read before the descent (Marlin, Klipper), a drop at a random motion of a carry;
    the job is followed to its end through the printed next commands.  (GRBL's carry is
    watched by polling at ``poll_s``: a fake carry of a millisecond slips between two reports,
    so its drops are tested in real time above.)"""
    import tempfile

    machine = SENSING[kind]
    carried: list[int] = []

    def drop_when(n: int, line: str) -> bool:
        carried.append(n)
        return kind != "grbl" and drop is not None and len(carried) == drop

    with tempfile.TemporaryDirectory() as d:
        prog, job = files(Path(d), machine)
        fake = FakeController(kind, grip=Grip(fails=lambda n: n <= len(fails) and fails[n - 1], drop_when=drop_when),
                              time_scale=0.0002)
        fake.start()
        try:
            outputs = run_to_end(prog, job, fake, machine, max_runs=12, refused_ok=True)
            assert air_places(fake, job, machine) == 0
            done = read_journal(journal_path(prog)).moves_done
            assert placed(fake, job, machine) == done  # every part placed once (all of them, unless a resume was refused)
            assert done == job.plan.n_moves or RESUME_REFUSED in outputs[-1]
        finally:
            fake.close()


@pytest.mark.parametrize(("kind", "base", "table", "active_when_held"), [
    ("grbl", "grbl-gantry-sensor", 'held_when = "inactive"', False),  # a switch that opens at vacuum
    ("klipper", "klipper-gantry-sensor", 'method = "endstop"\ninput = "z"', True),  # QUERY_ENDSTOPS
    ("marlin", "marlin-xyz-sensor", 'held_when = "inactive"', False),
])
def test_the_other_wirings_and_inputs(tmp_path: Path, kind: str, base: str, table: str, active_when_held: bool):
    mdir = tmp_path / "machines"
    mdir.mkdir()
    (mdir / "other.toml").write_text(f'extends = "{base}"\n[machine]\nname = "other"\n[vacuum.sense]\n{table}\n')
    prog, job = files(tmp_path, base)
    fake = FakeController(kind, grip=Grip(fails=lambda n: n == 2, active_when_held=active_when_held),
                          time_scale=0.0002)
    fake.start()
    try:
        r = stream(prog, fake, "other", "--machines-dir", str(mdir))
        assert r.exit_code == 0, r.output
        assert "1 pick retry" in r.output
        assert air_places(fake, job, base) == 0 and fake.parts_placed == job.plan.n_moves
    finally:
        fake.close()


def test_what_the_answers_say() -> None:
    from pnpcam.stream.sense import held_in_answer, held_in_status, pins, sense_job

    assert pins("<Idle|MPos:0.000,0.000,0.000|FS:0,0|Pn:PZ|WCO:0,0,0>") == "PZ"
    assert pins("<Run|MPos:0.000,0.000,0.000|FS:0,0>") == ""  # no input active: no field (report.c)
    assert pins("ok") is None
    prof = load_profile("marlin-xyz-sensor")
    job = tiny_job("marlin-xyz-sensor")
    out = prepare(job.program.text)
    sj = sense_job(prof, out, facts(out, prof), None)
    assert sj is not None and sj.query == ("M400", "M119")
    assert held_in_answer(sj, ["Reporting endstop status", "x_min: open", "z_probe: TRIGGERED"]) is True
    assert held_in_answer(sj, ["Reporting endstop status", "z_probe: open"]) is False
    assert held_in_answer(sj, ["Reporting endstop status", "z_min: TRIGGERED"]) is None  # not its input
    assert held_in_status(sj, "<Idle|Pn:P>") is None  # Marlin's switch is not read from status reports
    assert len(sj.grip) == len(sj.carry) == job.plan.n_moves
    assert all(out.text[i].startswith(("G0", "G1")) for i in (*sj.grip, *sj.carry))
    assert sense_job(load_profile("marlin-xyz"), out, facts(out, prof), None) is None
    assert sense_job(load_profile("linuxcnc-gantry-retry"), out, facts(out, prof), None) is None  # in the program
