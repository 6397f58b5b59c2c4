"""Helpers that build real jobs for the tests (shared by build, golden and verify tests)."""

from __future__ import annotations

from functools import cache

from pnpcam.job import Job, build_job
from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.plan.planner import plan
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.stream.guards import Guarded, by_file_line, guard_for
from pnpcam.stream.prepare import prepare
from pnpcam.verify.simulate import Report, Worlds, verify_program

MACHINES = ("grbl-gantry", "grbl-gantry-paper", "grbl-gantry-spindle", "grbl-gantry-adaptive", "marlin-xyz", "linuxcnc-gantry",
            "linuxcnc-gantry-sensor",
            "klipper-gantry")


@cache
def profile(name: str) -> MachineProfile:
    return load_profile(name)


def tiny_job(machine: str, strategy: str = "los") -> Job:
    from conftest import tiny_pair

    prof = profile(machine)
    src, dst = tiny_pair()
    scene = make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    return verified(build_job(plan(scene, strategy), prof, ("tiny test job",)), machine)


@cache
def sample_job(machine: str, source: str, dest: str, strategy: str = "los") -> Job:
    """A verified sample job (cached: jobs are frozen; tests must not modify their arrays)."""
    return _sample_job(machine, source, dest, strategy)


def _sample_job(machine: str, source: str, dest: str, strategy: str = "los") -> Job:
    from conftest import sample_grid

    prof = profile(machine)
    scene = make_scene(sample_grid(source), sample_grid(dest), SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    return verified(build_job(plan(scene, strategy, seed=1), prof), machine)


def verified(job: Job, machine: str) -> Job:
    """``job``, after checking that the dry-run verifier passes it: every program the tests
    generate (and then stream, mutate or compare) is a safe one."""
    rep = verify(job, machine)
    assert rep.ok, rep.violations[:3]
    return job


def verify(job: Job, machine: str, text: str | None = None) -> Report:
    return verify_program(job.program.text if text is None else text, profile(machine), job.plan)


def guarded(text: str, machine: str | MachineProfile, plan: Worlds) -> Guarded:
    """What ``pnpcam stream`` sends for a whole program proven on ``plan``: its code lines, each
    rejection hazard followed by its guard (:mod:`pnpcam.stream.guards`)."""
    prof = profile(machine) if isinstance(machine, str) else machine
    rep = verify_program(text, prof, plan, hazards=True)
    assert rep.ok, rep.violations[:3]
    out = prepare(text)
    return guard_for(prof, out, by_file_line(out, {h.line: h.guard for h in rep.hazards}))
