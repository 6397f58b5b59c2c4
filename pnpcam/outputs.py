"""Writing a command's output files without destroying anything (used by the CLI only).

The rules (docs/user-guide.md, "Outputs"):

* ``-`` is standard output: a plain write, at most one output of a command goes there.
* A symlink is followed: the file it points to is written, the link stays a link (a dangling
  link gets its target created, as ``open()`` would).
* A regular file, or a new name in an existing folder, is written through a temporary file in
  the same folder (written in full and fsynced) and renamed over it; a replaced file keeps its
  mode (less the set-id bits) and, where the process may, its owner and group; a new file gets
  ``0o666`` less the umask.  A file the process may not write is refused, as ``open()`` would.
* Anything else that can be opened for writing (a character or block device, a FIFO) gets a
  plain write: never a rename, and the command writes no file beside it.
* No output is an input of the same command (same resolved path, or same device and inode),
  and no two outputs of a command are the same file.
* The outputs of one command appear together or not at all: every temporary file is written
  first, then they are renamed one after the other; if a rename (or a later plain write)
  fails, the files already renamed are put back as they were.  An existing output survives
  every failure.

Errors are :class:`~pnpcam.errors.OutputError` naming the file (exit 11), or
:class:`~pnpcam.errors.StdoutClosed` when standard output was closed under the write (EPIPE: the
reader of a pipe went away; the files are put back as for any failure and the CLI stops quietly).
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from pnpcam.errors import OutputError, StdoutClosed

#: the output name that means standard output
STDOUT = "-"


@dataclass(frozen=True)
class Target:
    """Where one output goes, classified before anything is written.

    Attributes:
        what: what is written, for messages ("the plan", "the program", ...).
        given: the name as the user gave it.
        option: the option that named it ("-o/--output", "--plan-out", ...), for messages.
        kind: ``"stdout"``, ``"file"`` (an existing regular file), ``"new"`` (no file yet) or
            ``"special"`` (a device or FIFO: a plain write).
        path: the resolved path (symlinks followed); None for standard output.
    """

    what: str
    given: str
    option: str
    kind: str
    path: Path | None

    @property
    def renamed(self) -> bool:
        """True when the output is written by renaming a temporary file onto ``path``."""
        return self.kind in ("file", "new")

    @property
    def shown(self) -> str:
        """The name to print: the given name, or "standard output"."""
        return "standard output" if self.kind == "stdout" else self.given


def is_stdout(given: str | os.PathLike[str] | None) -> bool:
    """True when an output option says ``-`` (standard output)."""
    return given is not None and os.fspath(given) == STDOUT


def target(given: str | os.PathLike[str], what: str, option: str = "-o/--output") -> Target:
    """Classify the output ``given``; OutputError naming it when it can never be written
    (a folder, a socket, a missing folder, a symlink loop, a file the process may not write)."""
    name = os.fspath(given)
    if name == STDOUT:
        return Target(what, name, option, "stdout", None)
    real = Path(os.path.realpath(name))
    via = f"it is a symlink to {real}, which " if os.path.islink(name) else "it "
    try:
        st = os.stat(real)
    except FileNotFoundError:
        st = None
    except OSError as exc:  # a symlink loop, a component that is a file, ...
        raise OutputError(f"{name}: cannot write {what}: {exc.strerror or exc}; give another {option}",
                          path=name) from exc
    if st is None:
        parent = real.parent
        if not parent.is_dir():
            where = f"it is a symlink to {real}, whose folder" if via != "it " else "folder"
            raise OutputError(f"{name}: cannot write {what}: {where} {parent} does not exist; create it first "
                              f"or give another {option}", path=name)
        return Target(what, name, option, "new", real)
    if stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{name}: cannot write {what}: {via}is a folder; give a file name", path=name)
    if stat.S_ISSOCK(st.st_mode):
        raise OutputError(f"{name}: cannot write {what}: {via}is a socket; give a file name", path=name)
    if not os.access(real, os.W_OK):
        if _read_only_mount(real):
            raise OutputError(f"{name}: cannot write {what}: {via}is on a read-only file system; give another {option}",
                              path=name)
        raise OutputError(f"{name}: cannot write {what}: {via}is read-only (mode {stat.S_IMODE(st.st_mode):04o}); "
                          f"make it writable or give another {option}", path=name)
    return Target(what, name, option, "file" if stat.S_ISREG(st.st_mode) else "special", real)


def _read_only_mount(path: Path) -> bool:
    """True when ``path`` is on a file system mounted read-only (False where unknown)."""
    try:
        return bool(os.statvfs(path).f_flag & getattr(os, "ST_RDONLY", 0))
    except (OSError, AttributeError):
        return False


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino) if stat.S_ISREG(st.st_mode) else None


def check_targets(targets: Sequence[Target], inputs: Iterable[tuple[str, str | os.PathLike[str]]]) -> None:
    """OutputError unless the outputs are distinct files, at most one is standard output, and
    none is one of the command's ``inputs`` (``(what, path)``, e.g. ``("the source mesh",
    "self.stl")``): compared by resolved path and by device and inode (hard links)."""
    outs = [t for t in targets if t.kind != "stdout"]
    to_stdout = [t for t in targets if t.kind == "stdout"]
    if len(to_stdout) > 1:
        raise OutputError(f"-: {to_stdout[0].what} ({to_stdout[0].option}) and {to_stdout[1].what} "
                          f"({to_stdout[1].option}) would both go to standard output; give one of them a file name",
                          path=STDOUT)
    for i, a in enumerate(outs):
        for b in outs[i + 1:]:
            assert a.path is not None and b.path is not None
            same_id = _identity(a.path)
            if a.path == b.path or (same_id is not None and same_id == _identity(b.path)):
                if a.kind == "special":
                    continue  # two plain writes to /dev/null destroy nothing
                raise OutputError(f"{b.given}: {a.what} ({a.option} {a.given}) and {b.what} ({b.option}) would "
                                  f"be the same file; give them different names", path=b.given, other=a.given)
    for what, given in inputs:
        src = Path(os.path.realpath(given))
        src_id = _identity(src)
        if src_id is None:
            continue  # not a regular file (a device, a FIFO): writing it destroys no file
        for t in outs:
            assert t.path is not None
            if t.path == src or _identity(t.path) == src_id:
                raise OutputError(f"{t.given}: refusing to write {t.what} onto {what} {os.fspath(given)} "
                                  f"(the same file); give another {t.option}", path=t.given, other=os.fspath(given))


def _stdout() -> BinaryIO:
    buf = getattr(sys.stdout, "buffer", None)
    return buf if buf is not None else sys.stdout  # type: ignore[return-value]


def _tmp_name(path: Path, tag: str) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=tag, dir=path.parent)
    os.close(fd)
    return tmp


def _fail(t: Target, exc: OSError, done: str) -> OutputError:
    if t.kind == "stdout" and isinstance(exc, BrokenPipeError):
        return StdoutClosed(f"{t.given}: cannot write {t.what}: standard output was closed; {done}", path=t.given)
    return OutputError(f"{t.given}: cannot write {t.what} ({exc.strerror or exc}); {done}", path=t.given)


def _write_temporary(t: Target, data: bytes) -> str:
    """The temporary file holding ``data`` for ``t`` (fsynced, with the mode, owner and group
    the written file is to have); removed again on failure."""
    assert t.path is not None
    fd, tmp = tempfile.mkstemp(prefix=f".{t.path.name}.", suffix=".tmp", dir=t.path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            old = os.stat(t.path) if t.kind == "file" else None
            if hasattr(os, "fchmod"):  # POSIX; elsewhere mkstemp's mode is the platform's default
                mode = (stat.S_IMODE(old.st_mode) & ~(stat.S_ISUID | stat.S_ISGID)) if old else 0o666 & ~_umask()
                os.fchmod(fh.fileno(), mode)
            if old is not None and hasattr(os, "fchown"):
                with contextlib.suppress(OSError):  # only root (or the owner, for the group) may
                    os.fchown(fh.fileno(), old.st_uid, old.st_gid)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return tmp


def _backup(path: Path) -> str:
    """A second name for the file at ``path`` (a hard link; a copy where links are not
    possible), so that a later failure can put it back."""
    bak = _tmp_name(path, ".old")
    try:
        os.unlink(bak)
        os.link(path, bak)
    except OSError:
        with open(path, "rb") as src, open(bak, "wb") as dst:
            dst.write(src.read())
            dst.flush()
            os.fsync(dst.fileno())
    return bak


def prepare(specs: Sequence[tuple[str | os.PathLike[str], str, str]],
            inputs: Iterable[tuple[str, str | os.PathLike[str]]] = ()) -> list[Target]:
    """The targets of ``specs`` (``(given, what, option)``), classified and checked against each
    other and the command's ``inputs`` (see :func:`check_targets`): called before the work, so a
    bad ``-o`` fails at once, and again by :func:`write_outputs`."""
    targets = [target(given, what, option) for given, what, option in specs]
    check_targets(targets, inputs)
    return targets


def write_outputs(items: Sequence[tuple[Target, bytes | str]],
                  inputs: Iterable[tuple[str, str | os.PathLike[str]]] = ()) -> None:
    """Write every ``(target, data)`` (str as UTF-8), all or nothing, by the rules above; the
    targets are classified and checked again first (a file may have appeared since).

    Raises OutputError naming the output that failed; the outputs are then as they were before
    (a plain write to a device, FIFO or standard output cannot be taken back, so those come last).
    """
    fresh = prepare([(t.given, t.what, t.option) for t, _ in items], inputs)
    items = [(t, d) for t, (_, d) in zip(fresh, items, strict=True)]
    raw = [(t, d.encode() if isinstance(d, str) else d) for t, d in items]
    renamed = [(t, d) for t, d in raw if t.renamed]
    plain = [(t, d) for t, d in raw if not t.renamed]
    temps: list[str] = []
    backups: dict[int, str | None] = {}
    done: list[int] = []
    try:
        for t, d in renamed:
            try:
                temps.append(_write_temporary(t, d))
            except OSError as exc:
                raise _fail(t, exc, "nothing was written, existing files are as they were") from exc
        for i, (t, _) in enumerate(renamed):
            assert t.path is not None
            try:
                backups[i] = _backup(t.path) if t.kind == "file" and len(raw) > 1 else None
                os.replace(temps[i], t.path)
            except OSError as exc:
                raise _fail(t, exc, _undo(renamed, done, backups)) from exc
            done.append(i)
        for t, d in plain:
            try:
                if t.kind == "stdout":
                    sys.stdout.flush()  # anything printed before goes first
                    out = _stdout()
                    out.write(d)
                    out.flush()
                else:
                    assert t.path is not None
                    with open(t.path, "wb") as fh:
                        fh.write(d)
            except OSError as exc:
                undone = _undo(renamed, done, backups)
                raise _fail(t, exc, "the other outputs are as they were" if undone.startswith("nothing") else undone
                            ) from exc
        for i in done:
            _fsync_dir(renamed[i][0])
    except BaseException:  # Ctrl-C between two renames: put the first back too
        _undo(renamed, done, backups)
        raise
    finally:
        for tmp in temps:
            Path(tmp).unlink(missing_ok=True)
        for bak in backups.values():
            if bak is not None:
                Path(bak).unlink(missing_ok=True)


def _undo(renamed: Sequence[tuple[Target, bytes]], done: list[int], backups: dict[int, str | None]) -> str:
    """Put back the outputs already renamed (newest first); what happened, for the message."""
    lost: list[str] = []
    for i in reversed(done):
        t = renamed[i][0]
        assert t.path is not None
        bak = backups.get(i)
        try:
            if bak is not None:
                os.replace(bak, t.path)
                backups[i] = None
            elif t.kind == "new":
                os.unlink(t.path)
        except OSError:
            lost.append(t.given)
    done.clear()
    if lost:
        return f"could not put back {', '.join(lost)}"
    return "nothing was written, existing files are as they were"


def _fsync_dir(t: Target) -> None:
    """Make the rename durable (best effort: not every platform opens folders)."""
    assert t.path is not None
    with contextlib.suppress(OSError):
        fd = os.open(t.path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _umask() -> int:
    """The process umask (read by setting and restoring it: POSIX has no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
