"""The modal G-code interpreter shared by the verifier and :func:`trace_program` (no world).

:class:`Interpreter` reads one line at a time and returns a :class:`Step`: what the line does
(vacuum switch, dwell, homing, sensor wait, program end, a straight motion from one tip
position to another) and the violations the line has wherever it stands.  It tracks only the
controller's modal state: position (per axis, unknown until commanded or after homing),
G90/G91, G20/G21, feed rate, G0/G1.
"""

from __future__ import annotations

import re
from typing import NamedTuple

from pnpcam.errors import VerifyError
from pnpcam.machine.profile import MachineProfile
from pnpcam.post.emit import fmt_num
from pnpcam.program_text import code_text
from pnpcam.verify.decode import HARMLESS, Ctx, Decoded, decode, decode_plain, signature
from pnpcam.verify.parser import parse_line

Point = tuple[float, float, float]

SKIP, CONFIRM, HOME, VAC_ON, VAC_OFF, CODE = range(6)


class Step(NamedTuple):
    """What one line does (a named tuple: one is made per line, ~4× faster than a frozen
    dataclass of ten fields).

    Attributes:
        kind: SKIP (no code), CONFIRM (vacuum sensor wait), HOME, VAC_ON, VAC_OFF or CODE.
        marker: the 1-based move number of a ``move N/M`` comment on the line, or None.
        errors: violations of the line itself.
        sig: the line's normalized words (for "sync line before the vacuum switch").
        dwell_s: dwell on the line, or None.
        ends: the line ends the program (M2/M30).
        start, end: tip positions (work mm) before and after a motion on the line; ``end`` is
            None when some axis is still unknown, ``start`` None when it was unknown before.
        moved: the line commands motion words.
        feed_mm_min: path feed of a G1 motion, 0 for G0.
    """

    kind: int
    marker: int | None
    errors: tuple[str, ...] = ()
    sig: tuple[str, ...] = ()
    dwell_s: float | None = None
    ends: bool = False
    start: Point | None = None
    end: Point | None = None
    moved: bool = False
    feed_mm_min: float = 0.0


_OWORD = re.compile(r"^[oO](\d+)\s+(while|if|endwhile|endif)\b", re.IGNORECASE)


class Interpreter:
    """Modal state of the controller for one program on one machine profile."""

    def __init__(self, prof: MachineProfile) -> None:
        d = prof.dialect
        self.prof = prof
        self.cx = Ctx(
            accepted=frozenset(a.upper() for a in d.accepted),
            harmless=frozenset({"G54", "M400", *HARMLESS, *(x.split()[0] for x in d.preamble)}),
            on_sig=signature(prof.vacuum_lines(True)[-1]),
            off_sig=signature(prof.vacuum_lines(False)[-1]),
            firmware=d.firmware,
            dwell_word=d.dwell_word,
            dwell_units=d.dwell_units,
            dwell_scale=0.001 if d.dwell_units == "ms" else 1.0,
            one_command_per_line=d.one_command_per_line,
        )
        self.home_lines = frozenset(code_text(h) for h in d.home)
        waits = sorted({code_text(c) for c in prof.confirm_lines()} - {""})
        self.confirm = (re.compile("|".join(re.escape(t).replace(re.escape("$MOVE"), r"\d+") for t in waits))
                        if waits else None)
        # a program that reads the vacuum switch itself (LinuxCNC [vacuum.sense]): its waits and
        # counters are sensor lines, and its O-word blocks (the retry loop, the abort) are the
        # branches a confirmed grip never takes: the verifier follows the confirmed run
        self.sense_wait = ""
        if prof.sense is not None and prof.dialect.sense and prof.dialect.sense[prof.sense.method].how == "program":
            way = prof.dialect.sense[prof.sense.method]
            wait = way.wait_active if prof.sense.held_when == "active" else way.wait_inactive
            self.sense_wait = code_text(wait.replace("$input", prof.sense.input).replace(
                "$timeout", fmt_num(prof.sense.timeout_s, d.decimals)))
        self._block: str | None = None  # the O-word label of the block being skipped
        self.literal = bool(self.home_lines) or self.confirm is not None
        # whether a homing or sensor line could itself be a plain G0/G1 line (decode_plain): else
        # those lines skip the literal checks
        self.literal_motion = any(t.startswith(("G0", "G1")) for t in (*self.home_lines, *waits))
        self.off = prof.tool_offset_mm
        self.pos: list[float | None] = [None, None, None]  # commanded, work mm
        self._tip: Point | None = None  # pos + tool offset (None while an axis is unknown), kept with pos
        self.absolute = True
        self.scale = 1.0
        self.feed = 0.0
        self.motion = "G0"
        self._cache: dict[str, Decoded] = {}  # lines repeat a lot (same columns, same codes)

    def tip(self) -> Point | None:
        """The tool tip (work mm): the commanded position plus the tool offset, None while an
        axis is unknown."""
        return self._tip

    def _set_pos(self, pos: list[float | None]) -> None:
        self.pos = pos
        o = self.off
        p0, p1, p2 = pos
        self._tip = None if p0 is None or p1 is None or p2 is None else (p0 + o[0], p1 + o[1], p2 + o[2])

    def _sense_step(self, raw: str) -> Step | None:
        """A line of a program's own sensor check (see ``sense_wait``), or None."""
        t = raw.strip()
        m = _OWORD.match(t)
        if self._block is not None:
            if m and m.group(1) == self._block and m.group(2).lower() in ("endwhile", "endif"):
                self._block = None
            return Step(CONFIRM, None)
        if m:
            self._block = m.group(1)
            return Step(CONFIRM, None)
        if t.startswith("#<") or code_text(t) == self.sense_wait:
            return Step(CONFIRM, None)
        return None

    def step(self, raw: str, n: int) -> Step:
        """Interpret line ``n`` (1-based) and update the modal state."""
        if self.sense_wait:
            st = self._sense_step(raw)
            if st is not None:
                return st
        dec = self._cache.get(raw)  # a cached line is neither a sensor wait nor a homing line
        if dec is None:
            dec = decode_plain(raw, self.cx)
            if dec is None or self.literal_motion:  # a plain motion line is no homing or sensor line
                ct = code_text(raw) if self.literal else ""
                if self.confirm is not None and self.confirm.fullmatch(ct):
                    return Step(CONFIRM, None)
                if ct in self.home_lines:
                    self._set_pos([None, None, None])  # the machine's reference, wherever that is in work mm
                    return Step(HOME, None, sig=(ct,))
            if dec is None:
                try:
                    ln = parse_line(raw, n)
                except VerifyError as exc:
                    return Step(CODE, None, (str(exc).split(": ", 1)[1],))
                dec = decode(ln, self.cx)
            if dec.marker is None:
                self._cache[raw] = dec
        if dec.empty:
            return Step(SKIP, dec.marker)
        if dec.vac:
            return Step(VAC_ON if dec.vac == 1 else VAC_OFF, dec.marker, dec.errors, dec.sig)
        errors = list(dec.errors)
        if dec.set_abs is not None:
            self.absolute = dec.set_abs
        if dec.set_scale is not None:
            self.scale = dec.set_scale
        if dec.motion is not None:
            self.motion = dec.motion
        if dec.feed is not None:
            self.feed = dec.feed * self.scale
        if dec.axes is None:
            return Step(CODE, dec.marker, tuple(errors), dec.sig, dec.dwell_s, dec.ends)
        start = self._tip
        new = list(self.pos)
        for a, v in enumerate(dec.axes):
            if v is None:
                continue
            v *= self.scale
            if self.absolute:
                new[a] = v
            elif self.pos[a] is None:
                errors.append("relative move before the position is known")
            else:
                new[a] = float(self.pos[a]) + v  # type: ignore[arg-type]
        feed = self.feed if self.motion == "G1" else 0.0
        if self.motion == "G1" and self.feed <= 0.0 and self.prof.dialect.feed_required and not dec.errors:
            # (a line with its own error, such as F-600, is refused for that: one reason is enough)
            errors.append(f"feed move (G1) before any feed rate (F) is set: {self.cx.firmware} refuses it")
        self._set_pos(new)
        return Step(CODE, dec.marker, tuple(errors), dec.sig, dec.dwell_s, dec.ends, start, self._tip, True, feed)
