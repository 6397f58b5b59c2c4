"""A tolerant G-code line reader: comments (both styles), line numbers and checksums.

:func:`parse_line` turns one line into a :class:`Line`: the words as ``(letter, value)``
pairs, an extended command (Klipper style ``SET_PIN PIN=x VALUE=1``) as text, and the comment
text (used to read move markers).  Errors are :class:`~pnpcam.errors.VerifyError` naming the
line number.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pnpcam.errors import VerifyError

_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_EXT = re.compile(r"^[A-Z_][A-Z0-9_]*(\s+[A-Z0-9_]+=\S+)*$")
_MOVE = re.compile(r"move (\d+)/(\d+)")


@dataclass(frozen=True)
class Line:
    """One parsed line.

    Attributes:
        number: 1-based line number in the file.
        words: ``(letter, value)`` in order, e.g. ``(("G", 1.0), ("X", 10.0))``.
        extended: an extended command's normalized text, or "".
        comment: comment text, or "".
        text: the line's code with comments removed (normalized spacing, upper case).
    """

    number: int
    words: tuple[tuple[str, float], ...]
    extended: str
    comment: str
    text: str

    def move_marker(self) -> int | None:
        """The 1-based move number of a ``move N/M`` comment, or None."""
        m = _MOVE.search(self.comment)
        return int(m.group(1)) if m else None


def parse_line(raw: str, number: int) -> Line:
    """Parse one line of G-code (any dialect pnpcam knows)."""
    comment_parts: list[str] = []
    code_chars: list[str] = []
    depth = 0
    i = 0
    n = len(raw)
    while i < n:
        ch = raw[i]
        if depth:
            if ch == ")":
                depth = 0
            else:
                comment_parts.append(ch)
        elif ch == "(":
            depth = 1
        elif ch == ";":
            comment_parts.append(raw[i + 1 :])
            break
        else:
            code_chars.append(ch)
        i += 1
    if depth:
        raise VerifyError(f"line {number}: unclosed '(' comment")
    code = "".join(code_chars).strip().upper()
    comment = "".join(comment_parts).strip()
    if "*" in code:  # RepRap checksum: "N12 G1 X1*57"
        code = code.split("*", 1)[0].strip()
    if code.startswith("N"):
        m = re.match(r"N\s*\d+\s*", code)
        if m:
            code = code[m.end() :]
    if not code:
        return Line(number, (), "", comment, "")
    first = code.split()[0]
    if not re.fullmatch(r"[A-Z][-+]?[\d.]+", first) and _EXT.match(code):
        return Line(number, (), " ".join(code.split()), comment, " ".join(code.split()))
    words = []
    pos = 0
    for m in _WORD.finditer(code):
        gap = code[pos : m.start()]
        if gap.strip():
            raise VerifyError(f"line {number}: cannot read {gap.strip()!r} in {raw.strip()!r}")
        words.append((m.group(1), float(m.group(2))))
        pos = m.end()
    if code[pos:].strip():
        raise VerifyError(f"line {number}: cannot read {code[pos:].strip()!r} in {raw.strip()!r}")
    return Line(number, tuple(words), "", comment, " ".join(code.split()))
