"""What each line to be sent does to the machine (pure): the basis of tracking and barriers.

For every line of an :class:`~pnpcam.stream.prepare.Outgoing` this module derives

* its **kind**: ``motion`` (G0/G1 with axis words), ``vac_on`` / ``vac_off`` (the profile's
  vacuum lines), ``home`` (the dialect's homing lines), ``sync`` (the firmware answers it only
  after every earlier motion ran: the dialect's ``link.sync`` words, e.g. GRBL ``G4``, Marlin
  ``M400``), ``other`` (modal codes);
* whether the firmware's ``ok`` to it **proves execution** of everything up to it (a sync line,
  or a vacuum line that is itself a sync line, as GRBL's M8/M9);
* the commanded **position** after it (work mm, ``float64 (n, 3)``, NaN where unknown — after
  homing until all three axes are set again) and whether a **part is held** after it;
* a **barrier**: line *i* is sent only once every earlier line is acknowledged ``ok``.  A
  rejected line (``error:N``) does not stop the firmware from running the lines already in its
  receive buffer (grbl/grbl#817), so after a rejection only lines that are safe without their
  predecessor may be in flight.  When the verifier has proven the program on its world, the
  hazards it found are guarded (:mod:`pnpcam.stream.guards`) and only a hazard with no guard,
  or a homing line, holds the next line back.  Without that proof (``--no-verify``) the rule is
  blunt: skipping a line of a straight run (same direction) leaves the path on the same straight
  line, so such runs stream freely; every change of direction, every vacuum, dwell, sync,
  homing or modal line, and the first motion after one, is a barrier;
* a **fence**: a vacuum line of a new move is sent only when no vacuum line is unacknowledged,
  so at most one move's part is ever uncertain (the journal's ``held_part``); GRBL and Marlin
  answer a vacuum line only after it ran (GRBL M8/M9 wait for the planner; Marlin after the
  preceding M400); Klipper answers ``SET_PIN`` when it queues it, so there the streamer drains
  (``M400``) before a fence line while an earlier vacuum line is not proven run
  (:meth:`pnpcam.stream.session.Session._journal_before_vacuum`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.program_text import NUMBER, code_text
from pnpcam.stream.prepare import Outgoing

MOTION, VAC_ON, VAC_OFF, HOME, SYNC, OTHER = "motion", "vac_on", "vac_off", "home", "sync", "other"

_AXIS = re.compile(r"([XYZ])\s*(" + NUMBER + r")")


@dataclass(frozen=True)
class Facts:
    """Per-line facts of an Outgoing (all tuples/arrays of length ``len(out.text)``).

    Attributes:
        kind: one of ``motion``, ``vac_on``, ``vac_off``, ``home``, ``sync``, ``other``.
        proves: the firmware's ok to this line means every line up to it has been executed.
        pos_mm: ``float64 (n, 3)`` commanded work position after the line, NaN = unknown.
        held: a part is in the gripper after the line.
        barrier: the line is sent only when every earlier line is acknowledged.
        fence: the line (a vacuum line of a new move) is sent only when no vacuum line is
            unacknowledged.
    """

    kind: tuple[str, ...]
    proves: tuple[bool, ...]
    pos_mm: np.ndarray
    held: tuple[bool, ...]
    barrier: tuple[bool, ...]
    fence: tuple[bool, ...] = ()


def _first_word(ct: str) -> str:
    return ct.split(" ", 1)[0] if ct else ""


def facts(out: Outgoing, prof: MachineProfile, held_at_start: bool = False,
          unguarded: frozenset[int] | None = None) -> Facts:
    """Facts of ``out`` on ``prof`` (see module doc); ``unguarded``: indices of the hazards
    without a guard when ``out`` is guarded (:func:`pnpcam.stream.guards.guard`), None when
    the program was not proven (the blunt barrier rule)."""
    d = prof.dialect
    on = code_text(prof.vacuum_lines(True)[-1])
    off = code_text(prof.vacuum_lines(False)[-1])
    home = {code_text(h) for h in d.home}
    sync = set(d.link.sync)
    n = len(out.text)
    kind: list[str] = []
    proves: list[bool] = []
    held: list[bool] = []
    barrier: list[bool] = []
    fence: list[bool] = []
    last_vac_move = -1
    pos = np.full((n, 3), np.nan)
    cur = [np.nan, np.nan, np.nan]
    holding = held_at_start
    prev_kind = OTHER
    prev_dir: tuple[float, float, float] | None = None
    for i, raw in enumerate(out.text):
        ct = code_text(raw)
        w = _first_word(ct)
        if ct == on:
            k = VAC_ON
        elif ct == off:
            k = VAC_OFF
        elif ct in home:
            k = HOME
        elif w in ("G0", "G00", "G1", "G01") and _AXIS.search(ct):
            k = MOTION
        elif w in sync:
            k = SYNC
        else:
            k = OTHER
        is_sync = w in sync or ct in home
        direction: tuple[float, float, float] | None = None
        if k == MOTION:
            new = list(cur)
            for a, v in _AXIS.findall(ct):
                new[ord(a) - ord("X")] = float(v)
            delta = [b - a for a, b in zip(cur, new, strict=True)]
            length = float(np.sqrt(sum(x * x for x in delta))) if all(x == x for x in delta) else float("nan")
            if length == length and length > 1e-9:
                direction = (delta[0] / length, delta[1] / length, delta[2] / length)
            cur = new
        elif k == HOME:
            cur = [np.nan, np.nan, np.nan]
        if k == VAC_ON:
            holding = True
        elif k == VAC_OFF:
            holding = False
        straight = (k == MOTION and prev_kind == MOTION and direction is not None and prev_dir is not None
                    and sum(a * b for a, b in zip(direction, prev_dir, strict=True)) > 1 - 1e-9)
        if unguarded is None:
            barrier.append(i > 0 and not straight)
        else:
            barrier.append(i > 0 and (i - 1 in unguarded or prev_kind == HOME))
        fence.append(k in (VAC_ON, VAC_OFF) and out.move[i] != last_vac_move)
        if k in (VAC_ON, VAC_OFF):
            last_vac_move = out.move[i]
        kind.append(k)
        proves.append(is_sync)
        held.append(holding)
        pos[i] = cur
        prev_kind = k
        if k == MOTION:
            prev_dir = direction if direction is not None else prev_dir
    return Facts(tuple(kind), tuple(proves), pos, tuple(held), tuple(barrier), tuple(fence))
