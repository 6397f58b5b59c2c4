"""The operator's paths through a stop (issue 20), shared by tests/test_stream_operator.py and
scripts/stream_faults.py.

A scenario streams a small job to a fake controller (GRBL, Marlin, Klipper on a pty), injects
one fault on the first run, and then does what an operator does: reads the report, takes the
command in backticks after ``next:`` **verbatim** (``shlex.split``; after a replug only the
port's name is the new pty's, as the OS would keep it), looks at the machine to choose between
two ways when a part was held (the part at its place cell: the ``place cell`` way; in the
gripper, fallen or never picked: put back at its pick cell), homes by hand when the report says
so — and runs it, until the job ends.  Where the report is gone (``kill -9``, a closed terminal)
the operator runs the command from the shell history again.

Each run's executed events (motion as it really ended, vacuum switches, homing) are replayed by
the dry-run verifier from the world the operator left; the outcome counts parts lost or doubled
(a run whose motion leaves no job state, or a job that does not end placed), collisions, motion
that started while the controller's position was lost (after a power-up or reset, before
homing), hangs (a run longer than a clean one plus the timeout plus 2 s, plus 0.5 s for a loaded machine), printed commands that
failed (refused, or ending in a traceback) and tracebacks.  The overlapped-motion margins
(``motion.side_margin_mm``: a comfort gap above columns, not a collision) are not counted.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shlex
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from click.testing import CliRunner
from fake_controllers import Event, FakeController, Faults
from jobs import guarded, tiny_job
from replay import executed_gcode

from pnpcam.cli import main
from pnpcam.job import Job
from pnpcam.machine.profile import MachineProfile, load_profile
from pnpcam.plan.planner import plan_to_dict
from pnpcam.stream.journal import Journal, journal_path, read_journal
from pnpcam.stream.recovery import world_after
from pnpcam.verify.simulate import WorldPair, verify_program

TIMEOUT_S = 2.0
SLACK_S = 0.5  # a shared, loaded machine: a run is a hang past a clean one + the timeout + 2 s + this
TIME_SCALE = 0.0005
FIRMWARES = ("grbl", "marlin", "klipper")
MACHINE = {"grbl": "grbl-home", "marlin": "marlin-xyz", "klipper": "klipper-gantry"}
QUERIES = {"grbl": 3, "marlin": 2, "klipper": 0}  # pre-flight queries counted before the program ($$ $# $G; M503 M211)
SIGNALS = {"sigint": signal.SIGINT, "double-sigint": signal.SIGINT, "sigterm": signal.SIGTERM,
           "sighup": signal.SIGHUP, "kill-9": signal.SIGKILL}
COMMON = ("error", "reset", "power-cycle", "port-loss", "silence", "garbage", "sigint", "double-sigint", "sigterm",
          "sighup", "kill-9", "set-down-reset", "rerun")
KINDS: dict[str, tuple[str, ...]] = {
    "grbl": (*COMMON, "alarm", "noise-bf", "noise-no-bf"),
    "marlin": (*COMMON, "alarm", "noise", "reboot", "stale-resend"),
    "klipper": (*COMMON, "noise"),
}
GRBL_HOME = 'extends = "grbl-gantry"\n[machine]\nname = "grbl-home"\n[motion]\nhome_at_start = true\n'
REPLAY = {"grbl": "grbl-gantry", "marlin": "marlin-xyz", "klipper": "klipper-replay"}  # same machines, not homing:
KLIPPER_REPLAY = 'extends = "klipper-gantry"\n[machine]\nname = "klipper-replay"\n[motion]\nhome_at_start = false\n'


@dataclass
class Outcome:
    """What one scenario did (see the module doc)."""

    firmware: str
    kind: str
    where: float
    runs: int = 0
    parts: list[str] = field(default_factory=list)  # parts lost or doubled, wrong worlds
    collisions: list[str] = field(default_factory=list)
    unhomed: int = 0
    hangs: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)  # printed commands that did not work
    tracebacks: int = 0
    log: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.parts or self.collisions or self.unhomed or self.hangs or self.failed or self.tracebacks)

    def summary(self) -> str:
        return (f"{self.firmware}/{self.kind}@{self.where:.2f}: runs {self.runs}, parts {self.parts}, collisions "
                f"{self.collisions}, unhomed {self.unhomed}, hangs {self.hangs}, failed {self.failed}, tracebacks "
                f"{self.tracebacks}\n" + "\n".join(self.log))


@cache
def _homing_profile_dir() -> Path:
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="pnpcam-machines-"))
    (d / "grbl-home.toml").write_text(GRBL_HOME)
    (d / "klipper-replay.toml").write_text(KLIPPER_REPLAY)
    return d


def profile(firmware: str) -> MachineProfile:
    return load_profile(MACHINE[firmware], (_homing_profile_dir(),))


@cache
def job_for(firmware: str) -> Job:
    if firmware != "grbl":
        return tiny_job(MACHINE[firmware])
    from conftest import tiny_pair

    from pnpcam.job import build_job
    from pnpcam.plan.planner import plan
    from pnpcam.plan.scene import SceneOptions, make_scene

    prof = profile("grbl")
    src, dst = tiny_pair()
    scene = make_scene(src, dst, SceneOptions(stock=prof.stock, pitch_mm=prof.part_mm))
    return build_job(plan(scene, "los"), prof, ("tiny test job",))


@cache
def code_lines(firmware: str) -> tuple[str, ...]:
    job = job_for(firmware)
    return tuple(guarded(job.program.text, profile(firmware), job.plan).out.text)


def _after_home(events: list[Event]) -> list[Event]:
    homes = [i for i, e in enumerate(events) if e.kind == "home"]
    return events[homes[-1] + 1:] if homes else events


def replay(events: list[Event], firmware: str, m0: int, m1: int) -> tuple[list[str], list[str]]:
    """(collisions, other violations) of ``events`` from the world after ``m0`` moves to the
    world after ``m1`` moves."""
    job, prof = job_for(firmware), load_profile(REPLAY[firmware], (_homing_profile_dir(),))
    s = job.plan.sequence
    w0 = world_after(job.plan.world_initial(), s.picks, s.places, m0)
    w1 = world_after(job.plan.world_initial(), s.picks, s.places, m1)
    joined = (int(s.places[m0 - 1][0]), int(s.places[m0 - 1][1])) if m0 else None
    rep = verify_program(executed_gcode(_after_home(events), prof, skip_preamble_off=True), prof, WorldPair(w0, w1), joined_from=joined)
    hits = [str(v) for v in rep.violations if "sweeps" in v.reason or "envelope" in v.reason]
    return hits, [str(v) for v in rep.violations if str(v) not in hits]


def unread_bytes(fake: FakeController) -> int:
    """Bytes a client wrote to the port that the controller has not read yet (``FIONREAD`` on
    the pty's master side: what a process wrote before it died stays readable)."""
    try:
        return int(struct.unpack("i", fcntl.ioctl(fake.master, termios.FIONREAD, b"\0\0\0\0"))[0])
    except OSError:
        return 0


def settled(fake: FakeController) -> bool:
    """The machine has stopped by itself: nothing left to read, parse, queue or run (a pnpcam
    killed after it wrote a line leaves that line on its way: a real controller still runs it,
    so the operator looks once it has — under load the fake's thread may not have read it yet;
    GRBL's critical alarm runs nothing it holds until a reset, which empties the buffer:
    protocol.c, serial_reset_read_buffer() in main.c)."""
    if fake._critical:  # GRBL's critical alarm runs nothing until a reset, which empties the buffer
        return not fake.planner and fake.state != "Run"
    return (not fake.planner and not fake._rx and not fake._queue and fake.state != "Run"
            and not unread_bytes(fake))


def hand_home(fake: FakeController) -> None:
    """The operator homes the machine and sets the work offset by hand: the controller's idea
    of the position is true again (as after a homing cycle at machine zero)."""
    with fake._mx:
        fake.mpos = (0.0, 0.0, 0.0)
        fake._bo = (0.0, 0.0, 0.0)
        if hasattr(fake, "_gc_pos"):
            fake._gc_pos = (0.0, 0.0, 0.0)
        fake._homed = set("XYZ")
        fake.position_lost = False
        if fake.state == "Alarm":
            fake.state = "Idle"
        fake._log("home", "by hand")


def first_faults(kind: str, k: int, firmware: str, fake_ref: list[FakeController], sc: Any) -> Faults:
    """The fault of ``kind`` at received line ``k`` (``trigger(n)`` is called as each line starts
    executing, for the signals)."""
    if kind in SIGNALS:
        return Faults()
    simple = {"error": "error_at", "reset": "reset_at", "power-cycle": "power_cycle_at", "port-loss": "port_loss_at",
              "silence": "silent_after", "garbage": "garbage_at", "reboot": "reboot_at",
              "stale-resend": "stale_resend_at", "noise": "noise_at", "noise-bf": "noise_at",
              "noise-no-bf": "noise_at", "rerun": "error_at"}
    if kind in simple:
        f = Faults()
        setattr(f, simple[kind], k)  # the one field this kind arms
        return f
    if kind == "alarm":
        return Faults(alarm_at=k) if firmware == "grbl" else Faults(kill_at=k)
    if kind == "set-down-reset":  # an error in the carry, then a brown-out as pnpcam's set-down moves
        code, off = code_lines(firmware), QUERIES[firmware]

        def setdown(n: int, line: str) -> bool:
            rec = fake_ref[0].received
            i = n - 1 - off
            return (n > sc.k and line.split()[:1] in (["G0"], ["G1"]) and 0 <= n - 1 < len(rec)
                    and (i >= len(code) or rec[n - 1] != code[i]))
        return Faults(error_at=k, reset_when=setdown)
    raise ValueError(kind)


def carry_k(firmware: str, where: float) -> int:
    """A received-line number inside a carry (for the set-down reset)."""
    from pnpcam.stream.facts import facts

    job, prof = job_for(firmware), profile(firmware)
    g = guarded(job.program.text, prof, job.plan)
    f = facts(g.out, prof, unguarded=g.unguarded)
    carries = [i for i in range(len(g.out.text)) if f.held[i] and f.kind[i] == "motion"]
    return QUERIES[firmware] + 1 + carries[int(where * (len(carries) - 1))]


def parse_ways(text: str) -> list[str]:
    """The ways of a report (after ``next:``) or of a refusal (after ``To carry it on:``)."""
    if "To carry it on:" in text:
        part = text.split("To carry it on:", 1)[1].split(". Or, if the structure", 1)[0]
    elif "next:" in text:
        part = text.split("next:", 1)[1].split("\n", 1)[0]
    elif "Next:" in text:
        part = text.split("Next:", 1)[1].split("\n", 1)[0]
    else:
        return []
    return part.split("; or ")


@dataclass
class _Run:
    code: int
    out: str
    wall_s: float
    traceback: bool


class Scenario:
    """One fault kind at one position on one firmware, followed to the end (see module doc)."""

    def __init__(self, firmware: str, kind: str, where: float, tmp: Path) -> None:
        self.firmware, self.kind, self.where, self.tmp = firmware, kind, where, tmp
        self.o = Outcome(firmware, kind, where)
        self.job = job_for(firmware)
        self.n = self.job.plan.n_moves
        self.prog = tmp / "job.gcode"
        self.prog.write_text(self.job.program.text)
        (tmp / "job.plan.json").write_text(json.dumps(plan_to_dict(self.job.plan)))
        self.mdir = tmp / "machines"
        self.mdir.mkdir(exist_ok=True)
        (self.mdir / "grbl-home.toml").write_text(GRBL_HOME)
        self.proc: subprocess.Popen[bytes] | None = None
        self._arm: tuple[str, int] | None = None  # a GRBL fault armed once streaming starts (after $C)
        self.k = 0
        self._tty: int | None = None
        self.lost_at_motion = 0
        self.t_fault: float | None = None
        # the operator took the part out of the gripper (the report said to): the vacuum output
        # may still be on, but a vacuum-off before the next pick drops nothing
        self.emptied = False

    # -- the fake ------------------------------------------------------------------------
    def _recorder(self, trigger_k: int | None) -> Any:
        def on_execute(n: int, line: str) -> None:
            fake = self.fake
            if self._arm is not None and not fake.check_mode:  # GRBL: the check-mode pass is over
                name, k = self._arm
                self._arm = None
                self.k = max(k, len(fake.received) + 1)
                setattr(fake.faults, name, self.k)
            if fake.position_lost and line.split()[:1] in (["G0"], ["G1"], ["G2"], ["G3"]):
                self.lost_at_motion += 1
            if trigger_k is not None and n == trigger_k and self.t_fault is None:
                self.t_fault = time.monotonic()
                self._signal()
        return on_execute

    def _signal(self) -> None:
        p = self.proc
        if p is None:
            return
        sig = SIGNALS[self.kind]
        if self.kind == "sighup" and self._tty is not None:
            with contextlib.suppress(OSError):
                os.close(self._tty)  # the terminal window closes
            self._tty = None
        fake = self.fake
        n_rt, n_rx = len(fake.realtime), len(fake.received)  # called under the fake's lock
        with contextlib.suppress(ProcessLookupError):
            os.kill(p.pid, sig)
        if self.kind == "double-sigint":
            def stopping(f: FakeController) -> bool:
                # pnpcam took the first Ctrl-C: its stop began (GRBL's feed hold, Marlin/Klipper's M400);
                # a press before that may merge with the first (CPython runs a handler once for
                # signals that arrive together), one after the run ends finds no handler
                return "!" in f.realtime[n_rt:] or any("M400" in x for x in f.received[n_rx:])

            def again() -> None:
                fake.wait(stopping, timeout_s=5.0)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGINT)
            threading.Thread(target=again, daemon=True).start()

    # -- running a command -----------------------------------------------------------------
    def _invoke(self, args: list[str], subprocess_run: bool) -> _Run:
        t0 = time.monotonic()
        if not subprocess_run:
            limit = clean_wall_s(self.firmware, False) + TIMEOUT_S + 2.0 + 3.0 if self.kind != "clean" else 60.0
            watchdog = threading.Timer(limit, self._break_hang)
            watchdog.start()
            try:
                r = CliRunner().invoke(main, args[1:])
            finally:
                watchdog.cancel()
            tb = r.exception is not None and not isinstance(r.exception, SystemExit)
            return _Run(r.exit_code, r.output, time.monotonic() - t0, tb or "Traceback" in r.output)
        self._tty = None
        if self.kind == "sighup":
            master, slave = os.openpty()
            self._tty = master
            self.proc = subprocess.Popen([sys.executable, "-m", "pnpcam", *args[1:]], stdin=subprocess.DEVNULL,
                                         stdout=slave, stderr=slave)
            os.close(slave)
            chunks: list[bytes] = []

            def drain() -> None:
                while True:
                    try:
                        b = os.read(master, 4096)
                    except OSError:
                        return
                    if not b:
                        return
                    chunks.append(b)
            threading.Thread(target=drain, daemon=True).start()
            code = self._wait()
            with contextlib.suppress(OSError):
                if self._tty is not None:
                    os.close(self._tty)
            out = b"".join(chunks).decode(errors="replace")
        else:
            self.proc = subprocess.Popen([sys.executable, "-m", "pnpcam", *args[1:]], stdin=subprocess.DEVNULL,
                                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
            try:
                data, _ = self.proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                data, _ = self.proc.communicate()
                self.o.hangs.append("a run did not end in 60 s")
            code = self.proc.returncode
            out = data.decode(errors="replace")
        self.proc = None
        return _Run(code, out, time.monotonic() - t0, "Traceback" in out)

    def fix_halt(self) -> None:
        """What the operator does to a controller that halted and waits for them: Marlin after
        kill() (the reset button: a power-up), Klipper after a shutdown (FIRMWARE_RESTART in
        its console)."""
        f = self.fake
        with f._mx:
            if f.kind == "klipper" and f.state == "Shutdown":
                f.state = "Idle"
                f.send("// Klipper state: Ready")
            elif f.kind == "marlin" and f._killed:
                f._power_up("reset-button")

    def _break_hang(self) -> None:
        """A run that hangs: record it and pull the cable (the port disappears) to end it."""
        self.o.hangs.append("a run hung: ended by pulling the port")
        with self.fake._mx:
            self.fake._lose_port()

    def _wait(self) -> int:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            self.o.hangs.append("a run did not end in 60 s")
            return -9

    def _command(self, text: str) -> list[str]:
        args = shlex.split(text)
        if "--port" in args:  # after a replug: the same port, by the OS's name for it
            args[args.index("--port") + 1] = self.fake.path
        return args

    # -- the operator ----------------------------------------------------------------------
    def truth(self, events: list[Event], m0: int, jr: Journal | None) -> tuple[int, bool] | None:
        """(moves placed in the world now, a part of the next move is out of its cells — carried
        or fallen), or None when the run's motion leaves no job state (parts lost or doubled)."""
        first_on = next((k for k, e in enumerate(events) if e.kind == "vacuum_on"), len(events))
        dropped = any(e.kind == "vacuum_off" and e.cause and not (self.emptied and k < first_on)
                      for k, e in enumerate(events))
        carried = self.fake.vacuum or dropped
        if carried:
            hits, _ = replay(events, self.firmware, m0, m0)
            self.o.collisions += hits
            if jr is None or jr.held_part is None:
                self.o.parts.append("a part is carried or fell, and the journal names none")
                return None
            return jr.held_part.move - 1, True
        for m in range(m0, self.n + 1):
            hits, other = replay(events, self.firmware, m0, m)
            other = [v for v in other if "within motion.side_margin_mm" not in v]  # a margin, not a part
            if not hits and not other:
                return m, False
        hits, other = replay(events, self.firmware, m0, m0)
        self.o.collisions += hits
        self.o.parts.append(f"run {self.o.runs}: the executed motion leaves no job state ({(hits + other)[:2]})")
        return None

    def choose(self, text: str, m_true: int, jr: Journal | None) -> str | None:
        """The way the operator takes (its text), from what they see."""
        ways = parse_ways(text)
        if not ways:
            return None
        if len(ways) == 1:
            return ways[0]
        hp = jr.held_part if jr is not None else None
        if hp is None or m_true not in (hp.move - 1, hp.move):
            return None  # what the operator sees is neither way (e.g. the machine ran on past the part)
        want = "at its place cell" if m_true == hp.move else "back at its pick cell"
        pick = [w for w in ways if want in w]
        return pick[0] if pick else None

    def run(self) -> Outcome:
        fw, kind = self.firmware, self.kind
        settings: dict[int, float] | None = {10: 3 if kind == "noise-bf" else 1} if kind.startswith("noise-") else None
        lines = code_lines(fw)
        k = (carry_k(fw, self.where) if kind == "set-down-reset"
             else QUERIES[fw] + 1 + int(self.where * (len(lines) - 1)))
        fake_ref: list[FakeController] = []
        self.k = k
        faults = first_faults(kind, k, fw, fake_ref, self)
        if fw == "grbl":  # GRBL's check-mode pass counts lines too: the fault is for the streaming
            for name in ("error_at", "garbage_at", "port_loss_at", "silent_after", "noise_at"):
                if getattr(faults, name) is not None:
                    self._arm = (name, getattr(faults, name))
                    setattr(faults, name, None)
        self.fake = FakeController(fw, faults, time_scale=TIME_SCALE, settings=settings)
        fake_ref.append(self.fake)
        faults.on_execute = self._recorder(k if kind in SIGNALS else None)
        self.fake.start()
        try:
            self._follow(k)
        finally:
            self.fake.close()
            self.o.unhomed = self.lost_at_motion
        return self.o

    def _follow(self, k: int) -> None:
        fw, kind = self.firmware, self.kind
        first = ["pnpcam", "stream", str(self.prog), "--port", self.fake.path, "--startup-wait", "0",
                 "--timeout", f"{TIMEOUT_S:g}", "-q", *(["--machines-dir", str(self.mdir)] if fw == "grbl" else [])]
        cmd = first
        m0 = 0
        base = clean_wall_s(fw, kind in SIGNALS)
        for run in range(1, 7):
            self.o.runs = run
            n0 = len(self.fake.executed)
            sent0 = len(self.fake.received)
            r = self._invoke(cmd, subprocess_run=run == 1 and kind in SIGNALS)
            self.o.log.append(f"$ {shlex.join(cmd)}\n  -> exit {r.code} ({r.wall_s:.2f} s)\n" +
                              "\n".join("  | " + x for x in r.out.strip().splitlines()[-8:]))
            if r.traceback:
                self.o.tracebacks += 1
                if run > 1:
                    self.o.failed.append(f"run {run}: traceback")
            if r.wall_s > base + TIMEOUT_S + 2.0 + SLACK_S:
                self.o.hangs.append(f"run {run}: {r.wall_s:.1f} s (a clean run {base:.1f} s)")
            jp = journal_path(self.prog)
            jr = read_journal(jp) if jp.exists() else None
            if run == 1:  # the fault is over: the operator waits for the machine to stop and fixes the cause
                for _ in range(2):  # twice, 50 ms apart: bytes a dead writer left reach the master side late
                    self.fake.wait(settled, timeout_s=10)
                    time.sleep(0.05)
                self.fake.faults = Faults(on_execute=self._recorder(None))
                if kind == "port-loss" and self.fake.port_lost:
                    self.fake.replug()
                if kind == "silence":
                    self.fake.unmute()
                self.fix_halt()
            events = list(self.fake.executed)[n0:]
            if run > 1 and r.code not in (0, 9):
                self.o.failed.append(f"run {run}: exit {r.code}")
                return
            if r.code == 0:
                t = self.truth(events, m0, jr)
                if t is not None and t != (self.n, False):
                    self.o.parts.append(f"the job ended with {t[0]} of {self.n} moves placed")
                return
            if run > 1 and len(self.fake.received) == sent0 and "To carry it on:" not in r.out:
                self.o.failed.append(f"run {run}: refused: {r.out.strip().splitlines()[-1][:300]}")
                return
            t = self.truth(events, m0, jr)
            if t is None:
                return
            m_true, _out_of_cells = t
            text = r.out
            if run == 1 and kind in ("kill-9", "sighup", "rerun"):
                # the report is gone (or not read): the command from the shell history again
                if jr is not None and (jr.state == "done" or (jr.held_part is None and jr.moves_done >= self.n)):
                    if m_true != self.n:
                        self.o.parts.append(f"the journal says complete, {m_true} of {self.n} placed")
                    return
                sent_before = len(self.fake.received)
                n0 = len(self.fake.executed)
                r2 = self._invoke(first, False)
                self.o.log.append(f"$ {shlex.join(first)}  (from the shell history)\n  -> exit {r2.code}\n"
                                  + "\n".join("  | " + x for x in r2.out.strip().splitlines()[-4:]))
                if m_true > 0 or (jr is not None and jr.held_part is not None):
                    if r2.code != 9 or len(self.fake.received) != sent_before or "To carry it on:" not in r2.out:
                        self.o.parts.append("a plain re-run of an unfinished job was not refused")
                        return
                    text = r2.out
                else:  # nothing was built: a plain re-run is the right thing
                    if r2.code == 0:
                        t2 = self.truth(list(self.fake.executed)[n0:], 0, None)
                        if t2 != (self.n, False):
                            self.o.parts.append("the re-run did not place every part once")
                        return
                    text = r2.out
            way = self.choose(text, m_true, jr)
            self.emptied = "take it out of the gripper" in text  # what the operator does first
            if way is None:
                self.o.failed.append(f"run {run}: no way on for what the operator sees ({m_true} placed): "
                                     f"{text.strip().splitlines()[-1][:300]}")
                return
            got = re.findall(r"`([^`]+)`", way)
            if not got:
                if m_true != self.n or "complete" not in way:
                    self.o.failed.append(f"run {run}: '{way}' but {m_true} of {self.n} placed")
                return
            if "by hand" in way:
                hand_home(self.fake)
            cmd = self._command(got[0])
            m0 = m_true
        self.o.failed.append("the job did not end in 6 runs")


_CLEAN: dict[tuple[str, bool], float] = {}


def clean_wall_s(firmware: str, subprocess_run: bool) -> float:
    """Wall seconds of a fault-free run of the job (a subprocess also imports pnpcam)."""
    key = (firmware, subprocess_run)
    if key not in _CLEAN:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            s = Scenario(firmware, "error", 0.0, Path(d))
            fake = FakeController(firmware, None, time_scale=TIME_SCALE)
            fake.start()
            s.fake = fake
            s.kind = "clean"
            try:
                args = ["pnpcam", "stream", str(s.prog), "--port", fake.path, "--startup-wait", "0", "--timeout",
                        f"{TIMEOUT_S:g}", "-q", "--machines-dir", str(s.mdir)]
                _CLEAN[key] = s._invoke(args, subprocess_run).wall_s
            finally:
                fake.close()
    return _CLEAN[key]


def run_scenario(firmware: str, kind: str, where: float, tmp: Path) -> Outcome:
    return Scenario(firmware, kind, where, tmp).run()
