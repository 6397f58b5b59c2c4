"""``pnpcam stream``: verified streaming with a journal, safe stops and ``--resume``.

The CLI side of :mod:`pnpcam.stream`: it parses the options, has the run assembled
(:func:`pnpcam.app.streaming.stream_session`), opens the port (leaving DTR as it is on close,
so the next open does not reset the board), installs the Ctrl-C handler (first press: stop
safely; second: feed hold now) and formats :class:`~pnpcam.errors.StreamStopped` into the
report a person reads, ending with the one command to run next.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import click

from pnpcam.app.streaming import (
    HELD_CHOICES,
    StreamRequest,
    move_estimates_s,
    stream_session,
)
from pnpcam.cli.common import (
    MAX_INDEX_OPTION,
    MAX_SEED_OPTION,
    dialects_dir_option,
    errors_to_exit,
    hms,
    machines_dir_option,
    say_violations,
)
from pnpcam.cli.stream_report import Command, SafeText, num, report_stop, with_ways
from pnpcam.cli.verify import program_machine
from pnpcam.errors import StreamError, StreamStopped, UnsafeProgram, UnsafeResume
from pnpcam.machine.profile import MachineProfile


def open_port(port: str, baud: int, prof: MachineProfile) -> Any:
    """Open ``port`` (a ``serial.Serial``) and clear HUPCL, so that closing it leaves DTR
    asserted: the next open does not pulse DTR, and an Arduino-class board is not reset by a
    resume (as ``stty -hupcl``)."""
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


def confirm_home(home_ok: bool) -> Callable[[str], bool]:
    """The operator's word that the machine may home: ``--home``, else a prompt on a terminal,
    else no."""
    def confirm(question: str) -> bool:
        if home_ok:
            return True
        if not sys.stdin.isatty():
            return False
        return click.confirm(f"\n{question}", default=False, err=True)

    return confirm


class Interrupts:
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


class ProgressFeed:
    """Feeds the streamer's progress callback into :class:`pnpcam.render.progress.Progress`."""

    def __init__(self, progress: Any) -> None:
        self.p = progress
        self.last = -1

    def __call__(self, done: int, n_moves: int, acked: int, n_lines: int) -> None:
        if done != self.last:
            self.last = done
            self.p.update(done, done)


@click.command("stream")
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


def _stream(cmd: Command, machine: str | None, baud: int | None, resume: bool, held_part: str | None,
            from_move: int | None, restart: bool, timeout_s: float, startup_wait_s: float, plan_path: Path | None,
            no_verify: bool, quiet: bool, check_only: bool, preflight: bool, home_ok: bool,
            machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...], err: SafeText) -> None:
    from pnpcam.machine.profile import load_profile
    from pnpcam.render.progress import Progress
    from pnpcam.stream.streamer import Streamer

    program, port = cmd.program, cmd.port
    interrupts = Interrupts(err)
    with errors_to_exit(), interrupts.installed():  # a stop request while checking: nothing is sent
        req = StreamRequest(resume, held_part, from_move, restart, plan_path, not no_verify, check_only, preflight,
                            timeout_s, startup_wait_s, confirm_home(home_ok))
        text, name = program_machine(program, machine)
        prof = load_profile(name, machines_dirs, dialects_dirs)
        try:
            session = stream_session(req, program, text, prof)
        except UnsafeResume as exc:
            say_violations(exc.violations, "  resume: ", err=True)
            raise
        except UnsafeProgram as exc:
            say_violations(exc.violations, err=True)
            raise
        except StreamError as exc:
            told = with_ways(exc, cmd)
            if told is exc:
                raise
            raise told from exc
        job, out, start, s = session.job, session.out, session.start, prof.serial
        progress = Progress(move_estimates_s(session.plan, prof, out.n_moves, text), err, quiet=quiet,
                            start_move=start - 1)
        echo = (lambda m: None) if quiet else progress.message
        if interrupts():
            raise StreamError("stopped (interrupt or SIGTERM/SIGHUP) before the port was opened: nothing was sent, "
                              "the journal is as it was")
        ser = open_port(port, baud or s.baud, prof)
        try:
            streamer = Streamer(ser, session.config, lambda m: echo(f"  controller: {m}"), ProgressFeed(progress),
                                interrupts=interrupts, interrupted_by=interrupts.source)
            if check_only:
                click.echo(f"checking {len(out.text)} lines ({out.n_moves} moves) in the controller's check "
                           f"mode at {port} (nothing moves)")
                res = streamer.check(out)
                click.echo(f"checked: the controller accepted all {res.lines_acked} lines, "
                           f"{hms(res.elapsed_s)}")
                return
            n_guards = session.n_guards
            guards = f", {n_guards} of them guard lines" if n_guards else ""
            click.echo(f"streaming {len(out.text)} lines{guards} (moves {start}..{out.n_moves}) to {port} "
                       f"({s.protocol}, {baud or s.baud} baud); journal {session.journal_path}")
            try:
                res = streamer.stream(job)
            except StreamStopped as exc:
                progress.update(job.journal.moves_done, job.journal.moves_done)  # as the report says
                progress.finish()
                report_stop(exc, job.journal, cmd, prof.home_at_start)
                sys.exit(9)
            progress.finish()
        finally:
            session.journal_file.close()
            with contextlib.suppress(OSError):
                ser.close()
        click.echo(f"done: {res.lines_acked} lines acknowledged, {res.moves_done} of {out.n_moves} moves placed, "
                   f"{hms(res.elapsed_s)}" + (f", {res.retries} pick retr{'y' if res.retries == 1 else 'ies'}" if job.sense is not None else ""))
