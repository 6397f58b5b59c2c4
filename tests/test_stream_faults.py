"""Issue 20's streamer faults through the CLI against the fakes over a real pty: never unhomed,
line noise, the second Ctrl-C, resets while empty and during pnpcam's own set-down, Marlin's
stale Resend while draining, a bare ok to ``$C``.  Each asserts what the operator reads and what
the machine executed (the fake's ``executed``)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from fake_controllers import FakeController, Faults
from jobs import tiny_job
from test_stream_recovery import GRBL, carry_line, check_run, guarded, run_stream, small_rx_profile

from pnpcam.cli import main
from pnpcam.machine.profile import load_profile
from pnpcam.plan.planner import plan_to_dict
from pnpcam.stream.facts import facts
from pnpcam.stream.journal import journal_path, read_journal


def _motion_before_home(fake: FakeController) -> list[str]:
    """Motion the machine ran after its last power-up and before a homing cycle."""
    ev = list(fake.executed)
    ups = [i for i, e in enumerate(ev) if e.kind == "reset" and e.line == "power-up"]
    if not ups:
        return []
    bad = []
    for e in ev[ups[-1] + 1:]:
        if e.kind == "home":
            break
        if e.kind == "motion":
            bad.append(e.line)
    return bad


def test_a_new_job_on_a_board_in_its_homing_lock_is_not_unlocked(job_files):
    """GRBL powered up with $22=1 ([MSG:'$H'|'$X' to unlock]): without --home (no terminal)
    refused, nothing sent but the handshake, never $X; with --home it homes with $H first."""
    prog, job = job_files
    fake = FakeController("grbl", None, time_scale=0.0005, locked=True)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: refused" in r.output and "--home" in r.output, r.output
        assert "$X" not in fake.received and not [e for e in fake.executed if e.kind == "motion"]
        assert "position is kept" not in r.output
        r = run_stream(prog, fake, "--home")
        assert r.exit_code == 0, r.output
        assert "$X" not in fake.received and fake.received.count("$H") == 1
        kinds = [e.kind for e in fake.executed]
        assert kinds.index("home") < kinds.index("motion")
        check_run(list(fake.executed), job, 0, 2)
    finally:
        fake.close()


def test_a_power_cycle_mid_job_then_from_move_homes_before_any_motion(job_files):
    """A power cycle into the lock mid-job: stopped, position lost; the operator's --from-move
    with --home: $H before the first motion, no $X ever, every part placed once."""
    prog, job = job_files
    k = carry_line(job)
    fake = FakeController("grbl", Faults(power_cycle_at=k), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: reset" in r.output, r.output
        assert "position may be lost" in r.output
        j = read_journal(journal_path(prog))
        assert j.position_lost
        fake.faults.power_cycle_at = None
        placed = j.moves_done
        n0 = len(fake.executed)
        r = run_stream(prog, fake, "--from-move", str(placed + 1))  # no --home: refused, nothing moves
        assert r.exit_code == 9 and "--home" in r.output and len(fake.executed) == n0, r.output
        r = run_stream(prog, fake, "--from-move", str(placed + 1), "--home")
        assert r.exit_code == 0, r.output
        assert "$X" not in fake.received and not _motion_before_home(fake)
    finally:
        fake.close()


def test_a_reset_while_the_gripper_is_empty_says_no_part_fell(job_files):
    """Reset as the move's vacuum-on starts (before the vacuum switched on): no part involved."""
    prog, job = job_files
    prof = load_profile("grbl-gantry")
    g = guarded(job.program.text, prof, job.plan)
    f = facts(g.out, prof, unguarded=g.unguarded)
    k = f.kind.index("vac_on") + 1
    fake = FakeController("grbl", Faults(reset_at=k), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: reset" in r.output, r.output
        assert not [e for e in fake.executed if e.kind == "vacuum_on"]  # it never ran
        assert "may have fallen" not in r.output and "no part in the gripper" in r.output
        assert read_journal(journal_path(prog)).held_part is None
    finally:
        fake.close()


def test_a_reset_during_pnpcams_own_set_down_loses_the_position(job_files):
    """An error while carrying, then a brown-out during the set-down: the journal records the
    position lost, the part may have fallen."""
    prog, job = job_files
    prof, mdir = small_rx_profile(prog.parent)
    k = carry_line(job, prof, alone=True)
    fake = FakeController("grbl", Faults(error_at=k, reset_when=lambda n, line: n > k + 1), time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake, "--machine", "grbl-small", "--machines-dir", str(mdir))
        assert r.exit_code == 9 and "stopped: error" in r.output, r.output
        assert "the machine position may be lost" in r.output and "may have fallen" in r.output
        assert any(e.kind == "reset" for e in fake.executed)
        j = read_journal(journal_path(prog))
        assert j.position_lost and j.held_part is not None
    finally:
        fake.close()


def _noise_run(prog: Path, mask: int, at: int):
    fake = FakeController("grbl", Faults(noise_at=at), time_scale=0.0005, settings={10: mask})
    fake.start()
    t0 = time.monotonic()
    r = run_stream(prog, fake)
    return fake, r, time.monotonic() - t0


def test_line_noise_stops_in_time_with_or_without_the_buffer_field(job_files):
    """Garbled answers and garbage between readable status reports ($10=1 has no Bf:): the run
    stops within the timeout plus 2 s, says "line noise" or "garbled", and leaves nothing in the
    controller: a cycle start afterwards runs nothing."""
    prog, _ = job_files
    for mask in (1, 3):
        fake, r, took = _noise_run(prog, mask, 12)
        try:
            assert r.exit_code == 9, r.output
            assert took < 3 + 2 + 3, took  # --timeout 3 (+ the set-up)
            assert "stopped: garbled" in r.output or "stopped: line noise" in r.output, r.output
            assert "no answer to an empty line" not in r.output and "Traceback" not in r.output
            fake.faults.noise_at = None
            n = len(fake.executed)
            fake.cycle_start()
            time.sleep(0.3)
            assert not [e for e in fake.executed[n:] if e.kind in ("motion", "vacuum_on", "vacuum_off")]
        finally:
            fake.close()


def test_line_noise_from_the_start_is_line_noise_not_silence(job_files):
    prog, _ = job_files
    fake, r, _ = _noise_run(prog, 1, 0)
    try:
        assert r.exit_code == 9 and "stopped: line noise" in r.output, r.output
        assert "no answer to an empty line" not in r.output
        assert not [e for e in fake.executed if e.kind == "motion"]
    finally:
        fake.close()


@pytest.mark.parametrize(("scale", "later"), [(0.002, 2), (0.3, 1)])  # the hold after / during the carry
def test_a_second_ctrl_c_holds_then_empties_the_controller(job_files, scale, later):
    """Two Ctrl-C presses while carrying: feed hold, and once at rest a soft reset empties GRBL
    (position kept); the cycle-start button then runs nothing; the report's part matches the
    vacuum the machine really had."""
    prog, job = job_files
    k = carry_line(job)

    def twice(n: int, line: str) -> None:
        if n in (k, k + later):  # the second press while the stop drains (two at once are one signal)
            os.kill(os.getpid(), signal.SIGINT)

    fake = FakeController("grbl", Faults(on_execute=twice), time_scale=scale)
    fake.start()
    try:
        r = run_stream(prog, fake)
        assert r.exit_code == 9 and "stopped: interrupt" in r.output, r.output
        assert "Traceback" not in r.output
        assert not fake.planner and not fake.position_lost
        assert not read_journal(journal_path(prog)).position_lost
        ev = list(fake.executed)
        resets = [i for i, e in enumerate(ev) if e.kind == "reset"]
        # emptied by a soft reset unless nothing was left in it (a reset would let a part go)
        assert bool(resets) == ("emptied by a soft reset" in r.output), r.output
        assert bool(resets) or "nothing left in the controller" in r.output, r.output
        upto = resets[-1] if resets else len(ev)
        vac = [e.kind for e in ev[:upto] if e.kind in ("vacuum_on", "vacuum_off") and e.cause != "reset"]
        was_on = bool(vac) and vac[-1] == "vacuum_on"
        part = "may have fallen" if resets else "is in the gripper"
        assert (part in r.output) == was_on, r.output
        assert ("no part in the gripper" in r.output) == (not was_on)
        n = len(fake.executed)
        fake.cycle_start()
        time.sleep(0.3)
        assert not [e for e in fake.executed[n:] if e.kind in ("motion", "vacuum_on", "vacuum_off")]
    finally:
        fake.close()


def test_marlin_stale_resend_while_draining_is_not_silence(tmp_path: Path):
    """Ctrl-C while carrying on Marlin; the drain's M400 meets a stale Error/Resend/ok group for
    an acknowledged line: the drain finishes and the held part is set down."""
    job = tiny_job("marlin-xyz")
    prog = tmp_path / "m.gcode"
    prog.write_text(job.program.text)
    (tmp_path / "m.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    prof = load_profile("marlin-xyz")
    k = carry_line(job, prof)

    def interrupt(n: int, line: str) -> None:
        if n == k:
            fake.faults.stale_resend_at = "M400"  # the next M400 to arrive: the stop's drain
            os.kill(os.getpid(), signal.SIGINT)

    fake = FakeController("marlin", Faults(on_execute=interrupt), time_scale=0.0005)
    fake.start()
    try:
        r = CliRunner().invoke(main, ["stream", str(prog), "--port", fake.path, "--startup-wait", "0",
                                      "--timeout", "3", "-q", "--no-preflight"])  # k counts program lines
        assert r.exit_code == 9 and "stopped: interrupt" in r.output, r.output
        assert fake.faults.stale_resend_at is None  # the group was sent
        assert "stopped answering" not in r.output and "resend-refused" not in r.output
        assert "set down at its" in r.output, r.output
        assert not fake.vacuum
        assert read_journal(journal_path(prog)).held_part is None
    finally:
        fake.close()


def test_a_bare_ok_to_check_mode_is_check_mode(job_files):
    """A GRBL that answers $C with a bare ok: the pre-flight's check-mode pass runs all the same
    (the status report shows Check), then the job."""
    prog, job = job_files
    fake = FakeController("grbl", Faults(check_bare_ok=True), time_scale=0.0005)
    fake.start()
    try:
        r = CliRunner().invoke(main, ["stream", str(prog), "--port", fake.path, "--startup-wait", "0",
                                      "--timeout", "3", "-q"])
        assert r.exit_code == 0, r.output
        assert "refused $C" not in r.output and fake.checked  # the pass ran
        check_run(list(fake.executed), job, 0, 2)
    finally:
        fake.close()


def test_a_resume_after_a_pre_flight_refusal_runs_the_check_mode_pass(job_files):
    prog, job = job_files
    fake = FakeController("grbl", None, time_scale=0.0005, g54_mm=(-800.0, -800.0, -200.0))
    fake.start()
    try:
        args = ["stream", str(prog), "--port", fake.path, "--startup-wait", "0", "--timeout", "3", "-q"]
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 9 and "stopped: refused" in r.output, r.output
        fake.g54 = (-800.0, -800.0, -300.0)  # the operator fixes the work offset
        r = CliRunner().invoke(main, [*args, "--resume"])
        assert r.exit_code == 0, r.output
        assert fake.checked  # nothing had run: the check-mode pass was not skipped
        check_run(list(fake.executed), job, 0, 2)
    finally:
        fake.close()


def test_a_soft_limit_alarm_keeps_the_position_as_data(job_files):
    """ALARM:2 (soft limit, position kept: the dialect's link.position_kept) is recorded as a
    kept position — decided from the alarm's code, not from pnpcam's message text."""
    prog, _ = job_files
    fake = FakeController("grbl", None, time_scale=0.0005, g54_mm=(-800.0, -800.0, -200.0))
    fake.start()
    try:
        r = run_stream(prog, fake)  # --no-preflight: GRBL itself raises ALARM:2
        assert r.exit_code == 9 and "stopped: alarm" in r.output and "ALARM:2" in r.output, r.output
        assert "the machine position may be lost" not in r.output
        assert not read_journal(journal_path(prog)).position_lost
    finally:
        fake.close()


def _files(tmp_path: Path, machine: str):
    job = tiny_job(machine)
    prog = tmp_path / "job.gcode"
    prog.write_text(job.program.text)
    (tmp_path / "job.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    return prog, job


def test_klipper_write_ahead_counts_every_move_before_it_done(tmp_path: Path):
    """Klipper answers SET_PIN when it queues it (klippy/gcode.py acks a command when its handler
    returns): before a move's first vacuum line the streamer proves the earlier ones ran (M400),
    so each write-ahead record names that move's part with every move before it done — the
    machine has placed them, and a resume after pnpcam dies neither repeats nor skips one."""
    from test_stream import KLIPPER, stream_to

    job = tiny_job("klipper-gantry")
    fake = FakeController("klipper", None, time_scale=0.0005)
    fake.start()
    seen: list[tuple[object, int]] = []

    class Sink(list):
        def append(self, j) -> None:  # the journal as written, and what the machine had placed by then
            seen.append((j, fake.parts_placed))

    try:
        stream_to(fake, KLIPPER, job.program.text, journals=Sink())
    finally:
        fake.close()
    ahead = [(j, placed) for j, placed in seen if j.held_part is not None and j.state == "streaming"]
    assert sorted({j.held_part.move for j, _ in ahead}) == list(range(1, job.plan.n_moves + 1))
    for j, placed in ahead:
        assert j.moves_done == j.held_part.move - 1 == placed, (j, placed)


MACHINE = {"grbl": GRBL, "marlin": "marlin-xyz", "klipper": "klipper-gantry"}
STRAYS = [("grbl", "[MSG:stray]"), ("grbl", "<Run|MPos:1.000,2.000,3.000|FS:100,0>"), ("marlin", "echo:stray"),
          ("klipper", "// stray")]


@pytest.mark.parametrize("every", [None, 0.05], ids=["once", "every-50ms"])
@pytest.mark.parametrize(("fw", "stray"), STRAYS, ids=["grbl-msg", "grbl-status", "marlin", "klipper"])
def test_the_stop_after_a_silence_has_one_deadline(tmp_path: Path, fw: str, stray: str, every: float | None):
    """The controller goes silent mid-carry but lets a stray line out during the stop's probe
    (once, or one every 50 ms from the start of the silence; on GRBL a message or a standing
    status report): no such line extends a wait, so the stop comes within the timeout plus 2 s
    of the silence, and reports the link gone — or, where the status reports passed for life,
    the GRBL hold and its emptying (before: the stray line passed for an answer and the drain
    waited another timeout; a line every 50 ms kept the send loop waiting for ever)."""
    prog, job = _files(tmp_path, MACHINE[fw])
    timeout_s = 3.0
    k = carry_line(job, load_profile(MACHINE[fw]))
    after = timeout_s + 0.1 if every is None else 0.0
    fake = FakeController(fw, Faults(silent_after=k, stray=stray, stray_after_s=after, stray_every_s=every),
                          time_scale=0.0005)
    fake.start()
    try:
        r = run_stream(prog, fake)
        t_end = time.monotonic()
        assert fake._silent_t is not None
        took = t_end - fake._silent_t
        assert r.exit_code == 9 and "stopped: timeout" in r.output, r.output
        assert took < timeout_s + 2.0, (took, r.output)
        assert "Traceback" not in r.output and stray in fake.sent
        if stray.startswith("<"):
            assert "the link is gone" in r.output or "emptied by a soft reset" in r.output, r.output
        else:
            assert "the link is gone" in r.output, r.output
    finally:
        fake.close()
