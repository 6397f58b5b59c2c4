"""Guard lines: what makes any one rejected line harmless without holding the stream back (pure).

GRBL answers a line it rejects with ``error:N`` and goes on with the lines already in its
receive buffer (grbl/grbl#817); Marlin and Klipper run the commands queued behind an unknown
one.  Whatever is in flight behind a line must therefore be safe if that line never runs.  The
dry-run verifier lists the lines where that is not so (:class:`~pnpcam.verify.simulate.Hazard`):
a motion whose successor, run from the motion's start, would sweep through a part; the motion
and sync lines that place and time a vacuum switch; the vacuum lines themselves; mode lines.
For each it gives a *guard*: an idempotent line that is a no-op when the hazard ran and does its
work when it was rejected (``G1 Z50 F600`` after ``G1 X205 Y125 Z50 F600``: a zero-length move,
which GRBL, Marlin and Klipper drop from their planners; ``M9`` after ``M9``: no state change).
:func:`guard` sends each guard directly after its line, so the stream needs no barrier there:
the receive buffer stays full (docs/benchmarks.md, "Streaming").

A hazard with no guard (relative motion, a code with side effects) keeps a barrier: the next
line is sent only once the hazard is acknowledged (:mod:`pnpcam.stream.facts`).

The model is one rejection at a time: after a rejection the streamer sends nothing more and
stops (:mod:`pnpcam.stream.streamer`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pnpcam.machine.profile import MachineProfile
from pnpcam.stream.prepare import Outgoing


@dataclass(frozen=True)
class Guarded:
    """An :class:`Outgoing` with guard lines, and what the stream must still hold back.

    Attributes:
        out: the lines to send, guards included (a guard has its line's file line and move).
        is_guard: per line of ``out``, whether it is a guard.
        unguarded: indices into ``out`` of hazards with no guard: the line after each waits for
            its acknowledgement.
    """

    out: Outgoing
    is_guard: tuple[bool, ...]
    unguarded: frozenset[int]


def guard(out: Outgoing, hazards: Mapping[int, str | None]) -> Guarded:
    """``out`` with the guard of each hazard (index into ``out`` -> guard text or None) sent
    directly after it."""
    text: list[str] = []
    file_line: list[int] = []
    move: list[int] = []
    is_guard: list[bool] = []
    unguarded: set[int] = set()
    for i, line in enumerate(out.text):
        text.append(line)
        file_line.append(out.file_line[i])
        move.append(out.move[i])
        is_guard.append(False)
        if i not in hazards:
            continue
        g = hazards[i]
        if g is None:
            unguarded.add(len(text) - 1)
            continue
        text.append(g)
        file_line.append(out.file_line[i])
        move.append(out.move[i])
        is_guard.append(True)
    return Guarded(Outgoing(tuple(text), tuple(file_line), tuple(move), out.n_moves), tuple(is_guard),
                   frozenset(unguarded))


def guard_for(prof: MachineProfile, out: Outgoing, hazards: Mapping[int, str | None]) -> Guarded:
    """:func:`guard` where lines can be in flight behind a rejected one (character counting,
    or ``serial.max_in_flight`` > 1); with one line at a time nothing runs behind a rejection,
    and ``out`` goes as it is, with no barrier."""
    s = prof.serial
    if s.protocol == "char-count" or s.max_in_flight > 1:
        return guard(out, hazards)
    return Guarded(out, (False,) * len(out.text), frozenset())


def by_file_line(out: Outgoing, hazards: Mapping[int, str | None]) -> dict[int, str | None]:
    """Hazards keyed by program file line (a verifier run on the whole file, ``out`` prepared
    from move 1: one line of ``out`` per code line) -> keyed by index into ``out``."""
    return {i: hazards[n] for i, n in enumerate(out.file_line) if n in hazards}
