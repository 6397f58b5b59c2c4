"""The ``pnpcam`` console command (and ``python -m pnpcam``), before anything heavy is imported.

numpy's BLAS (OpenBLAS) starts a pool of threads when numpy is imported.  Nothing in pnpcam
multiplies matrices, but a process with those threads cannot fork safely, and ``build`` forks
to use a second core (:mod:`pnpcam.parallel`).  So the command starts the BLAS libraries with
one thread — unless the environment already says how many — and only then imports the CLI.
Importing pnpcam as a library changes nothing.
"""

from __future__ import annotations

import os

#: the thread-count variables of the BLAS builds numpy and scipy ship with (OpenBLAS) and of
#: the others a user's numpy may use
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def blas_one_thread() -> None:
    """Start the BLAS libraries with one thread, where the environment does not set their
    thread counts: only effective before numpy is first imported (this module imports nothing
    heavy, so a test suite or a script can call it first too)."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")


def run() -> None:
    """:func:`blas_one_thread`, then :func:`pnpcam.cli.run`."""
    blas_one_thread()
    from pnpcam.cli import run as cli_run

    cli_run()
