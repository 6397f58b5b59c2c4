"""Fake controllers on a real pseudo-terminal, speaking GRBL 1.1 and Marlin 2 / Klipper
serial protocols, with injectable faults.

The fake owns the pty master; the code under test opens the slave path like a serial port.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field


@dataclass
class Faults:
    error_at: int | None = None  # answer error:20 / !! to the n-th code line (1-based)
    alarm_after: int | None = None  # GRBL: ALARM:1 after n lines
    silent_after: int | None = None  # stop answering after n lines
    reset_after: int | None = None  # GRBL: banner (controller reset) after n lines
    corrupt: set[int] = field(default_factory=set)  # Marlin: garble the n-th numbered line (noise)
    busy_every: int | None = None  # Marlin: "echo:busy: processing" before every n-th ok
    kill_at: int | None = None  # Marlin: "Error:Printer halted. kill() called!"
    unknown: set[str] = field(default_factory=set)  # Marlin: command words this build lacks (skipped)
    boot_s: float = 0.0  # the board resets when the port opens: input is lost for this long
    eeprom_s: float = 0.0  # GRBL: an EEPROM write (G10, G28.1, G30.1, $x=) stops serial RX this long


class FakeController(threading.Thread):
    """Base: a thread reading the pty master, answering line by line."""

    def __init__(self, kind: str, faults: Faults | None = None, line_delay_s: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.kind = kind
        self.faults = faults or Faults()
        self.delay = line_delay_s
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # a serial line: no echo, no line editing (pyserial does the same)
        self.path = os.ttyname(self.slave)
        self.received: list[str] = []  # code lines, as received (numbers and checksums removed)
        self.realtime: list[str] = []  # GRBL realtime characters received (!, ~, ?, ctrl-x)
        self.lost = 0  # lines sent while the board was booting or writing EEPROM
        self.check_mode = False  # GRBL $C
        self.checked: list[str] = []  # lines parsed in check mode (no motion)
        self.alarm = False  # GRBL refuses $C unless idle (grbl/system.c: STATUS_IDLE_ERROR)
        self.raw: list[str] = []
        self.max_buffered_bytes = 0
        self.max_unanswered = 0
        self.overflow = False
        self.stop = threading.Event()
        self.booted_at = time.monotonic() + self.faults.boot_s
        if not self.faults.boot_s:
            self.banner()

    def send(self, text: str) -> None:
        os.write(self.master, (text + "\r\n").encode())

    def banner(self) -> None:
        if self.kind == "grbl":
            self.send("")
            self.send("Grbl 1.1h ['$' for help]")
        elif self.kind == "marlin":
            self.send("start")

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=5)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def run(self) -> None:
        buf = b""
        booting = bool(self.faults.boot_s)
        while not self.stop.is_set():
            if booting and time.monotonic() >= self.booted_at:
                booting = False
                self.banner()
            r, _, _ = select.select([self.master], [], [], 0.02)
            if r:
                try:
                    chunk = os.read(self.master, 4096)
                except OSError:
                    return
                if booting:
                    self.lost += chunk.count(b"\n")  # the bootloader does not pass input on
                    continue
                if self.kind == "grbl":
                    # realtime commands never reach the line buffer (GRBL's serial ISR takes them)
                    for rt in (b"!", b"~", b"?", b"\x18"):
                        self.realtime += [rt.decode()] * chunk.count(rt)
                        chunk = chunk.replace(rt, b"")
                buf += chunk
                if self.kind == "grbl":
                    # bytes waiting in GRBL's 128-byte serial receive buffer
                    self.max_buffered_bytes = max(self.max_buffered_bytes, len(buf))
                    if len(buf) > 128:
                        self.overflow = True
            while True:
                cut = min((i for i in (buf.find(b"\n"), buf.find(b"\r")) if i >= 0), default=-1)
                if cut < 0:
                    break
                line, buf = buf[:cut].decode(errors="replace"), buf[cut + 1 :]
                self.max_unanswered = max(self.max_unanswered, buf.count(b"\n") + 1)
                if self.delay:
                    time.sleep(self.delay)
                if self.kind == "grbl" and self.faults.eeprom_s and _writes_eeprom(line.strip()):
                    # GRBL Known Issues: the AVR disables interrupts, serial RX included, while it
                    # writes EEPROM, then answers: what arrives meanwhile (and the rest of the
                    # burst still on the wire) is lost
                    time.sleep(self.faults.eeprom_s)
                    while select.select([self.master], [], [], 0)[0]:
                        buf += os.read(self.master, 4096)
                    self.lost += buf.count(b"\n")
                    buf = b""
                self.handle(line.strip())

    def handle(self, line: str) -> None:
        getattr(self, f"_{self.kind}")(line)

    # -- GRBL 1.1: "ok" / "error:N" per line, empty lines answered "ok" ------------------

    def _grbl(self, line: str) -> None:
        f = self.faults
        if not line:
            self.send("ok")
            return
        if line == "$C":  # grbl/system.c: toggle check mode; leaving it soft-resets
            if self.check_mode:
                self.check_mode = False
                self.send("[MSG:Disabled]")
                self.send("ok")
                self.send("")
                self.send("Grbl 1.1h ['$' for help]")
            elif self.alarm:
                self.send("error:8")
            else:
                self.check_mode = True
                self.checked = []
                self.send("[MSG:Enabled]")
                self.send("ok")
            return
        if self.check_mode:
            if line.startswith("$"):  # grbl/system.c: $H and other $ commands need IDLE (or ALARM)
                self.send("error:8")
                return
            self.checked.append(line)
            self.send("error:20" if len(self.checked) == f.error_at else "ok")
            return
        self.received.append(line)
        n = len(self.received)
        if f.silent_after is not None and n > f.silent_after:
            return
        if f.reset_after is not None and n > f.reset_after:
            self.send("Grbl 1.1h ['$' for help]")
            return
        if f.alarm_after is not None and n > f.alarm_after:
            self.send("ALARM:1")
            return
        if n != f.error_at and line.split(" ", 1)[0] in ("M2", "M30"):
            self.send("[MSG:Pgm End]")  # GRBL 1.1 report.c: MESSAGE_PROGRAM_END, before the ok
        self.send("error:20" if n == f.error_at else "ok")

    # -- Marlin 2: N<n> … *<xor>, Resend, echo:busy ---------------------------------------
    last_line = 0
    oks = 0

    def _marlin(self, line: str) -> None:
        f = self.faults
        if not line:
            return
        self.raw.append(line)
        if line.startswith("N"):
            idx = len(self.raw)
            if idx in f.corrupt:
                line = line.replace("X", "Y", 1) if "X" in line else line[:-1] + "0"
            body, _, cs = line.partition("*")
            num = int(body.split()[0][1:])
            code = body.split(" ", 1)[1] if " " in body else ""
            xor = 0
            for b in body.encode():
                xor ^= b
            if not cs or int(cs) != xor:
                self._resend("Error:checksum mismatch, Last Line: ")
                return
            if num != self.last_line + 1:
                self._resend("Error:Line Number is not Last Line Number+1, Last Line: ")
                return
            self.last_line = num
        else:
            code = line
        if code.startswith("M110"):
            self.last_line = int(code.split("N")[1]) if "N" in code else 0
            self.send("ok")
            return
        self.received.append(code)
        n = len(self.received)
        if f.silent_after is not None and n > f.silent_after:
            return
        if f.kill_at == n:
            self.send("Error:Printer halted. kill() called!")
            return
        if code.split(" ", 1)[0] in f.unknown:
            # Marlin 2 gcode.cpp: SERIAL_ECHO_MSG(STR_UNKNOWN_COMMAND, command, "\""), then "ok"
            self.send(f'echo:Unknown command: "{code}"')
        self.oks += 1
        if f.busy_every and self.oks % f.busy_every == 0:
            self.send("echo:busy: processing")
        self.send("ok")

    def _resend(self, msg: str) -> None:
        self.send(f"{msg}{self.last_line}")
        self.send(f"Resend: {self.last_line + 1}")
        self.send("ok")

    # -- Klipper: "ok" per command, "!! …" on errors ---------------------------------------
    def _klipper(self, line: str) -> None:
        if not line:
            return
        self.received.append(line)
        n = len(self.received)
        if self.faults.error_at == n:
            self.send(f'!! Unknown command:"{line.split()[0]}"')
            return
        self.send("ok")


def _writes_eeprom(line: str) -> bool:
    word = line.split(" ", 1)[0].upper()
    return word in ("G10", "G28.1", "G30.1") or (word.startswith("$") and "=" in word)
