"""The operator's side of ``pnpcam stream`` (issue 20).

The property: wherever a fault of any kind strikes, on GRBL, Marlin and Klipper fakes, following
the printed next command verbatim (tests/operator_scenarios.py) ends the job with every part
placed exactly once, no collision, no motion while the position is lost (after a power-up or
reset, before homing), no run longer than a clean one plus the timeout plus 2 s, and no
traceback.  Then the pieces: the ways on and the re-run guard (pure), the carried options.
"""

from __future__ import annotations

import io
import os
import shlex
import time
from pathlib import Path

import pytest
from fake_controllers import FakeController
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from operator_scenarios import FIRMWARES, KINDS, run_scenario, settled, unread_bytes

from pnpcam.cli.stream_report import Command, SafeText, ways_text
from pnpcam.stream.journal import Ended, HeldPart, Journal
from pnpcam.stream.resume import ResumeRefused, resume_point, start_conflict, ways_on

# kinds whose fix is the other half of issue 20 (the streamer and the fakes, branch stream-core)
NEEDS_CORE: dict[tuple[str, str], str] = {
}

# kinds that pass at their row's point but not anywhere: kept out of the property, with why
NOT_ANYWHERE: dict[tuple[str, str], str] = {
}

PAIRS = [(fw, k) for fw in FIRMWARES for k in KINDS[fw]]


def _check(fw: str, kind: str, where: float, tmp: Path) -> None:
    o = run_scenario(fw, kind, where, tmp)
    assert o.ok, o.summary()


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pair=st.sampled_from([p for p in PAIRS if p not in NEEDS_CORE and p not in NOT_ANYWHERE]),
       where=st.floats(0.0, 1.0))
def test_any_fault_anywhere_followed_verbatim_places_every_part_once(tmp_path_factory, pair, where):
    _check(*pair, where, tmp_path_factory.mktemp("op"))


def _rows() -> list[object]:
    rows: list[object] = []
    where = {"set-down-reset": 0.0, "kill-9": 0.5, "sighup": 0.5, "sigterm": 0.6}
    for fw, kind in PAIRS:
        why = NEEDS_CORE.get((fw, kind), "")
        # strict where it fails every time; the two that depend on timing may pass
        marks = [pytest.mark.xfail(strict="timing" not in why and "second timeout" not in why,
                                   reason=f"needs stream-core: {why}")] if why else []
        rows.append(pytest.param(fw, kind, where.get(kind, 0.4), marks=marks, id=f"{fw}-{kind}"))
    # Klipper silent late in the job: it acknowledges a line when it queues it and runs on while
    # silent (the report once offered only ways for a part the machine had gone past)
    rows.append(pytest.param("klipper", "silence", 0.9, id="klipper-silence-late"))
    return rows


@pytest.mark.parametrize(("fw", "kind", "where"), _rows())
def test_each_kind_on_each_firmware(tmp_path: Path, fw: str, kind: str, where: float) -> None:
    """One row per firmware and kind (the @example rows of the property, run as parameters so
    that a kind the other half of the issue fixes can be marked on its own)."""
    _check(fw, kind, where, tmp_path)


# -- the ways on (pure) -----------------------------------------------------------------------

def _j(**kw: object) -> Journal:
    base: dict[str, object] = dict(program="job.gcode", program_sha256="abc", machine="m", n_moves=22, state="stopped",
                                   moves_done=2)
    base.update(kw)
    return Journal(**base)  # type: ignore[arg-type]


HP = HeldPart(3, (1, 2, 0), (4, 5, 1))
CMD = Command(Path("my job.gcode"), "/dev/ttyUSB0", ("--machine", "grbl-home", "--timeout", "2", "-q"))


@given(moves=st.integers(0, 22), held=st.booleans(), lost=st.booleans(), homes=st.booleans(),
       state=st.sampled_from(["streaming", "stopped", "done"]), word=st.sampled_from([None, "returned", "placed"]))
@example(moves=22, held=False, lost=False, homes=True, state="stopped", word=None)  # every part placed
@example(moves=21, held=True, lost=False, homes=True, state="stopped", word="placed")  # the last part held
@example(moves=2, held=True, lost=True, homes=False, state="stopped", word="returned")  # a reset, no homing
def test_resume_point_accepts_exactly_the_printed_resume_ways(moves, held, lost, homes, state, word):
    """resume_point and the printed ways decide from one function: a printed ``--resume`` way
    is accepted and starts where the way says; a way that is not ``--resume`` is refused."""
    hp = HeldPart(moves + 1, (0, 0, 0), (1, 1, 1)) if held and moves < 22 else None
    j = _j(moves_done=moves, held_part=hp, position_lost=lost, state=state)
    ways = ways_on(j, homes)
    for w in ways:
        if w.flags and w.flags[0] == "--resume":
            given_word = w.flags[w.flags.index("--held-part") + 1] if "--held-part" in w.flags else None
            rp = resume_point(j, "j", "abc", "m", given_word, homes)
            assert rp.moves_done == w.moves_done and rp.from_move == w.moves_done + 1
    resumable = {w.held_word for w in ways if w.flags and w.flags[0] == "--resume"}
    if (word or "") not in resumable:
        with pytest.raises(ResumeRefused):
            resume_point(j, "j", "abc", "m", word, homes)
    text = ways_text(j, homes, CMD)
    for w in ways:  # every command printed is the way's, pasteable
        if w.flags is not None:  # a re-homing resume carries the operator's --home
            assert f"`{CMD.line((*w.flags, '--home') if w.rehome else w.flags)}`" in text
            assert shlex.split(CMD.line(w.flags))[2] == "my job.gcode"


def test_the_issue_reports():
    # the rejected dwell after the last place: the journal has every move placed
    j = _j(moves_done=22)
    assert ways_text(j, True, CMD).startswith("nothing: every part is placed")
    with pytest.raises(ResumeRefused, match="nothing to resume"):
        resume_point(j, "j", "abc", "m", None, True)
    # a part of the last move in doubt: placed means the job is complete (no command)
    j = _j(moves_done=21, held_part=HeldPart(22, (0, 0, 0), (1, 1, 1), certain=False))
    t = ways_text(j, True, CMD)
    assert "--held-part returned" in t and "--held-part placed" not in t and "the job is complete" in t
    # a reset while carrying on a machine that does not home: put the part back, home by hand, --from-move
    j = _j(moves_done=2, held_part=HP, position_lost=True, ended=Ended("reset", 40, 3, "reset"))
    t = ways_text(j, False, CMD)
    assert "--resume" not in t and "by hand" in t
    assert "--from-move 3`" in t and "--from-move 4`" in t
    assert start_conflict(j, "abc", 3) is None and start_conflict(j, "abc", 4) is None  # the printed ones run


def test_a_plain_rerun_or_a_repeating_from_move_beside_an_unfinished_job_is_refused():
    j = _j(moves_done=5)
    assert start_conflict(j, "abc", None) is not None
    assert "moves 2..5" in (start_conflict(j, "abc", 2) or "")
    assert start_conflict(j, "abc", 6) is None
    assert start_conflict(j, "other", 6) is not None  # a rebuilt program beside a half-built structure
    assert start_conflict(_j(state="done", moves_done=22), "abc", None) is None  # a finished job: a new one
    assert start_conflict(_j(moves_done=0), "abc", None) is None  # nothing built yet
    assert start_conflict(_j(moves_done=0, held_part=HeldPart(1, (0, 0, 0), (1, 1, 1))), "abc", None) is not None


def test_safe_text_survives_a_gone_terminal():
    class Gone(io.StringIO):
        def write(self, s: str) -> int:
            raise OSError(5, "Input/output error")

    t = SafeText(Gone())
    assert t.write("report\n") == 7
    t.flush()
    assert t.gone and not t.isatty()


@pytest.mark.parametrize(("kind", "name"), [("sigterm", "SIGTERM"), ("sigint", "Ctrl-C")])
def test_the_stop_names_the_signal_that_stopped_it(tmp_path: Path, kind: str, name: str) -> None:
    """The CLI's handler records the first stop request; the report (and the journal's
    ended detail) says which it was, not "Ctrl-C" for every signal (SIGHUP: its terminal is
    gone, so its report is not read here; the handler's record of it is checked below)."""
    o = run_scenario("grbl", kind, 0.6, tmp_path)
    assert o.ok, o.summary()
    stopped = [x for x in o.log[0].splitlines() if "stopped:" in x]
    assert stopped and f"interrupted ({name})" in stopped[0], o.log[0]
    others = {"SIGTERM", "SIGHUP", "Ctrl-C"} - {name}
    assert not any(f"interrupted ({n})" in stopped[0] for n in others)


@pytest.mark.parametrize(("sigs", "count"), [(("SIGHUP",), 1), (("SIGHUP", "SIGTERM"), 1), (("SIGTERM", "SIGINT"), 2),
                                             (("SIGINT", "SIGTERM"), 1), (("SIGINT", "SIGINT"), 2)])
def test_the_handler_records_the_first_stop_request(sigs: tuple[str, ...], count: int) -> None:
    import signal

    from pnpcam.cli.stream import Interrupts

    it = Interrupts(io.StringIO())
    assert it.source() == "Ctrl-C" and it() == 0  # nothing asked yet
    for name in sigs:
        it.handler(getattr(signal, name), None)
    first = "Ctrl-C" if sigs[0] == "SIGINT" else sigs[0]
    assert it.source() == first
    assert it() == count  # a signal stops as the first Ctrl-C does; only a Ctrl-C counts on


def test_the_operator_looks_once_the_controller_has_read_what_a_killed_pnpcam_wrote() -> None:
    """A pnpcam killed right after writing a line leaves it on its way (a real controller still
    runs it): the operator's look waits for it, not only for an empty planner (under load the
    fake's thread had not read the line yet, ran it after the look, and a part counted twice)."""
    fake = FakeController("klipper", None)  # not started: its thread has read nothing
    try:
        fd = os.open(fake.path, os.O_RDWR | os.O_NOCTTY)
        os.write(fd, b"SET_PIN PIN=vacuum VALUE=1\n")
        os.close(fd)  # the writer dies
        for _ in range(200):  # the kernel passes the bytes to the master side a moment later
            if unread_bytes(fake):
                break
            time.sleep(0.01)
        assert not fake.planner and not fake._rx and fake.state != "Run"  # the old look: standing still
        assert not settled(fake)
    finally:
        fake.close()
