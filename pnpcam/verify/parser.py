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
from pnpcam.program_text import NUMBER, WORD, move_marker

_WORD = WORD
_EXT = re.compile(r"^[A-Z_][A-Z0-9_]*(\s+[A-Z0-9_]+=\S+)*$")
_LINE = re.compile(r"(?:\s*[A-Z]\s*" + NUMBER + r")*\s*")
_FIRST = re.compile(r"[A-Z][-+]?[\d.]+")
_N = re.compile(r"N\s*\d+\s*")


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
        m = move_marker(self.comment)
        return m[0] if m else None


def parse_line(raw: str, number: int) -> Line:
    """Parse one line of G-code (any dialect pnpcam knows)."""
    comment_parts: list[str] = []
    code = raw
    if "(" in code or ";" in code:
        pieces: list[str] = []
        rest = code
        while rest:
            po, sc = rest.find("("), rest.find(";")
            if sc != -1 and (po == -1 or sc < po):
                pieces.append(rest[:sc])
                comment_parts.append(rest[sc + 1 :])
                break
            if po == -1:
                pieces.append(rest)
                break
            close = rest.find(")", po + 1)
            if close == -1:
                raise VerifyError(f"line {number}: unclosed '(' comment")
            pieces.append(rest[:po])
            comment_parts.append(rest[po + 1 : close])
            rest = rest[close + 1 :]
        code = "".join(pieces)
    code = code.strip().upper()
    comment = "".join(comment_parts).strip()
    if "*" in code:  # RepRap checksum: "N12 G1 X1*57"
        code = code.split("*", 1)[0].strip()
    if code.startswith("N"):
        m = _N.match(code)
        if m:
            code = code[m.end() :]
    if not code:
        return Line(number, (), "", comment, "")
    if _LINE.fullmatch(code):  # fast path: a well-formed word line
        words = tuple((a, float(b)) for a, b in _WORD.findall(code))
        return Line(number, words, "", comment, " ".join(code.split()))
    first = code.split()[0]
    if not _FIRST.fullmatch(first) and _EXT.match(code):
        return Line(number, (), " ".join(code.split()), comment, " ".join(code.split()))
    # not a word line: name the first piece that is not a word
    pos = 0
    for m in _WORD.finditer(code):
        if code[pos : m.start()].strip():
            break
        pos = m.end()
    bad = code[pos:].strip().split()[0] if code[pos:].strip() else code
    raise VerifyError(f"line {number}: cannot read {bad!r} in {raw.strip()!r}")
