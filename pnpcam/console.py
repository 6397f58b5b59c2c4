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


def run() -> None:
    """Set the BLAS thread counts (where not set), then run :func:`pnpcam.cli.run`."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")
    from pnpcam.cli import run as cli_run

    cli_run()
