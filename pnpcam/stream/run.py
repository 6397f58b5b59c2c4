"""What a stream run is given and what it returns (data, no I/O): how to talk to the
controller (:class:`StreamConfig`), the run (:class:`StreamJob`: the lines, their facts, the
journal and the operator's callbacks) and its result (:class:`StreamResult`).

:class:`pnpcam.stream.streamer.Streamer` streams a :class:`StreamJob`; the CLI builds one per run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pnpcam.post.dialect import Link
from pnpcam.stream.facts import Facts
from pnpcam.stream.journal import HeldPart, Journal
from pnpcam.stream.prepare import Outgoing
from pnpcam.stream.sense import SenseJob


@dataclass(frozen=True)
class StreamConfig:
    """How to talk to the controller.

    Attributes:
        protocol: ``"char-count"`` or ``"ok-per-line"``.
        rx_buffer_bytes: controller receive buffer (char-count).
        max_in_flight: unacknowledged lines allowed (ok-per-line).
        checksums: send line numbers and checksums (ok-per-line, Marlin).
        timeout_s: longest silence while lines are outstanding before giving up.
        startup_wait_s: wait after opening the port (boards reset on DTR) before streaming.
        messages: documented meanings of controller answers (the dialect's ``[messages]``).
        stream_alone: first words of lines sent alone (GRBL EEPROM writes).
        link: the dialect's answer patterns, sync codes and realtime bytes.
        status_s: period of status queries (GRBL ``?``) while streaming.
        home: the dialect's homing lines (GRBL ``$H``): sent when the position is lost, the
            controller reports homing enabled and the operator confirms (``--home``).
    """

    protocol: str
    rx_buffer_bytes: int = 128
    max_in_flight: int = 1
    checksums: bool = False
    timeout_s: float = 60.0
    startup_wait_s: float = 2.0
    messages: tuple[tuple[str, str], ...] = ()
    stream_alone: tuple[str, ...] = ()
    link: Link = field(default_factory=Link)
    status_s: float = 0.25
    home: tuple[str, ...] = ()


@dataclass(frozen=True)
class StreamResult:
    """What was streamed: lines acknowledged, moves completed, wall time, and the receive-buffer
    fill in bytes of sent, unanswered lines (char-count): ``mean_fill_bytes`` averaged over the
    streamer's turns (one per answer), ``time_fill_bytes`` averaged over the wall time from the
    first line sent to the last answer."""

    lines_acked: int
    moves_done: int
    elapsed_s: float
    mean_fill_bytes: float = 0.0
    time_fill_bytes: float = 0.0
    streaming_s: float = 0.0  # from the first program line sent to the last answer
    retries: int = 0  # picks tried again after the vacuum switch showed them not held


Log = Callable[[str], None]
#: ``recover(executed_lines, tip_xy_mm, held) -> (lines, "placed"|"returned") or None``
Recover = Callable[[tuple[str, ...], tuple[float, float], HeldPart], tuple[tuple[str, ...], str] | None]
#: progress callback: (moves_done, n_moves, lines_acked, n_lines)
ProgressFn = Callable[[int, int, int, int], None]


def _nolog(_: str) -> None:
    return None


def _noprogress(_a: int, _b: int, _c: int, _d: int) -> None:
    return None


@dataclass
class StreamJob:
    """A run: the lines, their facts, and what the journal needs.

    Attributes:
        out, facts: the lines to send and what each does.
        cells: move (1-based) -> (pick, place) cells, from the boundary comments.
        journal: the journal at the start of the run (identity, counters).
        write_journal: persists a journal (the CLI passes :func:`journal.write_journal` bound to the path).
        moves_before: moves already done before this run's first line (resume).
        recover: sets a held part down (generated and verified lines), or None when it cannot.
        may_unlock: a controller found in alarm may be unlocked (``link.unlock``) without homing
            (the CLI: only on a resume after an alarm that keeps the position, GRBL ALARM:2).
        confirm_home: asked (with a question) before pnpcam homes a machine whose position was
            lost (GRBL ``$H`` with ``$22=1``): the ``--home`` flag, a prompt, or no.
        queries, judge: the pre-flight against the firmware's own settings — the lines sent before
            any motion (GRBL ``$$``, ``$#``, ``$G``; Marlin ``M503``) and a function from their
            answers to findings ``(fatal, message)``; a fatal finding stops the run before motion.
    """

    out: Outgoing
    facts: Facts
    cells: dict[int, tuple[tuple[int, int, int], tuple[int, int, int]]]
    journal: Journal
    write_journal: Callable[[Journal], None]
    moves_before: int = 0
    recover: Recover | None = None
    may_unlock: bool = False  # an alarm lock may be cleared without homing (position kept)
    check_first: bool = False  # GRBL: run the lines through check mode ($C) before anything moves
    queries: tuple[str, ...] = ()  # pre-flight: lines whose answers report the firmware's settings
    judge: Callable[[dict[str, str]], tuple[tuple[bool, str], ...]] | None = None  # answers -> (fatal, message)
    confirm_home: Callable[[str], bool] = lambda _question: False  # the operator says the machine is clear
    sense: SenseJob | None = None  # the vacuum switch: grip checks, retries, carry watch (pnpcam.stream.sense)
