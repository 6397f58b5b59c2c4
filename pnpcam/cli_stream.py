"""``pnpcam stream``: verified streaming with a journal, safe stops and ``--resume``.

The CLI side of :mod:`pnpcam.stream`: it opens the port (leaving DTR as it is on close, so the
next open does not reset the board), reads and writes the journal file, installs the Ctrl-C
handler (first press: stop safely; second: feed hold now) and formats
:class:`~pnpcam.errors.StreamStopped` into the report a person reads, ending with the one
command to run next.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import click

from pnpcam.cli import (
    MAX_INDEX_OPTION,
    MAX_SEED_OPTION,
    dialects_dir_option,
    errors_to_exit,
    machines_dir_option,
    main,
)
from pnpcam.cli_commands import MAX_SHOWN, _hms, machine_for, plan_path_for, read_plan, read_program
from pnpcam.cli_stream_report import Command, SafeText, num, report_stop, standing, ways_text
from pnpcam.errors import PnpcamError, StreamError, StreamStopped, VerifyError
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
    from pnpcam.verify.simulate import Report

HELD_CHOICES = ("returned", "placed")


def open_port(port: str, baud: int, prof: MachineProfile) -> Any:
    """Open ``port`` and clear HUPCL, so that closing it leaves DTR asserted: the next open does
    not pulse DTR, and an Arduino-class board is not reset by a resume (as ``stty -hupcl``)."""
    import serial

    s = prof.serial
    try:
        ser = serial.Serial(port, baud, timeout=0.2, rtscts=s.flow_control == "rtscts",
                            xonxoff=s.flow_control == "xonxoff")
    except (serial.SerialException, OSError, ValueError) as exc:
        raise StreamError(f"{port}: cannot open the serial port ({exc})") from exc
    try:
        import termios
    except ImportError:  # not POSIX: the driver decides
        return ser
    try:
        fd = ser.fileno()
        attrs = termios.tcgetattr(fd)
        attrs[2] &= ~termios.HUPCL
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except (OSError, ValueError, AttributeError, termios.error):
        pass  # not a tty (e.g. a socket:// URL): nothing to keep
    return ser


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
    from pnpcam.post.emit import fmt_num

    dec = prof.dialect.decimals
    return (f"G0 Z{fmt_num(prof.clearance_mm - prof.tool_offset_mm[2], dec)}"
            + (f" F{fmt_num(prof.rapid_feed_mm_min, dec)}" if prof.dialect.rapid_needs_feed else ""))


def entry_lines(prof: MachineProfile, text: str, start: int) -> tuple[str, ...]:
    """How a run that starts at move ``start`` > 1 joins the program: a vertical lift to the
    clearance height, then travel at that height to above where the move's first motion line
    goes (X then Y on ``x_then_y`` machines), so that line is a vertical descent, as the move's
    travel expects: it leaves from above the previous move's place cell."""
    import re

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
    hazards are numbered by line of ``out``, 1-based)."""
    from pnpcam.stream.recovery import _World, world_after
    from pnpcam.verify.simulate import verify_program

    s = plan.sequence
    w = world_after(plan.world_initial(), s.picks, s.places, moves_done)
    joined = (int(s.places[moves_done - 1][0]), int(s.places[moves_done - 1][1])) if moves_done else None
    rep = verify_program("\n".join(out.text) + "\n", prof, _World(w, plan.world_final()), hazards=True,
                         joined_from=joined)
    if not rep.ok:
        for v in rep.violations[:MAX_SHOWN]:
            click.echo(f"  resume: {v}", err=True)
        raise VerifyError(f"the resumed program from move {moves_done + 1} is not safe on the world after "
                          f"{moves_done} moves ({len(rep.violations)} violations): not streamed")
    return rep


def make_recover(prof: MachineProfile, plan: Plan, moves_before: int) -> Any:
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


def _confirm_home(home_ok: bool) -> Any:
    """The operator's word that the machine may home: ``--home``, else a prompt on a terminal,
    else no."""
    def confirm(question: str) -> bool:
        if home_ok:
            return True
        if not sys.stdin.isatty():
            return False
        return click.confirm(f"\n{question}", default=False, err=True)

    return confirm


class _Interrupts:
    """Counts stop requests instead of raising KeyboardInterrupt mid-write: Ctrl-C (a second
    press holds the machine at once), and SIGTERM / SIGHUP (``systemctl stop``, ``docker
    stop``, ``kill``, a closed terminal), which stop as the first Ctrl-C does and never
    escalate to the hold."""

    SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

    def __init__(self, err: Any) -> None:
        self.count = 0
        self.err = err
        self.first = ""  # the first stop request: "Ctrl-C", "SIGTERM", "SIGHUP" (the report says which)

    def __call__(self) -> int:
        return self.count

    def source(self) -> str:
        return self.first or "Ctrl-C"

    def handler(self, sig: int, _frame: FrameType | None) -> None:
        if not self.first:
            self.first = "Ctrl-C" if sig == signal.SIGINT else signal.Signals(sig).name
        if sig == signal.SIGINT:
            self.count += 1
        else:
            self.count = max(self.count, 1)
        if self.count == 1 and sig == signal.SIGINT:
            self._say("\ninterrupt: stopping safely (press Ctrl-C again to feed-hold at once)")
        elif sig != signal.SIGINT:
            self._say(f"\n{signal.Signals(sig).name}: stopping safely")

    def _say(self, text: str) -> None:
        with contextlib.suppress(OSError, RuntimeError, ValueError):  # the terminal may be gone
            self.err.write(text + "\n")
            self.err.flush()

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        """The handler on SIGINT, SIGTERM and SIGHUP for the ``with`` block; the old ones after."""
        old = {s: signal.getsignal(s) for s in self.SIGNALS}
        try:
            for s in self.SIGNALS:
                signal.signal(s, self.handler)
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def move_estimates_s(plan: Plan | None, prof: MachineProfile, n_moves: int, text: str) -> Any:
    """``float64 (n_moves,)`` cumulative estimated machine seconds per move: the build's timing
    of the plan on this machine, or (without a plan) the header's total spread evenly."""
    import re

    import numpy as np

    if plan is not None and plan.n_moves == n_moves:
        from pnpcam.job import build_job

        try:
            return np.cumsum(build_job(plan, prof).timing.move_dur_s)
        except PnpcamError:
            pass
    m = re.search(r"estimated machine time ([\d.]+) s", text[:2000])
    total = float(m.group(1)) if m else float(n_moves)
    return np.linspace(total / max(n_moves, 1), total, max(n_moves, 1))


class _ProgressFeed:
    """Feeds the streamer's progress callback into :class:`pnpcam.render.progress.Progress`."""

    def __init__(self, progress: Any) -> None:
        self.p = progress
        self.last = -1

    def __call__(self, done: int, n_moves: int, acked: int, n_lines: int) -> None:
        if done != self.last:
            self.last = done
            self.p.update(done, done)


@main.command("stream")
@click.argument("program", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.option("--port", "-p", required=True, help="Serial device, e.g. /dev/ttyUSB0 or /tmp/printer.")
@click.option("--machine", "-m", default=None,
              help="Machine profile name or .toml path (default: the one named in PROGRAM's first line).")
@click.option("--baud", type=click.IntRange(min=1, max=MAX_INDEX_OPTION), default=None, help="Override the profile's serial.baud.")
@click.option("--resume", is_flag=True, help="Continue from the journal PROGRAM.stream.json after a stop.")
@click.option("--held-part", type=click.Choice(HELD_CHOICES), default=None,
              help="With --resume, after a stop with a part held: where you put it (its pick cell: returned; "
                   "its place cell: placed).")
@click.option("--from-move", type=click.IntRange(min=1, max=MAX_SEED_OPTION), default=None,
              help="Experts: start at this move boundary (the preamble is sent first, then a lift to clearance); "
                   "below the journal's moves done only with --restart.")
@click.option("--restart", is_flag=True,
              help="Start a new job over the journal of an unfinished one: you say the structure is back as the "
                   "start expects (every part at its pick cell; with --from-move N, as after move N-1).")
@click.option("--home", "home_ok", is_flag=True,
              help="The machine is clear and the gripper empty: if the controller has lost its position "
                   "(power-up, reset) and reports homing enabled (GRBL $22=1), home it ($H) before the job. "
                   "Without it pnpcam asks on a terminal and refuses otherwise.")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0, min_open=True), default=60.0, show_default=True,
              help="Give up after this many seconds without an answer.")
@click.option("--startup-wait", "startup_wait_s", type=click.FloatRange(min=0), default=2.0, show_default=True,
              help="Seconds to wait after opening the port (boards reset when it opens).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Plan JSON for the safety check (default: PROGRAM's NAME.plan.json).")
@click.option("--no-verify", is_flag=True, help="Stream without the dry-run check (not recommended).")
@click.option("--quiet", "-q", is_flag=True, help="Do not echo the controller's messages or progress.")
@click.option("--check", "check_only", is_flag=True,
              help="GRBL: run the program through the controller's check mode ($C): every line parsed by "
                   "the firmware, nothing moves.")
@click.option("--preflight/--no-preflight", default=True, show_default=True,
              help="Before anything moves: read the firmware's settings (GRBL $$ $# $G, Marlin M503) and refuse "
                   "a job that does not fit them; GRBL: run a new job through check mode ($C) once.")
@machines_dir_option
@dialects_dir_option
def stream_cmd(program: Path, port: str, machine: str | None, baud: int | None, resume: bool,
               held_part: str | None, from_move: int | None, restart: bool, timeout_s: float, startup_wait_s: float,
               plan_path: Path | None, no_verify: bool, quiet: bool, check_only: bool, preflight: bool,
               home_ok: bool, machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...]) -> None:
    """Send PROGRAM to the controller at PORT with the machine's flow control; stop safely and
    resume exactly once.  SIGTERM and SIGHUP stop as the first Ctrl-C does."""
    cmd = Command(program, port, carried_options(click.get_current_context()))
    err = SafeText(sys.stderr)
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = SafeText(sys.stdout), err
    try:
        _stream(cmd, machine, baud, resume, held_part, from_move, restart, timeout_s, startup_wait_s, plan_path,
                no_verify, quiet, check_only, preflight, home_ok, machines_dirs, dialects_dirs, err)
    finally:
        sys.stdout, sys.stderr = saved


def carried_options(ctx: click.Context) -> tuple[str, ...]:
    """The options the operator gave that every next run of the job needs, as arguments (the
    printed next command carries them)."""
    from click.core import ParameterSource

    p = ctx.params

    def given(name: str) -> bool:
        return ctx.get_parameter_source(name) in (ParameterSource.COMMANDLINE, ParameterSource.ENVIRONMENT)

    out: list[str] = []
    if given("machine") and p["machine"] is not None:
        out += ["--machine", str(p["machine"])]
    for d in p["machines_dirs"]:
        out += ["--machines-dir", str(d)]
    for d in p["dialects_dirs"]:
        out += ["--dialects-dir", str(d)]
    if given("baud") and p["baud"] is not None:
        out += ["--baud", str(p["baud"])]
    if given("plan_path") and p["plan_path"] is not None:
        out += ["--plan", str(p["plan_path"])]
    if given("timeout_s"):
        out += ["--timeout", num(p["timeout_s"])]
    if given("startup_wait_s"):
        out += ["--startup-wait", num(p["startup_wait_s"])]
    if p["no_verify"]:
        out.append("--no-verify")
    if not p["preflight"]:
        out.append("--no-preflight")
    if p["quiet"]:
        out.append("-q")
    if p["home_ok"]:
        out.append("--home")
    return tuple(out)


def refuse_start(j: Journal, jpath: Path, conflict: str, cmd: Command, homes: bool, from_move: int | None) -> None:
    """A new run beside an unfinished job's journal: say where the job stands and the ways on."""
    again = ["--restart"] + (["--from-move", str(from_move)] if from_move is not None else [])
    raise StreamError(
        f"{jpath}: the job is not finished ({standing(j)}): {conflict}. To carry it on: "
        f"{ways_text(j, homes, cmd, 'as it stands')}. Or, if the structure is back "
        + ("at its start (every part at its pick cell)" if from_move is None else f"as after move {from_move - 1}")
        + f", start again: `{cmd.line(again)}`")


def _stream(cmd: Command, machine: str | None, baud: int | None, resume: bool, held_part: str | None,
            from_move: int | None, restart: bool, timeout_s: float, startup_wait_s: float, plan_path: Path | None,
            no_verify: bool, quiet: bool, check_only: bool, preflight: bool, home_ok: bool,
            machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...], err: SafeText) -> None:
    from pnpcam.machine.profile import load_profile
    from pnpcam.stream.facts import facts
    from pnpcam.stream.guards import by_file_line, guard_for
    from pnpcam.stream.preflight import preflight as run_preflight
    from pnpcam.stream.preflight import queries
    from pnpcam.stream.prepare import prepare
    from pnpcam.stream.resume import ResumeRefused, resume_point, start_conflict
    from pnpcam.stream.sense import sense_for
    from pnpcam.stream.streamer import StreamConfig, Streamer
    from pnpcam.stream.streamer import StreamJob as Job
    from pnpcam.verify.simulate import verify_program

    program, port = cmd.program, cmd.port
    interrupts = _Interrupts(err)
    with errors_to_exit(), interrupts.installed():  # a stop request while checking: nothing is sent
        if held_part is not None and not resume:
            raise StreamError("--held-part goes with --resume")
        if resume and from_move is not None:
            raise StreamError("give either --resume or --from-move, not both")
        if resume and restart:
            raise StreamError("give either --resume or --restart, not both")
        text = read_program(program)
        name = machine_for(program, text, machine)
        prof = load_profile(name, machines_dirs, dialects_dirs)
        if check_only and prof.serial.protocol != "char-count":
            raise StreamError(f"--check: machine {prof.name} ({prof.dialect.firmware}, {prof.serial.protocol} "
                              "protocol) has no check mode (GRBL's $C); nothing was sent — dry-run the program "
                              f"with `pnpcam verify {program}` instead")
        jpath = journal_path(program)
        sha = program_hash(text)
        plan: Plan | None = None
        if not no_verify:
            plan = read_plan(plan_path or plan_path_for(program),
                             "give --plan, or --no-verify to skip the safety check")
        moves_done = 0
        runs = 1
        position_lost = False
        kept_alarm = False  # the last run stopped at an alarm that keeps the position (GRBL ALARM:2)
        if resume:
            old = read_journal(jpath)
            try:
                rp = resume_point(old, str(jpath), sha, prof.name, held_part, prof.home_at_start)
            except ResumeRefused as exc:
                raise StreamError(f"{exc}. Next: {ways_text(old, prof.home_at_start, cmd)}") from exc
            moves_done, start = rp.moves_done, rp.from_move
            runs = old.runs + 1
            position_lost = old.position_lost
            kept_alarm = not position_lost and old.ended is not None and old.ended.reason == "alarm"
        else:
            if not restart and not check_only and jpath.exists():
                try:
                    old = read_journal(jpath)
                except StreamError as exc:
                    raise StreamError(f"{exc}. Where the job stands is unknown: check the structure by hand; if "
                                      f"it is at its start, run `{cmd.line(['--restart'])}`, else "
                                      f"`{cmd.line(['--restart', '--from-move', 'N'])}` with N the first move "
                                      "not done") from exc
                conflict = start_conflict(old, sha, from_move)
                if conflict is not None:
                    refuse_start(old, jpath, conflict, cmd, prof.home_at_start, from_move)
            start = from_move or 1
            moves_done = start - 1
        out = prepare(text, start, entry_lines(prof, text, start) if start > 1 else ())
        unguarded: frozenset[int] | None = None  # no proof: the blunt barriers
        n_guards = 0
        if plan is not None and start == 1:
            rep = verify_program(text, prof, plan, hazards=True)
            if not rep.ok:
                for v in rep.violations[:MAX_SHOWN]:
                    click.echo(str(v), err=True)
                raise VerifyError(f"{program}: {len(rep.violations)} violations — not streamed "
                                  f"(`pnpcam verify {program} --all-violations` lists them)")
            g = guard_for(prof, out, by_file_line(out, {h.line: h.guard for h in rep.hazards}))
            out, unguarded, n_guards = g.out, g.unguarded, sum(g.is_guard)
        elif plan is not None:
            rep = verify_resume(out, prof, plan, moves_done)
            g = guard_for(prof, out, {h.line - 1: h.guard for h in rep.hazards})
            out, unguarded, n_guards = g.out, g.unguarded, sum(g.is_guard)
        s = prof.serial
        cfg = StreamConfig(protocol=s.protocol, rx_buffer_bytes=s.rx_buffer_bytes, max_in_flight=s.max_in_flight,
                           checksums=s.checksums, timeout_s=timeout_s, startup_wait_s=startup_wait_s,
                           messages=prof.dialect.messages, stream_alone=prof.dialect.stream_alone,
                           link=prof.dialect.link, home=prof.dialect.home)
        jfile = JournalFile(jpath)
        journal = Journal(program=program.name, program_sha256=sha, machine=prof.name, n_moves=out.n_moves,
                          moves_done=moves_done, runs=runs, position_lost=position_lost)
        job = Job(out=out, facts=facts(out, prof, unguarded=unguarded), cells=cells_by_move(text), journal=journal,
                  write_journal=jfile.write, moves_before=moves_done,
                  recover=None if plan is None else make_recover(prof, plan, moves_done),
                  may_unlock=kept_alarm,
                  check_first=preflight and start == 1 and moves_done == 0,
                  confirm_home=_confirm_home(home_ok),
                  queries=queries(prof) if preflight else (),
                  judge=lambda answers: tuple((f.fatal, str(f)) for f in run_preflight(prof, text, answers)),
                  sense=sense_for(prof, out, facts(out, prof, unguarded=unguarded), plan, moves_done))
        from pnpcam.render.progress import Progress

        progress = Progress(move_estimates_s(plan, prof, out.n_moves, text), err, quiet=quiet,
                            start_move=start - 1)
        echo = (lambda m: None) if quiet else progress.message
        if interrupts():
            raise StreamError("stopped (interrupt or SIGTERM/SIGHUP) before the port was opened: nothing was sent, "
                              "the journal is as it was")
        ser = open_port(port, baud or s.baud, prof)
        try:
            streamer = Streamer(ser, cfg, lambda m: echo(f"  controller: {m}"), _ProgressFeed(progress),
                                interrupts=interrupts, interrupted_by=interrupts.source)
            if check_only:
                click.echo(f"checking {len(out.text)} lines ({out.n_moves} moves) in the controller's check "
                           f"mode at {port} (nothing moves)")
                res = streamer.check(out)
                click.echo(f"checked: the controller accepted all {res.lines_acked} lines, "
                           f"{_hms(res.elapsed_s)}")
                return
            guards = f", {n_guards} of them guard lines" if n_guards else ""
            click.echo(f"streaming {len(out.text)} lines{guards} (moves {start}..{out.n_moves}) to {port} "
                       f"({s.protocol}, {baud or s.baud} baud); journal {jpath}")
            try:
                res = streamer.stream(job)
            except StreamStopped as exc:
                progress.update(job.journal.moves_done, job.journal.moves_done)  # as the report says
                progress.finish()
                report_stop(exc, job.journal, cmd, prof.home_at_start)
                sys.exit(9)
            progress.finish()
        finally:
            jfile.close()
            with contextlib.suppress(OSError):
                ser.close()
        click.echo(f"done: {res.lines_acked} lines acknowledged, {res.moves_done} of {out.n_moves} moves placed, "
                   f"{_hms(res.elapsed_s)}" + (f", {res.retries} pick retr{'y' if res.retries == 1 else 'ies'}" if job.sense is not None else ""))
