"""What ``pnpcam stream`` tells the operator: the stop report, where a job stands, and the
next command — pasteable as printed.

The ways on come from :func:`pnpcam.stream.resume.ways_on` on the journal the run ended with
(the one source :func:`~pnpcam.stream.resume.resume_point` also decides from), so a printed
``--resume`` is never refused.  :class:`Command` rebuilds the command the operator typed with
the options the next run needs (machine, folders, baud, plan, timeouts, ``-q`` …), each
argument quoted with :func:`shlex.quote`.

:class:`SafeText` wraps stdout/stderr so that a report written after the terminal went away
(SIGHUP: EIO; a closed pipe: EPIPE) does not crash pnpcam: the journal is the record.
"""

from __future__ import annotations

import contextlib
import os
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from pnpcam.app.streaming import JobUnfinished, JournalUnreadable, ResumeNotPossible
from pnpcam.errors import StreamError, StreamStopped
from pnpcam.stream.journal import Journal
from pnpcam.stream.resume import Way, complete, ways_on


@dataclass(frozen=True)
class Command:
    """``pnpcam stream PROGRAM --port PORT`` plus the options carried to every next run."""

    program: Path
    port: str
    carried: tuple[str, ...] = ()

    def line(self, flags: Sequence[str] = ()) -> str:
        """The whole command, each argument quoted for a POSIX shell."""
        args = ["pnpcam", "stream", str(self.program), "--port", self.port, *self.carried, *flags]
        return " ".join(shlex.quote(a) for a in args)


def num(v: float) -> str:
    """``v`` as the shortest text that reads back as the same float."""
    s = f"{v:g}"
    return s if float(s) == v else repr(v)


def standing(j: Journal) -> str:
    """Where the job of journal ``j`` stands, in one sentence."""
    s = f"{j.moves_done} of {j.n_moves} moves done"
    hp = j.held_part
    if hp is not None:
        s += (f"; the part of move {hp.move} (pick cell {list(hp.pick)}, place cell {list(hp.place)}) "
              + ("may be in the gripper, on the floor or at its place cell" if hp.certain
                 else "may or may not have been picked"))
    if j.position_lost:
        s += "; the machine position may be lost"
    if j.ended is not None:
        s += f"; the last run stopped: {j.ended.reason} (move {j.ended.move})"
    elif j.state == "streaming":
        s += "; the last run never ended (pnpcam was killed or crashed)"
    return s


def _way(w: Way, j: Journal, cmd: Command, lead: str) -> str:
    hp = j.held_part
    steps: list[str] = []
    if hp is not None and w.held_word == "returned":
        steps.append(f"put it back at its pick cell {list(hp.pick)}")
    elif hp is not None and w.held_word == "placed":
        steps.append(f"put it at its place cell {list(hp.place)}")
    if w.hand_home:
        steps.append("home the machine and set the work offset by hand (the position may be lost)")
    if w.flags is None:
        return ", ".join(steps) + (": then every part is placed and the job is complete (nothing to run)"
                                   if steps else "")
    flags = w.flags
    if w.rehome and "--home" not in cmd.carried:  # the operator's word that the machine may home
        steps.append("make sure the machine is clear")
        flags = (*flags, "--home")
    rehome = " (it re-homes the machine first)" if w.rehome else ""
    run = f"run `{cmd.line(flags)}`{rehome}"
    if steps:
        return ", ".join(steps) + ", then " + run
    return f"{lead}, {run}" if lead else run


def ways_text(j: Journal, homes: bool, cmd: Command, lead: str = "after fixing the cause") -> str:
    """The ways on from ``j`` in one or two sentences, each ending with its command in backticks
    (``; or`` between two ways)."""
    if complete(j):
        return "nothing: every part is placed, the job is complete"
    ways = ways_on(j, homes)
    text = "; or ".join(_way(w, j, cmd, lead) for w in ways)
    hp = j.held_part
    if hp is not None:
        text = (f"find the part of move {hp.move} and take it out of the gripper if it is there; "
                + ("it may never have been picked (look at its pick cell); " if not hp.certain else "")
                + text)
    return text


HELD_TEXT = {"held": "is in the gripper", "may have fallen": "may have fallen (the vacuum went off)",
             "uncertain": "may or may not be in the gripper"}


def where_text(exc: StreamStopped) -> str:
    """``at line L (move M)``, or before the first move (the pre-flight, the handshake)."""
    if exc.move == 0:
        return "before the first move" if exc.reason == "refused" else f"at line {exc.line}, before the first move"
    return f"at line {exc.line} (move {exc.move})"


def report_stop(exc: StreamStopped, journal: Journal, cmd: Command, homes: bool) -> None:
    """The stop report on stderr: what happened, the machine, the part, the way on (from the
    journal the run ended with)."""
    click.echo(f"stopped: {exc.reason} {where_text(exc)}: {exc.detail}", err=True)
    click.echo(f"  machine now: {exc.machine_now}", err=True)
    click.echo(f"  moves done: {journal.moves_done} of {journal.n_moves}", err=True)
    if exc.held is not None:
        move, pick, place = exc.held
        status = {**HELD_TEXT, "placed": f"was set down at its place cell {list(place)} by pnpcam",
                  "returned": f"was put back at its pick cell {list(pick)} by pnpcam"}.get(exc.held_status,
                                                                                      exc.held_status)
        click.echo(f"  part of move {move} (pick {list(pick)}, place {list(place)}): {status}", err=True)
    else:
        click.echo("  no part in the gripper", err=True)
    if journal.position_lost:
        click.echo("  the machine position may be lost", err=True)
    lead = {"interrupt": "to carry on", "pick-failed": "once the cell holds a part that comes free (the pick is "
            "tried again)"}.get(exc.reason, "after fixing the cause")
    click.echo(f"  next: {ways_text(journal, homes, cmd, lead)}", err=True)


class SafeText:
    """A text stream that stops writing, without raising, once its terminal or pipe has gone
    (EIO after SIGHUP, EPIPE): the descriptor is then pointed at ``/dev/null`` so that the
    interpreter's last flush does not fail either."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.gone = False

    def _lost(self) -> None:
        self.gone = True
        with contextlib.suppress(Exception):
            fd = self.inner.fileno()
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)

    def write(self, s: str) -> int:
        if not self.gone:
            try:
                return int(self.inner.write(s))
            except OSError:
                self._lost()
        return len(s)

    def flush(self) -> None:
        if not self.gone:
            try:
                self.inner.flush()
            except OSError:
                self._lost()

    def isatty(self) -> bool:
        try:
            return not self.gone and bool(self.inner.isatty())
        except (OSError, ValueError):
            return False

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def with_ways(exc: StreamError, cmd: Command) -> StreamError:
    """The error the operator reads for a refused start or resume of :mod:`pnpcam.app.streaming`,
    ending with the commands that carry the job on (``exc`` itself for any other)."""
    if isinstance(exc, ResumeNotPossible):
        return StreamError(f"{exc}. Next: {ways_text(exc.journal, exc.homes, cmd)}")
    if isinstance(exc, JournalUnreadable):
        return StreamError(f"{exc}. Where the job stands is unknown: check the structure by hand; if "
                           f"it is at its start, run `{cmd.line(['--restart'])}`, else "
                           f"`{cmd.line(['--restart', '--from-move', 'N'])}` with N the first move "
                           "not done")
    if isinstance(exc, JobUnfinished):
        j, from_move = exc.journal, exc.from_move
        again = ["--restart"] + (["--from-move", str(from_move)] if from_move is not None else [])
        return StreamError(
            f"{exc.journal_path}: the job is not finished ({standing(j)}): {exc.conflict}. To carry it on: "
            f"{ways_text(j, exc.homes, cmd, 'as it stands')}. Or, if the structure is back "
            + ("at its start (every part at its pick cell)" if from_move is None else f"as after move {from_move - 1}")
            + f", start again: `{cmd.line(again)}`")
    return exc
