"""The send windows (pure): how much may be in flight, by the firmware's own flow control.

* :class:`CharCount` (GRBL, wiki "Interface", "Character-counting streaming"): the bytes of sent,
  unanswered lines stay within the controller's receive buffer (``serial.rx_buffer_bytes`` − 1:
  a ring of 128 holds 127);
* :class:`OkPerLine` (Marlin, Klipper): at most ``serial.max_in_flight`` unanswered lines.

Both keep the lines in flight in order as ``(index, bytes)``: the firmwares answer in order, so
an answer is the oldest line's (:meth:`Window.answered`).  A Marlin ``Resend:`` rewinds
(:meth:`Window.rewind`): what was in flight is sent again.
"""

from __future__ import annotations

from collections import deque


class Window:
    """Lines sent and not yet answered (see module doc)."""

    def __init__(self) -> None:
        self.pending: deque[tuple[int, int]] = deque()  # (index, bytes), oldest first
        self.used = 0  # bytes in flight

    def room(self, size: int) -> bool:
        """Whether a line of ``size`` bytes may go now."""
        raise NotImplementedError

    def fits(self, size: int) -> bool:
        """Whether a line of ``size`` bytes can ever go."""
        return True

    def sent(self, idx: int, size: int) -> None:
        self.pending.append((idx, size))
        self.used += size

    def answered(self) -> int:
        """The oldest line in flight has been answered: its index."""
        idx, size = self.pending.popleft()
        self.used -= size
        return idx

    def drop(self, idx: int) -> None:
        """Line ``idx`` will get no answer (Marlin refused it without asking again)."""
        for entry in [e for e in self.pending if e[0] == idx]:
            self.pending.remove(entry)
            self.used -= entry[1]

    def drop_from(self, idx: int) -> list[int]:
        """Lines from ``idx`` on will get no answer: their indices."""
        gone = [i for i, _ in self.pending if i >= idx]
        self.pending = deque(e for e in self.pending if e[0] < idx)
        self.used = sum(s for _, s in self.pending)
        return gone

    def rewind(self) -> list[int]:
        """Nothing in flight any more (a resend rewinds, a reset empties): the indices it held."""
        gone = [i for i, _ in self.pending]
        self.pending.clear()
        self.used = 0
        return gone


class CharCount(Window):
    """Bytes of unanswered lines within the receive buffer's ``cap`` bytes."""

    def __init__(self, cap: int) -> None:
        super().__init__()
        self.cap = cap

    def room(self, size: int) -> bool:
        return self.used + size <= self.cap

    def fits(self, size: int) -> bool:
        return size <= self.cap


class OkPerLine(Window):
    """At most ``max_in_flight`` unanswered lines."""

    def __init__(self, max_in_flight: int) -> None:
        super().__init__()
        self.max_in_flight = max_in_flight

    def room(self, size: int) -> bool:
        return len(self.pending) < self.max_in_flight
