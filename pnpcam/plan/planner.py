"""The planning stage ``Scene -> Plan`` and the plan file format ``pnpcam.plan/1``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pnpcam.errors import PlanError
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.flow import flow_lower_bound
from pnpcam.plan.physics import Violation, validate
from pnpcam.plan.scene import Scene, scene_heights
from pnpcam.plan.strategies import STRATEGIES, Columns, Sequence, run_strategy
from pnpcam.voxel.grid import BoolGrid, IntArray

PLAN_FORMAT = "pnpcam.plan/1"


@dataclass(frozen=True)
class Plan:
    """A sequenced transformation.

    Attributes:
        strategy: ``gos``, ``los``, ``gss``, ``rss`` or ``opt``.
        seed: RNG seed (RSS only; recorded for all).
        pitch_mm: part size in mm.
        z_max: clearance layer of Eq. 1.
        source, destination: ``int64 (n, 3)`` cells in the common grid, canonical order.
        stock_initial, stock_final: ``int64 (n, 3)`` stock cells filled before / after.
        grid_shape: ``(NX, NY, NZ)`` of the common grid.
        sequence: the moves.
        lower_bound: GOS cost (the minimum over all assignments, feasible or not); None only
            in plans built by hand without it.
    """

    strategy: str
    seed: int
    pitch_mm: float
    z_max: int
    source: IntArray
    destination: IntArray
    stock_initial: IntArray
    stock_final: IntArray
    grid_shape: tuple[int, int, int]
    sequence: Sequence
    lower_bound: int | None

    @property
    def cost(self) -> int:
        return self.sequence.cost

    @property
    def n_moves(self) -> int:
        return len(self.sequence)

    @property
    def n_stages(self) -> int:
        return int(self.sequence.stages.max(initial=0))

    def world_initial(self) -> BoolGrid:
        return _world(self.grid_shape, self.source, self.stock_initial)

    def world_final(self) -> BoolGrid:
        return _world(self.grid_shape, self.destination, self.stock_final)

    def replay_violation(self) -> Violation | None:
        """First physical violation replaying the moves, or None (see :func:`validate`)."""
        s = self.sequence
        return validate(self.world_initial(), s.picks, s.places, self.world_final())


def _world(shape: tuple[int, int, int], *cell_sets: IntArray) -> BoolGrid:
    w = np.zeros(shape, dtype=bool)
    for cells in cell_sets:
        if len(cells):
            w[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return w


def _cells(occ: BoolGrid) -> IntArray:
    c = np.argwhere(occ).astype(np.int64)
    return c[np.lexsort((c[:, 0], c[:, 1], c[:, 2]))] if len(c) else c


def columns(scene: Scene) -> Columns:
    """The column model (start/end heights and z_max) of a scene."""
    h0, hf = scene_heights(scene)
    return Columns(h0, hf, scene.z_max)


def lower_bound(scene: Scene) -> int:
    """The GOS cost of ``scene`` (no sequence costs less), by the column flow of
    :mod:`pnpcam.plan.flow` — equal to GOS's assignment cost, without its O(n³)."""
    return flow_lower_bound(columns(scene))


def sequence(scene: Scene, strategy: str = "los", seed: int = 0) -> Sequence:
    """Only the sequencing of ``scene`` with ``strategy`` (what the benchmarks time)."""
    if strategy not in STRATEGIES:
        raise PlanError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    return run_strategy(strategy, columns(scene), seed)


def assemble(scene: Scene, strategy: str, seed: int, seq: Sequence, bound: int | None) -> Plan:
    """The plan of ``scene`` sequenced as ``seq`` with lower bound ``bound``."""
    return Plan(
        strategy=strategy,
        seed=seed,
        pitch_mm=scene.pitch_mm,
        z_max=scene.z_max,
        source=_cells(scene.source),
        destination=_cells(scene.destination),
        stock_initial=scene.stock_initial,
        stock_final=scene.stock_final,
        grid_shape=scene.shape,
        sequence=seq,
        lower_bound=bound,
    )


def plan(scene: Scene, strategy: str = "los", seed: int = 0) -> Plan:
    """Sequence ``scene`` with ``strategy`` and attach the GOS lower bound (pure stage).

    Raises PlanError for an unknown strategy.
    """
    if strategy not in STRATEGIES:
        raise PlanError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    cols = columns(scene)
    seq = run_strategy(strategy, cols, seed)
    return assemble(scene, strategy, seed, seq, bound_for(scene, strategy, seq))


def bound_for(scene: Scene, strategy: str, seq: Sequence) -> int:
    """The lower bound of a plan sequenced as ``seq``: GOS's assignment and OPT's column flow are
    optimal, so their own cost is the bound (no second solve); otherwise the column flow."""
    return seq.cost if strategy in ("gos", "opt") else lower_bound(scene)


def plan_to_dict(p: Plan) -> dict[str, Any]:
    """The JSON document of a plan (format ``pnpcam.plan/1``, see ``docs/plan-format.md``)."""
    s = p.sequence
    return {
        "format": PLAN_FORMAT,
        "strategy": p.strategy,
        "seed": p.seed,
        "pitch_mm": p.pitch_mm,
        "z_max": p.z_max,
        "grid_shape": list(p.grid_shape),
        "feasible": s.feasible,
        "cost": p.cost,
        "lower_bound": p.lower_bound,
        "n_moves": len(s),
        "n_stages": p.n_stages,
        "source": p.source.tolist(),
        "destination": p.destination.tolist(),
        "stock_initial": p.stock_initial.tolist(),
        "stock_final": p.stock_final.tolist(),
        "moves": [
            {"pick": a, "place": b, "stage": st, "cost": c}
            for a, b, st, c in zip(
                s.picks.tolist(), s.places.tolist(), s.stages.tolist(), s.costs.tolist(), strict=True
            )
        ],
    }


def _cell_array(doc: dict[str, Any], key: str, where: str) -> IntArray:
    raw = doc.get(key)
    if not isinstance(raw, list):
        raise PlanError(f"{where}: key {key!r} must be a list of [i, j, k] cells")
    try:
        a = _int_cells(raw)
    except (ValueError, TypeError) as exc:
        raise PlanError(f"{where}: key {key!r} must hold integer [i, j, k] cells ({exc})") from exc
    if len(a) != len(raw):
        raise PlanError(f"{where}: key {key!r} must hold integer [i, j, k] cells")
    return a


def _int_cells(raw: Any) -> IntArray:
    """``int64 (n, 3)`` from JSON lists of integers; a non-integer (1.5, 2.0, true) is refused,
    not truncated.  Raises ValueError."""
    a = np.asarray(raw)
    if a.size and a.dtype.kind != "i":
        flat = a.reshape(-1)
        odd = [x for x in flat.tolist() if not (isinstance(x, int) and not isinstance(x, bool))]
        raise ValueError(f"cells must be integers, got {odd[0]!r}")
    return a.astype(np.int64).reshape(-1, 3)


def plan_from_dict(doc: Any, where: str = "plan") -> Plan:
    """Parse and check a plan document.  Raises PlanError naming the key at fault.

    The moves are replayed under the physical model; a plan that does not turn
    ``source + stock_initial`` into ``destination + stock_final`` is rejected.
    """
    if not isinstance(doc, dict):
        raise PlanError(f"{where}: a plan must be a JSON object")
    if doc.get("format") != PLAN_FORMAT:
        raise PlanError(f"{where}: key 'format' must be {PLAN_FORMAT!r}, got {doc.get('format')!r}")
    try:
        strategy = str(doc["strategy"])
        pitch = float(doc["pitch_mm"])
        z_max = int(doc["z_max"])
        moves = doc["moves"]
        lb = doc["lower_bound"]
        lower = None if lb is None else int(lb)
    except KeyError as exc:
        raise PlanError(f"{where}: missing key {exc.args[0]!r}") from exc
    except (TypeError, ValueError) as exc:
        raise PlanError(f"{where}: a scalar key has the wrong type ({exc})") from exc
    if not (math.isfinite(pitch) and pitch > 0):
        raise PlanError(f"{where}: key 'pitch_mm' must be a positive number of mm, got {doc['pitch_mm']!r}")
    if not isinstance(moves, list):
        raise PlanError(f"{where}: key 'moves' must be a list")
    src = _cell_array(doc, "source", where)
    dst = _cell_array(doc, "destination", where)
    s0 = _cell_array(doc, "stock_initial", where)
    s1 = _cell_array(doc, "stock_final", where)
    try:
        picks = _int_cells([m["pick"] for m in moves])
        places = _int_cells([m["place"] for m in moves])
        stages = np.asarray([m.get("stage", n + 1) for n, m in enumerate(moves)], dtype=np.int64)
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanError(f"{where}: every move needs integer 'pick' and 'place' [i, j, k] ({exc})") from exc
    every = np.concatenate([src, dst, s0, s1, picks, places]) if len(moves) else np.concatenate([src, dst, s0, s1])
    if len(every) and every.min() < 0:
        raise PlanError(f"{where}: cells must have non-negative indices")
    shape_raw = doc.get("grid_shape")
    if isinstance(shape_raw, list) and len(shape_raw) == 3:
        shape = (int(shape_raw[0]), int(shape_raw[1]), int(shape_raw[2]))
    else:
        hi = every.max(axis=0) + 1 if len(every) else np.ones(3, dtype=np.int64)
        shape = (int(hi[0]), int(hi[1]), max(int(hi[2]), z_max))
    if len(every) and (every.max(axis=0) >= np.array(shape)).any():
        raise PlanError(f"{where}: a cell lies outside grid_shape {list(shape)}")
    seq = Sequence(picks, places, stages, pair_costs(picks, places, z_max), bool(doc.get("feasible", True)))
    p = Plan(strategy, int(doc.get("seed", 0)), pitch, z_max, src, dst, s0, s1, shape, seq, lower)
    v = p.replay_violation()
    if v is not None:
        raise PlanError(f"{where}: the moves do not replay: {v}")
    return p
