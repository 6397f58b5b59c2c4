"""LinuxCNC programs checked by LinuxCNC's own interpreter (``rs274``), not by pnpcam's.

``rs274`` is the standalone RS274NGC interpreter of LinuxCNC (Debian package
``linuxcnc-uspace``).  It reads the program exactly as the controller would and prints the
canonical machining calls it makes (``STRAIGHT_TRAVERSE``, ``STRAIGHT_FEED``,
``SET_AUX_OUTPUT_BIT``, ``DWELL``, ...).  These tests replay those calls on their own: every
``M64 P0`` (vacuum on) must happen on the top face of the part the plan picks, every ``M65 P0``
on the seat of the cell it places into, in plan order; every motion, sampled every 0.25 mm,
keeps the tip (and a carried part) above the columns of the world as it is at that moment;
each vacuum change is followed by its settle dwell.

Skipped where ``rs274`` is not installed (``apt install linuxcnc-uspace``); see
docs/user-guide.md, "Checking programs with firmware interpreters".
"""

from __future__ import annotations

import contextlib
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from jobs import profile, sample_job, tiny_job

from pnpcam.job import Job

RS274 = shutil.which("rs274")
pytestmark = pytest.mark.skipif(RS274 is None, reason="LinuxCNC's rs274 interpreter is not installed")

CALL = re.compile(r"^\s*\d+ N\.\.\.\.\. ([A-Z_0-9]+)\((.*)\)\s*$")


def canon_calls(job: Job, tmp_path: Path) -> list[tuple[str, list[float]]]:
    """Run rs274 on the program; return its canonical calls ``(name, numeric args)``."""
    src = tmp_path / "job.ngc"
    out = tmp_path / "job.canon"
    src.write_text(job.program.text)
    assert RS274 is not None
    res = subprocess.run([RS274, "-g", str(src), str(out)], stdin=subprocess.DEVNULL, capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, f"rs274 rejected the program: {res.stdout[-400:]}"
    calls = []
    for line in out.read_text().splitlines():
        m = CALL.match(line)
        if not m:
            continue
        args = []
        for tok in m.group(2).replace(",", " ").split():
            with contextlib.suppress(ValueError):
                args.append(float(tok))
        calls.append((m.group(1), args))
    return calls


def replay(job: Job, calls: list[tuple[str, list[float]]], machine: str = "linuxcnc-gantry") -> None:
    prof = profile(machine)
    p = prof.part_mm
    ox, oy, oz = prof.grid_origin_mm
    pos: list[float] | None = None
    picks: list[tuple[int, int, int]] = []
    places: list[tuple[int, int, int]] = []
    pending_dwell: float | None = None
    holding = False
    occ = job.plan.world_initial().copy()
    tol = prof.pick_tolerance_mm
    for name, args in calls:
        if name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED"):
            assert pending_dwell is None, "motion before the vacuum settle dwell"
            new = args[:3]
            if pos is not None:
                _assert_clear(occ, prof, pos, new, holding, tol)
            pos = new
        elif name in ("SET_AUX_OUTPUT_BIT", "CLEAR_AUX_OUTPUT_BIT"):
            if pos is None:  # the preamble's "vacuum off" before any motion
                assert name == "CLEAR_AUX_OUTPUT_BIT"
                continue
            i = (pos[0] - ox) / p - 0.5
            j = (pos[1] - oy) / p - 0.5
            k = (pos[2] - oz) / p - 1.0
            cell = (round(i), round(j), round(k))
            assert np.allclose((i, j, k), cell, atol=1e-6), f"vacuum switched off-grid at {pos}"
            if name == "SET_AUX_OUTPUT_BIT":
                assert not holding
                occ[cell] = False
                picks.append(cell)
                pending_dwell = prof.settle_on_s
            else:
                if holding:
                    occ[cell] = True
                    places.append(cell)
                    pending_dwell = prof.settle_off_s
            holding = name == "SET_AUX_OUTPUT_BIT"
        elif name == "DWELL" and pending_dwell is not None:
            assert args[0] >= pending_dwell - 1e-9
            pending_dwell = None
    seq = job.plan.sequence
    assert picks == [tuple(c) for c in seq.picks.tolist()]
    assert places == [tuple(c) for c in seq.places.tolist()]
    assert not holding


def _assert_clear(occ: np.ndarray, prof, a: list[float], b: list[float], holding: bool, tol: float) -> None:
    """Sample the segment every 0.25 mm: the columns under the tip (under the carried part's
    footprint, shrunk by ``tol``) must be lower than the body's bottom (within ``tol``)."""
    p = prof.part_mm
    ox, oy, oz = prof.grid_origin_mm
    n = max(2, int(np.ceil(np.linalg.norm(np.subtract(b, a)) / 0.25)) + 1)
    pts = np.linspace(a, b, n)
    heights = np.where(occ.any(axis=2), occ.shape[2] - np.argmax(occ[:, :, ::-1], axis=2), 0)
    half = p / 2 - tol if holding else 0.0
    for dx in (-half, half):
        for dy in (-half, half):
            i = np.floor((pts[:, 0] + dx - ox) / p).astype(int)
            j = np.floor((pts[:, 1] + dy - oy) / p).astype(int)
            inside = (i >= 0) & (i < occ.shape[0]) & (j >= 0) & (j < occ.shape[1])
            top = np.zeros(n)
            top[inside] = oz + heights[i[inside], j[inside]] * p
            bottom = pts[:, 2] - (p if holding else 0.0)
            assert (bottom >= top - tol - 1e-6).all(), f"motion {a} -> {b} passes through a column"


def test_rs274_accepts_and_executes_the_tiny_job(tmp_path):
    job = tiny_job("linuxcnc-gantry")
    replay(job, canon_calls(job, tmp_path))


@pytest.mark.parametrize(("src", "dst", "strategy"), [("pyramid", "igloo", "los"), ("cube", "stairs", "opt")])
def test_rs274_replays_sample_jobs_move_for_move(tmp_path, src, dst, strategy):
    job = sample_job("linuxcnc-gantry", src, dst, strategy)
    calls = canon_calls(job, tmp_path)
    assert sum(name == "SET_AUX_OUTPUT_BIT" for name, _ in calls) == job.plan.n_moves
    replay(job, calls)


def test_the_replay_catches_a_vacuum_switched_in_the_wrong_place(tmp_path):
    import dataclasses

    job = tiny_job("linuxcnc-gantry")
    lines = job.program.text.splitlines()
    first_on = lines.index("M64 P0")
    # feed to 1 mm above the part's top face instead of onto it: rs274 accepts it, the part is not held
    lines[first_on - 1] = re.sub(r"Z([-\d.]+)", lambda m: f"Z{float(m.group(1)) + 1:g}", lines[first_on - 1])
    bad = dataclasses.replace(job, program=dataclasses.replace(job.program, text="\n".join(lines) + "\n"))
    with pytest.raises(AssertionError, match="off-grid"):
        replay(bad, canon_calls(bad, tmp_path))


def test_rs274_runs_the_vacuum_sensor_checks(tmp_path):
    """M66 + an O-word abort block after every pick: rs274 parses them all (unique labels) and
    the moves replay unchanged (its standalone M66 reads 0, so the abort never fires)."""
    job = sample_job("linuxcnc-gantry-sensor", "pyramid", "igloo")
    assert job.program.text.count("M66 P0 L3 Q2") == job.plan.n_moves
    calls = canon_calls(job, tmp_path)
    replay(job, calls, "linuxcnc-gantry-sensor")


def test_rs274_aborts_when_the_sensor_check_fails(tmp_path):
    import dataclasses

    job = tiny_job("linuxcnc-gantry-sensor")
    text = job.program.text.replace("if [#5399 LT 0]", "if [#5399 LT 1]", 1)  # as if the wait timed out
    bad = dataclasses.replace(job, program=dataclasses.replace(job.program, text=text))
    src = tmp_path / "job.ngc"
    src.write_text(bad.program.text)
    assert RS274 is not None
    res = subprocess.run([RS274, "-g", str(src), str(tmp_path / "out")], stdin=subprocess.DEVNULL,
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 1 and "vacuum not confirmed at move 1" in res.stdout + res.stderr
