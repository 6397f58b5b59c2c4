"""The planner's memory guard follows the planners (issue 21 §3).

* a job the guard admits runs within its estimate: measured as the peak resident memory
  planning adds, in a forked child per strategy (tests/plan_peak.py), numba included;
* a job it refuses would exceed the limit: the estimate is checked against the sizes of the
  arrays the code allocates, computed from the same inputs (no huge job is run);
* the refusal says what would fit, and that suggestion is admitted.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pnpcam.errors import PlanError
from pnpcam.pipeline import (
    LoadOptions,
    check_plan_size,
    load_scene,
    plan_refusal,
    precheck_plan,
    read_pair,
)
from pnpcam.plan.memory import PlanSize, estimate, limit_bytes
from pnpcam.plan.planner import columns
from pnpcam.plan.registry import STRATEGIES
from pnpcam.plan.scene import SceneOptions
from pnpcam.plan.strategies import GOS_MAX_PAIRS, LOS_DENSE_MAX_CELLS
from pnpcam.plan.transport import grid_graph
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

HERE = Path(__file__).parent

#: (source, dest, --voxels, strategies): GOS at paper size (its n² matrix dominates); the
#: others at 25,000 parts, where LOS mixes dense and flow stages and GSS/OPT load numba
JOBS = [("wall", "pyramid", 2400, "gos,los,gss,rss,opt"), ("starfish", "eiger", 25000, "los,gss,rss,opt")]


@pytest.fixture(scope="module")
def peaks() -> dict[tuple[str, str], dict[str, int]]:
    if not Path("/proc/self/clear_refs").exists():
        pytest.skip("needs Linux /proc/self/clear_refs to measure a peak")
    out: dict[tuple[str, str], dict[str, int]] = {}
    for a, b, n, names in JOBS:
        r = subprocess.run([sys.executable, str(HERE / "plan_peak.py"), a, b, str(n), names],
                           capture_output=True, text=True, check=True, timeout=300)
        for line in r.stdout.splitlines():
            row = json.loads(line)
            out[(f"{a}->{b}", row["strategy"])] = row
    return out


@pytest.mark.parametrize(("pair", "name"), [(f"{a}->{b}", s) for a, b, _, names in JOBS for s in names.split(",")])
def test_an_admitted_job_runs_within_its_estimate(peaks, pair, name):
    row = peaks[(pair, name)]
    assert row["estimate"] <= limit_bytes(MAX_CELLS_DEFAULT)  # admitted by the default guard
    assert 0 < row["peak"] <= row["estimate"], row


def test_gos_estimate_is_tight_where_its_matrix_dominates(peaks):
    """GOS's n² matrix is most of its estimate: the measured peak is at least 60 % of it, so a
    job refused for exceeding the limit by that margin would exceed it when run."""
    row = peaks[("wall->pyramid", "gos")]
    assert row["peak"] >= 0.6 * row["estimate"], row


def _arcs(nx: int, ny: int) -> int:
    """Arcs of the 4-connected grid: both directions of every neighbour pair."""
    return 2 * ((nx - 1) * ny + nx * (ny - 1))


def test_arc_count_is_the_grid_graphs():
    assert len(grid_graph(7, 5).tails) == _arcs(7, 5)


def _arrays_at_once(strategy: str, size: PlanSize, nx: int, ny: int) -> int:
    """Bytes of the arrays the planner provably holds at one moment (from its code), for the
    same inputs as the estimate: the result sequence (picks, places int64 (n, 3); stages,
    costs (n,)); GOS's float64 n × n matrix; LOS's dense float64 R × C stage matrix or its
    grid flow; the grid flow's arc arrays (tails, heads, costs, capacities int64, and their
    sorted copies)."""
    n = size.moves
    seq = n * (2 * 3 * 8 + 2 * 8)
    flow = 2 * 4 * 8 * _arcs(nx, ny)
    if strategy == "gos":
        return seq + 8 * n * n
    if strategy == "los":
        return seq + max(8 * min(size.shrinking * size.growing, LOS_DENSE_MAX_CELLS), flow)
    return seq + flow  # opt: its flow; gss, rss: the lower bound's flow beside the sequence


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize(("nx", "ny", "moves"), [(40, 40, 2_000), (300, 200, 400_000), (2000, 1500, 9_000_000)])
def test_a_refused_job_would_exceed_the_limit(strategy, nx, ny, moves):
    size = PlanSize(moves, nx * ny, nx * ny // 3, nx * ny // 3)
    est = estimate(strategy, size).total
    held = _arrays_at_once(strategy, size, nx, ny)
    assert est >= held
    gos_cap = strategy == "gos" and moves > GOS_MAX_PAIRS
    # refused just below the estimate (so the job's arrays alone exceed any limit under `held`)
    err = plan_refusal("a -> b", strategy, size, est - 1, "")
    assert err is not None and ("memory limit" in str(err) or gos_cap)
    assert (plan_refusal("a -> b", strategy, size, est, "") is None) != gos_cap


def test_gos_keeps_its_own_pair_limit():
    size = PlanSize(GOS_MAX_PAIRS + 1, 10_000, 100, 100)
    err = plan_refusal("a -> b", "gos", size, 10**15, "")
    assert err is not None and f"refuses more than {GOS_MAX_PAIRS:,}" in str(err) and "use opt" in str(err)
    assert plan_refusal("a -> b", "gos", PlanSize(GOS_MAX_PAIRS, 10_000, 100, 100), 10**15, "") is None


def test_the_guard_refuses_above_the_estimate_and_says_what_fits():
    _, scene = load_scene("wall", "pyramid", LoadOptions(), SceneOptions())
    size = PlanSize.of(columns(scene))
    est = {s: estimate(s, size).total for s in STRATEGIES}
    assert est["gos"] > max(v for k, v in est.items() if k != "gos")  # its n² matrix
    limit = est["gos"] - 1
    with pytest.raises(PlanError, match="over the planner's memory limit") as exc:
        check_plan_size(scene, "gos", limit)
    msg = str(exc.value)
    assert "--strategy los or gss or rss or opt" in msg and "--max-cells" in msg
    need = int(msg.split("--max-cells ")[-1].split()[0].replace(",", ""))
    check_plan_size(scene, "gos", limit_bytes(need))  # the --max-cells it suggests is admitted
    for s in STRATEGIES:
        if s != "gos":
            check_plan_size(scene, s, limit)  # the ones it names fit
    check_plan_size(scene, "gos", est["gos"])


@pytest.mark.parametrize("strategy", ["los", "gss"])
def test_issue_21_jobs_are_admitted(strategy):
    """castle -> igloo at 250,000 parts: refused before (70,537,544 "matrix entries"), within
    the limit now: the estimate from the meshes needs no trial scene."""
    opts = LoadOptions(voxels=250_000)
    rp = read_pair("castle", "igloo", opts)
    precheck_plan(rp, opts, SceneOptions(), strategy, limit_bytes(MAX_CELLS_DEFAULT))


def test_the_precheck_refuses_far_over_the_limit_from_a_coarse_trial():
    opts = LoadOptions(voxels=300_000)
    rp = read_pair("wall", "pyramid", opts)
    with pytest.raises(PlanError, match="from a trial"):
        precheck_plan(rp, opts, SceneOptions(), "los", 10_000_000)
    precheck_plan(rp, opts, SceneOptions(), "los", limit_bytes(MAX_CELLS_DEFAULT))
    with pytest.raises(PlanError, match="GOS would assign about"):
        precheck_plan(rp, opts, SceneOptions(), "gos", 1)
