"""The streamer against fake controllers over a real pseudo-terminal, with faults."""

from __future__ import annotations

import dataclasses
import functools
import operator
import time
from pathlib import Path

import pytest
import serial
from click.testing import CliRunner
from fake_controllers import FakeController, Faults
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jobs import guarded, sample_job, tiny_job

from pnpcam.app.files import read_plan
from pnpcam.app.streaming import cells_by_move, lift_line
from pnpcam.cli import main
from pnpcam.errors import StreamError, StreamStopped
from pnpcam.machine.profile import load_profile
from pnpcam.stream.facts import facts
from pnpcam.stream.journal import Journal, program_hash
from pnpcam.stream.prepare import checksum, numbered, prepare, strip_comment
from pnpcam.stream.streamer import StreamConfig, Streamer, StreamJob


def cfg_for(machine: str, **kw) -> StreamConfig:
    prof = load_profile(machine)
    s = prof.serial
    base = dict(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, max_in_flight=s.max_in_flight,
                checksums=s.checksums, timeout_s=3, startup_wait_s=0.2, messages=prof.dialect.messages,
                stream_alone=prof.dialect.stream_alone, link=prof.dialect.link, status_s=0.05)
    base.update(kw)
    return StreamConfig(**base)


GRBL = cfg_for("grbl-gantry", stream_alone=())
MARLIN = cfg_for("marlin-xyz", max_in_flight=3, checksums=True)
KLIPPER = cfg_for("klipper-gantry", max_in_flight=1)


def machine_of(cfg: StreamConfig) -> str:
    """The profile whose dialect speaks ``cfg``'s link."""
    return next(m for m in ("grbl-gantry", "marlin-xyz", "klipper-gantry") if load_profile(m).dialect.link == cfg.link)


@pytest.fixture
def controller(request):
    kind, faults = request.param
    fake = FakeController(kind, faults)
    fake.start()
    yield fake
    fake.close()


def make_job(program: str, machine: str, from_move: int = 1, journals: list | None = None) -> StreamJob:
    prof = load_profile(machine)
    out = prepare(program, from_move, (lift_line(prof),) if from_move > 1 else ())
    sink = journals if journals is not None else []
    j = Journal("job.gcode", program_hash(program), machine, out.n_moves, moves_done=from_move - 1)
    return StreamJob(out, facts(out, prof), cells_by_move(program), j, sink.append, moves_before=from_move - 1)


def stream_to(fake: FakeController, cfg: StreamConfig, program: str, from_move: int = 1,
              machine: str | None = None, journals: list | None = None, barriers: bool = True, **kw):
    port = serial.Serial(fake.path, 115200, timeout=0.05)
    try:
        job = make_job(program, machine or machine_of(cfg), from_move, journals)
        if not barriers:  # controls: what happens without them
            job.facts = dataclasses.replace(job.facts, barrier=(False,) * len(job.facts.barrier))
        return Streamer(port, cfg, **kw).stream(job)
    finally:
        port.close()


def code_lines(program: str) -> list[str]:
    return [c for c in (strip_comment(x) for x in program.splitlines()) if c]


@pytest.fixture(scope="module")
def grbl_program() -> str:
    return sample_job("grbl-gantry", "pyramid", "igloo").program.text


def test_prepare_and_checksums():
    out = prepare("(head)\nG21\n(move 1/2 x)\nG0 X1 ; go\n\n(move 2/2 y)\nG0 X2\nM2\n")
    assert out.text == ("G21", "G0 X1", "G0 X2", "M2") and out.move == (0, 1, 2, 2) and out.n_moves == 2
    assert out.file_line == (2, 4, 7, 8)
    r = prepare("G21\n(move 1/2 x)\nG0 X1\n(move 2/2 y)\nG0 X2\n", 2, ("G0 Z9",))
    assert r.text == ("G21", "G0 Z9", "G0 X2")
    with pytest.raises(StreamError, match="no 'move 5"):
        prepare("G21\n(move 1/1 x)\n", 5)
    assert checksum("N1 G28") == functools.reduce(operator.xor, b"N1 G28")
    assert numbered(3, "G1 X1").startswith("N3 G1 X1*")


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_grbl_char_count_streams_everything_without_overflow(controller, grbl_program):
    """The program as ``pnpcam stream`` sends a proven one (guards, no barriers)."""
    prof = load_profile("grbl-gantry")
    g = guarded(grbl_program, prof, sample_job("grbl-gantry", "pyramid", "igloo").plan)
    job = make_job(grbl_program, "grbl-gantry")
    job.out, job.facts = g.out, facts(g.out, prof, unguarded=g.unguarded)
    port = serial.Serial(controller.path, 115200, timeout=0.05)
    try:
        res = Streamer(port, GRBL).stream(job)
    finally:
        port.close()
    assert controller.received == list(g.out.text)
    assert not controller.overflow and controller.max_buffered_bytes <= 128
    assert controller.max_buffered_bytes > 100  # it really fills the buffer, not line by line
    assert res.time_fill_bytes > 100 and res.mean_fill_bytes > 100
    assert res.moves_done == prepare(grbl_program).n_moves


@pytest.mark.parametrize("controller", [("grbl", Faults(error_at=200))], indirect=True)
def test_grbl_error_stops_with_line_and_move(controller, grbl_program):
    out = prepare(grbl_program)
    with pytest.raises(StreamError) as exc:
        stream_to(controller, GRBL, grbl_program)
    e = exc.value
    assert isinstance(e, StreamStopped) and e.reason == "error"
    assert (e.line, e.move) == (out.file_line[199], out.move[199]) and "error:20" in e.detail
    assert "does not support" in e.detail  # the dialect's documented meaning of error:20
    time.sleep(0.1)
    rt = [c for c in controller.realtime if c != "?"]
    assert rt[0] == "!"  # feed hold first, as a realtime character (no newline), then the drain


@pytest.mark.parametrize("controller", [("grbl", Faults(alarm_after=50))], indirect=True)
def test_grbl_alarm(controller, grbl_program):
    with pytest.raises(StreamError, match=r"ALARM:1 \(a hard limit switch was hit.*re-home"):
        stream_to(controller, GRBL, grbl_program)


@pytest.mark.parametrize("controller", [("grbl", Faults(reset_after=30))], indirect=True)
def test_grbl_reset_mid_job(controller, grbl_program):
    with pytest.raises(StreamError, match="reset"):
        stream_to(controller, GRBL, grbl_program)


@pytest.mark.parametrize("controller", [("grbl", Faults(silent_after=20))], indirect=True)
def test_silent_controller_times_out(controller, grbl_program):
    cfg = dataclasses.replace(GRBL, timeout_s=0.5)
    with pytest.raises(StreamError, match="no answer"):
        stream_to(controller, cfg, grbl_program)


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_resume_from_a_move(controller, grbl_program):
    stream_to(controller, GRBL, grbl_program, from_move=3)
    lines = code_lines(grbl_program)
    pre = prepare(grbl_program)
    n_pre = pre.move.count(0)
    first3 = pre.move.index(3)
    assert controller.received == [*lines[:n_pre], "G0 Z240", *lines[first3:]]


@pytest.mark.parametrize("controller", [("marlin", Faults(corrupt={7, 8, 40}, busy_every=5))], indirect=True)
def test_marlin_resend_and_busy(controller):
    program = tiny_job("marlin-xyz").program.text
    res = stream_to(controller, MARLIN, program)
    assert controller.received == code_lines(program)  # every line exactly once, in order
    assert res.lines_acked == len(code_lines(program))
    assert any(r.startswith("N") and "*" in r for r in controller.raw)


@pytest.mark.parametrize("controller", [("marlin", Faults(boot_s=1.5, busy_every=4))], indirect=True)
def test_marlin_that_resets_on_open_gets_every_line_once(controller):
    program = tiny_job("marlin-xyz").program.text
    res = stream_to(controller, dataclasses.replace(MARLIN, timeout_s=10), program)  # wait 0.2 s < boot
    assert controller.lost >= 1  # the first M110 N0 went to the bootloader
    assert controller.received == code_lines(program)  # every line exactly once, in order
    assert res.lines_acked == len(code_lines(program))


@pytest.mark.parametrize("controller", [("grbl", Faults(boot_s=1.5))], indirect=True)
def test_grbl_that_resets_on_open_gets_every_line_once(controller, grbl_program):
    res = stream_to(controller, dataclasses.replace(GRBL, timeout_s=10), grbl_program)  # wait 0.2 s < boot
    assert controller.lost >= 1  # the first hello went to the bootloader
    assert controller.received == code_lines(grbl_program) and res.lines_acked == len(code_lines(grbl_program))
    assert not controller.overflow


def eeprom_program() -> str:
    """A GRBL program that sets its work offset with G10 L2 (an EEPROM write) in the preamble."""
    import dataclasses

    from pnpcam.job import build_job

    prof = dataclasses.replace(load_profile("grbl-gantry"), work_offset="set", work_offset_mm=(-790.0, -790.0, -300.0))
    text = build_job(tiny_job("grbl-gantry").plan, prof).program.text
    assert "G10 L2 P1" in text
    return text


@pytest.mark.parametrize("controller", [("grbl", Faults(eeprom_s=0.3))], indirect=True)
def test_grbl_eeprom_write_is_streamed_alone(controller):
    program = eeprom_program()
    cfg = dataclasses.replace(GRBL, stream_alone=load_profile("grbl-gantry").dialect.stream_alone)
    stream_to(controller, cfg, program, machine="grbl-gantry")
    assert controller.received == code_lines(program) and controller.lost == 0


@pytest.mark.parametrize("controller", [("grbl", Faults(eeprom_s=0.3))], indirect=True)
def test_grbl_eeprom_write_loses_lines_when_streamed_in_a_burst(controller):
    """The control: without the rule (and without barriers), the lines behind G10 are lost and
    the job stalls."""
    program = eeprom_program()
    cfg = dataclasses.replace(GRBL, stream_alone=(), timeout_s=1.0)
    with pytest.raises(StreamError, match="no answer"):
        stream_to(controller, cfg, program, machine="grbl-gantry", barriers=False)
    assert controller.lost > 0


@pytest.mark.parametrize("controller", [("marlin", Faults(kill_at=10))], indirect=True)
def test_marlin_kill(controller):
    with pytest.raises(StreamError, match="kill"):
        stream_to(controller, MARLIN, tiny_job("marlin-xyz").program.text)


@pytest.mark.parametrize("controller", [("marlin", Faults(unknown={"M106"}))], indirect=True)
def test_marlin_skipping_the_vacuum_code_stops_the_job(controller):
    program = tiny_job("marlin-xyz").program.text
    lines = code_lines(program)
    first_on = next(i for i, c in enumerate(lines) if c.startswith("M106"))
    with pytest.raises(StreamError, match="does not know") as exc:
        stream_to(controller, MARLIN, program)
    assert exc.value.move == 1 and exc.value.moves_done == 0  # type: ignore[attr-defined]
    # stopped at the skipped code: at most the in-flight window beyond it was sent
    assert len(controller.received) <= first_on + MARLIN.max_in_flight


@pytest.mark.parametrize("controller", [("klipper", Faults(error_at=12))], indirect=True)
def test_klipper_error(controller):
    program = tiny_job("klipper-gantry").program.text
    with pytest.raises(StreamError, match="Unknown command") as exc:
        stream_to(controller, KLIPPER, program)
    assert "line " in str(exc.value)
    # nothing sent past the failing line; then M400 proves everything accepted has run (the drain)
    assert controller.received == [*code_lines(program)[:12], "M400", "M114"]  # the drain


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_stream_cli(controller, tmp_path: Path):
    out = tmp_path / "job.gcode"
    assert CliRunner().invoke(main, ["build", "pyramid", "igloo", "-o", str(out), "-q"]).exit_code == 0
    r = CliRunner().invoke(main, ["stream", str(out), "--port", controller.path, "--startup-wait", "0.2",
                                  "--timeout", "3"])
    assert r.exit_code == 0, r.output
    queries = ("$$", "$#", "$G")  # the pre-flight reads the firmware's settings first
    sent = guarded(out.read_text(), "grbl-gantry", read_plan(tmp_path / "job.plan.json", ""))
    got = [x for x in controller.received if x not in queries]
    assert "done:" in r.output and got == list(sent.out.text)  # every line and its guard, once, in order
    assert [x for x, g in zip(got, sent.is_guard, strict=True) if not g] == code_lines(out.read_text())
    assert [x for x in controller.received if x in queries] == list(queries)
    bad = tmp_path / "bad.gcode"
    bad.write_text(out.read_text().replace("M8\n", "", 1))  # a pick without vacuum
    (tmp_path / "bad.plan.json").write_text((tmp_path / "job.plan.json").read_text())
    r = CliRunner().invoke(main, ["stream", str(bad), "--port", controller.path])
    assert r.exit_code == 8 and "not streamed" in r.output
    r = CliRunner().invoke(main, ["stream", str(out), "--port", "/dev/no-such-port", "--startup-wait", "0"])
    assert r.exit_code == 9 and "cannot open" in r.output
    r = CliRunner().invoke(main, ["stream", str(out), "--port", controller.path, "--from-move", "0"])
    assert r.exit_code == 2 and "--from-move" in r.output
    r = CliRunner().invoke(main, ["stream", str(out), "--port", controller.path, "--check", "--startup-wait", "0.2",
                                  "--timeout", "3", "-q"])
    assert r.exit_code == 0 and "accepted all" in r.output, r.output
    assert controller.checked == list(sent.out.text) and not controller.check_mode


def check_to(fake: FakeController, program: str):
    port = serial.Serial(fake.path, 115200, timeout=0.05)
    try:
        return Streamer(port, GRBL).check(prepare(program))
    finally:
        port.close()


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_grbl_check_mode_parses_everything_without_motion(controller, grbl_program):
    res = check_to(controller, grbl_program)
    lines = code_lines(grbl_program)
    assert controller.checked == lines and res.lines_acked == len(lines)
    assert controller.received == []  # nothing reached the motion side
    assert controller.raw == [] and not controller.check_mode and not controller.overflow


@pytest.mark.parametrize("controller", [("grbl", Faults(error_at=40))], indirect=True)
def test_grbl_check_mode_reports_the_rejected_line_and_leaves_the_mode(controller, grbl_program):
    with pytest.raises(StreamError, match="error:20") as exc:
        check_to(controller, grbl_program)
    out = prepare(grbl_program)
    assert f"line {out.file_line[39]} " in str(exc.value)
    assert not controller.check_mode  # the second $C was sent after the in-flight answers
    assert controller.realtime == []  # nothing moves in check mode: no feed hold


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_grbl_check_mode_needs_an_idle_controller(controller, grbl_program):
    controller.alarm = True
    with pytest.raises(StreamError, match=r"home it first"):
        check_to(controller, grbl_program)


def test_check_mode_is_grbl_only():
    with pytest.raises(StreamError, match="pnpcam verify"):
        Streamer(None, MARLIN).check(prepare(tiny_job("marlin-xyz").program.text))  # type: ignore[arg-type]


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(1, 120))
def test_grbl_error_anywhere_names_its_line(grbl_program, k):
    """Wherever the controller rejects a line, the report names that line and its move, and the
    buffer never held more than GRBL's 128 bytes."""
    fake = FakeController("grbl", Faults(error_at=k))
    fake.start()
    try:
        out = prepare(grbl_program)
        with pytest.raises(StreamError) as exc:
            stream_to(fake, GRBL, grbl_program)
        assert f"line {out.file_line[k - 1]} (move {out.move[k - 1]})" in str(exc.value)
        assert not fake.overflow and fake.received[k - 1] == out.text[k - 1]
    finally:
        fake.close()


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_progress_counts_whole_moves(controller, grbl_program):
    seen: list[int] = []
    res = stream_to(controller, GRBL, grbl_program, progress=lambda done, n, acked, lines: seen.append(done))
    n_moves = prepare(grbl_program).n_moves
    assert seen == sorted(seen) and seen[-1] == n_moves == res.moves_done  # moves placed, in order


@pytest.mark.parametrize("controller", [("grbl", None)], indirect=True)
def test_check_mode_skips_system_commands(controller, grbl_program):
    """A program that homes with $H (refused in check mode) is checked without that line."""
    lines = grbl_program.splitlines()
    first = next(i for i, x in enumerate(lines) if "move 1/" in x)
    program = "\n".join([*lines[:first], "$H", *lines[first:]]) + "\n"
    notes: list[str] = []
    port = serial.Serial(controller.path, 115200, timeout=0.05)
    try:
        Streamer(port, GRBL, notes.append).check(prepare(program))
    finally:
        port.close()
    assert controller.checked == [c for c in code_lines(program) if c != "$H"]
    assert any("skips" in n and "$H" in n for n in notes)
