"""The exception tree.  ``PnpcamError`` is the one root; each stage has its own subclass.

Only the CLI maps these to exit codes (see ``EXIT_CODES`` in :mod:`pnpcam.cli.common`).
"""

from __future__ import annotations

import enum


class PnpcamError(Exception):
    """Root of every error pnpcam raises on purpose."""


class InputError(PnpcamError):
    """A structure file cannot be read or is not a usable mesh or voxel file."""


class VoxelizeError(PnpcamError):
    """Rasterization failed or would produce a wrong or oversized grid."""


class EmptyGridError(VoxelizeError):
    """A mesh is too small for the pitch: no cell centre falls inside it.  Carries the data
    (``name``; ``size_mm``, the mesh's extent ``(x, y, z)``; ``pitch_mm``) so a caller that
    chose the pitch itself (``--fit``) can say it without the advice meant for ``--pitch``."""

    def __init__(self, name: str, size_mm: tuple[float, float, float], pitch_mm: float) -> None:
        self.name = name
        self.size_mm = size_mm
        self.pitch_mm = pitch_mm
        super().__init__(f"{name}: the mesh is {self.size()} mm; at pitch {pitch_mm:.4g} mm no cell centre falls "
                         "inside it; use --voxels N, a smaller --pitch, or --units/--scale if it is not in mm")

    def size(self) -> str:
        return " × ".join(f"{v:.4g}" for v in self.size_mm)


class FeasibilityError(PnpcamError):
    """The transformation cannot be done under the top-access physical model."""


class PlanError(PnpcamError):
    """Planning failed, or a plan file is malformed or does not replay."""


class ProfileError(PnpcamError):
    """A machine profile is missing, malformed, or physically inconsistent."""


class DialectError(PnpcamError):
    """A post-processor dialect is missing or malformed."""


class ToolpathError(PnpcamError):
    """A plan cannot be turned into safe toolpaths on the chosen machine."""


class JobTooLarge(ToolpathError):
    """The job's grid does not fit the machine (``build``); ``notes`` are the loading notes
    (the scale lines say why the job is this big)."""

    def __init__(self, message: str, notes: tuple[str, ...]) -> None:
        super().__init__(message)
        self.notes = notes


class TimingError(PnpcamError):
    """Jerk-limited timing failed for a segment."""


class VerifyError(PnpcamError):
    """The dry-run interpreter found the program unsafe or unreadable."""


class UnsafeProgram(VerifyError):
    """A program the job made or was to stream failed the dry run: ``violations`` are the
    verifier's (:class:`pnpcam.verify.simulate.Violation`, in program order)."""

    def __init__(self, message: str, violations: tuple[object, ...]) -> None:
        super().__init__(message)
        self.violations = violations


class UnsafeResume(UnsafeProgram):
    """The resumed part of a program is not safe on the world the moves done left."""


class StreamError(PnpcamError):
    """Streaming to a controller failed."""


class RenderError(PnpcamError):
    """A picture cannot be drawn (e.g. Pillow, a core dependency, fails to load)."""


class StopReason(enum.StrEnum):
    """Why a streaming run stopped (the values are the journal's and the report's words)."""

    ERROR = "error"  # the controller rejected a line
    ALARM = "alarm"
    RESET = "reset"  # the controller (re)started: a banner, a reboot, an MCU shutdown
    PORT_LOST = "port-lost"
    TIMEOUT = "timeout"  # no answer within the deadline
    INTERRUPT = "interrupt"  # Ctrl-C (or a signal handled like it)
    GARBLED = "garbled"  # an answer to a line arrived unreadable
    LINE_NOISE = "line noise"  # a burst of unreadable answers
    RESEND_REFUSED = "resend-refused"
    HALT = "halt"
    UNKNOWN_COMMAND = "unknown-command"
    REFUSED = "refused"  # pre-flight: nothing of the program ran
    PICK_FAILED = "pick-failed"  # the vacuum switch never showed the part held, retries included
    PART_LOST = "part-lost"  # the vacuum switch showed the part gone while it was carried
    NO_SENSOR = "no-sensor"  # the vacuum switch could not be read


class HeldStatus(enum.StrEnum):
    """Where the part of the stop's move is (the values are the report's words)."""

    NONE = ""  # no part involved
    HELD = "held"  # in the gripper, vacuum on
    MAY_HAVE_FALLEN = "may have fallen"  # it was in the gripper when the vacuum went off
    UNCERTAIN = "uncertain"  # may or may not have been gripped
    PLACED = "placed"  # pnpcam set it down at its place cell
    RETURNED = "returned"  # pnpcam put it back at its pick cell


class StreamStopped(StreamError):
    """A streaming run stopped before the end.  Carries what the CLI reports (never parsed
    back from the message).

    Attributes:
        reason: a :class:`StopReason` (a ``str``: compares equal to its value).
        detail: the controller's words or what happened, in plain text.
        line, move: program file line and 1-based move the stop concerns (0 = preamble).
        moves_done, n_moves: moves whose part is placed / moves in the program.
        held: the part of the stop's move ``(move, pick, place)`` or None.
        held_status: a :class:`HeldStatus` (a ``str``).
        machine_now: what the machine is doing now, in plain words.
        position_lost: a reset or alarm may have lost the machine position (re-home).
        resumable: ``--resume`` can continue (possibly after ``--held-part``).
        ran_to_line: the last program file line known to have run (0 = none), for the report.
    """

    def __init__(self, reason: str, detail: str, line: int, move: int, moves_done: int, n_moves: int,
                 held: tuple[int, tuple[int, int, int], tuple[int, int, int]] | None, held_status: str,
                 machine_now: str, position_lost: bool, resumable: bool = True, ran_to_line: int = 0) -> None:
        super().__init__(f"line {line} (move {move}): {detail}")
        self.reason = StopReason(reason)
        self.detail = detail
        self.line = line
        self.move = move
        self.moves_done = moves_done
        self.n_moves = n_moves
        self.held = held
        self.held_status = HeldStatus(held_status)
        self.machine_now = machine_now
        self.position_lost = position_lost
        self.resumable = resumable
        self.ran_to_line = ran_to_line


class OutputError(PnpcamError):
    """An output file (plan, program, picture) cannot be written: missing folder, permissions,
    full disk, or it is one of the command's inputs.  Not the input's fault, so it has its own
    exit code.

    Attributes:
        path: the output as given (``-`` for standard output), or None.
        other: the file it clashes with (an input, or another output of the command), or None.
    """

    def __init__(self, message: str, path: str | None = None, other: str | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.other = other


class StdoutClosed(OutputError):
    """Standard output was closed before an output written there was (EPIPE: ``| head``).  The
    CLI stops quietly on it (exit 141, :func:`pnpcam.cli.group.run`)."""

