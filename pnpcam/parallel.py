"""Two pure computations at once on a second core (a forked child), or one after the other.

``build`` on a 2,400-part job spends ~1.3 s (on one core) in two places that split into
independent halves: timing the ``--objective time`` candidates
(:func:`pnpcam.order.objective.fastest`) and the kept sequence's detour walk, with the plan's
machine-time bound beside it (:class:`pnpcam.job.TwoCoreWalk`).  :func:`both`
runs one half in a child made by ``os.fork`` — it starts at once with the parent's memory, so
nothing is imported or sent to it — and the other in this process, and returns both results;
the child sends its result back pickled through a pipe.  The results are the same values,
and the program the same bytes, as running them in turn (tested): both halves are pure.

Why not :mod:`multiprocessing`: a pool pickles its arguments to the workers and its *spawn* and
*forkserver* workers import numpy, scipy and pnpcam again (~0.5 s, the time there is to save);
a bare fork needs neither.

Forking is only safe in a process with one thread (a lock held by another thread at the fork
stays locked in the child; Python 3.12 warns about it).  The ``pnpcam`` command starts with
numpy's BLAS pool at one thread (:mod:`pnpcam.console`, before numpy is imported; nothing in
pnpcam uses BLAS), so it is single-threaded; anywhere else — a library caller or a test
process whose BLAS already runs threads, a platform without ``fork`` or without
``/proc/self/task`` to count threads by — :func:`both` runs the halves in turn, as it does for
``PNPCAM_WORKERS=1``.  If the child fails in any way (an exception, killed, an
unpicklable result) the parent computes its half itself, so errors are raised here, with their
data, as they would be without the child.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
from collections.abc import Callable
from typing import TypeVar, cast

A = TypeVar("A")
B = TypeVar("B")

#: ``PNPCAM_WORKERS=1`` in the environment turns the second core off (same results)
WORKERS_ENV = "PNPCAM_WORKERS"


def workers() -> int:
    """How many processes :func:`both` may use: 2 when this process can fork safely (a POSIX
    ``fork``, one thread, more than one CPU, not turned off by ``PNPCAM_WORKERS=1``), else 1."""
    if os.environ.get(WORKERS_ENV, "").strip() == "1" or not hasattr(os, "fork"):
        return 1
    if (os.cpu_count() or 1) < 2 or _threads() != 1:
        return 1
    return 2


def _threads() -> int:
    """Threads of this process (Linux: ``/proc/self/task``; elsewhere: unknown, reported as 2
    so nothing forks)."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 2


def both(child: Callable[[], A], here: Callable[[], B]) -> tuple[A, B]:
    """``(child(), here())``: ``child`` in a forked process while ``here`` runs in this one when
    :func:`workers` allows two, else one after the other.  Both must be pure (the child's
    effects on memory are lost; its result is pickled back)."""
    if workers() < 2:
        return child(), here()
    read_fd, write_fd = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: compute, send, leave without running the parent's exit handlers
        os.close(read_fd)
        status = 1
        try:
            data = pickle.dumps(child(), protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(write_fd, "wb") as out:
                out.write(data)
            status = 0
        finally:
            os._exit(status)
    os.close(write_fd)
    try:
        mine = here()
    except BaseException:
        _reap(pid, read_fd)
        raise
    theirs = _collect(pid, read_fd)
    if theirs is None:  # the child failed: compute its half here (its error, if any, is raised here)
        return child(), mine
    return cast(A, theirs[0]), mine


def _collect(pid: int, read_fd: int) -> tuple[object] | None:
    """The child's result (``(value,)``), or None if it did not deliver one."""
    with os.fdopen(read_fd, "rb") as inp:
        data = inp.read()
    _, status = os.waitpid(pid, 0)
    if status != 0 or not data:
        return None
    try:
        return (pickle.loads(data),)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError):
        return None


def _reap(pid: int, read_fd: int) -> None:
    """End the child of a computation that failed here (it would only be waited for)."""
    import signal

    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    os.close(read_fd)
    os.waitpid(pid, 0)
