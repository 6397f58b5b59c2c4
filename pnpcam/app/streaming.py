"""``stream``: what a run of a program on a controller needs, assembled (:func:`stream_session`):
the machine's lines from where the run starts, the guard lines the dry run asks for, the
streamer's configuration and job (journal, recovery of a held part, pre-flight, vacuum sensing).
Prints nothing, opens no port (the CLI does, :func:`pnpcam.cli.stream.open_port`) and writes no
file itself: the streamer writes the journal through the job's ``write_journal``."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pnpcam.app.files import plan_path_for, read_plan
from pnpcam.errors import PnpcamError, StreamError, UnsafeProgram, UnsafeResume
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.program_text import move_cells, move_marker
from pnpcam.stream.journal import (
    HeldPart,
    Journal,
    JournalFile,
    journal_path,
    program_hash,
    read_journal,
)
from pnpcam.stream.prepare import Outgoing

if TYPE_CHECKING:
    from pnpcam.stream.run import Recover
    from pnpcam.stream.streamer import StreamConfig, StreamJob
    from pnpcam.verify.simulate import Report

#: ``--held-part``: where the operator put the part a stopped run held
HELD_CHOICES = ("returned", "placed")


class ResumeNotPossible(StreamError):
    """``resume`` cannot go on from ``journal`` (the message says why); ``homes``: whether the
    machine homes at start (the ways on depend on it)."""

    def __init__(self, message: str, journal: Journal, homes: bool) -> None:
        super().__init__(message)
        self.journal = journal
        self.homes = homes


class JournalUnreadable(StreamError):
    """A new run beside a journal that cannot be read: where the job stands is unknown."""


class JobUnfinished(StreamError):
    """A new run beside the journal of an unfinished job (``journal`` at ``journal_path``):
    ``conflict`` says what the new run would repeat; ``from_move`` is the run's ``--from-move``."""

    def __init__(self, journal: Journal, journal_path: Path, conflict: str, homes: bool,
                 from_move: int | None) -> None:
        super().__init__(f"{journal_path}: the job is not finished: {conflict}")
        self.journal = journal
        self.journal_path = journal_path
        self.conflict = conflict
        self.homes = homes
        self.from_move = from_move


def _never(_question: str) -> bool:
    return False


@dataclass(frozen=True)
class StreamRequest:
    """How to run a program (the ``pnpcam stream`` options).

    Attributes:
        resume: continue from the journal after a stop.
        held_part: with ``resume``, where the operator put a held part (:data:`HELD_CHOICES`).
        from_move: start at this move boundary (experts).
        restart: start a new job over the journal of an unfinished one.
        plan_path: the plan for the safety check (default: the program's NAME.plan.json).
        verify: prove the lines safe first (and guard them); off: no plan is read.
        check_only: GRBL's check mode ($C): nothing moves.
        preflight: check the firmware's settings before anything moves.
        timeout_s: give up after this long without an answer, s.
        startup_wait_s: wait after opening the port, s.
        confirm_home: asked (with a question) before homing a machine whose position was lost.
    StreamError on options that do not go together.
    """

    resume: bool = False
    held_part: str | None = None
    from_move: int | None = None
    restart: bool = False
    plan_path: Path | None = None
    verify: bool = True
    check_only: bool = False
    preflight: bool = True
    timeout_s: float = 60.0
    startup_wait_s: float = 2.0
    confirm_home: Callable[[str], bool] = _never

    def __post_init__(self) -> None:
        if self.held_part is not None and not self.resume:
            raise StreamError("--held-part goes with --resume")
        if self.resume and self.from_move is not None:
            raise StreamError("give either --resume or --from-move, not both")
        if self.resume and self.restart:
            raise StreamError("give either --resume or --restart, not both")


@dataclass(frozen=True)
class StreamSession:
    """A run ready to send: ``job`` for :meth:`pnpcam.stream.streamer.Streamer.stream` (or
    ``job.out`` for ``check``) with ``config``; ``journal_file`` (close it after the run) at
    ``journal_path``; ``start``: the first move sent; ``n_guards``: guard lines added; ``plan``:
    the plan checked against (None with ``verify`` off)."""

    profile: MachineProfile
    config: StreamConfig
    job: StreamJob
    journal_file: JournalFile
    journal_path: Path
    start: int
    n_guards: int
    plan: Plan | None

    @property
    def out(self) -> Outgoing:
        return self.job.out


def cells_by_move(text: str) -> dict[int, tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Move (1-based) -> (pick, place) from the program's boundary comments."""
    out: dict[int, tuple[tuple[int, int, int], tuple[int, int, int]]] = {}
    for raw in text.splitlines():
        if "move " in raw:
            m = move_marker(raw)
            c = move_cells(raw)
            if m and c:
                out[m[0]] = c
    return out


def lift_line(prof: MachineProfile) -> str:
    """The vertical lift to the clearance height on ``prof``."""
    from pnpcam.post.emit import fmt_num

    dec = prof.dialect.decimals
    return (f"G0 Z{fmt_num(prof.clearance_mm - prof.tool_offset_mm[2], dec)}"
            + (f" F{fmt_num(prof.rapid_feed_mm_min, dec)}" if prof.dialect.rapid_needs_feed else ""))


def entry_lines(prof: MachineProfile, text: str, start: int) -> tuple[str, ...]:
    """How a run that starts at move ``start`` > 1 joins the program: a vertical lift to the
    clearance height, then travel at that height to above where the move's first motion line
    goes (X then Y on ``x_then_y`` machines), so that line is a vertical descent, as the move's
    travel expects: it leaves from above the previous move's place cell."""
    from pnpcam.post.emit import fmt_num

    lift = lift_line(prof)
    target: tuple[float, float] | None = None
    current = 0
    for raw in text.splitlines():
        m = move_marker(raw) if ("(" in raw or ";" in raw) else None
        if m:
            current = m[0]
            continue
        if current == start:
            x = re.search(r"X(-?[\d.]+)", raw)
            y = re.search(r"Y(-?[\d.]+)", raw)
            if raw.split()[:1] in (["G0"], ["G1"]) and x and y:
                target = (float(x.group(1)), float(y.group(1)))
                break
    if target is None:
        return (lift,)
    d = prof.dialect
    z = fmt_num(prof.clearance_mm - prof.tool_offset_mm[2], d.decimals)
    rapid = f" F{fmt_num(prof.rapid_feed_mm_min, d.decimals)}" if d.rapid_needs_feed else ""
    xs, ys = fmt_num(target[0], d.decimals), fmt_num(target[1], d.decimals)
    if prof.travel == "x_then_y":
        return (lift, f"G0 X{xs} Z{z}{rapid}", f"G0 X{xs} Y{ys} Z{z}{rapid}")
    return (lift, f"G0 X{xs} Y{ys} Z{z}{rapid}")


def verify_resume(out: Outgoing, prof: MachineProfile, plan: Plan, moves_done: int) -> Report:
    """The resumed lines are proven safe from the world after ``moves_done`` moves (the report's
    hazards are numbered by line of ``out``, 1-based); :class:`~pnpcam.errors.UnsafeResume`
    with the violations otherwise."""
    from pnpcam.stream.recovery import world_after
    from pnpcam.verify.simulate import WorldPair, verify_program

    s = plan.sequence
    w = world_after(plan.world_initial(), s.picks, s.places, moves_done)
    joined = (int(s.places[moves_done - 1][0]), int(s.places[moves_done - 1][1])) if moves_done else None
    rep = verify_program("\n".join(out.text) + "\n", prof, WorldPair(w, plan.world_final()), hazards=True,
                         joined_from=joined)
    if not rep.ok:
        raise UnsafeResume(f"the resumed program from move {moves_done + 1} is not safe on the world after "
                           f"{moves_done} moves ({len(rep.violations)} violations): not streamed",
                           tuple(rep.violations))
    return rep


def make_recover(prof: MachineProfile, plan: Plan, moves_before: int) -> Recover:
    """The streamer's way to set a held part down after a stop (:func:`pnpcam.stream.recovery.plan_recovery`
    on the worlds of ``plan`` after the move is done or undone), for a run that starts after
    ``moves_before`` moves."""
    from pnpcam.stream.recovery import plan_recovery, world_after

    s = plan.sequence
    start = world_after(plan.world_initial(), s.picks, s.places, moves_before)

    def recover(executed: tuple[str, ...], tip_xy: tuple[float, float], held: HeldPart
                ) -> tuple[tuple[str, ...], str] | None:
        k = held.move
        placed = world_after(plan.world_initial(), s.picks, s.places, k)
        returned = world_after(plan.world_initial(), s.picks, s.places, k - 1)
        rec = plan_recovery(prof, executed, start, placed, returned, tip_xy, held.pick, held.place,
                            return_first=not held.certain)
        return None if rec is None else (rec.lines, rec.where)

    return recover


def move_estimates_s(plan: Plan | None, prof: MachineProfile, n_moves: int, text: str) -> np.ndarray:
    """``float64 (n_moves,)`` cumulative estimated machine seconds per move: the build's timing
    of the plan on this machine, or (without a plan) the header's total spread evenly."""
    if plan is not None and plan.n_moves == n_moves:
        from pnpcam.job import build_job

        try:
            return np.cumsum(build_job(plan, prof).timing.move_dur_s)
        except PnpcamError:
            pass
    m = re.search(r"estimated machine time ([\d.]+) s", text[:2000])
    total = float(m.group(1)) if m else float(n_moves)
    return np.linspace(total / max(n_moves, 1), total, max(n_moves, 1))


def stream_session(req: StreamRequest, program: Path, text: str, prof: MachineProfile) -> StreamSession:
    """Assemble the run of ``program`` (its ``text``) on machine ``prof`` (``pnpcam stream``):
    where it starts (the journal, ``resume``/``from_move``/``restart``), the lines from there,
    the dry run and its guard lines, the streamer's configuration and job.  Raises
    :class:`~pnpcam.errors.UnsafeProgram` / :class:`~pnpcam.errors.UnsafeResume` with the
    violations, :class:`ResumeNotPossible`, :class:`JournalUnreadable`, :class:`JobUnfinished`
    and other StreamErrors; nothing is sent."""
    from pnpcam.stream.facts import facts
    from pnpcam.stream.guards import by_file_line, guard_for
    from pnpcam.stream.preflight import preflight as run_preflight
    from pnpcam.stream.preflight import queries
    from pnpcam.stream.prepare import prepare
    from pnpcam.stream.resume import ResumeRefused, resume_point, start_conflict
    from pnpcam.stream.sense import sense_for
    from pnpcam.stream.streamer import StreamConfig, StreamJob
    from pnpcam.verify.simulate import verify_program

    if req.check_only and prof.serial.protocol != "char-count":
        raise StreamError(f"--check: machine {prof.name} ({prof.dialect.firmware}, {prof.serial.protocol} "
                          "protocol) has no check mode (GRBL's $C); nothing was sent — dry-run the program "
                          f"with `pnpcam verify {program}` instead")
    jpath = journal_path(program)
    sha = program_hash(text)
    plan: Plan | None = None
    if req.verify:
        plan = read_plan(req.plan_path or plan_path_for(program),
                         "give --plan, or --no-verify to skip the safety check")
    moves_done = 0
    runs = 1
    position_lost = False
    kept_alarm = False  # the last run stopped at an alarm that keeps the position (GRBL ALARM:2)
    if req.resume:
        old = read_journal(jpath)
        try:
            rp = resume_point(old, str(jpath), sha, prof.name, req.held_part, prof.home_at_start)
        except ResumeRefused as exc:
            raise ResumeNotPossible(str(exc), old, prof.home_at_start) from exc
        moves_done, start = rp.moves_done, rp.from_move
        runs = old.runs + 1
        position_lost = old.position_lost
        kept_alarm = not position_lost and old.ended is not None and old.ended.reason == "alarm"
    else:
        if not req.restart and not req.check_only and jpath.exists():
            try:
                old = read_journal(jpath)
            except StreamError as exc:
                raise JournalUnreadable(str(exc)) from exc
            conflict = start_conflict(old, sha, req.from_move)
            if conflict is not None:
                raise JobUnfinished(old, jpath, conflict, prof.home_at_start, req.from_move)
        start = req.from_move or 1
        moves_done = start - 1
    out = prepare(text, start, entry_lines(prof, text, start) if start > 1 else ())
    unguarded: frozenset[int] | None = None  # no proof: the blunt barriers
    n_guards = 0
    if plan is not None and start == 1:
        rep = verify_program(text, prof, plan, hazards=True)
        if not rep.ok:
            raise UnsafeProgram(f"{program}: {len(rep.violations)} violations — not streamed "
                                f"(`pnpcam verify {program} --all-violations` lists them)", tuple(rep.violations))
        g = guard_for(prof, out, by_file_line(out, {h.line: h.guard for h in rep.hazards}))
        out, unguarded, n_guards = g.out, g.unguarded, sum(g.is_guard)
    elif plan is not None:
        rep = verify_resume(out, prof, plan, moves_done)
        g = guard_for(prof, out, {h.line - 1: h.guard for h in rep.hazards})
        out, unguarded, n_guards = g.out, g.unguarded, sum(g.is_guard)
    s = prof.serial
    cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, max_in_flight=s.max_in_flight,
                       checksums=s.checksums, timeout_s=req.timeout_s, startup_wait_s=req.startup_wait_s,
                       messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                       link=prof.dialect.link, home=prof.dialect.home)
    jfile = JournalFile(jpath)
    journal = Journal(program=program.name, program_sha256=sha, machine=prof.name, n_moves=out.n_moves,
                      moves_done=moves_done, runs=runs, position_lost=position_lost)
    job = StreamJob(out=out, facts=facts(out, prof, unguarded=unguarded), cells=cells_by_move(text), journal=journal,
              write_journal=jfile.write, moves_before=moves_done,
              recover=None if plan is None else make_recover(prof, plan, moves_done),
              may_unlock=kept_alarm,
              check_first=req.preflight and start == 1 and moves_done == 0,
              confirm_home=req.confirm_home,
              queries=queries(prof) if req.preflight else (),
              judge=lambda answers: tuple((f.fatal, str(f)) for f in run_preflight(prof, text, answers)),
              sense=sense_for(prof, out, facts(out, prof, unguarded=unguarded), plan, moves_done))
    return StreamSession(prof, cfg, job, jfile, jpath, start, n_guards, plan)
