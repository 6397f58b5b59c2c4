"""``plan`` and ``compare``: a pick-and-place sequence for two structures (:func:`plan`), and
every strategy side by side (:func:`compare`).  Prints and writes nothing."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pnpcam.app.files import dump_json, plan_doc
from pnpcam.app.structures import (
    DEFAULT_MACHINE,
    StructureOptions,
    load_structures,
    max_plan_bytes,
    plan_budget,
    scene_options,
)
from pnpcam.errors import InputError, PlanError
from pnpcam.machine.profile import MachineProfile
from pnpcam.pipeline import Loaded, Progress, check_plan_size
from pnpcam.plan.model import Budget
from pnpcam.plan.planner import Plan, assemble, bound_for, columns, lower_bound, sequence
from pnpcam.plan.registry import STRATEGIES
from pnpcam.plan.scene import Scene
from pnpcam.plan.stock import StockSpec

if TYPE_CHECKING:
    from pnpcam.order.jobchoice import TurnHint
    from pnpcam.plan.flow import ColumnFlow


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class PlanRequest:
    """What ``plan`` takes: ``source`` -> ``dest`` (files or sample names) with ``strategy``
    (one of :data:`pnpcam.plan.registry.STRATEGIES`) and ``seed``; ``part_mm``: the part size
    recorded in the plan (default: ``structure.pitch_mm``, else 10 mm); ``max_seconds``: stop
    planning with a PlanError after this long (None: no limit).  InputError on a bad ``part_mm``."""

    source: str
    dest: str
    strategy: str = "los"
    seed: int = 0
    part_mm: float | None = None
    structure: StructureOptions = field(default_factory=StructureOptions)
    max_seconds: float | None = None

    def __post_init__(self) -> None:
        if self.part_mm is not None and not (self.part_mm > 0 and self.part_mm < float("inf")):
            raise InputError(f"--part-mm must be a positive number of mm, got {self.part_mm}")


@dataclass(frozen=True)
class PlanResult:
    """The plan, the scene and loading it came from, and how long sequencing and the lower
    bound took (s, this computer)."""

    loaded: Loaded
    scene: Scene
    plan: Plan
    sequence_s: float
    bound_s: float

    def plan_text(self) -> str:
        """The plan JSON (``pnpcam.plan/1``) with its ``inputs`` records."""
        return dump_json(plan_doc(self.plan, self.loaded))


def plan(req: PlanRequest, progress: Progress = _quiet) -> PlanResult:
    """Plan ``req.source`` -> ``req.dest`` (``pnpcam plan``)."""
    part = req.part_mm if req.part_mm is not None else (req.structure.pitch_mm or 10.0)
    loaded, scene = load_structures(req.structure, req.source, req.dest, StockSpec(), part, progress,
                                    strategy=req.strategy)
    check_plan_size(scene, req.strategy, max_plan_bytes(req.structure))
    progress(f"sequencing with {req.strategy}")
    t0 = time.perf_counter()
    seq = sequence(scene, req.strategy, req.seed, plan_budget(progress, req.max_seconds))
    dt = time.perf_counter() - t0
    progress("computing the GOS lower bound")
    t0 = time.perf_counter()
    bound = bound_for(scene, req.strategy, seq)
    dt_bound = time.perf_counter() - t0
    return PlanResult(loaded, scene, assemble(scene, req.strategy, req.seed, seq, bound), dt, dt_bound)


@dataclass(frozen=True)
class CompareRequest:
    """What ``compare`` takes: the pair, the ``strategies`` to run (in this order), the machine
    whose estimated time is shown, and whose sequence is timed (``objective``: ``"cost"``, each
    strategy's own; ``"time"``, the one build keeps)."""

    source: str
    dest: str
    strategies: tuple[str, ...] = STRATEGIES
    seed: int = 0
    machine: str = DEFAULT_MACHINE
    objective: str = "cost"
    structure: StructureOptions = field(default_factory=StructureOptions)
    max_seconds: float | None = None
    machines_dirs: tuple[Path, ...] = ()
    dialects_dirs: tuple[Path, ...] = ()


@dataclass(frozen=True)
class CompareRow:
    """One strategy of a comparison: ``skipped`` says why it was not run (else None);
    ``over_pct``: its cost over the lower bound, %; ``compute_s``: time to sequence;
    ``machine_s``: estimated machine time, s, and its lower bound (or the estimate's text when
    there is none, :func:`pnpcam.report.model.machine_time_s`)."""

    strategy: str
    skipped: str | None = None
    cost: int = 0
    over_pct: float = 0.0
    stages: int = 0
    feasible: bool = True
    compute_s: float = 0.0
    machine_s: tuple[float, float] | str = ""


@dataclass(frozen=True)
class Comparison:
    """A comparison under way: the scene, its column flow (solved once: the bound and OPT share
    it) and lower bound; :meth:`rows` runs the strategies one by one."""

    req: CompareRequest
    profile: MachineProfile
    loaded: Loaded
    scene: Scene
    flow: ColumnFlow
    bound: int
    budget: Budget
    progress: Progress

    @property
    def n_pairs(self) -> int:
        return self.scene.n_movers + len(self.scene.stock_initial)

    def rows(self) -> Iterator[CompareRow]:
        """Each strategy's row, as it is planned (one time limit for the whole comparison)."""
        from pnpcam.plan.strategies import GOS_MAX_PAIRS
        from pnpcam.report.model import machine_time_s

        req, scene = self.req, self.scene
        for name in req.strategies:
            if name == "gos" and self.n_pairs > GOS_MAX_PAIRS:
                yield CompareRow(name, f"{self.n_pairs:,} pairs exceed GOS's dense limit of {GOS_MAX_PAIRS:,}")
                continue
            try:
                check_plan_size(scene, name, max_plan_bytes(req.structure))
            except PlanError as exc:
                yield CompareRow(name, str(exc))
                continue
            self.progress(f"sequencing with {name}")
            t0 = time.perf_counter()
            seq = sequence(scene, name, req.seed, self.budget, self.flow)
            dt = time.perf_counter() - t0
            over = 100.0 * (seq.cost / self.bound - 1) if self.bound else 0.0
            est = machine_time_s(assemble(scene, name, req.seed, seq, self.bound), self.profile, req.objective)
            yield CompareRow(name, None, seq.cost, over, int(seq.stages.max(initial=0)), seq.feasible, dt, est)

    def turn(self) -> tuple[str, TurnHint | None]:
        """What a quarter turn of the destination would save (build --rotate), with the first of
        LOS/OPT compared (else LOS), on the straight-travel estimates: the strategy, and the hint
        (None: no turn is faster)."""
        from pnpcam.order.jobchoice import turn_hint
        from pnpcam.order.objective import quick_best_s
        from pnpcam.plan.planner import plan as plan_scene

        req, prof = self.req, self.profile
        st = next((n for n in req.strategies if n in ("los", "opt")), "los")
        self.progress("what a quarter turn would save (build --rotate)")
        kept_s = quick_best_s(plan_scene(self.scene, st, req.seed), prof)
        h = turn_hint(self.loaded.source, self.loaded.destination,
                      scene_options(req.structure, prof.stock, req.structure.pitch_mm or prof.part_mm),
                      prof, lower_bound(self.scene), kept_s, st, req.seed)
        return st, h


def compare(req: CompareRequest, progress: Progress = _quiet) -> Comparison:
    """Load the pair on ``req.machine``'s part size and stock and solve the column flow and the
    lower bound (``pnpcam compare``); the strategies run as :meth:`Comparison.rows` is read."""
    from pnpcam.machine.profile import load_profile
    from pnpcam.plan.flow import column_flow

    prof = load_profile(req.machine, req.machines_dirs, req.dialects_dirs)
    loaded, scene = load_structures(req.structure, req.source, req.dest, prof.stock,
                                    req.structure.pitch_mm or prof.part_mm, progress)
    progress("computing the GOS lower bound (column flow)")
    budget = plan_budget(progress, req.max_seconds)  # one limit for the whole comparison
    flow = column_flow(columns(scene))
    return Comparison(req, prof, loaded, scene, flow, lower_bound(scene, flow), budget, progress)

