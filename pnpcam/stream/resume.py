"""Where a resumed run starts (pure): the journal, the operator's word, the machine's needs.

:func:`resume_point` refuses — with a sentence saying what to do — a journal of another program
or machine, a finished job, a part that may be in the gripper or on the floor without the
operator's ``--held-part``, ``--held-part`` without a held part, and a lost position on a
machine that does not home.  Otherwise it names the first move to run: a move whose vacuum-off
ran is done (never repeated); a part the operator put back at its pick cell restarts its move;
a part put at its place cell counts as placed (never skipped).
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


def resume_point(j: Journal, where: str, program_sha256: str, machine: str, held_part: str | None,
                 homes: bool) -> ResumePoint:
    """The move to resume at (see module doc); ``where`` names the journal in messages."""
    if j.program_sha256 != program_sha256:
        raise StreamError(f"{where}: the journal is for another program ({j.program}, sha256 "
                          f"{j.program_sha256[:12]}…): this file changed since it was streamed — rebuild it and "
                          "start again with --from-move N after checking the machine by hand")
    if j.machine != machine:
        raise StreamError(f"{where}: the journal is for machine {j.machine}, not {machine}: resume with "
                          f"--machine {j.machine}")
    if j.state == "done":
        raise StreamError(f"{where}: the job finished (all {j.n_moves} moves): nothing to resume")
    hp = j.held_part
    if hp is not None and held_part is None:
        state = "may still be in the gripper or may have fallen" if hp.certain else "may or may not have been picked"
        raise StreamError(
            f"{where}: the part of move {hp.move} (pick cell {list(hp.pick)}, place cell {list(hp.place)}) {state}. "
            f"Take it out of the gripper if it is there and put it at its pick cell, then resume with "
            f"--held-part returned; or put it at its place cell and resume with --held-part placed")
    if hp is None and held_part is not None:
        raise StreamError(f"{where}: --held-part {held_part}: the journal says no part was held when the run "
                          "stopped; resume without --held-part")
    done = (hp.move - 1 if held_part == "returned" else hp.move) if hp is not None else j.moves_done
    if j.position_lost and not homes:
        raise StreamError(f"{where}: the machine position may be lost ({j.ended.reason if j.ended else 'reset'}) "
                          f"and machine {machine} does not home at start: home it and set the work offset by hand "
                          f"as for a new job, then run --from-move {done + 1}")
    if done >= j.n_moves:
        raise StreamError(f"{where}: all {j.n_moves} moves are done: nothing to resume")
    return ResumePoint(done + 1, done)
