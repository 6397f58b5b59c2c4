"""The paper's worked example (Figs. 2-7), decoded in shared/reference/paper-notes.md."""

from __future__ import annotations

import numpy as np
import pytest

from pnpcam.plan.cost import cost_matrix
from pnpcam.plan.planner import columns, plan
from pnpcam.plan.strategies import accessible, gos, movers, voids


# common grid: the source's x = -1 is column 0, so paper x -> x + 1
def paper(c: tuple[int, int]) -> list[int]:
    return [c[0] + 1, 0, c[1]]


M = {1: (-1, 0), 4: (2, 0), 5: (3, 0), 8: (2, 1)}
V = {5: (0, 2), 6: (1, 2), 7: (0, 3), 8: (1, 3)}


def test_classification_and_zmax(worked_scene):
    assert (worked_scene.n_movers, worked_scene.n_voids, worked_scene.n_overlap) == (4, 4, 4)
    assert worked_scene.z_max == 4
    assert len(worked_scene.stock_initial) == len(worked_scene.stock_final) == 0


def test_full_cost_matrix(worked_scene):
    cols = columns(worked_scene)
    m, v = movers(cols), voids(cols)
    assert m.tolist() == [paper(M[k]) for k in (1, 4, 5, 8)]
    assert v.tolist() == [paper(V[k]) for k in (5, 6, 7, 8)]
    assert cost_matrix(m, v, 4).tolist() == [[7, 8, 6, 7], [8, 7, 7, 6], [9, 8, 8, 7], [7, 6, 6, 5]]


def test_gos_total_and_feasibility(worked_scene):
    g = gos(columns(worked_scene))
    assert g.lower_bound == 27
    # our column model orders any optimal assignment whose precedence graph is acyclic
    assert g.sequence.feasible
    p = plan(worked_scene, "gos")
    assert p.replay_violation() is None


def test_alternative_optimum_deadlocks():
    from pnpcam.plan.strategies import _order_levels

    picks = np.array([paper(M[5]), paper(M[1]), paper(M[8]), paper(M[4])])
    places = np.array([paper(V[5]), paper(V[7]), paper(V[8]), paper(V[6])])
    assert _order_levels(picks, places) is None  # Fig. 5: 8->8' and 4->6' deadlock


def test_los_stages(worked_scene):
    cols = columns(worked_scene)
    am, av = accessible(cols.h0, cols.hf)
    assert am.tolist() == [paper(M[k]) for k in (1, 5, 8)]
    assert av.tolist() == [paper(V[k]) for k in (5, 6)]
    assert cost_matrix(am, av, 4).tolist() == [[7, 8], [9, 8], [7, 6]]
    p = plan(worked_scene, "los")
    s = p.sequence
    assert p.cost == 27 and p.n_stages == 2
    stage1 = {(tuple(a), tuple(b)) for a, b, st in zip(s.picks.tolist(), s.places.tolist(), s.stages.tolist(), strict=False) if st == 1}
    assert stage1 == {(tuple(paper(M[1])), tuple(paper(V[5]))), (tuple(paper(M[8])), tuple(paper(V[6])))}
    assert int(s.costs[s.stages == 2].sum()) == 14
    assert p.replay_violation() is None


def test_gss_order(worked_scene):
    p = plan(worked_scene, "gss")
    order = [(8, 6), (4, 8), (1, 5), (5, 7)]
    assert p.sequence.picks.tolist() == [paper(M[a]) for a, _ in order]
    assert p.sequence.places.tolist() == [paper(V[b]) for _, b in order]
    assert p.sequence.costs.tolist() == [6, 6, 7, 8]
    assert p.cost == 27


def test_rss_is_seeded_and_valid(worked_scene):
    a, b = plan(worked_scene, "rss", seed=3), plan(worked_scene, "rss", seed=3)
    assert a.sequence.picks.tolist() == b.sequence.picks.tolist()
    assert a.replay_violation() is None and a.cost >= 27


def test_opt_reaches_the_bound(worked_scene):
    p = plan(worked_scene, "opt")
    assert p.cost == 27 and p.replay_violation() is None


def test_rss_refuses_a_negative_seed(worked_scene):
    from pnpcam.errors import PlanError

    with pytest.raises(PlanError, match="non-negative"):
        plan(worked_scene, "rss", seed=-1)
