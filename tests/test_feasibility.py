from __future__ import annotations

import numpy as np
import pytest

from pnpcam.errors import FeasibilityError, PlanError
from pnpcam.plan.physics import validate
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.grid import VoxelGrid


def table() -> VoxelGrid:
    occ = np.zeros((3, 1, 3), bool)
    occ[0, 0, :2] = occ[2, 0, :2] = True
    occ[:, 0, 2] = True  # the table top overhangs the middle column
    return VoxelGrid(occ, 10.0, "table.npy")


def block() -> VoxelGrid:
    return VoxelGrid(np.ones((3, 1, 3), bool), 10.0, "block.npy")


def test_overhanging_destination_rejected_with_cells():
    with pytest.raises(FeasibilityError, match=r"destination table.npy: 1 cells overhang.*\[1,0,2\].*--fill-overhangs"):
        make_scene(block(), table(), SceneOptions())


def test_fill_overhangs_adds_parts():
    g, added = table().with_overhangs_filled()
    assert added == 2 and len(g.floating_cells()) == 0
    scene = make_scene(block(), g, SceneOptions())
    assert scene.n_movers == scene.n_voids == 0


def test_stock_balances_counts():
    small = VoxelGrid(np.ones((2, 1, 1), bool), 10.0, "small")
    scene = make_scene(block(), small, SceneOptions(stock=StockSpec(side="+x", gap_cells=2)))
    assert len(scene.stock_final) == 7 and len(scene.stock_initial) == 0
    assert (scene.stock_final[:, 0] >= 5).all()  # beyond the footprint and the gap


def test_zmax_below_structures_rejected():
    with pytest.raises(FeasibilityError, match="z_max"):
        make_scene(block(), block(), SceneOptions(z_max=1))


def test_bad_stock_spec():
    with pytest.raises(PlanError, match="side"):
        StockSpec(side="up")


def test_validate_reports_first_violation():
    w = np.zeros((2, 1, 3), bool)
    w[0, 0, :2] = True
    v = validate(w, np.array([[0, 0, 0]]), np.array([[1, 0, 0]]))
    assert v is not None and v.move == 0 and "under a part" in v.reason
    v = validate(w, np.array([[0, 0, 1]]), np.array([[1, 0, 1]]))
    assert v is not None and "onto air" in v.reason
    v = validate(w, np.array([[1, 0, 0]]), np.array([[1, 0, 1]]))
    assert v is not None and "empty" in v.reason
    assert validate(w, np.array([[0, 0, 1]]), np.array([[1, 0, 0]])) is None


def test_grid_helpers():
    g = table()
    assert g.heights().tolist() == [[3], [3], [3]]
    assert sorted(map(tuple, g.top_accessible().tolist())) == [(0, 0, 2), (1, 0, 2), (2, 0, 2)]
    assert g.floating_cells().tolist() == [[1, 0, 2]]
    assert block().floating_cells().shape == (0, 3)


def test_place_faults_carry_whether_the_part_lands():
    """Each way a place can be wrong, as data: only a part released onto air still lands in its cell."""
    import numpy as np

    from pnpcam.plan.physics import place_fault, place_problem

    w = np.zeros((2, 1, 3), dtype=bool)
    w[0, 0, 0] = w[0, 0, 2] = True
    cases = {(0, 0, 1): ("place under a part (no top access)", False), (0, 0, 0): ("place into an occupied cell", False),
             (1, 0, 1): ("place onto air (nothing below)", True), (2, 0, 0): ("place outside the grid", False)}
    for c, (why, lands) in cases.items():
        f = place_fault(w, c)
        assert f is not None and (f.why, f.lands) == (why, lands) and place_problem(w, c) == why
    assert place_fault(w, (1, 0, 0)) is None and place_problem(w, (1, 0, 0)) is None
