"""LinuxCNC's in-program pick check (``[vacuum.sense]`` method ``m66``) run by LinuxCNC's own
interpreter ``rs274``: the O-word retry loop, a fake input that fails twice and then holds, an
input that never closes (the abort with its message), and programs without the table unchanged.

rs274's standalone M66 sets ``#5399`` to 0 (never a timeout), so the fake input is the program
itself: each ``M66`` becomes a count of reads and the timeout test ``[#5399 LT 0]`` becomes
``[#<_in> LT k]`` (the first k-1 reads fail).  Skipped where ``rs274`` is not installed.
"""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import pytest
from jobs import profile, sample_job, tiny_job
from test_firmware_linuxcnc import RS274, canon_calls, replay

from pnpcam.job import Job

pytestmark = pytest.mark.skipif(RS274 is None, reason="LinuxCNC's rs274 interpreter is not installed")

MACHINE = "linuxcnc-gantry-retry"


def _with_fake_input(job: Job, ok_from_read: int) -> Job:
    """``job`` whose switch reads fail until read number ``ok_from_read`` (1-based, whole program)."""
    text = job.program.text.replace("M66 P0 L3 Q2", "#<_in> = [#<_in> + 1]")
    text = text.replace("[#5399 LT 0]", f"[#<_in> LT {ok_from_read}]")
    lines = text.splitlines()
    lines.insert(1, "#<_in> = 0")
    return dataclasses.replace(job, program=dataclasses.replace(job.program, text="\n".join(lines) + "\n"))


def test_a_program_with_the_sense_runs_in_rs274_and_replays_as_planned(tmp_path: Path) -> None:
    job = sample_job(MACHINE, "pyramid", "igloo")
    assert job.program.text.count("M66 P0 L3 Q2") == 2 * job.plan.n_moves  # the wait, and the wait of a retry
    assert job.program.text.count("(abort, pick of move") == job.plan.n_moves
    replay(job, canon_calls(job, tmp_path), MACHINE)


def test_a_pick_that_fails_twice_is_retried_in_place_and_then_goes_on(tmp_path: Path) -> None:
    job = tiny_job(MACHINE)
    prof = profile(MACHINE)
    calls = canon_calls(_with_fake_input(job, 3), tmp_path)
    vac = [i for i, (name, _) in enumerate(calls) if name in ("SET_AUX_OUTPUT_BIT", "CLEAR_AUX_OUTPUT_BIT")]
    names = [calls[i][0] for i in vac]
    first_on = names.index("SET_AUX_OUTPUT_BIT")
    # on, off, on, off, on: two retries, then the pick holds and the program goes on
    assert names[first_on:first_on + 5] == ["SET_AUX_OUTPUT_BIT", "CLEAR_AUX_OUTPUT_BIT"] * 2 + ["SET_AUX_OUTPUT_BIT"]
    assert names[first_on + 5] == "CLEAR_AUX_OUTPUT_BIT"  # the place
    a, b = vac[first_on], vac[first_on + 4]
    pick_xyz = [c for c in calls[:a] if c[0].startswith("STRAIGHT")][-1][1][:3]
    retry_moves = [c[1][:3] for c in calls[a:b] if c[0].startswith("STRAIGHT")]
    assert len(retry_moves) == 4  # up, down, up, down
    for k, p in enumerate(retry_moves):
        assert p[:2] == pytest.approx(pick_xyz[:2])  # straight up and down in the pick's column
        assert p[2] == pytest.approx(pick_xyz[2] + (prof.approach_mm if k % 2 == 0 else 0.0))
    # without the retries' calls the run is the planned one, replayed against the world
    replay(job, calls[:a] + calls[b:], MACHINE)


def test_an_empty_cell_aborts_the_program_with_the_move_and_the_cell(tmp_path: Path) -> None:
    job = _with_fake_input(tiny_job(MACHINE), 10**6)
    src = tmp_path / "job.ngc"
    src.write_text(job.program.text)
    assert RS274 is not None
    res = subprocess.run([RS274, "-g", str(src), str(tmp_path / "out")], stdin=subprocess.DEVNULL,
                         capture_output=True, text=True, timeout=60, check=False)
    pick = [int(v) for v in job.toolpath.picks[0]]
    assert res.returncode == 1
    assert f"pick of move 1 at {pick} failed 3 times" in res.stdout + res.stderr
    calls = canon_calls_upto_abort(tmp_path / "out")
    vac = [n for n in calls if n in ("SET_AUX_OUTPUT_BIT", "CLEAR_AUX_OUTPUT_BIT")]
    assert vac[-1] == "CLEAR_AUX_OUTPUT_BIT" and vac.count("SET_AUX_OUTPUT_BIT") == 3  # vacuum off before the abort


def canon_calls_upto_abort(out: Path) -> list[str]:
    import re

    call = re.compile(r"^\s*\d+ N\.\.\.\.\. ([A-Z_0-9]+)\(")
    return [m.group(1) for line in out.read_text().splitlines() if (m := call.match(line))]


def test_programs_without_the_sense_have_no_loop() -> None:
    for machine in ("linuxcnc-gantry", "linuxcnc-gantry-sensor"):
        assert " while " not in tiny_job(machine).program.text


def test_the_retry_taken_at_every_pick_passes_the_verifier() -> None:
    """The verifier follows the confirmed run (it skips the O-word blocks); this proves the other
    branch: with every loop body taken once — vacuum off, up, down, vacuum on at each pick — the
    program still passes."""
    import re

    from pnpcam.verify.simulate import verify_program

    job = sample_job(MACHINE, "pyramid", "igloo")
    prof = profile(MACHINE)
    out, skip = [], False
    for line in job.program.text.splitlines():
        m = re.match(r"o\d+ (while|endwhile|if|endif)\b", line)
        if m:
            skip = m.group(1) == "if"  # the abort block: left out; the while body: taken once
            continue
        if not skip and not line.startswith("#<"):
            out.append(line)
    text = "\n".join(out) + "\n"
    assert text.count("M64 P0") == 2 * job.plan.n_moves  # every pick and its retry
    rep = verify_program(text, prof, job.plan)
    assert rep.ok, [str(v) for v in rep.violations[:5]]
