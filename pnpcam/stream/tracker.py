"""What the machine has done (pure, no I/O): executed line -> moves done, held part, tip.

The streamer tells the tracker which lines the firmware has proven executed
(:meth:`Tracker.executed`), which it rejected (:attr:`Tracker.rejected`: a rejected line counts
as not run) and the controller's status reports; the tracker answers how many moves are done
(a move is done once its vacuum-off ran), whether a part is held after the executed line, the
part a vacuum line in flight may concern, and where the tip is (work mm).
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.stream.answers import Status
from pnpcam.stream.facts import SYNC, VAC_OFF, VAC_ON, Facts
from pnpcam.stream.journal import HeldPart
from pnpcam.stream.prepare import Outgoing

Cells = dict[int, tuple[tuple[int, int, int], tuple[int, int, int]]]


@dataclass
class Tracker:
    """Execution state of one run (see module doc).

    Attributes:
        out, facts, cells: the lines, what each does, move -> (pick, place) cells.
        moves_before: moves done before this run's first line.
        exec_idx: last line known executed (-1: none).
        rejected: lines the controller rejected (never run).
        status: the last status report (GRBL), wco_mm: the last work offset it reported.
    """

    out: Outgoing
    facts: Facts
    cells: Cells
    moves_before: int = 0
    exec_idx: int = -1
    status: Status | None = None
    wco_mm: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        self.rejected: set[int] = set()
        self._prefix()

    def _prefix(self) -> None:
        f = self.facts
        offs = [0]
        for i, k in enumerate(f.kind):  # releases: a vacuum-off with a part held before it
            offs.append(offs[-1] + (k == VAC_OFF and i > 0 and f.held[i - 1]))
        self.off_prefix = offs

    def executed(self, idx: int) -> bool:
        """Every line up to ``idx`` is known executed; whether that is news."""
        if idx <= self.exec_idx:
            return False
        self.exec_idx = idx
        return True

    def moves_done(self) -> int:
        """Moves whose vacuum-off has run (this run's), plus those done before it."""
        if not self.rejected:  # the common case, once per answer
            return self.moves_before + self.off_prefix[self.exec_idx + 1]
        return self.moves_before + self.effective(self.exec_idx)[1]

    def effective(self, idx: int) -> tuple[bool, int, int | None]:
        """After line ``idx`` ran, with the rejected lines skipped: (part held, releases this
        run, the move whose grip is uncertain — its settle dwell after a vacuum switch was
        rejected, so the head moved on at once — or None)."""
        f = self.facts
        if idx < 0:
            return False, 0, None
        first = min((r for r in self.rejected if r <= idx), default=None)
        if first is None:
            return f.held[idx], self.off_prefix[idx + 1], None
        held = f.held[first - 1] if first > 0 else False
        offs = self.off_prefix[first]
        uncertain: int | None = None
        for i in range(first, idx + 1):
            k = f.kind[i]
            if i in self.rejected:
                if k == SYNC and i > 0 and f.kind[i - 1] in (VAC_ON, VAC_OFF):
                    uncertain = self.out.move[i]
                continue
            if k == VAC_ON:
                held = True
            elif k == VAC_OFF:
                offs += held
                held = False
        return held, offs, uncertain

    def tip(self) -> tuple[float, float, float] | None:
        """Where the tip is (work mm): the last status report, else the executed line's end."""
        st = self.status
        if st is not None:
            if st.wpos_mm is not None:
                return st.wpos_mm
            if st.mpos_mm is not None and self.wco_mm is not None:
                m, w = st.mpos_mm, self.wco_mm
                return (m[0] - w[0], m[1] - w[1], m[2] - w[2])
        if self.exec_idx >= 0:
            p = self.facts.pos_mm[self.exec_idx]
            if not any(v != v for v in p):
                return (float(p[0]), float(p[1]), float(p[2]))
        return None

    def held_part(self) -> HeldPart | None:
        """The part held after the executed line (None if none); not ``certain`` when a
        rejected settle dwell may have left it behind."""
        held, _, uncertain = self.effective(self.exec_idx)
        if not held:
            return None
        move = self.out.move[self.exec_idx]
        return self.part_of(move, uncertain != move)

    def part_of(self, move: int, certain: bool) -> HeldPart | None:
        cells = self.cells.get(move)
        if cells is None:
            return None
        return HeldPart(move, cells[0], cells[1], certain)

    def in_flight_vacuum(self, sent: int) -> tuple[int, str] | None:
        """The first vacuum line sent (of the first ``sent``) and not proven executed that
        switches the vacuum: (index, ``vac_on`` or ``vac_off``), or None."""
        f = self.facts
        for i in range(self.exec_idx + 1, sent):
            k = f.kind[i]
            # a switch to the state already reached (a guard line after its vacuum line) changes nothing
            if k in (VAC_ON, VAC_OFF) and i > 0 and f.held[i - 1] == (k == VAC_ON):
                continue
            if k in (VAC_ON, VAC_OFF):
                return i, k
        return None

    def uncertain_part(self, sent: int) -> HeldPart | None:
        """The part whose vacuum line was sent but not proven executed, if any."""
        v = self.in_flight_vacuum(sent)
        return None if v is None else self.part_of(self.out.move[v[0]], certain=False)

    def released(self) -> None:
        """A recovery set the held part down: no part is held from the executed line on."""
        f, idx = self.facts, self.exec_idx
        held = tuple(h if i < idx else False for i, h in enumerate(f.held))
        self.facts = Facts(f.kind, f.proves, f.pos_mm, held, f.barrier, f.fence)
        self._prefix()
