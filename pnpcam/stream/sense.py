"""Reading the vacuum switch while streaming (pure): where the streamer checks a grip, the
lines of a retry, what an answer says (``[vacuum.sense]``, docs/machines.md).

Two kinds of *sense points*, each a line index of the :class:`~pnpcam.stream.prepare.Outgoing`
that is not sent before the switch was read (with every earlier line executed):

* **grip** — the first motion after a pick's vacuum-on (and its settle dwell): the lift.  A
  part not held there is picked again: vacuum off, rise ``approach_mm``, descend again, vacuum
  on, settle, read — up to ``retries`` times, each retry's lines proven safe by the verifier on
  the live world (the run's executed lines followed by the retry) as the set-down lines of
  :mod:`pnpcam.stream.recovery` are.  When the retries run out: vacuum off, rise (proven the
  same way), and the safe stop, with no part held.
* **carry** — on firmwares read by a query (Marlin ``M119``, Klipper ``QUERY_BUTTON``), the last
  motion before the place's vacuum-off: the descent onto the place.  The part must still be
  held there, else it was lost in the carry: the machine stands (nothing was in flight) and
  the run stops.  GRBL has no carry point: its status reports (``Pn:``) are polled every
  ``poll_s`` while a part is carried, and a drop holds the machine at once.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.post.emit import fmt_num
from pnpcam.stream.facts import MOTION, VAC_OFF, VAC_ON, Facts
from pnpcam.stream.prepare import Outgoing

#: (lines the run executed so far, move, lines to send) -> whether the verifier proves them safe
#: (ending with the move's part back in its pick cell)
Prove = Callable[[tuple[str, ...], int, tuple[str, ...]], bool]


@dataclass(frozen=True)
class SenseJob:
    """What the streamer needs to read the switch (see module doc).

    Attributes:
        how: ``"status"`` (GRBL: a letter of a status-report field) or ``"query"``.
        field, letter: ``status``: the field (``Pn``) and the letter of the input (``P``).
        query: ``query``: the lines sent to read it (``M400``, ``M119``), ``$input`` filled in.
        answer: ``query``: the answer line's pattern (group 1: the state word).
        active: ``query``: the state word of an active input.
        held_when_active: a part is held when the input reads active (else: when inactive).
        retries: picks tried again before the run stops.
        poll_s: status query period while a part is carried (``status``).
        grip: line index of each grip point -> move (1-based).
        carry: line index of each carry point -> move (``query`` firmwares).
        place_mm: move -> commanded tip position (work mm) of its vacuum-off.
        carry_end: move -> index of the vacuum-off that sets its part down.
        retry_lines: move -> the lines of one retry (from the pick's contact point back to it).
        release_lines: move -> the lines that let go of a failed pick (vacuum off, rise).
        vacuum_off: the profile's vacuum-off lines.
        prove: the verifier on the live world, or None (an unproven program: retries are then
            the lines of the program's own pick, sent as they are).
        retry_s: machine time of one retry, s.
    """

    how: str
    field: str
    letter: str
    query: tuple[str, ...]
    answer: re.Pattern[str] | None
    active: str
    held_when_active: bool
    retries: int
    poll_s: float
    grip: Mapping[int, int]
    carry: Mapping[int, int]
    place_mm: Mapping[int, tuple[float, float, float]]
    carry_end: Mapping[int, int]
    retry_lines: Mapping[int, tuple[str, ...]]
    release_lines: Mapping[int, tuple[str, ...]]
    vacuum_off: tuple[str, ...]
    prove: Prove | None
    retry_s: float

    def points(self) -> frozenset[int]:
        return frozenset(self.grip) | frozenset(self.carry)


def pins(text: str, field: str = "Pn") -> str | None:
    """The letters of a GRBL status report's ``Pn:`` field ("" when the field is left out: no
    input active, report.c), or None when ``text`` is no status report."""
    if not (text.startswith("<") and text.endswith(">")):
        return None
    for f in text[1:-1].split("|")[1:]:
        key, _, val = f.partition(":")
        if key == field:
            return val
    return ""


def held_in_status(sj: SenseJob, text: str) -> bool | None:
    """Whether the status report ``text`` says a part is held (None: not a status report, or the
    switch is not read from status reports)."""
    p = pins(text, sj.field) if sj.how == "status" else None
    if p is None:
        return None
    return (sj.letter in p) == sj.held_when_active


def held_in_answer(sj: SenseJob, lines: list[str]) -> bool | None:
    """Whether the answer lines to the query say a part is held (None: no line reports the input)."""
    assert sj.answer is not None
    for line in lines:
        m = sj.answer.search(line.strip())
        if m:
            return (m.group(1) == sj.active) == sj.held_when_active
    return None


def _lines(prof: MachineProfile, here: tuple[float, float, float], retry: bool) -> tuple[str, ...]:
    d = prof.dialect
    dec = d.decimals

    def f(v: float) -> str:
        return fmt_num(v, dec)

    def dwell(v: float) -> list[str]:
        v *= 1000.0 if d.dwell_units == "ms" else 1.0
        return [f"G4 {d.dwell_word}{fmt_num(v, 0 if d.dwell_units == 'ms' else dec)}"] if v > 0 else []

    x, y, z = here
    feed = f"F{f(prof.approach_feed_mm_min)}"
    up = f"G1 X{f(x)} Y{f(y)} Z{f(z + prof.approach_mm)} {feed}"
    out = [*prof.vacuum_lines(False), *dwell(prof.settle_off_s), up]
    if retry:
        out += [f"G1 X{f(x)} Y{f(y)} Z{f(z)} {feed}", *prof.vacuum_lines(True), *dwell(prof.settle_on_s)]
    return tuple(out)


def sense_job(prof: MachineProfile, out: Outgoing, fx: Facts, prove: Prove | None) -> SenseJob | None:
    """The sense points of ``out`` and how to read the switch, or None when ``prof`` has no
    streamed ``[vacuum.sense]`` (none, or the program reads it itself: LinuxCNC)."""
    s = prof.sense
    ways = prof.dialect.sense or {}
    if s is None or s.method not in ways or ways[s.method].how == "program":
        return None
    way = ways[s.method]
    grip: dict[int, int] = {}
    carry: dict[int, int] = {}
    place: dict[int, tuple[float, float, float]] = {}
    end: dict[int, int] = {}
    retry: dict[int, tuple[str, ...]] = {}
    release: dict[int, tuple[str, ...]] = {}
    n = len(out.text)
    for i, k in enumerate(fx.kind):
        if k not in (VAC_ON, VAC_OFF) or (i > 0 and fx.held[i - 1] == (k == VAC_ON)):
            continue  # a guard line repeating a switch changes nothing
        move = out.move[i]
        pos = fx.pos_mm[i]
        if np.isnan(pos).any():
            continue
        here = (float(pos[0]), float(pos[1]), float(pos[2]))
        j = next((t for t in range(i + 1, n) if fx.kind[t] == MOTION), None)
        if k == VAC_ON and j is not None:
            grip[j] = move
            retry[move] = _lines(prof, here, True)
            release[move] = _lines(prof, here, False)
        elif k == VAC_OFF:
            place[move], end[move] = here, i
            # the descent onto the place: the last motion that moves (a guard repeats its end)
            last = next((t for t in range(i - 1, 0, -1) if fx.kind[t] == MOTION
                         and not np.array_equal(fx.pos_mm[t], fx.pos_mm[t - 1])), None)
            if way.how == "query" and last is not None and out.move[last] == move and last not in grip:
                carry[last] = move
    answer = None
    if way.how == "query":
        answer = re.compile(way.answer.replace("$input", re.escape(s.input)))
    return SenseJob(
        how=way.how, field=way.field, letter=way.letter,
        query=tuple(q.replace("$input", s.input) for q in way.query), answer=answer, active=way.active,
        held_when_active=s.held_when == "active", retries=s.retries, poll_s=s.poll_s,
        grip=grip, carry=carry, place_mm=place, carry_end=end, retry_lines=retry, release_lines=release,
        vacuum_off=tuple(prof.vacuum_lines(False)), prove=prove, retry_s=prof.retry_s())


def at(a: tuple[float, float, float] | None, b: tuple[float, float, float], tol_mm: float) -> bool:
    """Whether the tip ``a`` is within ``tol_mm`` of ``b`` (work mm)."""
    return a is not None and max(abs(a[0] - b[0]), abs(a[1] - b[1]), abs(a[2] - b[2])) <= tol_mm


def make_prove(prof: MachineProfile, initial: np.ndarray, picks: np.ndarray, places: np.ndarray,
               moves_before: int) -> Prove:
    """The verifier on the live world: the run's executed lines (from the world after
    ``moves_before`` moves; ``initial`` bool (NX, NY, NZ), ``picks``/``places`` int64 (m, 3))
    followed by the new lines must raise no violation in the new lines, which end with the
    move's part back in its cell (what already ran is done: a retry is proven with the release
    lines after it, so that the state it leaves can be let go safely)."""
    from pnpcam.stream.recovery import world_after
    from pnpcam.verify.simulate import WorldPair, verify_program

    start = world_after(initial, picks, places, moves_before)

    def prove(executed: tuple[str, ...], move: int, lines: tuple[str, ...]) -> bool:
        goal = world_after(initial, picks, places, move - 1)
        rep = verify_program("\n".join((*executed, *lines)) + "\n", prof, WorldPair(start, goal))
        return not [v for v in rep.violations if v.line > len(executed)]

    return prove


def sense_for(prof: MachineProfile, out: Outgoing, fx: Facts, plan: object | None, moves_before: int) -> SenseJob | None:
    """:func:`sense_job` with the verifier of ``plan`` (a :class:`~pnpcam.plan.planner.Plan`, or
    None for an unproven program) on the world after ``moves_before`` moves."""
    prove = None
    if plan is not None:
        seq = plan.sequence  # type: ignore[attr-defined]
        prove = make_prove(prof, plan.world_initial(), seq.picks, seq.places, moves_before)  # type: ignore[attr-defined]
    return sense_job(prof, out, fx, prove)
