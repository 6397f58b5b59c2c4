"""The stream journal ``NAME.stream.json``: where the job stands, written atomically.

The journal is the one record a resume trusts.  It is written before each move's first vacuum
line is sent (write-ahead: from then on the move's part may be in the gripper), at most every
2 s while what is known executed changes, and when a run ends — so it survives Ctrl-C, a crash
of pnpcam and a dead port.  It is small (one object, no history) and deterministic (no
timestamps).

How it is written (:class:`JournalFile`): the first and the last record of a run go to a
temporary file that is fsynced and renamed over the journal (atomic, durable); the records in
between overwrite the file in place with one ``pwrite`` of a fixed-size record (the JSON padded
with spaces, which JSON allows).  One write of under a page is never torn by the death of the
writing process (Ctrl-C, a crash of pnpcam, ``kill -9``), so a reader sees the old record or the
new one; a power cut of the computer during such a write could tear it, and the resume then
refuses a corrupt journal.  An in-place write costs about 10 µs here against 160–340 µs for a
rename, whose cost on ext4 (the data flush a rename over an existing file triggers) would be
most of the streaming's (docs/benchmarks.md, "Streaming").

Format ``pnpcam.stream/1``::

    {"format": "pnpcam.stream/1",
     "program": "job.gcode", "program_sha256": "…", "machine": "grbl-gantry", "n_moves": 22,
     "state": "streaming" | "stopped" | "done",
     "executed_line": 345,            # last program file line known executed (0 = none)
     "moves_done": 3,                 # moves whose part is placed (their vacuum-off ran)
     "vacuum": "on" | "off" | "unknown",
     "held_part": null | {"move": 4, "pick": [i, j, k], "place": [i, j, k], "certain": true},
     "tip_mm": [x, y, z] | null,      # work coordinates of the controlled point, last known
     "position_lost": false,          # a reset or alarm may have moved the machine's zero
     "ended": null | {"reason": "error", "line": 346, "move": 4, "detail": "…"},
     "runs": 1}
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pnpcam.errors import StreamError

FORMAT = "pnpcam.stream/1"


@dataclass(frozen=True)
class HeldPart:
    """The part in the gripper: its move (1-based), pick and place cells; ``certain`` is
    False when the part may or may not have been picked (the link died around the pick)."""

    move: int
    pick: tuple[int, int, int]
    place: tuple[int, int, int]
    certain: bool = True


@dataclass(frozen=True)
class Ended:
    """How a run ended: reason (``error``, ``alarm``, ``reset``, ``port-lost``, ``timeout``,
    ``interrupt``, ``garbled``, ``resend-refused``, ``halt``, ``unknown-command``), the program
    file line and move it concerns, and the controller's words."""

    reason: str
    line: int
    move: int
    detail: str


@dataclass(frozen=True)
class Journal:
    """See the module doc."""

    program: str
    program_sha256: str
    machine: str
    n_moves: int
    state: str = "streaming"
    executed_line: int = 0
    moves_done: int = 0
    vacuum: str = "unknown"
    held_part: HeldPart | None = None
    tip_mm: tuple[float, float, float] | None = None
    position_lost: bool = False
    ended: Ended | None = None
    runs: int = 1
    format: str = field(default=FORMAT)

    def with_(self, **kw: Any) -> Journal:
        return replace(self, **kw)


def program_hash(text: str) -> str:
    """SHA-256 of the program text (the journal's identity check)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def journal_path(program: Path) -> Path:
    """``job.gcode`` -> ``job.stream.json`` beside it."""
    return program.with_name((program.stem if program.suffix else program.name) + ".stream.json")


def to_dict(j: Journal) -> dict[str, Any]:
    """The journal as JSON data (by hand: ``dataclasses.asdict`` deep-copies, and this runs once
    per move while streaming)."""
    hp, en = j.held_part, j.ended
    return {
        "format": FORMAT, "program": j.program, "program_sha256": j.program_sha256, "machine": j.machine,
        "n_moves": j.n_moves, "state": j.state, "executed_line": j.executed_line, "moves_done": j.moves_done,
        "vacuum": j.vacuum,
        "held_part": None if hp is None else {"move": hp.move, "pick": list(hp.pick), "place": list(hp.place),
                                              "certain": hp.certain},
        "tip_mm": None if j.tip_mm is None else [round(v, 4) for v in j.tip_mm],
        "position_lost": j.position_lost,
        "ended": None if en is None else {"reason": en.reason, "line": en.line, "move": en.move,
                                          "detail": en.detail},
        "runs": j.runs,
    }


def _cell(v: Any, where: str) -> tuple[int, int, int]:
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, int) for x in v)):
        raise StreamError(f"{where}: expected a cell [i, j, k] of integers, got {v!r}")
    return (v[0], v[1], v[2])


def from_dict(d: Any, where: str) -> Journal:
    """Validate a parsed journal (StreamError naming the file and key)."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise StreamError(f"{where}: not a pnpcam stream journal (format {FORMAT} expected)")
    try:
        hp = d.get("held_part")
        held = None if hp is None else HeldPart(int(hp["move"]), _cell(hp["pick"], f"{where}: held_part.pick"),
                                                _cell(hp["place"], f"{where}: held_part.place"),
                                                bool(hp.get("certain", True)))
        en = d.get("ended")
        ended = None if en is None else Ended(str(en["reason"]), int(en["line"]), int(en["move"]),
                                              str(en["detail"]))
        tip = d.get("tip_mm")
        j = Journal(
            program=str(d["program"]), program_sha256=str(d["program_sha256"]), machine=str(d["machine"]),
            n_moves=int(d["n_moves"]), state=str(d["state"]), executed_line=int(d["executed_line"]),
            moves_done=int(d["moves_done"]), vacuum=str(d["vacuum"]), held_part=held,
            tip_mm=None if tip is None else (float(tip[0]), float(tip[1]), float(tip[2])),
            position_lost=bool(d["position_lost"]), ended=ended, runs=int(d.get("runs", 1)),
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StreamError(f"{where}: corrupt stream journal ({type(exc).__name__}: {exc}); "
                          "restart with --from-move N after checking the machine by hand") from exc
    if j.state not in ("streaming", "stopped", "done") or j.vacuum not in ("on", "off", "unknown"):
        raise StreamError(f"{where}: corrupt stream journal (state {j.state!r}, vacuum {j.vacuum!r})")
    if not 0 <= j.moves_done <= j.n_moves:
        raise StreamError(f"{where}: corrupt stream journal (moves_done {j.moves_done} of {j.n_moves})")
    return j


def write_journal(path: Path, j: Journal, pad_to: int = 0) -> None:
    """Write ``j`` to ``path`` atomically and durably (temporary file in the same folder,
    fsync, rename), padded with spaces to ``pad_to`` bytes.

    The rename is atomic, so a crash of pnpcam, Ctrl-C or a dead port leaves either the old or
    the new journal, never a torn one."""
    data = (json.dumps(to_dict(j)) + "\n").encode("utf-8")
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.ljust(pad_to))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise StreamError(f"{path}: cannot write the stream journal ({exc.strerror})") from exc


class JournalFile:
    """The journal of one run at ``path`` (see the module doc): call :meth:`write` with each
    record, :meth:`close` at the end."""

    RECORD_BYTES = 2048

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd: int | None = None

    def write(self, j: Journal) -> None:
        data = (json.dumps(to_dict(j)) + "\n").encode("utf-8")
        if self._fd is None or j.state != "streaming" or len(data) > self.RECORD_BYTES:
            self.close()
            write_journal(self.path, j, pad_to=self.RECORD_BYTES)
            if j.state == "streaming":
                try:
                    self._fd = os.open(self.path, os.O_WRONLY)
                except OSError as exc:
                    raise StreamError(f"{self.path}: cannot open the stream journal ({exc.strerror})") from exc
            return
        try:
            os.pwrite(self._fd, data.ljust(self.RECORD_BYTES), 0)
        except OSError as exc:
            raise StreamError(f"{self.path}: cannot write the stream journal ({exc.strerror})") from exc

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_journal(path: Path) -> Journal:
    """The journal at ``path``; StreamError when it is missing or corrupt."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise StreamError(f"{path}: no stream journal — nothing to resume (start the job without --resume, "
                          "or give --from-move N)") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise StreamError(f"{path}: cannot read the stream journal ({exc})") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StreamError(f"{path}: corrupt stream journal (not JSON: {exc}); restart with --from-move N after "
                          "checking the machine by hand") from exc
    return from_dict(doc, str(path))
