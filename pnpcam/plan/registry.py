"""The strategy registry: every sequencing strategy by name, in one table.

Each entry maps ``(Columns, seed, flow, budget) -> Sequence``; ``flow`` is the column flow of
:mod:`pnpcam.plan.flow` when the caller has already solved it (OPT then reuses it instead of
solving it again).  :func:`strategy` is the one place an unknown name is refused.
"""

from __future__ import annotations

from collections.abc import Callable

from pnpcam.errors import PlanError
from pnpcam.plan.flow import ColumnFlow, opt
from pnpcam.plan.model import Budget, Columns, Sequence
from pnpcam.plan.strategies import gos, gss, los, rss

Runner = Callable[[Columns, int, ColumnFlow | None, Budget], Sequence]

REGISTRY: dict[str, Runner] = {
    "gos": lambda c, seed, flow, b: gos(c).sequence,
    "los": lambda c, seed, flow, b: los(c, b),
    "gss": lambda c, seed, flow, b: gss(c, b),
    "rss": lambda c, seed, flow, b: rss(c, seed, b),
    "opt": lambda c, seed, flow, b: opt(c, flow, b),
}

#: strategy names, in the order the CLI lists them
STRATEGIES: tuple[str, ...] = tuple(REGISTRY)

#: strategies whose own cost is the GOS lower bound (their plans need no second solve)
OPTIMAL = frozenset({"gos", "opt"})


def strategy(name: str) -> Runner:
    """The runner of strategy ``name``; PlanError naming the choices for an unknown one."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise PlanError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}") from None
