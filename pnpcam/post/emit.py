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


def program_sense(prof: MachineProfile) -> bool:
    """Whether the program itself reads the vacuum switch (a ``program`` sense: LinuxCNC)."""
    s = prof.sense
    ways = prof.dialect.sense or {}
    return s is not None and s.method in ways and ways[s.method].how == "program"


SENSE_TRIES = "#<_pnp_tries>"  # the named parameter counting a pick's retries


def sense_loop(prof: MachineProfile, move: int, pick: tuple[int, ...], z_pick_mm: float) -> list[str]:
    """The lines after "vacuum on" of 1-based ``move`` that wait for the switch and retry the pick
    (tip at ``z_pick_mm``, commanded work mm) up to ``sense.retries`` times, then abort (LinuxCNC):
    ``M66`` leaves -1 in ``#5399`` on a timeout; an O-word while loop switches the vacuum off, rises
    ``approach_mm``, descends again, switches it on and waits again; when the retries run out the
    vacuum goes off, the head rises and ``(abort, …)`` ends the program with a message.  Labels are
    ``o<move><1|2>``: unique per program (rs274 rejects a duplicate O-word label)."""
    s = prof.sense
    assert s is not None and prof.dialect.sense is not None
    way = prof.dialect.sense[s.method]
    d = prof.dialect
    dec = d.decimals
    wait = (way.wait_active if s.held_when == "active" else way.wait_inactive)
    wait = wait.replace("$input", s.input).replace("$timeout", fmt_num(s.timeout_s, dec))
    feed = f"F{fmt_num(prof.approach_feed_mm_min, dec)}"
    z_up = f"Z{fmt_num(z_pick_mm + prof.approach_mm, dec)}"
    z_down = f"Z{fmt_num(z_pick_mm, dec)}"

    def dwell(v: float) -> list[str]:
        v *= 1000.0 if d.dwell_units == "ms" else 1.0
        return [f"G4 {d.dwell_word}{fmt_num(v, 0 if d.dwell_units == 'ms' else dec)}"] if v > 0 else []

    off, on = prof.vacuum_lines(False), prof.vacuum_lines(True)
    cell = "[" + ", ".join(str(int(c)) for c in pick) + "]"
    tries = s.retries + 1
    return [
        wait, f"{SENSE_TRIES} = 0",
        f"o{move}1 while [[{way.failed}] AND [{SENSE_TRIES} LT {s.retries}]]",
        *off, *dwell(prof.settle_off_s), f"G1 {z_up} {feed}", f"G1 {z_down} {feed}", *on,
        wait, f"{SENSE_TRIES} = [{SENSE_TRIES} + 1]",
        f"o{move}1 endwhile",
        f"o{move}2 if [{way.failed}]",
        *off, *dwell(prof.settle_off_s), f"G1 {z_up} {feed}",
        comment(d, f"abort, pick of move {move} at {cell} failed {tries} time{'s' if tries > 1 else ''}: the cell "
                   "may be empty or the part stuck"),
        f"o{move}2 endif",
    ]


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
    in_program = program_sense(prof)  # LinuxCNC: the program itself checks, retries and aborts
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

    cur = [float("nan")] * 3
    for n, k in enumerate(kinds):
        if k in (RAPID, FEED):
            cur = [v if v == v else c for v, c in zip(xyz[n], cur, strict=True)]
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
            elif in_program:
                out += sense_loop(prof, moves[n] + 1, tuple(picks[moves[n]]), cur[2])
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
