"""The planning stage ``Scene -> Plan``: sequencing by a registered strategy plus the GOS
lower bound, the column flow solved once for both.  :class:`Plan` lives in
:mod:`pnpcam.plan.model`, the file format in :mod:`pnpcam.plan.planfile` (both re-exported
here)."""

from __future__ import annotations

from pnpcam.plan.flow import ColumnFlow, column_flow, flow_lower_bound
from pnpcam.plan.model import NO_BUDGET, Budget, Columns, Plan, Sequence, grid_cells
from pnpcam.plan.planfile import PLAN_FORMAT, plan_from_dict, plan_to_dict
from pnpcam.plan.registry import OPTIMAL, STRATEGIES, strategy
from pnpcam.plan.scene import Scene, scene_heights

__all__ = ["PLAN_FORMAT", "STRATEGIES", "Plan", "assemble", "bound_for", "columns", "lower_bound", "plan",
           "plan_from_dict", "plan_to_dict", "sequence"]


def columns(scene: Scene) -> Columns:
    """The column model (start/end heights and z_max) of a scene."""
    h0, hf = scene_heights(scene)
    return Columns(h0, hf, scene.z_max)


def lower_bound(scene: Scene, flow: ColumnFlow | None = None) -> int:
    """The GOS cost of ``scene`` (no sequence costs less), by the column flow of
    :mod:`pnpcam.plan.flow` — equal to GOS's assignment cost, without its O(n³).
    ``flow``: the scene's column flow if already solved."""
    return flow_lower_bound(columns(scene), flow)


def sequence(scene: Scene, strategy_name: str = "los", seed: int = 0, budget: Budget = NO_BUDGET,
             flow: ColumnFlow | None = None) -> Sequence:
    """Only the sequencing of ``scene`` with a registered strategy (what the benchmarks time).

    ``flow``: the scene's column flow if already solved (OPT reuses it).  Raises PlanError
    for an unknown strategy or when ``budget`` runs out.
    """
    run = strategy(strategy_name)
    return run(columns(scene), seed, flow, budget)


def assemble(scene: Scene, strategy_name: str, seed: int, seq: Sequence, bound: int | None) -> Plan:
    """The plan of ``scene`` sequenced as ``seq`` with lower bound ``bound``."""
    return Plan(
        strategy=strategy_name,
        seed=seed,
        pitch_mm=scene.pitch_mm,
        z_max=scene.z_max,
        source=grid_cells(scene.source),
        destination=grid_cells(scene.destination),
        stock_initial=scene.stock_initial,
        stock_final=scene.stock_final,
        grid_shape=scene.shape,
        sequence=seq,
        lower_bound=bound,
    )


def plan(scene: Scene, strategy_name: str = "los", seed: int = 0, budget: Budget = NO_BUDGET) -> Plan:
    """Sequence ``scene`` with a strategy and attach the GOS lower bound (pure stage).

    The column flow is solved at most once: OPT's sequence and the bound share it; GOS and
    OPT prove the bound with their own cost.  Raises PlanError for an unknown strategy.
    """
    strategy(strategy_name)  # refuse an unknown name before any work
    flow = column_flow(columns(scene)) if strategy_name == "opt" else None
    seq = sequence(scene, strategy_name, seed, budget, flow)
    return assemble(scene, strategy_name, seed, seq, bound_for(scene, strategy_name, seq, flow))


def bound_for(scene: Scene, strategy_name: str, seq: Sequence, flow: ColumnFlow | None = None) -> int:
    """The lower bound of a plan sequenced as ``seq``: GOS's assignment and OPT's column flow are
    optimal, so their own cost is the bound (no second solve); otherwise the column flow
    (``flow`` if already solved)."""
    return seq.cost if strategy_name in OPTIMAL else lower_bound(scene, flow)

