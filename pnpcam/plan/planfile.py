"""The plan file format ``pnpcam.plan/1`` (JSON; see ``docs/plan-format.md``): a
:class:`~pnpcam.plan.planner.Plan` to and from its document."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pnpcam.errors import PlanError
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.model import Plan, Sequence
from pnpcam.voxel.grid import IntArray

PLAN_FORMAT = "pnpcam.plan/1"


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
