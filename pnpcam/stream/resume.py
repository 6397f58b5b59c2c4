"""Where a job stands and the ways on from there (pure): the journal, the operator's word, the
machine's needs.

:func:`ways_on` is the one source of truth: from a journal it lists each way the job can go on
— what the operator does first (put a held part back at its pick cell, or at its place cell;
home a machine that lost its position by hand) and the flags of the command that then works,
or none when the job is complete.  The stop report prints these ways (``next:``), and
:func:`resume_point` accepts exactly the ``--resume`` ways among them, so a printed command
is never refused.

:func:`resume_point` refuses — with a sentence saying what to do — a journal of another program
or machine, a finished job, a part that may be in the gripper or on the floor without the
operator's ``--held-part``, ``--held-part`` without a held part, and a lost position on a
machine that does not home.  Otherwise it names the first move to run: a move whose vacuum-off
ran is done (never repeated); a part the operator put back at its pick cell restarts its move;
a part put at its place cell counts as placed (never skipped).

:func:`start_conflict` guards a run that does not resume (no ``--resume``): a plain re-run, or
``--from-move N`` below the journal's moves done, beside the journal of an unfinished job would
pick from emptied cells and place into filled ones; it says what such a run would repeat unless
the operator gave ``--restart``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.errors import StreamError
from pnpcam.stream.journal import Journal


@dataclass(frozen=True)
class ResumePoint:
    """``from_move``: first move to run (1-based); ``moves_done``: moves before it."""

    from_move: int
    moves_done: int


@dataclass(frozen=True)
class Way:
    """One way on from where a job stands.

    Attributes:
        held_word: the ``--held-part`` word this way assumes (``"returned"``: the operator put the
            held part back at its pick cell; ``"placed"``: at its place cell) or ``""`` (no part).
        hand_home: the machine position may be lost and the machine does not home: the operator
            homes it and sets the work offset by hand first.
        rehome: the resumed run re-homes the machine itself first.
        flags: the flags after ``pnpcam stream PROGRAM --port P`` (e.g. ``("--resume",)``,
            ``("--from-move", "3")``), or None: nothing is left to run (the job is complete).
        moves_done: moves counted placed when it starts.
    """

    held_word: str
    hand_home: bool
    rehome: bool
    flags: tuple[str, ...] | None
    moves_done: int


def complete(j: Journal) -> bool:
    """The journal's job is complete: it finished, or every move is placed and no part is held."""
    return j.state == "done" or (j.held_part is None and j.moves_done >= j.n_moves)


def ways_on(j: Journal, homes: bool) -> tuple[Way, ...]:
    """The ways on from ``j`` on a machine that homes at start (``homes``) or not: one way
    without a held part, two with one (returned first, then placed)."""
    if complete(j):
        return (Way("", False, False, None, j.n_moves),)
    hp = j.held_part
    outcomes = [("", j.moves_done)] if hp is None else [("returned", hp.move - 1), ("placed", hp.move)]
    out = []
    for word, done in outcomes:
        hand = j.position_lost and not homes
        if done >= j.n_moves:
            flags: tuple[str, ...] | None = None
            hand = False
        elif hand:
            flags = ("--from-move", str(done + 1))
        else:
            flags = ("--resume", *(("--held-part", word) if word else ()))
        out.append(Way(word, hand, j.position_lost and homes and flags is not None, flags, done))
    return tuple(out)


class ResumeRefused(StreamError):
    """``--resume`` cannot go on from this journal; ``ways`` are the ways that work (the CLI
    formats them as commands)."""

    def __init__(self, message: str, ways: tuple[Way, ...] = ()) -> None:
        super().__init__(message)
        self.ways = ways


def resume_point(j: Journal, where: str, program_sha256: str, machine: str, held_part: str | None,
                 homes: bool) -> ResumePoint:
    """The move to resume at (see module doc); ``where`` names the journal in messages.
    Raises :class:`ResumeRefused` carrying the ways that work."""
    if j.program_sha256 != program_sha256:
        raise StreamError(f"{where}: the journal is for another program ({j.program}, sha256 "
                          f"{j.program_sha256[:12]}…): this file changed since it was streamed — rebuild it and "
                          "start again with --from-move N --restart after checking the machine by hand")
    if j.machine != machine:
        raise StreamError(f"{where}: the journal is for machine {j.machine}, not {machine}: resume with "
                          f"--machine {j.machine}")
    ways = ways_on(j, homes)
    if j.state == "done":
        raise ResumeRefused(f"{where}: the job finished (all {j.n_moves} moves): nothing to resume", ways)
    if complete(j):
        raise ResumeRefused(f"{where}: all {j.n_moves} moves are done: nothing to resume (the job is complete)",
                            ways)
    hp = j.held_part
    if hp is not None and held_part is None:
        state = "may still be in the gripper or may have fallen" if hp.certain else "may or may not have been picked"
        raise ResumeRefused(
            f"{where}: the part of move {hp.move} (pick cell {list(hp.pick)}, place cell {list(hp.place)}) {state}. "
            f"Take it out of the gripper if it is there and put it at its pick cell or at its place cell, "
            f"and say which", ways)
    if hp is None and held_part is not None:
        raise ResumeRefused(f"{where}: --held-part {held_part}: the journal says no part was held when the run "
                            "stopped", ways)
    way = next(w for w in ways if w.held_word == (held_part or ""))
    if way.flags is None:
        raise ResumeRefused(f"{where}: with the part of move {way.moves_done} placed, all {j.n_moves} moves are "
                            "done: nothing to resume (the job is complete)", ways)
    if way.flags[0] != "--resume":
        raise ResumeRefused(f"{where}: the machine position may be lost ({j.ended.reason if j.ended else 'reset'}) "
                            f"and machine {machine} does not home at start", ways)
    return ResumePoint(way.moves_done + 1, way.moves_done)


def unfinished(j: Journal) -> bool:
    """Some of the job is built (a part placed or held) and it is not complete: a run from the
    first move would pick from emptied cells and place into filled ones."""
    return not complete(j) and (j.moves_done > 0 or j.held_part is not None)


def start_conflict(j: Journal, program_sha256: str, from_move: int | None) -> str | None:
    """Why a new run beside journal ``j`` — plain (``from_move`` None) or ``--from-move N`` —
    would repeat work, in words; None when it would not: the job is complete or untouched, or
    ``--from-move`` starts after the journal's moves done."""
    if not unfinished(j):
        return None
    if j.program_sha256 != program_sha256:
        return (f"the journal is of an unfinished run of an earlier version of {j.program}: a new run would "
                "repeat what that one built")
    if from_move is None:
        return "a new run would start again at move 1 over what is built"
    if from_move - 1 >= j.moves_done:
        return None
    last = j.moves_done
    rep = f"move {from_move}" if last == from_move else f"moves {from_move}..{last}"
    return f"--from-move {from_move} would repeat {rep}, whose parts are placed already"
