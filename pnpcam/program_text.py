"""The program-text contract shared by emit, verify and stream (pure).

A pnpcam program is G-code with a few conventions the other stages read back:

* the first line is a header comment ``pnpcam VERSION for machine NAME [FIRMWARE]``
  (:func:`header_text`, read back by :func:`built_for`);
* every move starts with a boundary comment ``move K/M pick [i, j, k] place [i, j, k]``
  (:func:`move_text`, read back by :func:`move_marker`); K is 1-based, M the number of moves;
* comments are ``( … )`` or ``; …`` (the dialect's ``format.comment``);
* on ok-per-line links with checksums each line is sent as ``N<n> <code>*<xor>``
  (:func:`numbered`).
"""

from __future__ import annotations

import re

#: a G-code number as the firmwares read it (sign, digits, an optional point: ``-1``, ``2.``,
#: ``.5``), a regular-expression fragment without a group: the one spelling every reader of
#: program text and controller answers builds its patterns from
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)"
#: a G-code word: its letter (group 1) and its number (group 2)
WORD = re.compile(r"([A-Z])\s*(" + NUMBER + r")")

_PAREN = re.compile(r"\([^)]*\)")
_MOVE = re.compile(r"move (\d+)/(\d+)")
_BUILT_FOR = re.compile(r"^\s*[;(]\s*pnpcam \S+ for machine (\S+) [\[(]")


def strip_comment(line: str) -> str:
    """``line`` without ``( … )`` and ``; …`` comments, stripped (case kept)."""
    out = _PAREN.sub("", line) if "(" in line else line
    return out.split(";", 1)[0].strip()


def code_text(raw: str) -> str:
    """A line's code without comments, single-spaced, upper case (for literal matches)."""
    return " ".join(strip_comment(raw).split()).upper()


def header_text(version: str, machine: str, firmware: str) -> str:
    """Text of the header comment (without comment delimiters)."""
    return f"pnpcam {version} for machine {machine} ({firmware})"


def built_for(text: str) -> str | None:
    """The machine profile named in a pnpcam program's first line, or None.

    Inverse of :func:`header_text` as emitted: ``(pnpcam 0.5.0 for machine NAME [FIRMWARE])``
    or ``; pnpcam 0.5.0 for machine NAME [FIRMWARE]``.
    """
    first = text.split("\n", 1)[0]
    m = _BUILT_FOR.match(first)
    return m.group(1) if m else None


def move_text(move_1: int, n_moves: int, pick: object, place: object) -> str:
    """Text of a move boundary comment; ``move_1`` is 1-based."""
    return f"move {move_1}/{n_moves} pick {pick} place {place}"


def move_marker(text: str) -> tuple[int, int] | None:
    """``(K, M)`` of a ``move K/M`` boundary in a comment or raw line, or None."""
    m = _MOVE.search(text)
    return (int(m.group(1)), int(m.group(2))) if m else None


def checksum(line: str) -> int:
    """RepRap checksum: XOR of all bytes of ``N<n> <code>``."""
    cs = 0
    for b in line.encode("ascii", "replace"):
        cs ^= b
    return cs


def numbered(n: int, code: str) -> str:
    """``N<n> <code>*<checksum>`` as Marlin expects with line numbers."""
    body = f"N{n} {code}"
    return f"{body}*{checksum(body)}"


_CELLS = re.compile(r"pick \[(-?\d+), (-?\d+), (-?\d+)\] place \[(-?\d+), (-?\d+), (-?\d+)\]")


def move_cells(text: str) -> tuple[tuple[int, int, int], tuple[int, int, int]] | None:
    """``(pick, place)`` grid cells named by a move boundary comment, or None."""
    m = _CELLS.search(text)
    if not m:
        return None
    v = [int(x) for x in m.groups()]
    return (v[0], v[1], v[2]), (v[3], v[4], v[5])
