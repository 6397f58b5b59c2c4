"""Toolpath -> G-code text, one mechanism for every dialect (the dialect is data).

The output is deterministic: same toolpath, profile and header, same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam import __version__
from pnpcam.machine.profile import MachineProfile
from pnpcam.post.dialect import Dialect
from pnpcam.program_text import header_text, move_text
from pnpcam.toolpath.ops import DWELL, FEED, MARK, RAPID, VAC_OFF, VAC_ON, Toolpath


@dataclass(frozen=True)
class Program:
    """A G-code program.

    Attributes:
        text: the whole program, ``\\n`` line ends, final newline.
        n_lines: number of lines.
        move_first_line: ``int64 (n_moves,)`` 1-based line of each move's boundary comment.
    """

    text: str
    n_lines: int
    move_first_line: np.ndarray


def fmt_num(v: float, decimals: int) -> str:
    """Fixed-point without trailing zeros: 10 -> "10", 10.5 -> "10.5", -0.0 -> "0"."""
    s = f"{v:.{decimals}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def comment(d: Dialect, text: str) -> str:
    clean = text.replace("(", "[").replace(")", "]").replace(";", ",")
    return f"({clean})" if d.comment == "paren" else f"; {clean}"


def emit(tp: Toolpath, prof: MachineProfile, header: tuple[str, ...] = ()) -> Program:
    """Post-process ``tp`` for ``prof``'s dialect (pure)."""
    d = prof.dialect
    dec = d.decimals
    out: list[str] = []
    out.append(comment(d, header_text(__version__, prof.name, d.firmware)))
    out += [comment(d, h) for h in header]
    if prof.home_at_start and d.home_first:
        out += list(d.home)  # GRBL: nothing else is accepted before homing
    out += list(d.preamble)
    if prof.work_offset == "set":
        x, y, z = prof.work_offset_mm
        out.append(" ".join([*d.work_offset_set, f"X{fmt_num(x, dec)}", f"Y{fmt_num(y, dec)}", f"Z{fmt_num(z, dec)}"]))
    if prof.work_offset in ("set", "user") and d.work_offset_select:
        out.append(d.work_offset_select)
    on_lines = prof.vacuum_lines(True)
    confirm = bool(prof.confirm_lines())  # wait for the vacuum sensor after each "vacuum on"
    off_lines = prof.vacuum_lines(False)
    out += off_lines  # start with the vacuum off whatever state the machine was left in
    if prof.home_at_start and not d.home_first:
        out += list(d.home)  # then home (nothing is held)
    rapid_f = f" F{fmt_num(prof.rapid_feed_mm_min, dec)}" if d.rapid_needs_feed else ""
    n_moves = tp.n_moves
    first_line = np.zeros(n_moves, dtype=np.int64)
    kinds = tp.kind.tolist()
    xyz = tp.xyz_mm.tolist()
    feeds = tp.feed_mm_min.tolist()
    dwells = tp.dwell_s.tolist()
    moves = tp.move.tolist()
    picks = tp.picks.tolist()
    places = tp.places.tolist()
    words_of: dict[tuple[str, float], str] = {}  # "X12.5" per axis and value: coordinates repeat

    def word(letter: str, v: float) -> str:
        w = words_of.get((letter, v))
        if w is None:
            w = words_of[(letter, v)] = f"{letter}{fmt_num(v, dec)}"
        return w

    for n, k in enumerate(kinds):
        if k in (RAPID, FEED):
            words = ["G0" if k == RAPID else "G1"]
            for letter, v in zip("XYZ", xyz[n], strict=True):
                if v == v:  # not NaN
                    words.append(word(letter, v))
            line = " ".join(words)
            if k == FEED:
                line += f" F{fmt_num(feeds[n], dec)}"
            else:
                line += rapid_f
            out.append(line)
        elif k == MARK:
            m = moves[n]
            first_line[m] = len(out) + 1
            out.append(comment(d, move_text(m + 1, n_moves, picks[m], places[m])))
        elif k == VAC_ON:
            out += on_lines
            if confirm:
                out += prof.confirm_lines(moves[n] + 1)
        elif k == VAC_OFF:
            out += off_lines
        elif k == DWELL:
            v = dwells[n] * (1000.0 if d.dwell_units == "ms" else 1.0)
            out.append(f"G4 {d.dwell_word}{fmt_num(v, 0 if d.dwell_units == 'ms' else dec)}")
    out.append(comment(d, "end of job"))
    out += list(d.sync_end) if d.sync_end != d.postamble else []
    out += list(d.postamble)
    if d.line_numbers:
        step = d.line_number_step
        out = [line if line.startswith(("(", ";")) else f"N{(i + 1) * step} {line}" for i, line in enumerate(out)]
    return Program("\n".join(out) + "\n", len(out), first_line)
