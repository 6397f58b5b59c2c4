"""The jobs the ``pnpcam`` commands run, as functions a program can call: each takes a frozen
request and returns a frozen result, prints nothing, writes no file and raises
:class:`~pnpcam.errors.PnpcamError` subclasses carrying data (the CLI, :mod:`pnpcam.cli`, only
parses options, calls these, prints and maps errors to exit codes).

* :func:`build` (:class:`BuildRequest` -> :class:`BuildResult`): two structures to a verified
  program, its plan JSON and report page (:mod:`pnpcam.app.building`);
* :func:`plan`, :func:`compare`: sequences (:mod:`pnpcam.app.planning`);
* :func:`verify`: the dry run of a program file (:mod:`pnpcam.app.checking`);
* :func:`report`: a program's report page (:mod:`pnpcam.app.reporting`);
* :func:`stream_session`: a run on a controller assembled — lines, guards, the streamer's job
  with its recovery of a held part (:mod:`pnpcam.app.streaming`).

The structure options all of them share are :class:`StructureOptions`
(:mod:`pnpcam.app.structures`); reading programs and plans is :mod:`pnpcam.app.files`.
"""

from pnpcam.app.building import BuildRequest, BuildResult, build
from pnpcam.app.checking import VerifyRequest, VerifyResult, verify
from pnpcam.app.planning import (
    CompareRequest,
    CompareRow,
    Comparison,
    PlanRequest,
    PlanResult,
    compare,
    plan,
)
from pnpcam.app.reporting import ReportRequest, ReportResult, report
from pnpcam.app.streaming import StreamRequest, StreamSession, stream_session
from pnpcam.app.structures import DEFAULT_MACHINE, StructureOptions

__all__ = [
    "DEFAULT_MACHINE",
    "BuildRequest",
    "BuildResult",
    "CompareRequest",
    "CompareRow",
    "Comparison",
    "PlanRequest",
    "PlanResult",
    "ReportRequest",
    "ReportResult",
    "StreamRequest",
    "StreamSession",
    "StructureOptions",
    "VerifyRequest",
    "VerifyResult",
    "build",
    "compare",
    "plan",
    "report",
    "stream_session",
    "verify",
]
