"""Turning a program into the lines a controller is sent (pure).

Comments and blank lines are removed (GRBL counts every byte against its 128-byte receive
buffer; Marlin's line buffer is 96 bytes), and each sent line remembers its line number in the
file and the move it belongs to, for error reports and resume.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.errors import StreamError
from pnpcam.program_text import checksum, move_marker, numbered, strip_comment

__all__ = ["Outgoing", "checksum", "numbered", "prepare", "strip_comment"]


@dataclass(frozen=True)
class Outgoing:
    """Lines to send.

    Attributes:
        text: code without comments, e.g. ``"G0 X10 Y20 Z240"``.
        file_line: 1-based line number in the program file.
        move: 1-based move number (0 = preamble, before the first move).
        n_moves: number of moves in the program.
    """

    text: tuple[str, ...]
    file_line: tuple[int, ...]
    move: tuple[int, ...]
    n_moves: int


def prepare(program: str, from_move: int = 1, resume_lines: tuple[str, ...] = ()) -> Outgoing:
    """Lines of ``program`` to send, starting at move ``from_move``.

    When resuming (``from_move > 1``) the preamble (everything before move 1) is sent, then
    ``resume_lines`` (e.g. a vertical move to the clearance height), then the program from the
    boundary comment of ``from_move``: every move boundary is a safe point (vacuum off, head
    at its travel height).
    """
    text: list[str] = []
    file_line: list[int] = []
    move: list[int] = []
    current = 0
    n_moves = 0
    found = from_move <= 1
    for n, raw in enumerate(program.splitlines(), start=1):
        m = move_marker(raw) if ("(" in raw or ";" in raw) else None
        if m:
            current, n_moves = m
            if current == from_move and not found:
                found = True
                text.extend(resume_lines)
                file_line.extend([n] * len(resume_lines))
                move.extend([current] * len(resume_lines))
        code = strip_comment(raw)
        if not code:
            continue
        if current == 0 or current >= from_move:
            text.append(code)
            file_line.append(n)
            move.append(current)
    if not found:
        raise StreamError(f"--from-move {from_move}: the program has no 'move {from_move}/…' marker")
    return Outgoing(tuple(text), tuple(file_line), tuple(move), n_moves)
