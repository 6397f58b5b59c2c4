"""Stops and resumes through the CLI against the fake controllers with a planner (pty).

Each scenario runs ``pnpcam stream``, injects one fault, follows the printed next command (as an
operator would: ``--held-part returned`` puts the part back at its pick cell) and then replays
what the machine *executed* in each run on the voxel world with the dry-run verifier: no
collision anywhere, and at the end every part of the plan placed exactly once.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from fake_controllers import FakeController, Faults
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from jobs import guarded, tiny_job
from replay import collision_free

from pnpcam.cli import main
from pnpcam.job import build_job
from pnpcam.machine.profile import load_profile
from pnpcam.plan.planner import plan_to_dict
from pnpcam.stream.journal import journal_path, read_journal

GRBL = "grbl-gantry"


def run_stream(prog: Path, fake: FakeController, *extra: str):
    args = ["stream", str(prog), "--port", fake.path, "--startup-wait", "0", "--timeout", "3", "--no-preflight",
            "-q", *extra]
    return CliRunner().invoke(main, args)


def check_run(events, job, moves_from: int, moves_to: int, dropped: bool = False) -> None:
    """The run's executed events are collision-free on the world after ``moves_from`` moves
    and (unless a part was dropped) end in the world after ``moves_to`` moves."""
    collision_free(events, job, GRBL, moves_from, moves_to, exact=not dropped)


def carry_line(job, prof=None, alone: bool = False) -> int:
    """1-based received-line number of the first line sent while a part is carried, in the lines
    the streamer sends (guards included).  With ``alone``, the first one so early in the carry
    that the move's vacuum-off cannot be in flight with it (more than the receive buffer's bytes
    from it): a stop when the controller rejects it leaves the part in the gripper."""
    from pnpcam.stream.facts import facts

    prof = prof or load_profile(GRBL)
    g = guarded(job.program.text, prof, job.plan)
    out = g.out
    f = facts(out, prof, unguarded=g.unguarded)
    for i in range(1, len(out.text)):
        if f.held[i] and f.kind[i] == "motion":
            off = f.kind.index("vac_off", i)
            if not alone or sum(len(x) + 1 for x in out.text[i:off + 1]) > prof.serial.rx_buffer_bytes - 1:
                return i + 1
    raise AssertionError("no such carry line")


def test_error_while_carrying_sets_the_part_down_and_resume_finishes(job_files):
    prog, job = job_files
    prof, mdir = small_rx_profile(prog.parent)
    k = carry_line(job, prof, alone=True)
    fake = FakeController("grbl", Faults(error_at=k), time_scale=0.0005)
    fake.start()

    def run_stream(prog: Path, fake: FakeController, *extra: str):  # the machine with the smaller window
        return globals()["run_stream"](prog, fake, "--machine", "grbl-small", "--machines-dir", str(mdir), *extra)

    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9, r.output
        assert "stopped: error" in r.output and "set down at its place cell" in r.output, r.output
        assert "--resume`" in r.output and "--held-part" not in r.output.split("next:")[1]
        j = read_journal(journal_path(prog))
        assert j.held_part is None and j.moves_done == 1 and j.state == "stopped" and j.vacuum == "off"
        assert not fake.vacuum
        first = list(fake.executed)
        check_run(first, job, 0, 1)
        fake.faults.error_at = None
        n0 = len(fake.executed)
        r = run_stream(prog, fake, "--resume")
        assert r.exit_code == 0, r.output
        check_run(list(fake.executed)[n0:], job, 1, 2)
        assert read_journal(journal_path(prog)).state == "done"
        r = run_stream(prog, fake, "--resume")  # nothing left
        assert r.exit_code == 9 and "nothing to resume" in r.output
    finally:
        fake.close()


def small_rx_profile(tmp_path: Path):
    """grbl-gantry streaming into 48 of the 128 receive-buffer bytes: the tiny job's short
    carries then never have the move's vacuum-off in flight with their first line, as a real
    job's long carries do not (a stop there leaves the part in the gripper)."""
    mdir = tmp_path / "machines"
    mdir.mkdir(exist_ok=True)
    (mdir / "grbl-small.toml").write_text('extends = "grbl-gantry"\n[machine]\nname = "grbl-small"\n'
                                          '[serial]\nrx_buffer_bytes = 48\n')
    return load_profile("grbl-small", (mdir,)), mdir


def sharp_profile(tmp_path: Path):
    """grbl-gantry without corner blends (``motion.corner_blend_mm = 0``): the tiny job's carries
    are then a few lines, a move's vacuum-off in flight with the carry's first line (blended,
    they are not)."""
    mdir = tmp_path / "machines"
    mdir.mkdir(exist_ok=True)
    (mdir / "grbl-sharp.toml").write_text('extends = "grbl-gantry"\n[machine]\nname = "grbl-sharp"\n'
                                          '[motion]\ncorner_blend_mm = 0.0\n')
    return load_profile("grbl-sharp", (mdir,)), mdir


def homing_job(tmp_path: Path):
    """The tiny job on a GRBL gantry that homes at start (``$H`` in the preamble)."""
    from conftest import tiny_pair

    from pnpcam.job import build_job
    from pnpcam.plan.planner import plan
    from pnpcam.plan.scene import SceneOptions, make_scene

    mdir = tmp_path / "machines"
    mdir.mkdir()
    (mdir / "grbl-home.toml").write_text('extends = "grbl-gantry"\n[machine]\nname = "grbl-home"\n'
                                         '[motion]\nhome_at_start = true\n')
    prof = load_profile("grbl-home", (mdir,))
    src, dst = tiny_pair()
    scene = make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    job = build_job(plan(scene, "los"), prof, ("tiny test job",))
    prog = tmp_path / "home.gcode"
    prog.write_text(job.program.text)
    (tmp_path / "home.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    return prog, job, mdir


def test_reset_while_carrying_needs_the_operators_word(tmp_path: Path):
    prog, job, mdir = homing_job(tmp_path)
    k = carry_line(job, load_profile("grbl-home", (mdir,)))
    fake = FakeController("grbl", Faults(reset_at=k), time_scale=0.0005)
    fake.start()

    def run_stream(prog: Path, fake: FakeController, *extra: str):  # with the machines folder
        return globals()["run_stream"](prog, fake, "--machines-dir", str(mdir), *extra)

    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: reset" in r.output, r.output
        assert "may have fallen" in r.output and "--held-part returned" in r.output
        j = read_journal(journal_path(prog))
        assert j.held_part is not None and j.held_part.move == 1 and j.position_lost
        check_run(list(fake.executed), job, 0, 0, dropped=True)
        fake.faults.reset_at = None
        before = len(fake.received)
        r = run_stream(prog, fake, "--resume")  # refused: the part may be anywhere
        assert r.exit_code == 9 and "--held-part returned" in r.output
        assert len(fake.received) == before  # nothing sent
        n0 = len(fake.executed)
        r = run_stream(prog, fake, "--resume", "--held-part", "returned")  # the operator put it back
        assert r.exit_code == 0, r.output
        ran = list(fake.executed)[n0:]
        assert any(e.kind == "home" for e in ran)  # re-homed: the position was lost
        after_home = ran[max(i for i, e in enumerate(ran) if e.kind == "home") + 1:]
        check_run(after_home, job, 0, 2)
    finally:
        fake.close()


def test_ctrl_c_stops_safely(job_files):
    prog, job = job_files
    k = carry_line(job)

    def interrupt(n: int, line: str) -> None:
        if n == k:
            os.kill(os.getpid(), signal.SIGINT)

    fake = FakeController("grbl", Faults(on_execute=interrupt), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: interrupt" in r.output, r.output
        assert "Traceback" not in r.output and "Aborted" not in r.output
        j = read_journal(journal_path(prog))
        assert j.held_part is None and not fake.vacuum  # no part left hanging
        check_run(list(fake.executed), job, 0, j.moves_done)
        fake.faults.on_execute = None
        n0 = len(fake.executed)
        r = run_stream(prog, fake, "--resume")
        assert r.exit_code == 0, r.output
        check_run(list(fake.executed)[n0:], job, j.moves_done, 2)
    finally:
        fake.close()


def test_port_loss_is_a_stop_with_a_journal(job_files):
    prog, _ = job_files
    fake = FakeController("grbl", Faults(port_loss_at=12), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: port-lost" in r.output, r.output
        assert "Traceback" not in r.output
        j = read_journal(journal_path(prog))
        assert j.state == "stopped" and j.ended is not None and j.ended.reason == "port-lost"
    finally:
        fake.close()


@pytest.mark.parametrize("held", [None, "placed"])
def test_resume_bad_input_sends_nothing(job_files, tmp_path: Path, held):
    prog, _ = job_files
    fake = FakeController("grbl", None, time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake, "--resume", *(["--held-part", held] if held else []))
        assert r.exit_code == 9 and "nothing to resume" in r.output
        jp = journal_path(prog)
        jp.write_text("{not json")
        r = run_stream(prog, fake, "--resume")
        assert r.exit_code == 9 and "corrupt stream journal" in r.output
        r = run_stream(prog, fake)  # a plain run cannot tell where the job stands: refused …
        assert r.exit_code == 9 and "--restart`" in r.output, r.output
        r = run_stream(prog, fake, "--restart")  # … a new run (the operator's word) writes a journal …
        assert r.exit_code == 0, r.output
        doc = json.loads(jp.read_text())
        doc["state"], doc["moves_done"] = "stopped", 1
        jp.write_text(json.dumps(doc))
        n0 = len(fake.received)
        if held:
            r = run_stream(prog, fake, "--resume", "--held-part", held)
            assert r.exit_code == 9 and "no part was held" in r.output
        other = prog.with_name("other.gcode")
        other.write_text(prog.read_text() + "(changed)\n")
        (tmp_path / "other.plan.json").write_text((tmp_path / "job.plan.json").read_text())
        other.with_name("other.stream.json").write_text(jp.read_text())
        r = run_stream(other, fake, "--resume")
        assert r.exit_code == 9 and "another program" in r.output
        assert len(fake.received) == n0  # none of these sent anything
    finally:
        fake.close()


def marlin_stream(tmp_path: Path, faults: Faults, timeout_s: float):
    """The tiny job streamed to a fake Marlin with ``faults``: (job, fake, result)."""
    job = tiny_job("marlin-xyz")
    prog = tmp_path / "m.gcode"
    prog.write_text(job.program.text)
    (tmp_path / "m.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    fake = FakeController("marlin", faults, time_scale=0.0005)
    fake.start()
    r = CliRunner().invoke(main, ["stream", str(prog), "--port", fake.path, "--startup-wait", "0",
                                  "--timeout", f"{timeout_s:g}", "-q"])
    return job, fake, r


def test_marlin_resend_of_an_acknowledged_line_is_refused(tmp_path: Path):
    job, fake, r = marlin_stream(tmp_path, Faults(bogus_resend_at=14), 3)
    try:
        assert r.exit_code == 9 and "resend-refused" in r.output, r.output
        code = list(guarded(job.program.text, "marlin-xyz", job.plan).out.text)  # program lines and guards
        rec = [x for x in fake.received if x not in ("M503", "M211")]  # pre-flight queries first
        p = next(i for i, (a, b) in enumerate(zip(rec, code, strict=False)) if a != b)
        assert rec[p:p + 2] == ["M400", "M114"]  # the drain after the stop: everything accepted has run
        assert rec[:p] == code[:p]  # before it, nothing ran twice, nothing out of order
        tail = rec[p + 2:]  # then only pnpcam's set-down lines, if a part was held
        assert all(x.split()[0] in ("G0", "G1", "G4", "M107", "M400") for x in tail)
        assert bool(tail) == ("set down" in r.output)
        assert re.search(r"next: .*--resume", r.output)
    finally:
        fake.close()


def test_preflight_refuses_a_work_offset_outside_the_travel(job_files):
    """GRBL soft limits would raise ALARM:2 on the first G0 Z240 with G54 Z = -200 (the window
    is -310…-240 on grbl-gantry): refused before anything moves, the setting named."""
    prog, _ = job_files
    fake = FakeController("grbl", None, time_scale=0.0005, g54_mm=(-800.0, -800.0, -200.0))
    fake.start()
    try:
        r = CliRunner().invoke(main, ["stream", str(prog), "--port", fake.path, "--startup-wait", "0",
                                      "--timeout", "3", "-q"])
        assert r.exit_code == 9 and "stopped: refused" in r.output and "G54 Z" in r.output, r.output
        assert not [e for e in fake.executed if e.kind == "motion"]  # nothing moved
    finally:
        fake.close()


FAULTS = ("error", "reset", "alarm", "garbage", "sigint", "port-loss", "silence")


def _faults(kind: str, k: int) -> Faults:
    if kind == "sigint":
        def interrupt(n: int, line: str) -> None:
            if n == k:
                os.kill(os.getpid(), signal.SIGINT)
        return Faults(on_execute=interrupt)
    return Faults(**{{"error": "error_at", "reset": "reset_at", "alarm": "alarm_at", "garbage": "garbage_at",
                      "port-loss": "port_loss_at", "silence": "silent_after"}[kind]: k})


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(FAULTS), where=st.floats(0.0, 1.0))
@example(kind="error", where=1.0)  # the program's last line: every part already placed
@example(kind="alarm", where=0.0)  # the first line: GRBL then waits for a soft reset
@example(kind="port-loss", where=0.4)  # the cable yanked mid-job, plugged back (the board resets)
@example(kind="silence", where=0.4)  # the controller stops answering, runs on, then answers again
@example(kind="garbage", where=1.0)  # a garbled answer to the program's last line
def test_any_stop_then_the_printed_command_places_every_part_once(tmp_path_factory, kind, where):
    """Wherever a fault strikes (while carrying included), the run stops with exit 9; following
    the printed next command (the operator puts a fallen part back at its pick cell) finishes
    the job; the executed lines of every run are collision-free, and every part is placed once."""
    tmp = tmp_path_factory.mktemp("prop")
    prog, job, mdir = homing_job(tmp)
    n = len(guarded(job.program.text, load_profile("grbl-home", (mdir,)), job.plan).out.text)
    k = 1 + int(where * (n - 1))
    fake = FakeController("grbl", _faults(kind, k), time_scale=0.0005)
    fake.start()
    try:
        base = ["stream", str(prog), "--port", fake.path, "--startup-wait", "0", "--timeout", "3", "-q",
                "--machines-dir", str(mdir)]
        r = CliRunner().invoke(main, base)
        if r.exit_code == 0:  # the fault hit a line whose answer does not matter (e.g. after the end)
            check_run(list(fake.executed), job, 0, 2)
            return
        assert r.exit_code == 9 and "stopped:" in r.output and "Traceback" not in r.output, r.output
        j = read_journal(journal_path(prog))
        dropped = j.held_part is not None
        start = (j.held_part.move - 1) if dropped else j.moves_done
        first = [e for e in fake.executed]
        check_run(first, job, 0, start, dropped=dropped)
        if kind == "port-loss":
            fake.replug()
            base[3] = fake.path
        elif kind == "silence":
            fake.unmute()
        fake.faults = Faults()
        nxt = r.output.split("next:")[1]
        if j.moves_done == 2:  # the fault hit the program's end: every part is placed already
            assert "nothing" in nxt and j.held_part is None
            return
        extra = ["--resume"] + (["--held-part", "returned"] if "--held-part returned" in nxt else [])
        n0 = len(fake.executed)
        r = CliRunner().invoke(main, [*base, *extra])
        assert r.exit_code == 0, r.output
        ran = list(fake.executed)[n0:]
        homes = [i for i, e in enumerate(ran) if e.kind == "home"]
        check_run(ran[homes[-1] + 1:] if homes else ran, job, start, 2)
        assert read_journal(journal_path(prog)).state == "done"
    finally:
        fake.close()


def test_marlin_line_error_without_resend_is_reported_as_itself(tmp_path: Path):
    """On the program's last line, so no later line in flight draws a ``Resend:`` for it (that
    would be Marlin asking for the line after all, and the job would go on)."""
    job = tiny_job("marlin-xyz")
    last = 2 + len(guarded(job.program.text, "marlin-xyz", job.plan).out.text)  # after M503, M211
    _, fake, r = marlin_stream(tmp_path, Faults(error_no_resend_at=last), 5)
    try:
        assert r.exit_code == 9 and "stopped: error" in r.output, r.output
        assert "did not ask to resend" in r.output and "Line Number" in r.output
        assert "stopped: timeout" not in r.output  # reported as itself, not as silence
    finally:
        fake.close()


@pytest.mark.parametrize("small_rx", [False, True])
def test_rejected_settle_dwell_makes_the_grip_uncertain(job_files, small_rx):
    """The dwell after the pick's vacuum-on is rejected: the head moves on at once, so the part
    may not have come along.  The stop says so and the resume waits for the operator's word.
    With the whole carry in flight the program places the part itself; with a small window
    pnpcam sets the gripper down at the pick cell (right whether or not the part came)."""
    prog, job = job_files
    prof, mdir = small_rx_profile(prog.parent)
    if small_rx:
        extra = ["--machine", "grbl-small", "--machines-dir", str(mdir)]
    else:  # sharp corners: the tiny job's carries are three lines, all in flight with the carry's first
        prof, mdir = sharp_profile(prog.parent)
        job = build_job(job.plan, prof, ("tiny test job",))
        prog.write_text(job.program.text)
        extra = ["--machine", "grbl-sharp", "--machines-dir", str(mdir)]
    g = guarded(job.program.text, prof, job.plan)
    on = g.out.text.index("M8")
    k = next(i for i in range(on, len(g.out.text)) if g.out.text[i].startswith("G4")) + 1
    fake = FakeController("grbl", Faults(error_at=k), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake, *extra)
        assert r.exit_code == 9 and "stopped: error" in r.output and "settle dwell" in r.output, r.output
        j = read_journal(journal_path(prog))
        assert j.held_part is not None and j.held_part.move == 1 and not j.held_part.certain
        assert not fake.vacuum
        check_run(list(fake.executed), job, 0, 0, dropped=True)  # collision-free (the settle is missing)
        where = "returned" if "pick cell" in r.output.split("machine now:")[1].split("\n")[0] else "placed"
        assert where == ("returned" if small_rx else "placed")
        before = len(fake.received)
        r = run_stream(prog, fake, *extra, "--resume")  # refused: the operator must look first
        assert r.exit_code == 9 and "--held-part" in r.output and len(fake.received) == before
        fake.faults.error_at = None
        n0 = len(fake.executed)
        r = run_stream(prog, fake, *extra, "--resume", "--held-part", where)
        assert r.exit_code == 0, r.output
        check_run(list(fake.executed)[n0:], job, 0 if where == "returned" else 1, 2)
    finally:
        fake.close()


def test_a_crash_of_pnpcam_leaves_a_journal_the_resume_finishes_from(job_files):
    """``kill -9`` of pnpcam in the middle of a carry on a board that resets when DTR rises: the
    board runs on with what it had received (the port was closed with HUPCL cleared, so no
    reset); the journal on disk is readable and says which part may be held; after the operator's
    word the resume finishes — every part placed once, no collision, nothing run twice.  The
    first open resets the board into GRBL's homing lock ($22=1): the operator's --home homes it."""
    prog, job = job_files
    fake = FakeController("grbl", None, time_scale=0.01, reset_on_open=True)
    fake.start()
    try:
        cmd = [sys.executable, "-m", "pnpcam", "stream", str(prog), "--port", fake.path, "--startup-wait", "0",
               "--timeout", "3", "--no-preflight", "-q", "--home"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            assert fake.wait(lambda f: any(e.kind == "vacuum_on" for e in f.executed), timeout_s=30)
        finally:
            proc.kill()
            proc.wait()
        assert fake.wait(lambda f: f.state == "Idle" and not f.planner and not f._rx, timeout_s=10)
        j = read_journal(journal_path(prog))
        assert j.state == "streaming" and j.ended is None  # the run never ended: written ahead
        first = list(fake.executed)
        vac = [e.kind for e in first if e.kind in ("vacuum_on", "vacuum_off")]
        placed = sum(a == "vacuum_on" and b == "vacuum_off" for a, b in itertools.pairwise(vac))
        held_now = fake.vacuum
        assert j.held_part is not None and not j.held_part.certain
        # the operator looks: a part in the gripper goes back to its pick cell, a placed one stays
        word = "returned" if held_now else "placed"
        assert j.held_part.move == placed + (1 if held_now else 0)
        check_run(first, job, 0, placed, dropped=held_now)
        r = run_stream(prog, fake, "--resume")  # refused until the operator says what they did
        assert r.exit_code == 9 and "--held-part" in r.output
        n0 = len(fake.executed)
        r = run_stream(prog, fake, "--resume", "--held-part", word)
        assert r.exit_code == 0, r.output
        assert fake.hupcl_at_close[0] is False  # the killed pnpcam's port closed with DTR kept
        assert [e.cause for e in fake.executed if e.kind == "reset"] == ["dtr"]  # only the first open reset it
        check_run(list(fake.executed)[n0:], job, placed, 2)
        assert read_journal(journal_path(prog)).state == "done"
    finally:
        fake.close()


def test_a_homing_grbl_program_runs_from_the_power_up_alarm_by_itself(tmp_path: Path):
    """GRBL with homing enabled powers up in alarm and answers every G-code line with error:9
    until $H: the program homes first (dialect program.home_first), so even a plain sender that
    knows nothing of pnpcam runs it from power-up."""
    import serial

    from pnpcam.program_text import strip_comment

    _, job, _ = homing_job(tmp_path)
    code = [c for c in (strip_comment(x) for x in job.program.text.splitlines()) if c]
    assert code[0] == "$H"
    fake = FakeController("grbl", None, time_scale=0.0005, locked=True)
    fake.start()
    try:
        assert fake.alarm
        port = serial.Serial(fake.path, 115200, timeout=5)
        try:
            for line in code:  # one line at a time, each answered before the next
                port.write((line + "\n").encode())
                while True:
                    ans = port.readline().decode().strip()
                    if ans == "ok" or ans.startswith(("error", "ALARM")):
                        break
                assert ans == "ok", (line, ans)
        finally:
            port.close()
        check_run(list(fake.executed), job, 0, 2)
    finally:
        fake.close()
