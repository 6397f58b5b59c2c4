"""Fake controllers on a real pseudo-terminal, speaking GRBL 1.1, Marlin 2 and Klipper serial
protocols, with a simulated machine behind them and injectable faults.

The fake owns the pty master; the code under test opens the slave path like a serial port.  The
fake does not keep the slave open, so it sees the client open and close the port (on Linux a read
of the master gives EIO while no slave is open) and can model what a real board does then: a
USB-serial board resets when DTR is asserted on open; closing a port whose termios has HUPCL set
drops DTR, so the next open resets it again, while a port closed with HUPCL cleared leaves DTR
asserted and the board running (``reset_on_open``).

The machine runs in simulated time: each planner block moves in a straight line at constant
speed (G0 at the rapid rate ``$110-$112``, G1 at F, each axis capped at its rate), its duration
in machine seconds multiplied by ``time_scale`` (real seconds per machine second) with at least
``min_block_s`` per block, so acknowledgement runs ahead of execution as on the real boards, but
a test job runs in milliseconds.

What each fake models, with the source it follows:

* GRBL 1.1h (gnea/grbl): serial.c (128-byte RX ring, realtime bytes ``?`` ``!`` ``~`` 0x18 taken
  out in the ISR), protocol.c (one line at a time; ok for an empty line; auto cycle start when
  the RX buffer runs dry or the planner is full; a completed feed hold suspends the main loop,
  so nothing more is parsed until ``~``), planner.c (16-slot ring = 15 blocks; the executing
  block keeps its slot), gcode.c (M3/M4/M5, M8/M9 synchronise only when the state changes;
  G4, G10, G92, a G54-G59 change and M2/M30 wait for the planner to empty; M2/M30 end with
  ``[MSG:Pgm End]``), motion_control.c (mc_reset: spindle and coolant off at once; a reset in
  a motion state or during a hold's deceleration raises ALARM:3), limits.c (soft limits: hold,
  then reset, ALARM:2, position kept; hard limit ALARM:1), main.c (power-up: position zeroed,
  Alarm with ``[MSG:'$H'|'$X' to unlock]`` when homing is enabled; soft reset keeps the state),
  system.c (``$$ $# $G $C $X $H $I $N $x=``), report.c (status report fields, WCO/Ov refresh
  counters, Hold:0 = hold complete, Hold:1 = decelerating).
* Marlin 2 and Klipper: see :class:`FakeController` methods ``_marlin_main`` / ``_klipper_main``.

Attributes a test reads: ``received`` (code lines as the controller took them), ``executed``
(:class:`Event` list), ``realtime``, ``lost``, ``overflow``, ``max_buffered_bytes``, ``vacuum``,
``state``, ``position_mm`` (physical tip position in work coordinates), ``position_lost``; with a
:class:`Grip` (the vacuum switch, issue 23) ``gripping``, ``vacuum_ons``, ``releases`` (each
program vacuum-off: where, and whether a part was held), ``parts_placed`` and ``drops``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import math
import os
import re
import select
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, field

Vec = tuple[float, float, float]
Gen = Generator[None, None, None]

BANNER = "Grbl 1.1h ['$' for help]"
# usable planner blocks: GRBL and Marlin keep one slot of their 16-block ring empty (planner.h
# is_full(): tail == next(head)); Klipper's lookahead is bounded by buffered time instead
PLANNER_BLOCKS = {"grbl": 15, "marlin": 15, "klipper": 10_000}
RX_BYTES = 128  # GRBL RX_BUFFER_SIZE: a ring of 128 holds 127 bytes

# machines/grbl-gantry.toml's comments; the rest GRBL 1.1 defaults.h (generic)
GRBL_SETTINGS: dict[int, float] = {
    0: 10, 1: 255, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 3, 11: 0.010, 12: 0.002, 13: 0,
    20: 1, 21: 0, 22: 1, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000.0, 31: 0.0, 32: 0,
    100: 250.0, 101: 250.0, 102: 250.0, 110: 6000.0, 111: 6000.0, 112: 1800.0,
    120: 500.0, 121: 500.0, 122: 200.0, 130: 800.0, 131: 800.0, 132: 300.0,
}
_INT_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 32}


@dataclass
class Faults:
    """Faults to inject; ``n`` counts received code lines (1-based; empty lines and, for
    Marlin, ``M110`` not counted)."""

    error_at: int | None = None  # answer error:<error_code> (Klipper: !!) to the n-th line; not executed
    error_code: int = 20
    alarm_at: int | None = None  # GRBL: hard limit ALARM:1 as the n-th line starts executing
    reset_at: int | None = None  # spontaneous reset (brown-out) as the n-th line starts executing
    silent_after: int | None = None  # after the n-th line: nothing more is sent; execution goes on
    garbage_at: int | None = None  # the answer to the n-th line arrives garbled (b"o\xfek")
    port_loss_at: int | None = None  # the port disappears (master closed) when the n-th line arrives
    on_execute: Callable[[int, str], None] | None = None  # called as each line starts executing
    boot_s: float = 0.0  # input lost for this long after power-up (and after a DTR reset)
    eeprom_s: float = 0.0  # GRBL: an EEPROM write (G10, G28.1, G30.1, $x=) stops serial RX this long
    # Marlin
    reboot_at: int | None = None  # the board reboots as the n-th line starts executing
    bogus_resend_at: int | None = None  # on receiving line n: "Resend: k" for an acknowledged line
    error_no_resend_at: int | None = None  # on line n: an Error: about the line number, no Resend
    kill_at: int | None = None  # "Error:Printer halted. kill() called!" instead of the n-th ok
    corrupt: set[int] = field(default_factory=set)  # garble the n-th raw numbered line (noise)
    busy_every: int | None = None  # "echo:busy: processing" before every n-th ok
    unknown: set[str] = field(default_factory=set)  # command words this build lacks (skipped)
    stale_resend_at: int | str | None = None  # on receiving line n (or the first line whose code, number and
    #   checksum aside, is this text, e.g. "M400": pnpcam's drain): an Error/Resend/ok group asking again for
    #   the last line taken, already acknowledged (a late answer to noise on an earlier line); the line is then taken
    # the fault matrix of issue 20
    power_cycle_at: int | None = None  # the board is switched off and on as the n-th line starts executing:
    #   motion stops, outputs off, position lost; GRBL with $22=1 boots into the homing lock (main.c
    #   HOMING_INIT_LOCK): banner, "[MSG:'$H'|'$X' to unlock]", Alarm, every G-code line error:9 until $H/$X
    reset_when: Callable[[int, str], bool] | None = None  # a spontaneous reset (brown-out) as a line for
    #   which this is true starts executing, e.g. pnpcam's own set-down after a stop (any line, counted or not)
    noise_at: int | None = None  # from the arrival of the n-th line: line noise — every ok garbled and an
    #   unreadable line every noise_every_s; status reports stay readable (with Bf: only when $10 has bit 2,
    #   GRBL report.c: $10=1 reports MPos without the buffer field); set noise_at None to end it
    noise_every_s: float = 0.01
    stray: str | None = None  # while silent (silent_after): this one line still gets out (a stray "echo:…",
    #   "//…" or garbage), first stray_after_s after the silence began, then every stray_every_s (None: once)
    stray_after_s: float = 0.0
    stray_every_s: float | None = None
    check_bare_ok: bool = False  # GRBL: $C answered with a bare "ok" (no [MSG:Enabled] / [MSG:Disabled], as
    #   builds with messages off and clones); the mode is entered and left all the same
    # legacy spellings (answer-time faults of the first fake), mapped onto the above
    alarm_after: int | None = None  # = alarm_at n+1
    reset_after: int | None = None  # = reset_at n+1

    def __post_init__(self) -> None:
        if self.alarm_after is not None and self.alarm_at is None:
            self.alarm_at = self.alarm_after + 1
        if self.reset_after is not None and self.reset_at is None:
            self.reset_at = self.reset_after + 1


@dataclass
class Grip:
    """A vacuum switch over a modelled grip (issue 23).  The n-th vacuum-on (1-based, counting
    every switch-on, retries included) grips its part unless ``fails(n)``; a held part drops
    when the motion of received line n ends and ``drop_when(n, line)``; with ``silent`` the switch
    never reports (GRBL: no ``Pn:`` field, ever; Marlin ``M119`` and Klipper ``QUERY_BUTTON``:
    no line for the input).  The switch reads active while a part is held (``active_when_held``;
    False: the opposite wiring).  Inputs: GRBL the probe (``Pn:P``, report.c), Marlin
    ``z_probe`` (endstops.cpp M119), Klipper the ``[gcode_button vacuum]`` (gcode_button.py)."""

    fails: Callable[[int], bool] = lambda n: False
    drop_when: Callable[[int, str], bool] | None = None
    silent: bool = False
    active_when_held: bool = True


@dataclass(frozen=True)
class Event:
    """One thing the machine did.

    Attributes:
        kind: ``motion``, ``vacuum_on``, ``vacuum_off``, ``dwell``, ``home``, ``reset``,
            ``alarm`` or ``other``.
        line: for motion the normalised absolute move to where it really ended
            (``G0 X.. Y.. Z..`` / ``G1 X.. Y.. Z.. F..``, work coordinates, mm, mm/min);
            otherwise the command line or the alarm/reset text.
        wpos_mm: physical tip position after the event, work coordinates (G54+G92), mm.
        vacuum: vacuum output after the event.
        t_s: ``time.monotonic()`` when it happened.
        n: the received line (1-based) it belongs to, 0 if none.
        cause: why a vacuum_off/reset/alarm happened when not commanded (``reset``,
            ``alarm``, ``brown-out``, ``dtr``, ``power-cycle``, ``soft-limit``, ``reboot``…).
    """

    kind: str
    line: str
    wpos_mm: Vec
    vacuum: bool
    t_s: float
    n: int = 0
    cause: str = ""


@dataclass
class _Block:
    n: int
    rapid: bool
    start: Vec  # physical machine position, mm
    target: Vec
    feed_mm_min: float
    real_s: float
    accel_mm_s2: float
    started: bool = False
    programmed_mm_min: float = 0.0  # F as programmed (feed_mm_min: the rate it runs at)
    action: tuple[str, Callable[[], object] | None] | None = None  # Klipper SET_PIN / G4 in the queue


class _Abort(Exception):
    """The controller reset under the running main loop (GRBL's sys.abort)."""


def _fmt(v: float) -> str:
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _axes(v: Vec) -> str:
    return ",".join(f"{c:.3f}" for c in v)


def _add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")


class FakeController(threading.Thread):
    """A controller on a pty; ``kind`` is ``grbl``, ``marlin`` or ``klipper``.

    Args:
        kind: the firmware.
        faults: faults to inject.
        line_delay_s: extra real time the parser spends on each line.
        time_scale: real seconds per machine second of motion, dwell and homing.  The default
            runs a 3.6 h job in 0.13 s (acknowledgement still runs ahead of execution by up to
            the planner's 15 blocks); tests of lag or holds use 0.001-1.0.
        min_block_s: least real time a planner block takes.
        settings: GRBL ``$`` settings overriding :data:`GRBL_SETTINGS`.
        g54_mm: the G54 offset in machine coordinates (GRBL: in EEPROM, survives resets).
        reset_on_open: a USB-serial board: asserting DTR on open resets it (first open
            included); a close with HUPCL set drops DTR, so the next open resets it again.
        locked: start as after power-up with homing enabled (GRBL Alarm, Marlin unhomed);
            by default the board starts homed and idle, as the operator left it.
        vacuum_output: GRBL output driving the vacuum: ``coolant`` (M8/M9) or ``spindle``.
        travel_mm: Marlin soft endstops / Klipper position_max (min 0), mm.
        hold_parses: GRBL: keep parsing into the planner during a completed feed hold until
            the planner is full or a synchronising command (M8/M9/G4…) blocks the parser.
            GRBL 1.1h does not: protocol_exec_rt_suspend() holds the main loop once the hold
            is complete (the parser only runs on while it decelerates).
        emergency_parser: Marlin EMERGENCY_PARSER (off in Marlin's default configuration):
            M108, M112 and M410 act when they arrive instead of in queue order.
        marlin_flush_rx: Marlin's gcode_line_error() drops what is in the serial RX buffer
            (true to the source; lines already sent behind a bad one then get no answer at
            all).  Off by default: each line behind a bad one is refused on its own with
            Error/Resend/ok, as when they arrive after the flush.
    """

    def __init__(self, kind: str, faults: Faults | None = None, line_delay_s: float = 0.0, *,
                 time_scale: float = 0.00001, min_block_s: float = 0.0,
                 settings: dict[int, float] | None = None, g54_mm: Vec = (-800.0, -800.0, -300.0),
                 reset_on_open: bool = False, locked: bool = False, vacuum_output: str = "coolant",
                 travel_mm: Vec | None = None, marlin_flush_rx: bool = False,
                 hold_parses: bool = False, emergency_parser: bool = False, grip: Grip | None = None) -> None:
        super().__init__(daemon=True)
        self.grip = grip or Grip()
        self.gripping = False  # a part is in the gripper (the grip model)
        self.vacuum_ons = 0
        self.parts_placed = 0  # vacuum-offs with a part, away from where the vacuum went on
        self.releases: list[tuple[Vec, bool]] = []  # each program vacuum-off: (tip, work mm; a part was held)
        self.drops: list[Vec] = []  # where held parts dropped (tip, work mm)
        self._on_at: Vec = (0.0, 0.0, 0.0)
        if kind not in PLANNER_BLOCKS:
            raise ValueError(f"unknown controller kind {kind!r}")
        self.kind = kind
        self.faults = faults or Faults()
        self.delay = line_delay_s
        self.time_scale = time_scale
        self.min_block_s = min_block_s
        self.settings = {**GRBL_SETTINGS, **(settings or {})}
        self.reset_on_open = reset_on_open
        self.marlin_flush_rx = marlin_flush_rx
        self.hold_parses = hold_parses
        self.emergency_parser = emergency_parser
        self._ep_buf = bytearray()
        self.vacuum_output = vacuum_output
        self._new_pty()
        self.slave: int | None = None
        self._mx = threading.RLock()
        self.received: list[str] = []  # code lines, as received (numbers and checksums removed)
        self.realtime: list[str] = []  # GRBL realtime characters received (!, ~, ?, ctrl-x)
        self.executed: list[Event] = []
        self.lost = 0  # lines sent while the board was booting or writing EEPROM
        self.checked: list[str] = []  # lines parsed in GRBL check mode (no motion)
        self.raw: list[str] = []  # Marlin: lines as received, with numbers and checksums
        self.sent: list[str] = []  # every line the controller sent
        self.max_buffered_bytes = 0
        self.max_unanswered = 0
        self.overflow = False
        self.attached = False  # a client has the port open
        self.opens = 0
        self.hupcl_at_close: list[bool] = []
        self.port_lost = False
        self.stop = threading.Event()
        self._rx = bytearray()
        self._t = time.monotonic()
        self._epoch = 0
        # machine
        self.planner: deque[_Block] = deque()
        self._elapsed = 0.0  # real seconds into planner[0]
        self.state = "Idle"
        self._hold_complete = False
        self._decel: tuple[float, float, float, float] | None = None  # t0, t1, e0, e1
        self._critical = False
        self.position_lost = False
        self.mpos: Vec = (0.0, 0.0, 0.0)  # physical machine position
        self._bo: Vec = (0.0, 0.0, 0.0)  # physical minus the controller's belief
        self.g54: Vec = g54_mm if kind == "grbl" else (0.0, 0.0, 0.0)
        self.travel_mm: Vec = travel_mm or {"grbl": (800.0, 800.0, 300.0), "marlin": (700.0, 700.0, 300.0),
                                            "klipper": (600.0, 700.0, 300.0)}[kind]
        self.soft_endstops = True  # Marlin M211
        self._queue: deque[tuple[int, str]] = deque()  # Marlin's command ring (BUFSIZE 4)
        self._killed = False
        self._busy_at = 0.0
        self.last_line = 0  # Marlin: last accepted line number
        self.oks = 0
        self._homed = set() if locked else set("XYZ")
        self._boot_cause = "power-up"
        self.g92: Vec = (0.0, 0.0, 0.0)
        self.coolant = False
        self.spindle = 0  # 0 off, 3 cw, 4 ccw
        self.fan = 0  # Marlin fan 0 (the vacuum)
        self._wco_counter = 0
        self._ovr_counter = 0
        self._silent = False
        self._silent_t: float | None = None  # when the silence began (faults.stray)
        self._stray_n = 0
        self._boot_until = 0.0
        self._rx_off_until = 0.0
        self._dtr = False
        self._wake_at = 0.0
        self._last_begun = 0
        self._cur_line = ""  # GRBL: the line being executed, as received
        self._queued_n = 0
        self._noise_t = 0.0
        self._gc_init()
        if kind == "grbl" and locked and self.settings[22]:
            self.state = "Alarm"
        self.position_lost = locked
        self._main: Gen = self._new_main()
        if self.faults.boot_s:
            self._boot_until = time.monotonic() + self.faults.boot_s
        self._greet_pending = True
        self._greet_when_booted()

    def _new_pty(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)  # a serial line: no echo, no line editing (pyserial does the same)
        attrs = termios.tcgetattr(slave)
        attrs[2] |= termios.HUPCL  # a real serial port's default (a pty's is without it)
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        self.path = os.ttyname(slave)
        os.close(slave)  # not kept open: the fake sees the client's open and close
        fcntl.fcntl(self.master, fcntl.F_SETFL, fcntl.fcntl(self.master, fcntl.F_GETFL) | os.O_NONBLOCK)

    # -- public ----------------------------------------------------------------------
    def replug(self) -> None:
        """The USB cable plugged back in after a port loss: a new port (``path``) and a board
        reset as a USB-powered one is (motion stopped, outputs off, position lost), banner."""
        with self._mx:
            self._new_pty()
            self.port_lost = False
            self.attached = False
            self._dtr = False
            self._power_up("replug")

    def unmute(self) -> None:
        """The controller answers again after ``faults.silent_after`` (a loose TX wire fixed)."""
        with self._mx:
            self.faults.silent_after = None
            self._silent = False

    @property
    def vacuum(self) -> bool:
        """The vacuum output (GRBL coolant or spindle, Marlin fan 0, Klipper pin)."""
        if self.kind == "grbl":
            return self.coolant if self.vacuum_output == "coolant" else self.spindle != 0
        return self.fan > 0

    @property
    def position_mm(self) -> Vec:
        """Physical tip position in work coordinates (G54+G92), mm."""
        with self._mx:
            return _sub(self._now_mpos(), self._wco())

    @property
    def alarm(self) -> bool:
        return self.state == "Alarm"

    @alarm.setter
    def alarm(self, on: bool) -> None:
        with self._mx:
            self.state = "Alarm" if on else "Idle"

    @property
    def check_mode(self) -> bool:
        return self.state == "Check"

    def close(self) -> None:
        self.stop.set()
        if self.is_alive():
            self.join(timeout=5)
        with contextlib.suppress(OSError):
            if not self.port_lost:
                os.close(self.master)

    def cycle_start(self) -> None:
        """The cycle-start button (GRBL ``~``)."""
        with self._mx:
            self._rt(b"~"[0], record=False)

    def feed_hold(self) -> None:
        """The feed-hold button (GRBL ``!``)."""
        with self._mx:
            self._rt(b"!"[0], record=False)

    def estop(self) -> None:
        """The e-stop / reset button: GRBL's reset pin (mc_reset(), as 0x18), Marlin's kill
        pin (kill()), Klipper's M112 (an MCU shutdown)."""
        with self._mx:
            if self.kind == "grbl":
                self._soft_reset()
            elif self.kind == "marlin":
                self._marlin_emergency(0, "M112")
            else:
                self._klipper_shutdown(0)

    def power_cycle(self) -> None:
        """Switch the board off and on: motion stops where it is, outputs off, position lost;
        input is lost for ``faults.boot_s``, then the banner."""
        with self._mx:
            self._power_up("power-cycle")

    def wait(self, cond: Callable[[FakeController], bool], timeout_s: float = 5.0) -> bool:
        """Poll ``cond(self)`` until it holds or ``timeout_s`` passes; whether it held."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._mx:
                if cond(self):
                    return True
            time.sleep(0.001)
        return False

    # -- output ----------------------------------------------------------------------
    def send(self, text: str) -> None:
        if text.startswith("ok") and self._noisy():
            self._out(b"o\xfek\r\n")
            return
        self._out((text + "\r\n").encode(errors="replace"))

    def _out(self, data: bytes) -> None:
        if self._silent or self.port_lost or time.monotonic() < self._boot_until:
            return
        self.sent.append(data.decode(errors="replace").rstrip("\r\n"))
        with contextlib.suppress(OSError):  # nobody attached (EIO) or the pty is full (EAGAIN)
            os.write(self.master, data)

    def _answer(self, n: int, text: str) -> None:
        if n and self.faults.garbage_at == n and text.startswith("ok"):
            self._out(b"o\xfek\r\n")
            return
        self.send(text)

    def _noisy(self) -> bool:
        f = self.faults
        return f.noise_at is not None and len(self.received) >= f.noise_at

    def _noise_tick(self, now: float) -> None:
        """Line noise (``faults.noise_at``): an unreadable line every ``noise_every_s``."""
        if self._noisy() and now - self._noise_t >= self.faults.noise_every_s:
            self._noise_t = now
            self._out(b"\xfe\x07r\xff\xe0k\r\n")

    def _stray_tick(self, now: float) -> None:
        """A stray line while silent (``faults.stray``), written past the mute."""
        f = self.faults
        if not self._silent or f.stray is None:
            self._silent_t = None
            return
        if self._silent_t is None:
            self._silent_t, self._stray_n = now, 0
        due = self._silent_t + f.stray_after_s + (f.stray_every_s or 0.0) * self._stray_n
        if now >= due and (self._stray_n == 0 or f.stray_every_s is not None):
            self._stray_n += 1
            self.sent.append(f.stray)
            with contextlib.suppress(OSError):
                os.write(self.master, f.stray.encode("latin-1") + b"\r\n")

    def _greet(self) -> None:
        if self.kind == "grbl":
            self.send("")
            self.send(BANNER)
            if self.state == "Alarm":
                self.send("[MSG:'$H'|'$X' to unlock]")  # protocol.c MESSAGE_ALARM_LOCK
        elif self.kind == "marlin":  # MarlinCore.cpp setup(): "start", then the reset cause
            self.send("start")
            self.send("echo:" + {"dtr": " External Reset", "brown-out": " Brown out Reset",
                                 "reboot": " Watchdog Reset"}.get(self._boot_cause, " PowerUp"))
        else:
            self.send("// Klipper state: Ready")

    # -- events ----------------------------------------------------------------------
    def _wco(self) -> Vec:
        """Work coordinate offset: the active system (only G54 has an offset here) + G92."""
        return _add(self.g54 if self.coord == 54 else (0.0, 0.0, 0.0), self.g92)

    def switch_active(self) -> bool:
        """The vacuum switch's input: active while a part is held (or the opposite wiring)."""
        held = self.vacuum and self.gripping
        return held == self.grip.active_when_held

    def _grip_event(self, kind: str, line: str, n: int, cause: str) -> None:
        here = _sub(self._now_mpos(), self._wco())
        if kind == "vacuum_on":
            self.vacuum_ons += 1
            self.gripping = not self.grip.fails(self.vacuum_ons)
            self._on_at = here
        elif kind == "vacuum_off":
            away = max(abs(a - b) for a, b in zip(here, self._on_at, strict=True)) > 0.5
            if not cause:  # a line's vacuum-off, not a reset's
                self.releases.append((here, self.gripping))
                self.parts_placed += self.gripping and away
            self.gripping = False
        elif kind == "motion" and self.gripping and self.grip.drop_when is not None and self.grip.drop_when(n, line):
            self.gripping = False
            self.drops.append(here)

    def _log(self, kind: str, line: str, n: int = 0, cause: str = "") -> None:
        if kind in ("vacuum_on", "vacuum_off", "motion"):
            self._grip_event(kind, line, n, cause)
        self.executed.append(Event(kind, line, _sub(self._now_mpos(), self._wco()), self.vacuum,
                                   time.monotonic(), n, cause))

    def _motion_line(self, b: _Block, end: Vec) -> str:
        w = _sub(end, self._wco())
        head = "G0" if b.rapid else "G1"
        tail = "" if b.rapid and self.kind == "grbl" else f" F{_fmt(b.programmed_mm_min)}"
        return f"{head} X{_fmt(w[0])} Y{_fmt(w[1])} Z{_fmt(w[2])}{tail}"

    # -- the loop --------------------------------------------------------------------
    def run(self) -> None:
        while not self.stop.is_set():
            busy = self._io()
            with self._mx:
                now = time.monotonic()
                self._greet_when_booted()
                self._noise_tick(now)
                self._stray_tick(now)
                self._step_motion(now)
                self._step_main()
            if not busy and self.port_lost:
                time.sleep(0.001)

    def _io(self) -> bool:
        if self.port_lost:
            return False
        try:
            r, _, _ = select.select([self.master], [], [], self._timeout())
        except (OSError, ValueError):
            return False
        if not r:  # with no slave open the master is always readable (EIO)
            if not self.attached:
                with self._mx:
                    self._opened()
            return False
        try:
            chunk = os.read(self.master, 4096)
        except BlockingIOError:
            return False
        except OSError as e:
            if e.errno == errno.EIO:  # no slave open
                if self.attached:
                    with self._mx:
                        self._closed()
                time.sleep(0.002)
                return False
            raise
        with self._mx:
            if not self.attached:
                self._opened()
            self._receive(chunk)
        return True

    def _timeout(self) -> float:
        """How long the loop may sleep: until the next thing the machine does by itself."""
        with self._mx:
            now = time.monotonic()
            t = [now + 0.01]
            if self._wake_at > now:
                t.append(self._wake_at)
            if self.state == "Run" and self.planner:
                t.append(now + self.planner[0].real_s - self._elapsed)
            if self._decel is not None:
                t.append(self._decel[1])
            if self._greet_pending and self._boot_until > now:
                t.append(self._boot_until)
            return max(0.0, min(t) - now)

    def _opened(self) -> None:
        self.attached = True
        self.opens += 1
        if self.reset_on_open and not self._dtr:
            self._power_up("dtr")
        self._dtr = True

    def _closed(self) -> None:
        self.attached = False
        hupcl = bool(termios.tcgetattr(self.master)[2] & termios.HUPCL)  # the slave's termios
        self.hupcl_at_close.append(hupcl)
        if hupcl:
            self._dtr = False  # DTR dropped on close; asserted again (a reset) at the next open

    def _receive(self, chunk: bytes) -> None:
        now = time.monotonic()
        if now < self._boot_until or now < self._rx_off_until:
            self.lost += chunk.count(b"\n")  # the bootloader / a busy AVR does not pass input on
            return
        if self.kind == "marlin" and self.emergency_parser:
            self._emergency_scan(chunk)
        for c in chunk:
            if self.kind == "grbl" and c in b"?!~\x18":
                self._rt(c)
                continue
            if self.kind == "grbl" and c > 0x7F:
                continue  # serial.c: extended realtime commands (overrides…) never reach RX
            if self.kind == "grbl" and len(self._rx) >= RX_BYTES - 1:
                self.overflow = True  # serial.c: the byte is dropped
                continue
            self._rx.append(c)
        self.max_buffered_bytes = max(self.max_buffered_bytes, len(self._rx))
        self.max_unanswered = max(self.max_unanswered, self._rx.count(b"\n") + 1)

    def _take_line(self) -> str | None:
        cuts = [i for i in (self._rx.find(b"\n"), self._rx.find(b"\r")) if i >= 0]
        if not cuts:
            return None
        cut = min(cuts)
        line = bytes(self._rx[:cut]).decode(errors="replace")
        del self._rx[: cut + 1]
        return line.strip()

    def _step_main(self) -> None:
        epoch = self._epoch
        try:
            next(self._main)
        except _Abort:
            pass
        except StopIteration:
            if epoch == self._epoch:
                self._main = self._new_main()

    def _new_main(self) -> Gen:
        self._epoch += 1
        return {"grbl": self._grbl_main, "marlin": self._marlin_main, "klipper": self._klipper_main}[self.kind]()

    def _begin(self, n: int, line: str) -> None:
        """Line n starts executing: on_execute and the execution-time faults.  Raises
        :class:`_Abort` when a fault reset the controller under the caller."""
        f = self.faults
        epoch = self._epoch
        if not n or n == self._last_begun:
            if not n and f.reset_when is not None and line and f.reset_when(0, line):
                f.reset_when = None
                self._power_up("brown-out")
                if epoch != self._epoch:
                    raise _Abort
            return  # once per line
        self._last_begun = n
        if f.on_execute is not None:
            f.on_execute(n, line)
        if n and self.kind == "klipper" and n in (f.reset_at, f.reboot_at):
            self._klipper_shutdown(n)
        elif n and n == f.alarm_at and self.kind == "grbl":
            self._hard_limit(n)
        elif n and n == f.reset_at:
            self._power_up("brown-out")
        elif n and n == f.power_cycle_at:
            self._power_up("power-cycle") if self.kind != "klipper" else self._klipper_shutdown(n)
        elif f.reset_when is not None and f.reset_when(n, line):
            f.reset_when = None  # once
            self._power_up("brown-out") if self.kind != "klipper" else self._klipper_shutdown(n)
        elif n and n == f.reboot_at and self.kind != "grbl":
            self._power_up("reboot")
        if epoch != self._epoch:
            raise _Abort

    def _wait_s(self, real_s: float) -> Gen:
        end = time.monotonic() + real_s
        while time.monotonic() < end:
            self._wake_at = end
            yield

    # -- motion ----------------------------------------------------------------------
    def _now_mpos(self) -> Vec:
        if not self.planner or not self.planner[0].started:
            return self.mpos
        b = self.planner[0]
        k = min(1.0, self._elapsed / b.real_s) if b.real_s > 0 else 1.0
        return (b.start[0] + (b.target[0] - b.start[0]) * k, b.start[1] + (b.target[1] - b.start[1]) * k,
                b.start[2] + (b.target[2] - b.start[2]) * k)

    def _block(self, n: int, rapid: bool, target: Vec, feed: float) -> _Block:
        start = self.planner[-1].target if self.planner else self.mpos
        d = _sub(target, start)
        length = math.sqrt(sum(c * c for c in d))
        grbl = self.kind == "grbl"
        rate = feed if not (rapid and grbl) else math.inf  # Marlin/Klipper: G0 runs at F too
        acc = math.inf
        for i, c in enumerate(d):
            if c:
                vmax, amax = ((self.settings[110 + i], self.settings[120 + i]) if grbl else
                              (self.MAX_FEED_MM_S[i] * 60.0, self.MAX_ACCEL_MM_S2[i]))
                rate = min(rate, vmax * length / abs(c))
                acc = min(acc, amax * length / abs(c))
        dur = length / (rate / 60.0) if rate > 0 else 0.0
        return _Block(n, rapid, start, target, rate, max(self.min_block_s, dur * self.time_scale),
                      acc if math.isfinite(acc) else 1000.0, programmed_mm_min=feed)

    def _step_motion(self, now: float) -> None:
        dt, self._t = now - self._t, now
        if self.state == "Hold" and self._decel is not None:
            t0, t1, e0, e1 = self._decel
            k = 1.0 if t1 <= t0 else min(1.0, (now - t0) / (t1 - t0))
            self._elapsed = e0 + (e1 - e0) * k
            if self.planner and self._elapsed >= self.planner[0].real_s - 1e-12:
                self._finish_block()  # the block ended while decelerating: stopped at its end
                self._decel = None
                self._hold_complete = True
            elif now >= t1:
                self._decel = None
                self._hold_complete = True
            return
        if self.state not in ("Run",):
            return
        while self.planner and self.state == "Run":
            b = self.planner[0]
            if not b.started:
                b.started = True
                self._elapsed = 0.0
                epoch = self._epoch
                try:
                    self._begin(b.n, self.received[b.n - 1] if 0 < b.n <= len(self.received) else "")
                except _Abort:
                    return
                if epoch != self._epoch or not self.planner or self.planner[0] is not b:
                    return  # a fault at its start stopped the motion (Klipper's MCU shutdown empties the queue)
            rest = b.real_s - self._elapsed
            if dt < rest:
                self._elapsed += dt
                return
            dt -= rest
            self._finish_block()
        if not self.planner and self.state == "Run":
            self.state = "Idle"  # cycle stop

    def _finish_block(self) -> None:
        b = self.planner.popleft()
        self.mpos = b.target
        self._elapsed = 0.0
        if b.action is None:
            self._log("motion", self._motion_line(b, b.target), b.n)
            return
        code, act = b.action
        if act is None:
            self._log("dwell", code, b.n)
        else:
            before = self.vacuum
            act()
            self._log_output(b.n, code, before)

    def _stop_motion(self) -> None:
        """Kill the steppers where they are: the running block is logged as a partial move."""
        if self.planner and self.planner[0].started:
            b = self.planner[0]
            here = self._now_mpos()
            self.mpos = here
            if here != b.start:
                self._log("motion", self._motion_line(b, here), b.n)
        self.planner.clear()
        self._elapsed = 0.0
        self._decel = None

    def _outputs_off(self, cause: str) -> None:
        was = self.vacuum
        self.coolant, self.spindle, self.fan = False, 0, 0
        if was:
            self._log("vacuum_off", "", 0, cause)

    def _auto_cycle_start(self) -> None:
        if self.planner and self.state == "Idle":
            self.state = "Run"

    # -- GRBL realtime (serial ISR + protocol_exec_rt_system) -----------------------------
    def _rt(self, c: int, record: bool = True) -> None:
        ch = chr(c)
        if record:
            self.realtime.append(ch)
        if ch == "?":
            self._status()
        elif ch == "!":
            if self.state == "Run":
                self._start_hold()
            elif self.state == "Idle":
                self.state, self._hold_complete = "Hold", True
        elif ch == "~":
            if self.state == "Hold" and self._hold_complete:
                self._hold_complete = False
                self.state = "Run" if self.planner else "Idle"
        elif ch == "\x18":
            self._soft_reset()

    def _start_hold(self) -> None:
        now = time.monotonic()
        self.state, self._hold_complete = "Hold", False
        if not self.planner or not self.planner[0].started:
            self._decel = (now, now, self._elapsed, self._elapsed)
            return
        b = self.planner[0]
        v = b.feed_mm_min / 60.0
        decel_real = max(self.min_block_s, v / b.accel_mm_s2 * self.time_scale)
        # decelerating from v to 0 takes v/a and covers half the distance of cruising that long
        e1 = min(b.real_s, self._elapsed + decel_real / 2)
        self._decel = (now, now + decel_real, self._elapsed, e1)

    def _state_text(self) -> str:
        if self.state == "Hold":
            return "Hold:0" if self._hold_complete else "Hold:1"
        return self.state

    def _status(self) -> None:
        if self.kind != "grbl":
            return
        mask = int(self.settings[10])
        mpos = _sub(self._now_mpos(), self._bo)
        wco = self._wco()
        pos = mpos if mask & 1 else _sub(mpos, wco)
        parts = [self._state_text(), f"{'MPos' if mask & 1 else 'WPos'}:{_axes(pos)}"]
        if mask & 2:
            parts.append(f"Bf:{PLANNER_BLOCKS['grbl'] - len(self.planner)},{RX_BYTES - len(self._rx)}")
        rate = self.planner[0].feed_mm_min if self.state == "Run" and self.planner else 0.0
        parts.append(f"FS:{rate:.0f},{self.spindle_speed if self.spindle else 0:.0f}")
        if self.switch_active() and not self.grip.silent:
            parts.append("Pn:P")  # report.c: |Pn: with P while the probe input is active
        busy = self.state in ("Home", "Run", "Hold")
        if self._wco_counter > 0:
            self._wco_counter -= 1
        else:
            self._wco_counter = 29 if busy else 9  # REPORT_WCO_REFRESH_{BUSY,IDLE}_COUNT - 1
            if self._ovr_counter == 0:
                self._ovr_counter = 1
            parts.append(f"WCO:{_axes(wco)}")
        if self._ovr_counter > 0:
            self._ovr_counter -= 1
        else:
            self._ovr_counter = 19 if busy else 9
            parts.append("Ov:100,100,100")
            acc = ("S" if self.spindle == 3 else "C" if self.spindle == 4 else "") + ("F" if self.coolant else "")
            if acc:
                parts.append(f"A:{acc}")
        self.send("<" + "|".join(parts) + ">")

    # -- GRBL resets and alarms ------------------------------------------------------------
    def _gc_init(self) -> None:
        self.motion_mode = 0
        self.absolute = True
        self.inches = False
        self.coord = 54
        self.feed_mm_min = 0.0
        self.spindle_speed = 0.0
        self.tool = 0
        self.g92 = (0.0, 0.0, 0.0)
        self._gc_pos: Vec = _sub(self.mpos, self._bo)  # the parser's (believed) machine position

    def _soft_reset(self) -> None:
        """0x18: mc_reset() then main()'s re-initialisation (motion_control.c, main.c)."""
        in_motion = self.state in ("Run", "Home") or (self.state == "Hold" and not self._hold_complete)
        homing = self.state == "Home"
        self._stop_motion()
        if in_motion:
            self.position_lost = True
            self.state = "Alarm"
            code = 6 if homing else 3
            self._log("alarm", f"ALARM:{code}", 0, "reset")
            self.send(f"ALARM:{code}")
        self._outputs_off("reset")
        self._log("reset", "soft reset", 0, "reset")
        self._restart(keep_state=True)

    def _restart(self, keep_state: bool) -> None:
        self._rx.clear()
        self._critical = False
        self._hold_complete = False
        self._decel = None
        if (keep_state and self.state == "Alarm") or (not keep_state and self.kind == "grbl" and self.settings[22]):
            self.state = "Alarm"
        else:
            self.state = "Idle"
        self._gc_init()
        self._wco_counter = self._ovr_counter = 0
        self._main = self._new_main()
        self._greet_pending = True
        self._greet_when_booted()

    def _greet_when_booted(self) -> None:
        if self._greet_pending and time.monotonic() >= self._boot_until:
            self._greet_pending = False
            self._greet()

    def _power_up(self, cause: str) -> None:
        """Power-up (brown-out, DTR reset, power cycle, Marlin reboot): motion stops where it
        is, outputs off, the controller's position zeroed (main.c), input lost while booting."""
        self._stop_motion()
        self._outputs_off(cause)
        self._log("reset", "power-up", 0, cause)
        self.position_lost = True
        self._boot_cause = cause
        self._homed = set()
        self._bo = self.mpos  # the controller now believes it is at machine 0,0,0
        if self.kind != "grbl":
            self._marlin_reset()
        boot = self.faults.boot_s
        self._boot_until = time.monotonic() + boot if boot else 0.0
        self._restart(keep_state=False)

    def _hard_limit(self, n: int) -> None:
        """A limit switch (limits.c ISR): mc_reset(), ALARM:1, then only a reset helps."""
        self._stop_motion()
        self.position_lost = True
        self._critical_alarm(n, 1, "hard-limit")

    def _critical_alarm(self, n: int, code: int, cause: str) -> None:
        """ALARM:code, outputs off; then the controller only answers realtime bytes until a reset."""
        self.state = "Alarm"
        self._log("alarm", f"ALARM:{code}", n, cause)
        self._outputs_off("alarm")
        self.send(f"ALARM:{code}")
        self.send("[MSG:Reset to continue]")
        self._critical = True
        self._epoch += 1
        self._main = self._critical_loop()

    def _critical_loop(self) -> Gen:
        while True:  # protocol.c: block everything except reset and status reports
            yield

    def _checkpoint(self) -> Gen:
        """protocol_execute_realtime(): blocks while a completed hold suspends the main loop
        (GRBL 1.1h protocol_exec_rt_suspend()); with ``hold_parses`` the parser goes on until
        a full planner or a synchronising command stops it."""
        while self.state == "Hold" and self._hold_complete and not self.hold_parses:
            yield

    def _sync(self) -> Gen:
        """protocol_buffer_synchronize(): wait until every planned block has run."""
        self._auto_cycle_start()
        while self.planner or self.state == "Run" or self.state == "Hold":
            yield
            yield from self._checkpoint()

    # -- GRBL main loop (protocol.c) -----------------------------------------------------
    def _grbl_main(self) -> Gen:
        while True:
            line = self._take_line()
            if line is None:
                self._auto_cycle_start()  # RX ran dry: run what is planned
                yield
                yield from self._checkpoint()
                continue
            yield from self._checkpoint()
            if self.delay:
                yield from self._wait_s(self.delay)
            yield from self._grbl_line(line)

    def _grbl_line(self, line: str) -> Gen:
        f = self.faults
        code = re.sub(r"\([^)]*\)|;.*$", "", line).replace(" ", "").upper()
        if not code:
            self.send("ok")  # "Empty or comment line. For syncing purposes."
            return
        if self.state == "Check" and code != "$C":
            if code.startswith("$"):  # system commands need IDLE (or ALARM): error:8
                self.send("error:8")
                return
            self.checked.append(line)
            if len(self.checked) == f.error_at:
                self.send(f"error:{f.error_code}")
                return
            status = yield from self._gcode(0, code, check=True)
            self.send(status or "ok")
            return
        if code == "$C":
            if self.state == "Check":  # system.c: leaving check mode resets
                self._log("other", "$C")
                if not f.check_bare_ok:
                    self.send("[MSG:Disabled]")  # report.c MESSAGE_DISABLED
                self.send("ok")
                self._stop_motion()
                self._outputs_off("reset")
                self.state = "Idle"
                self._restart(keep_state=True)
                raise _Abort
            if self.state != "Idle":
                self.send("error:8")
                return
            self.state = "Check"
            self.checked = []
            if not f.check_bare_ok:
                self.send("[MSG:Enabled]")  # report.c MESSAGE_ENABLED
            self.send("ok")
            return
        self.received.append(line)
        n = len(self.received)
        if f.port_loss_at == n:
            self._lose_port()
        if f.silent_after is not None and n > f.silent_after:
            self._silent = True
        if f.error_at == n:
            self._answer(n, f"error:{f.error_code}")
            return
        if len(code) >= 79:  # protocol.c: LINE_BUFFER_SIZE 80, counted without spaces/comments
            self._answer(n, "error:11")
            return
        self._cur_line = line.strip()
        if code.startswith("$"):
            self._begin(n, line)
            status = yield from self._system(n, code)
        elif self.state == "Alarm":
            status = "error:9"  # STATUS_SYSTEM_GC_LOCK
        else:
            status = yield from self._gcode(n, code, check=False)
        if status is not None:
            self._answer(n, status)

    def _lose_port(self) -> None:
        self.port_lost = True
        self.attached = False
        with contextlib.suppress(OSError):
            os.close(self.master)

    def _system(self, n: int, code: str) -> Generator[None, None, str | None]:
        s = self.settings
        idle_or_alarm = self.state in ("Idle", "Alarm")
        if code == "$$":
            if self.state in ("Run", "Hold"):
                return "error:8"
            for k in sorted(s):
                v = s[k]
                self.send(f"${k}={int(v)}" if k in _INT_SETTINGS else f"${k}={v:.3f}")
            return "ok"
        if code == "$G":
            self.send(self._gc_report())
            return "ok"
        if code == "$X":
            if self.state == "Alarm":
                self.send("[MSG:Caution: Unlocked]")
                self.state = "Idle"
                self._log("other", "$X", n)
            return "ok"
        if code == "$I":
            self.send("[VER:1.1h.20190825:]")
            self.send("[OPT:V,15,128]")
            return "ok"
        if not idle_or_alarm:
            return "error:8"
        if code == "$#":
            zero: Vec = (0.0, 0.0, 0.0)
            coords: list[tuple[str, Vec]] = [("G54", self.g54), *((f"G{k}", zero) for k in range(55, 60)),
                                             ("G28", zero), ("G30", zero), ("G92", self.g92)]
            for name, xyz in coords:
                self.send(f"[{name}:{_axes(xyz)}]")
            self.send("[TLO:0.000]")
            self.send("[PRB:0.000,0.000,0.000:0]")
            return "ok"
        if code == "$H":
            if not s[22]:
                return "error:5"  # STATUS_SETTING_DISABLED
            self._begin(n, "$H")
            self.state = "Home"
            yield from self._wait_s(max(self.min_block_s, 2.0 * self.time_scale * 10))
            self.mpos = (0.0, 0.0, 0.0)  # home: machine 0,0,0 (no pull-off modelled)
            self._bo = (0.0, 0.0, 0.0)
            self._gc_pos = (0.0, 0.0, 0.0)
            self.position_lost = False
            self.state = "Idle"
            self._log("home", "$H", n)
            return "ok"
        if code == "$N":
            self.send("$N0=")
            self.send("$N1=")
            return "ok"
        m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", code)
        if m:
            k = int(m.group(1))
            if k not in s:
                return "error:3"
            yield from self._eeprom()
            s[k] = float(m.group(2))
            return "ok"
        return "error:3"  # STATUS_INVALID_STATEMENT

    def _eeprom(self) -> Gen:
        """FORCE_BUFFER_SYNC_DURING_EEPROM_WRITE, then the write (GRBL Known Issues: serial RX
        is off meanwhile: what arrives, and the rest of a burst still on the wire, is lost)."""
        yield from self._sync()
        if self.faults.eeprom_s:
            self.lost += self._rx.count(b"\n")
            self._rx.clear()
            self._rx_off_until = time.monotonic() + self.faults.eeprom_s
            yield from self._wait_s(self.faults.eeprom_s)

    def _gc_report(self) -> str:
        m = [f"G{self.motion_mode}", f"G{self.coord}", "G17", "G20" if self.inches else "G21",
             "G90" if self.absolute else "G91", "G94", f"M{self.spindle or 5}", "M8" if self.coolant else "M9",
             f"T{self.tool}", f"F{self.feed_mm_min:.0f}", f"S{self.spindle_speed:.0f}"]
        return "[GC:" + " ".join(m) + "]"

    def _gcode(self, n: int, code: str, check: bool) -> Generator[None, None, str | None]:
        """gc_execute_line() for the subset the fake knows; None when no answer is sent."""
        words = _WORD.findall(code)
        if "".join(a + b for a, b in words) != code:
            return "error:1" if not code[:1].isalpha() else "error:2"
        g: list[float] = []
        mw: list[int] = []
        val: dict[str, float] = {}
        for letter, num in words:
            if letter == "G":
                g.append(float(num))
            elif letter == "M":
                mw.append(int(float(num)))
            elif letter in "FSTPLXYZ":
                if letter in val:
                    return "error:25"  # repeated word
                val[letter] = float(num)
            else:
                return "error:20"
        known_g = {0, 1, 4, 10, 17, 20, 21, 53, 54, 55, 56, 57, 58, 59, 80, 90, 91, 92, 94}
        if any(x not in known_g for x in g) or any(x not in (0, 2, 3, 4, 5, 8, 9, 30) for x in mw):
            return "error:20"  # G2/G3, G28, G38, G93, M7… are not modelled
        unit = 25.4 if (20 in g or (self.inches and 21 not in g)) else 1.0
        if "F" in val:
            self.feed_mm_min = val["F"] * unit
        if "S" in val:
            self.spindle_speed = val["S"]
        if "T" in val:
            self.tool = int(val["T"])
        motion = self.motion_mode
        for x in g:
            if x in (0, 1):
                motion = int(x)
            elif x == 80:
                motion = 80
        axes = [a for a in "XYZ" if a in val]
        if motion == 1 and axes and self.feed_mm_min <= 0 and not ({4, 10, 92} & set(g)):
            return "error:22"  # STATUS_GCODE_UNDEFINED_FEED_RATE
        if 4 in g and "P" not in val:
            return "error:28"
        if check:  # motion_control.c mc_line(): "Soft limits still work" in check mode
            self.motion_mode = motion if motion != 80 else self.motion_mode
            if axes and motion in (0, 1):
                status = yield from self._grbl_motion(n, code, motion, val, unit, 53 in g, check=True)
                return status
            return "ok"
        # [7. spindle] / [8. coolant]: synchronised only when the state changes
        for m in mw:
            if m in (3, 4, 5) and (0 if m == 5 else m) != self.spindle:
                yield from self._sync()
                self._begin(n, self._cur_line)
                before = self.vacuum
                self.spindle = 0 if m == 5 else m
                self._log_output(n, self._cur_line, before)
            elif m in (8, 9) and (m == 8) != self.coolant:
                yield from self._sync()
                self._begin(n, self._cur_line)
                before = self.vacuum
                self.coolant = m == 8
                self._log_output(n, self._cur_line, before)
        if 4 in g:  # [10. dwell]
            yield from self._sync()
            self._begin(n, self._cur_line)
            yield from self._wait_s(max(self.min_block_s, val["P"] * self.time_scale))
            self._log("dwell", self._cur_line, n)
        if 20 in g or 21 in g:
            self.inches = 20 in g
        if 90 in g or 91 in g:
            self.absolute = 90 in g
        for x in g:
            if 54 <= x <= 59 and int(x) != self.coord:
                yield from self._sync()  # FORCE_BUFFER_SYNC_DURING_WCO_CHANGE
                self.coord = int(x)
        if 10 in g:
            lval, pval = int(val.get("L", 0)), int(val.get("P", 0))
            if lval not in (2, 20) or pval not in (0, 1):
                return "error:20"  # only G54 (P1, or P0 = active) is modelled
            yield from self._eeprom()
            self._begin(n, self._cur_line)
            cur = list(self.g54)
            for i, a in enumerate("XYZ"):
                if a in val:
                    v = val[a] * unit
                    cur[i] = v if lval == 2 else self._gc_pos[i] - self.g92[i] - v
            self.g54 = (cur[0], cur[1], cur[2])
            self._log("other", self._cur_line, n)
            return "ok"
        if 92 in g:
            yield from self._sync()
            cur = list(self.g92)
            for i, a in enumerate("XYZ"):
                if a in val:
                    cur[i] = self._gc_pos[i] - self.g54[i] - val[a] * unit
            self.g92 = (cur[0], cur[1], cur[2])
            self._log("other", self._cur_line, n)
            return "ok"
        if motion != 80:
            self.motion_mode = motion
        if axes and motion in (0, 1):
            status = yield from self._grbl_motion(n, code, motion, val, unit, 53 in g)
            if status != "ok":
                return status
        for m in mw:
            if m == 0:  # program pause: sync, then a completed hold until cycle start
                yield from self._sync()
                self._begin(n, self._cur_line)
                self.state, self._hold_complete = "Hold", True
            elif m in (2, 30):
                yield from self._sync()
                self._begin(n, self._cur_line)
                before = self.vacuum
                self.motion_mode, self.absolute, self.coord = 1, True, 54
                self.spindle, self.coolant = 0, False
                self.g92 = (0.0, 0.0, 0.0)
                self._log("other", self._cur_line, n)
                if before:
                    self._log("vacuum_off", self._cur_line, n)
                self.send("[MSG:Pgm End]")
        if self._queued_n != n:
            self._begin(n, self._cur_line)  # a line that planned no motion has run now
        return "ok"

    def _log_output(self, n: int, code: str, before: bool) -> None:
        if self.vacuum != before:
            self._log("vacuum_on" if self.vacuum else "vacuum_off", code, n)
        else:
            self._log("other", self._cur_line, n)

    def _grbl_motion(self, n: int, code: str, motion: int, val: dict[str, float], unit: float,
                     machine: bool, check: bool = False) -> Generator[None, None, str | None]:
        wco = self._wco()
        tgt = list(self._gc_pos)
        for i, a in enumerate("XYZ"):
            if a in val:
                v = val[a] * unit
                tgt[i] = v if machine else (v + wco[i] if self.absolute else tgt[i] + v)
        target: Vec = (tgt[0], tgt[1], tgt[2])
        # limits.c limits_soft_check, on the believed machine position
        if self.settings[20] and any(target[i] > 0 or target[i] < -self.settings[130 + i] for i in range(3)):
            yield from self._soft_limit(n)
            return None
        if check:
            self._gc_pos = target
            return "ok"
        if target == self._gc_pos:
            return "ok"  # zero length: nothing planned
        while len(self.planner) >= PLANNER_BLOCKS["grbl"]:  # mc_line: wait for a free block
            self._auto_cycle_start()
            yield
            yield from self._checkpoint()
        self.planner.append(self._block(n, motion == 0, _add(target, self._bo), self.feed_mm_min))
        self._gc_pos = target
        self._queued_n = n
        return "ok"

    def _soft_limit(self, n: int) -> Gen:
        if self.state == "Run":  # feed hold until stopped, position kept
            self._start_hold()
            while self._decel is not None:
                yield
        self._stop_motion()
        self._critical_alarm(n, 2, "soft-limit")
        raise _Abort

    # -- Marlin 2 (gcode/queue.cpp, gcode.cpp, planner.cpp) ------------------------------------
    #
    # get_serial_commands() moves lines from the serial buffer into a 4-command ring (BUFSIZE)
    # while it has room, checking N…*checksum on the way (a bad line: "Error:…Last Line: N",
    # the serial RX flushed, "Resend: N+1", "ok"); the main loop processes one command at a
    # time and answers "ok" when it is done: G0/G1 are done once in the planner (15 of 16 ring
    # slots usable), waiting for a free block when it is full; G4 and M400 synchronise
    # (planner.synchronize()); M106/M107 set the fan at once, not in step with motion; while a
    # command blocks, the host keepalive sends "echo:busy: processing" every 2 s (scaled).
    # M114 reports the *planned* position (report_current_position_projected).  Serial input
    # is only read between commands.

    STEPS_PER_MM = (80.0, 80.0, 400.0)
    MAX_FEED_MM_S = (150.0, 150.0, 20.0)  # M203, machines/marlin-xyz.toml
    MAX_ACCEL_MM_S2 = (1000.0, 1000.0, 100.0)  # M201

    def _marlin_reset(self) -> None:
        self.last_line = 0
        self._queue.clear()
        self._killed = False

    def _marlin_main(self) -> Gen:
        while True:
            if self._killed:
                yield
                continue
            while len(self._queue) < 4:  # BUFSIZE
                line = self._take_line()
                if line is None:
                    break
                self._marlin_take(line)
            if not self._queue:
                yield
                continue
            n, code = self._queue.popleft()
            if self.delay:
                yield from self._wait_s(self.delay)
            status = yield from self._marlin_cmd(n, code)
            if status is not None:
                self._ok(n)

    def _ok(self, n: int) -> None:
        f = self.faults
        if n and f.silent_after is not None and n > f.silent_after:
            self._silent = True
        self.oks += 1
        if f.busy_every and self.oks % f.busy_every == 0:
            self.send("echo:busy: processing")
        self._answer(n, "ok")

    def _line_error(self, msg: str, resend: bool = True) -> None:
        self.send(f"Error:{msg}, Last Line: {self.last_line}")
        if not resend:
            return
        if self.marlin_flush_rx:  # gcode_line_error(): what is in the RX buffer is dropped
            self.lost += self._rx.count(b"\n")
            self._rx.clear()
        self.send(f"Resend: {self.last_line + 1}")
        self.send("ok")

    def _marlin_take(self, line: str) -> None:
        """One serial line into the command ring, with Marlin's line-number checks."""
        f = self.faults
        line = line.strip()
        if not line:
            return
        self.raw.append(line)
        if line.startswith("N"):
            if len(self.raw) in f.corrupt:  # noise on the wire
                line = line.replace("X", "Y", 1) if "X" in line else line[:-1] + "0"
            body, star, cs = line.partition("*")
            m = re.match(r"N(-?\d+)\s*(.*)", body)
            num = int(m.group(1)) if m else -1
            code = (m.group(2) if m else body).strip()
            if num != self.last_line + 1 and "M110" not in code:
                self._line_error("Line Number is not Last Line Number+1")
                return
            if not star:
                self._line_error("No Checksum with line number")
                return
            xor = 0
            for b in body.encode():
                xor ^= b
            if not cs.strip().isdigit() or int(cs) != xor:
                self._line_error("checksum mismatch")
                return
            nxt = len(self.received) + 1
            if (f.stale_resend_at == nxt or f.stale_resend_at == code) and "M110" not in code:
                self._stale_resend()
            if f.bogus_resend_at == nxt and "M110" not in code:
                # a confused line counter: asks again for a line it already acknowledged
                k = max(1, num - 4)
                self.last_line = k - 1
                self._line_error("Line Number is not Last Line Number+1")
                return
            if f.error_no_resend_at == nxt and "M110" not in code:
                self._line_error("Line Number is not Last Line Number+1", resend=False)
                return
            self.last_line = num
        else:
            code = line
            if f.stale_resend_at == line:
                self._stale_resend()
        code = code.split(";", 1)[0].strip()
        if not code:
            return
        if code.upper().startswith("M110"):
            self._queue.append((0, code))
            return
        self.received.append(code)
        n = len(self.received)
        if f.port_loss_at == n:
            self._lose_port()
        self._queue.append((n, code))

    def _stale_resend(self) -> None:
        """A late Error/Resend/ok group for the last line taken (acknowledged already)."""
        self.faults.stale_resend_at = None  # once
        last = self.last_line
        self.send(f"Error:checksum mismatch, Last Line: {last - 1}")
        self.send(f"Resend: {last}")
        self.send("ok")

    def _emergency_scan(self, chunk: bytes) -> None:
        """Marlin's emergency parser watches the bytes as they arrive (serial ISR)."""
        self._ep_buf += chunk
        *lines, rest = re.split(rb"[\r\n]", bytes(self._ep_buf))
        self._ep_buf = bytearray(rest)
        for raw in lines:
            m = re.match(rb"\s*(?:N\d+\s*)?(M108|M112|M410)\b", raw.upper())
            if m:
                self._marlin_emergency(0, m.group(1).decode())

    def _marlin_emergency(self, n: int, word: str) -> None:
        """M410 quickstop: the planner is flushed, the steppers stop where they are and
        Marlin takes its position from them; M112: kill(); M108: ends a heating wait."""
        if word == "M410":
            self._stop_motion()
            self.state = "Idle"
            self._gc_pos = _sub(self.mpos, self._bo)
            self._log("other", "M410", n, "quickstop")
        elif word == "M112":
            self._stop_motion()
            self.send("Error:Printer halted. kill() called!")
            self._killed = True
            self.state = "Killed"
            self._log("alarm", "M112", n, "kill")

    def _busy(self) -> None:
        now = time.monotonic()
        if now - self._busy_at >= max(0.02, 2.0 * self.time_scale):
            self._busy_at = now
            self.send("echo:busy: processing")

    def _g28_home(self, w: dict[str, float], code: str, n: int) -> Gen:
        """Marlin/Klipper G28: after the planner empties, home the named axes (all if none) to 0."""
        yield from self._planner_sync()
        axes = [a for a in "XYZ" if a in w] or list("XYZ")
        yield from self._wait_s(max(self.min_block_s, 20.0 * self.time_scale))
        phys, belief = list(self.mpos), list(self._gc_pos)
        for i, a in enumerate("XYZ"):
            if a in axes:
                phys[i] = belief[i] = 0.0
        self.mpos = (phys[0], phys[1], phys[2])
        self._gc_pos = (belief[0], belief[1], belief[2])
        self._bo = _sub(self.mpos, self._gc_pos)
        self._homed |= set(axes)
        self.position_lost = self._homed != set("XYZ")
        self._log("home", code, n)

    def _planner_sync(self) -> Gen:
        self._busy_at = time.monotonic()
        self._auto_cycle_start()
        while self.planner or self.state == "Run":
            self._busy()
            yield

    def _words(self, code: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for letter, num in re.findall(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?", code.upper()[len(code.split()[0]):]):
            out[letter] = float(num) if num else math.nan
        return out

    def _marlin_cmd(self, n: int, code: str) -> Generator[None, None, str | None]:
        f = self.faults
        word = code.split()[0].upper()
        w = self._words(code)
        if word == "M110":
            if "N" in w and not math.isnan(w["N"]):
                self.last_line = int(w["N"])
            return "ok"
        if f.kill_at == n:
            self.send("Error:Printer halted. kill() called!")
            self._stop_motion()
            self._killed = True
            self.state = "Killed"
            self._log("alarm", "kill()", n, "kill")
            return None
        if word in ("M108", "M112", "M410"):
            if not self.emergency_parser:  # with it, the line was acted on when it arrived
                self._marlin_emergency(n, word)
            return None if word == "M112" else "ok"
        if word in f.unknown:
            # gcode.cpp: SERIAL_ECHO_MSG(STR_UNKNOWN_COMMAND, command, "\""), then "ok"
            self.send(f'echo:Unknown command: "{code}"')
            return "ok"
        if word in ("G0", "G1"):
            yield from self._marlin_move(n, word, w)
            return "ok"
        self._begin(n, code)
        if word == "G4":
            yield from self._planner_sync()
            ms = w.get("P", 0.0) if "S" not in w else w["S"] * 1000.0
            end = time.monotonic() + max(self.min_block_s, ms / 1000.0 * self.time_scale)
            while time.monotonic() < end:
                self._wake_at = end
                self._busy()
                yield
            self._log("dwell", code, n)
        elif word == "M400":
            yield from self._planner_sync()
        elif word in ("M106", "M107"):
            fan = int(w.get("P", 0) or 0)
            before = self.vacuum
            if fan == 0:
                self.fan = 0 if word == "M107" else int(w.get("S", 255) if not math.isnan(w.get("S", 255)) else 255)
            self._log_output(n, code, before)
        elif word in ("G90", "G91"):
            self.absolute = word == "G90"
        elif word == "G92":
            cur = list(self._gc_pos)
            for i, a in enumerate("XYZ"):
                if a in w:
                    cur[i] = w[a]
            self._bo = _sub(self._plan_end(), (cur[0], cur[1], cur[2]))
            self._gc_pos = (cur[0], cur[1], cur[2])
        elif word == "G28":
            yield from self._g28_home(w, code, n)
        elif word == "M114":
            p = self._gc_pos
            cnt = " ".join(f"{a}:{round(p[i] * self.STEPS_PER_MM[i])}" for i, a in enumerate("XYZ"))
            self.send(f"X:{p[0]:.2f} Y:{p[1]:.2f} Z:{p[2]:.2f} E:0.00 Count {cnt}")
        elif word == "M119":
            self.send("Reporting endstop status")
            for name in ("x_min", "y_min", "z_min"):
                self.send(f"{name}: open")
            if not self.grip.silent:
                self.send(f"z_probe: {'TRIGGERED' if self.switch_active() else 'open'}")
        elif word == "M211":
            if "S" in w:
                self.soft_endstops = bool(w["S"])
            for text in self._m211():
                self.send(text)
        elif word == "M503":
            for text in self._m503():
                self.send(text)
        elif word in ("G21", "M82", "M83", "M84", "M117", "M118", "G17", "M105"):
            pass
        else:
            self.send(f'echo:Unknown command: "{code}"')
        return "ok"

    def _m503(self) -> list[str]:
        s, v, a = self.STEPS_PER_MM, self.MAX_FEED_MM_S, self.MAX_ACCEL_MM_S2
        return ["echo:; Linear Units:", "echo:  G21 ; (mm)",
                "echo:; Steps per unit:", f"echo:  M92 X{s[0]:.2f} Y{s[1]:.2f} Z{s[2]:.2f}",
                "echo:; Max feedrates (units/s):", f"echo:  M203 X{v[0]:.2f} Y{v[1]:.2f} Z{v[2]:.2f}",
                "echo:; Max Acceleration (units/s2):", f"echo:  M201 X{a[0]:.2f} Y{a[1]:.2f} Z{a[2]:.2f}",
                "echo:; Acceleration (units/s2) (P<print-accel> R<retract-accel> T<travel-accel>):",
                "echo:  M204 P1000.00 R1000.00 T1000.00",
                "echo:; Advanced (B<min_segment_time_us> S<min_feedrate> T<min_travel_feedrate> J<junc_dev>):",
                "echo:  M205 B20000.00 S0.00 T0.00 J0.01",
                "echo:; Home offset:", "echo:  M206 X0.00 Y0.00 Z0.00",
                "echo:; Soft endstops:", *self._m211()]

    def _m211(self) -> list[str]:
        """Marlin 2.1 M211.cpp M211_report(): the replayable line, then both bounds (logical mm;
        STR_SOFT_MIN "  Min: ", STR_SOFT_MAX "  Max: ", each axis " X" value)."""
        lo, hi = (0.0, 0.0, 0.0), self.travel_mm
        on = self.soft_endstops
        return [f"echo:  M211 S{int(on)} ; {'ON' if on else 'OFF'}",
                f"echo:  Min:  X{lo[0]:.2f} Y{lo[1]:.2f} Z{lo[2]:.2f}   Max:  X{hi[0]:.2f} Y{hi[1]:.2f} Z{hi[2]:.2f}"]

    def _plan_end(self) -> Vec:
        return self.planner[-1].target if self.planner else self.mpos

    def _marlin_move(self, n: int, word: str, w: dict[str, float]) -> Gen:
        if "F" in w:
            self.feed_mm_min = w["F"]
        tgt = list(self._gc_pos)
        for i, a in enumerate("XYZ"):
            if a in w:
                tgt[i] = w[a] if self.absolute else tgt[i] + w[a]
                if self.soft_endstops:  # apply_motion_limits(): clamped, silently
                    tgt[i] = min(max(tgt[i], 0.0), self.travel_mm[i])
        target: Vec = (tgt[0], tgt[1], tgt[2])
        if target == self._gc_pos:
            self._begin(n, word)
            return
        self._busy_at = time.monotonic()
        limit = PLANNER_BLOCKS[self.kind]
        while len(self.planner) >= limit:  # planner.buffer_line() waits for a free block
            self._auto_cycle_start()
            self._busy()
            yield
        feed = self.feed_mm_min if self.feed_mm_min > 0 else 1500.0  # capped by M203 in _block
        b = self._block(n, word == "G0", _add(target, self._bo), feed)
        self.planner.append(b)
        self._gc_pos = target
        self._auto_cycle_start()

    # -- Klipper (klippy/gcode.py, toolhead.py) ------------------------------------------------
    #
    # Each command is handled in order and answered "ok" when handled; an error is "!! msg"
    # followed by "ok" (gcode.py acks a tty command after its error).  Moves go to the
    # lookahead queue; the gcode thread pauses while more than 2 s of motion is buffered
    # (toolhead BUFFER_TIME_HIGH).  G4 and SET_PIN are queued in step with motion (toolhead
    # dwell, output_pin lookahead callback); M400 waits for the moves; G28 homes.  A reset
    # (reset_at / reboot_at) is an MCU shutdown: "!! Lost communication with MCU 'mcu'", then
    # "!! Printer is not ready" until FIRMWARE_RESTART.

    def _klipper_main(self) -> Gen:
        while True:
            line = self._take_line()
            if line is None:
                self._auto_cycle_start()
                yield
                continue
            code = line.split(";", 1)[0].strip()
            if not code:
                continue
            if self.delay:
                yield from self._wait_s(self.delay)
            self.received.append(code)
            n = len(self.received)
            f = self.faults
            if f.port_loss_at == n:
                self._lose_port()
            if f.silent_after is not None and n > f.silent_after:
                self._silent = True
            if f.error_at == n:
                self.send(f'!! Unknown command:"{code.split()[0]}"')
                self._answer(n, "ok")
                continue
            err = yield from self._klipper_cmd(n, code)
            if err:
                self.send(f"!! {err}")
            self._answer(n, "ok")

    def _klipper_cmd(self, n: int, code: str) -> Generator[None, None, str | None]:
        word = code.split()[0].upper()
        if self.state == "Shutdown":
            if word == "FIRMWARE_RESTART":
                self.state = "Idle"
                self.send("// Klipper state: Ready")
                return None
            return "Printer is not ready"
        w = self._words(code) if word[:1] in "GM" else {}
        if word in ("G0", "G1"):
            if "F" in w:
                self.feed_mm_min = w["F"]
            tgt = list(self._gc_pos)
            for i, a in enumerate("XYZ"):
                if a in w:
                    tgt[i] = w[a] if self.absolute else tgt[i] + w[a]
            if any(not (0.0 <= tgt[i] <= self.travel_mm[i]) for i in range(3)):
                return f"Move out of range: {tgt[0]:.3f} {tgt[1]:.3f} {tgt[2]:.3f} [0.000]"
            while self._buffered_s() > 2.0 * self.time_scale:  # BUFFER_TIME_HIGH
                self._auto_cycle_start()
                yield
            if self.state == "Shutdown":  # shut down while this move waited for room: it is dropped
                return "Printer is not ready"
            target: Vec = (tgt[0], tgt[1], tgt[2])
            if target != self._gc_pos:
                self.planner.append(self._block(n, word == "G0", _add(target, self._bo),
                                                self.feed_mm_min or 1500.0))
                self._gc_pos = target
            return None
        if word == "SET_PIN":
            m = re.search(r"VALUE=([-+]?\d*\.?\d+)", code.upper())
            if not m:
                return "Error on 'SET_PIN': missing VALUE"
            value = float(m.group(1))
            self._queue_action(n, code, lambda: setattr(self, "fan", int(value > 0)))
            return None
        if word == "G4":
            ms = w.get("P", 0.0)
            self._queue_action(n, code, None, max(self.min_block_s, ms / 1000.0 * self.time_scale))
            return None
        self._begin(n, code)
        if word == "M400":
            yield from self._planner_sync()
        elif word == "G28":
            yield from self._g28_home(w, code, n)
        elif word in ("G90", "G91"):
            self.absolute = word == "G90"
        elif word == "M114":
            p = self._gc_pos
            self.send(f"X:{p[0]:.3f} Y:{p[1]:.3f} Z:{p[2]:.3f} E:0.000")
        elif word == "QUERY_ENDSTOPS":  # query_endstops.py: "x:open y:open z:TRIGGERED"
            z = "" if self.grip.silent else f" z:{'TRIGGERED' if self.switch_active() else 'open'}"
            self.send(f"x:open y:open{z}")
        elif word == "QUERY_BUTTON":
            if "BUTTON=VACUUM" in code.upper() and not self.grip.silent:
                self.send(f"// vacuum: {'PRESSED' if self.switch_active() else 'RELEASED'}")
        elif word in ("G21", "M82", "M83", "M84", "M117", "M118"):
            pass
        else:
            self.send(f'// Unknown command:"{word}"')
        return None

    def _klipper_shutdown(self, n: int) -> None:
        self._stop_motion()
        self._outputs_off("reset")
        self._log("reset", "mcu shutdown", n, "reset")
        self.position_lost = True
        self._homed = set()
        self.state = "Shutdown"
        self.send("!! Lost communication with MCU 'mcu'")

    def _buffered_s(self) -> float:
        return sum(b.real_s for b in self.planner) - self._elapsed

    def _queue_action(self, n: int, code: str, act: Callable[[], object] | None, real_s: float = 0.0) -> None:
        """A zero-distance planner entry run in step with motion (Klipper SET_PIN, G4)."""
        here = self._plan_end()
        b = _Block(n, False, here, here, 0.0, real_s, 1000.0, action=(code, act))
        self.planner.append(b)
