"""What a controller's answer line means (pure): :func:`classify` with the dialect's patterns.

The patterns are data (the dialect's ``[link]`` table, :class:`pnpcam.post.dialect.Link`):
GRBL's welcome banner and Marlin's ``start`` mean the board has reset; ``Resend: N`` asks for
line N again; ``echo:busy`` keeps the link alive.  An answer that is not printable ASCII (a
garbled ``ok``) is :attr:`Kind.GARBLED`, never mistaken for silence.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass

from pnpcam.post.dialect import Link


class Kind(enum.Enum):
    OK = "ok"
    ERROR = "error"
    ALARM = "alarm"
    RESET = "reset"
    RESEND = "resend"
    BUSY = "busy"
    HALT = "halt"
    UNKNOWN_COMMAND = "unknown-command"
    STATUS = "status"
    INFO = "info"
    GARBLED = "garbled"


@dataclass(frozen=True)
class Answer:
    """One classified answer line.

    Attributes:
        kind: what it means.
        text: the line as received (stripped).
        number: the line number of a RESEND, else None.
    """

    kind: Kind
    text: str
    number: int | None = None


_DIGITS = re.compile(r"\d+")
_PRINTABLE = re.compile(r"^[\x20-\x7e]*$")


def _matches(text: str, prefix: str, exact_word: bool) -> bool:
    if exact_word and not prefix.endswith((" ", ":")):
        return text == prefix  # Marlin's boot line is the word "start" alone
    return text.startswith(prefix)


def classify(text: str, link: Link) -> Answer:
    """Classify one stripped, non-empty answer line with the dialect's ``[link]`` patterns."""
    if text in link.ok:  # the answer to nearly every line, first
        return Answer(Kind.OK, text)
    if not _PRINTABLE.match(text):
        return Answer(Kind.GARBLED, text)
    low = text.lower()
    for p in link.resend:  # "Resend: 12" / "rs 12"
        if low.startswith(p.lower()):
            m = _DIGITS.search(text[len(p):])
            return Answer(Kind.RESEND, text, int(m.group()) if m else None)
    # halt before error: Marlin's "Error:Printer halted" starts like an error
    for kind, prefixes in ((Kind.HALT, link.halt), (Kind.ALARM, link.alarm), (Kind.RESET, link.reset),
                           (Kind.BUSY, link.busy), (Kind.UNKNOWN_COMMAND, link.unknown_command),
                           (Kind.ERROR, link.error)):
        if any(_matches(text, p, kind is Kind.RESET) for p in prefixes):
            return Answer(kind, text)
    for p in link.ok:
        if low == p or low.startswith(p + " "):
            return Answer(Kind.OK, text)
    if text.startswith("<") and text.endswith(">"):
        return Answer(Kind.STATUS, text)
    return Answer(Kind.INFO, text)


@dataclass(frozen=True)
class Status:
    """A GRBL status report ``<State|MPos:x,y,z|Bf:b,r|WCO:x,y,z|…>``.

    Attributes:
        state: "Idle", "Run", "Hold", "Alarm", "Check", "Home", "Door", "Jog", "Sleep".
        sub: the substate after ':' (``Hold:1`` -> 1), or None.
        mpos_mm, wpos_mm, wco_mm: positions when reported (mm), else None.
        planner_free, rx_free: the ``Bf:`` fields, else None.
    """

    state: str
    sub: int | None
    mpos_mm: tuple[float, float, float] | None
    wpos_mm: tuple[float, float, float] | None
    wco_mm: tuple[float, float, float] | None
    planner_free: int | None
    rx_free: int | None


def _vec(s: str) -> tuple[float, float, float] | None:
    try:
        v = [float(x) for x in s.split(",")[:3]]
    except ValueError:
        return None
    return (v[0], v[1], v[2]) if len(v) == 3 else None


def parse_status(text: str) -> Status | None:
    """A GRBL 1.1 status report, or None when ``text`` is not one."""
    if not (text.startswith("<") and text.endswith(">")):
        return None
    fields = text[1:-1].split("|")
    head = fields[0].split(":")
    state = head[0]
    sub = int(head[1]) if len(head) > 1 and head[1].isdigit() else None
    mpos = wpos = wco = None
    pf = rf = None
    for f in fields[1:]:
        key, _, val = f.partition(":")
        if key == "MPos":
            mpos = _vec(val)
        elif key == "WPos":
            wpos = _vec(val)
        elif key == "WCO":
            wco = _vec(val)
        elif key == "Bf":
            parts = val.split(",")
            if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
                pf, rf = int(parts[0]), int(parts[1])
    return Status(state, sub, mpos, wpos, wco, pf, rf)
