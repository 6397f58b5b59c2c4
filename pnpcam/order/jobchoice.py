"""Choosing the job by machine time (pure): where the destination sits (alignment), which way it
faces (quarter turns, opt-in) and which strategy's plan is built.

The paper aligns by maximum overlap (ties broken by centring, :func:`pnpcam.plan.align.align`)
and builds one strategy.  Here the candidates are

* *placements*: the :data:`N_SHIFTS` shifts of largest overlap (fewer on scenes of more than
  :data:`SCORE_COLUMNS` columns, :func:`shifts_to_score`) and every shift tied with them
  (:func:`~pnpcam.plan.align.best_shifts`), for the file's orientation and, with ``rotate``, the
  destination turned by 90°, 180° and 270° about Z; each scored by its Eq. 1 transport bound
  (the GOS cost, one column flow: a few ms).  Only the paper's alignment and the
  :data:`FEW` − 1 best others whose bound is below the paper's by more than :data:`MIN_GAIN` go
  on (with ``rotate``: that many in the file's orientation and that many turned, so the set
  holds the one without ``rotate``; beyond :data:`LARGE_MOVES` moves only the least bound):
  all others are pruned by their bound before any toolpath is built;
* *strategies*: each placement left is planned with every strategy asked for (``build``
  without ``-s``: LOS and OPT), and each plan's candidate sequences (its order, the time
  pairing, LOS's stages by time: :mod:`pnpcam.order.objective`) are timed with straight travels;
  the fastest is built in full (:func:`~pnpcam.order.objective.fastest_of`).

So the estimate the candidates are compared by (straight travels) is never above that of the
paper's alignment with the same strategies, nor with ``rotate`` above that without, and the
kept placement's Eq. 1 bound is never above the paper's.  With ``by_time``
off (``--objective cost``) the placement of least Eq. 1 bound is kept and one strategy is
planned, with no toolpath.

Without ``rotate`` the turned placements are still scored (their :data:`HINT_SHIFTS` best
shifts) so the command can say how much a turn would save (:attr:`JobChoice.turn_hint`): when
one's bound is below the kept one's by more than :data:`MIN_GAIN`, its straight-travel estimate
with the kept strategy is compared with the kept candidate's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from pnpcam.machine.profile import MachineProfile
from pnpcam.order.objective import Choice, fastest_of, quick_best_s
from pnpcam.plan.align import Alignment, best_shifts
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan, lower_bound, plan
from pnpcam.plan.scene import Scene, SceneOptions, make_scene, turned
from pnpcam.voxel.grid import VoxelGrid

#: shifts of largest overlap scored per orientation (and every tie)
N_SHIFTS = 60
#: shifts scored per turned orientation when the turns only give a hint (no ``rotate``)
HINT_SHIFTS = 12
#: placements planned and timed: the paper's and the best ``FEW - 1`` others
FEW = 3
#: a placement goes on only if its Eq. 1 bound is below the paper's by more than this fraction
MIN_GAIN = 0.005
#: columns of a scene up to which :data:`N_SHIFTS` shifts are scored; larger scenes score
#: proportionally fewer (not below :data:`MIN_SHIFTS`): one column flow takes ~5 ms at 2,500
#: columns, ~50 ms at 11,000, ~0.4 s at 25,000
SCORE_COLUMNS = 5_000
MIN_SHIFTS = 4
#: beyond this many moves only one placement is timed (the least Eq. 1 bound, the paper's on ties)
LARGE_MOVES = 25_000


def shifts_to_score(columns: int, n: int = N_SHIFTS) -> int:
    """How many best-overlap shifts to score on a scene of ``columns`` columns (module constants)."""
    return max(MIN_SHIFTS, min(n, n * SCORE_COLUMNS // max(columns, 1)))


@dataclass(frozen=True)
class Placement:
    """One candidate placement of the destination.

    Attributes:
        turn: quarter turns of the destination, counter-clockwise about Z (0-3).
        alignment: the source's shift onto the (turned) destination and its overlap.
        bound: the Eq. 1 transport bound of the scene (GOS cost), cost units.
        paper: the paper's choice (file orientation, maximum overlap, ties by centring).
    """

    turn: int
    alignment: Alignment
    bound: int
    paper: bool

    def to_dict(self) -> dict[str, Any]:
        return {"turn_deg": 90 * self.turn, "shift": list(self.alignment.shift), "overlap": self.alignment.overlap,
                "eq1_bound": self.bound, "paper": self.paper}


@dataclass(frozen=True)
class TurnHint:
    """What a quarter turn would save: ``turn`` (quarter turns), ``saving_s`` on the
    straight-travel estimate of the kept strategy (s), ``bound`` its Eq. 1 bound."""

    turn: int
    saving_s: float
    bound: int


@dataclass(frozen=True)
class JobChoice:
    """The chosen job: its scene and placement, the kept plan (with its :class:`Choice` when
    chosen by time), and what was weighed.

    Attributes:
        scene: the kept placement's scene.
        placement: the kept placement.
        paper: the paper's placement (the same object when it was kept).
        plan: the kept plan.
        choice: the objective-time choice (toolpath, timing, times), None with ``by_time`` off.
        scored: how many placements were scored by their bound.
        timed: the placements planned and timed, in order.
        strategies: the strategies planned.
        times_s: per (placement index into ``timed``, strategy) the best straight-travel (or
            full, without overlapped motion) estimate of its candidates, s.
        turn_hint: what a turn would save when ``rotate`` is off and one would, else None.
        rotate: quarter turns were allowed.
        by_time: chosen by machine time (else by the Eq. 1 bound alone).
        searched: placements were searched (False: ``--align overlap`` or ``--no-align``).
        given_positions: ``--no-align``: the files' own positions.
    """

    scene: Scene
    placement: Placement
    paper: Placement
    plan: Plan
    choice: Choice | None
    scored: int
    timed: tuple[Placement, ...]
    strategies: tuple[str, ...]
    times_s: tuple[tuple[int, str, float], ...]
    turn_hint: TurnHint | None
    rotate: bool
    by_time: bool
    searched: bool = True
    given_positions: bool = False

    @property
    def why(self) -> str:
        """One line saying which placement and strategy were kept and why."""
        pl = self.placement
        if self.given_positions:
            return f"shift {list(pl.alignment.shift)}: kept given positions (--no-align)"
        if not self.searched:
            return (f"shift {list(pl.alignment.shift)}: the paper's alignment (--align overlap: maximum overlap "
                    f"{pl.alignment.overlap}" + (f", {pl.alignment.ties} equally good shifts, tie broken by centring"
                                                 if pl.alignment.ties > 1 else "") + f"), Eq. 1 bound {pl.bound}")
        where = f"shift {list(pl.alignment.shift)}" + (f", destination turned {90 * pl.turn}°" if pl.turn else "")
        if pl.paper and len(self.timed) == 1:
            reason = (f"the paper's alignment (maximum overlap {pl.alignment.overlap}"
                      + (f", {pl.alignment.ties} equally good shifts, tie broken by centring" if pl.alignment.ties > 1
                         else "") + f"); no other of the {self.scored} placements scored has an Eq. 1 bound "
                      f"more than {100 * MIN_GAIN:g} % below its {pl.bound}")
        elif pl.paper:
            reason = (f"the paper's alignment (maximum overlap {pl.alignment.overlap}), the fastest of "
                      f"{len(self.timed)} placements timed (of {self.scored} scored by their Eq. 1 bound)")
        elif not self.by_time:
            reason = (f"the least Eq. 1 bound ({pl.bound}, the paper's alignment {self.paper.bound}) of "
                      f"{self.scored} placements, overlap {pl.alignment.overlap}")
        else:
            t_paper = min(t for i, _, t in self.times_s if self.timed[i].paper)
            t_kept = min(t for i, _, t in self.times_s if self.timed[i] == pl)
            reason = (f"the fastest of {len(self.timed)} placements timed (of {self.scored} scored by their Eq. 1 "
                      f"bound): Eq. 1 bound {pl.bound} against the paper's alignment's {self.paper.bound} "
                      f"(shift {list(self.paper.alignment.shift)}, overlap {self.paper.alignment.overlap}), "
                      f"{_hms(t_paper - t_kept)} faster with straight travels; overlap {pl.alignment.overlap}")
        return f"{where}: {reason}"

    def strategy_line(self) -> str | None:
        """Which strategy won and by how much (None when only one was planned)."""
        if len(self.strategies) < 2:
            return None
        k = self.timed.index(self.placement)
        mine = {s: t for i, s, t in self.times_s if i == k}
        won = self.plan.strategy
        others = ", ".join(f"{s.upper()} {_hms(t)}" for s, t in mine.items() if s != won)
        second = min((t for s, t in mine.items() if s != won), default=mine[won])
        return (f"strategy by time: {won.upper()} kept, {_hms(mine[won])} against {others} "
                f"(straight-travel estimates; {_hms(second - mine[won])} faster, "
                f"{100 * (1 - mine[won] / max(second, 1e-9)):.1f} %)")

    def turn_line(self) -> str | None:
        """``--rotate: 180° saves …`` when a turn would save time and ``rotate`` was off."""
        h = self.turn_hint
        if h is None:
            return None
        return (f"--rotate: {90 * h.turn}° saves about {_hms(h.saving_s)} (straight-travel estimate with "
                f"{self.plan.strategy.upper()}; Eq. 1 bound {h.bound} against {self.placement.bound}); "
                "this build keeps the file's orientation")

    def to_dict(self) -> dict[str, Any]:
        """The plan JSON's ``job_choice`` record."""
        return {"placement": self.placement.to_dict(), "paper_placement": self.paper.to_dict(),
                "why": self.why, "placements_scored": self.scored,
                "placements_timed": [p.to_dict() for p in self.timed],
                "strategies": list(self.strategies), "strategy": self.plan.strategy,
                "sequence": None if self.choice is None else self.choice.kept.split(": ")[-1],
                "estimates_s": [{"placement": i, "strategy": s, "s": round(t, 1)} for i, s, t in self.times_s],
                "rotate": self.rotate, "by_time": self.by_time,
                "turn_hint": None if self.turn_hint is None else
                {"turn_deg": 90 * self.turn_hint.turn, "saving_s": round(self.turn_hint.saving_s, 1),
                 "eq1_bound": self.turn_hint.bound}}


def _hms(s: float) -> str:
    h, r = divmod(round(abs(s)), 3600)
    m, sec = divmod(r, 60)
    return f"{'-' if s < 0 else ''}{h}:{m:02d}:{sec:02d}"


def _scene(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, turn: int, al: Alignment) -> Scene:
    return make_scene(source, turned(dest, turn), replace(sopts, given=al))


def placements(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, turns: tuple[int, ...],
               n_shifts: int = N_SHIFTS, budget: Budget = NO_BUDGET) -> list[tuple[Placement, Scene]]:
    """Every candidate placement for ``turns`` (quarter turns), scored by its Eq. 1 bound, least
    first (ties: turn, then the overlap ranking); the paper's among them when 0 is in ``turns``.
    ``budget`` hears how many are scored."""
    out: list[tuple[Placement, Scene]] = []
    for t, turn in enumerate(turns):
        shifts = best_shifts(source.occ, turned(dest, turn).occ, n_shifts)
        for k, al in enumerate(shifts):
            budget.tick("choosing the job: placements scored", t * len(shifts) + k, len(turns) * len(shifts))
            sc = _scene(source, dest, sopts, turn, al)
            out.append((Placement(turn, al, lower_bound(sc), turn == 0 and k == 0), sc))
    out.sort(key=lambda ps: (ps[0].bound, ps[0].turn))  # stable: the overlap ranking on ties
    return out


def choose_job(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, prof: MachineProfile,
               strategies: tuple[str, ...], by_time: bool = True, rotate: bool = False, seed: int = 0,
               budget: Budget = NO_BUDGET, search: bool = True,
               fits: Callable[[Scene], bool] = lambda _: True) -> JobChoice:
    """The job of least estimated machine time (module docstring).  ``search`` off (``--align
    overlap``, or ``sopts.align`` off: ``--no-align`` keeps given positions) plans only the
    paper's scene; ``fits``: whether a placement's scene fits the machine (others are dropped)."""
    search = search and sopts.align
    turns = (0, 1, 2, 3) if rotate and search else (0,)
    if search:
        sc0 = make_scene(source, dest, sopts)
        n = shifts_to_score(sc0.shape[0] * sc0.shape[1])
        scored = [ps for ps in placements(source, dest, sopts, turns, n, budget) if ps[0].paper or fits(ps[1])]
        paper = next(ps for ps in scored if ps[0].paper)
    else:
        sc0 = make_scene(source, dest, sopts)
        al0 = sc0.alignment or Alignment((sc0.source_offset[0] - sc0.dest_offset[0],
                                          sc0.source_offset[1] - sc0.dest_offset[1]), sc0.n_overlap, 1)
        paper = (Placement(0, al0, lower_bound(sc0), True), sc0)
        scored = [paper]
    better = [ps for ps in scored if not ps[0].paper and ps[0].bound < paper[0].bound * (1 - MIN_GAIN)]
    if not by_time:
        pl, sc = min([paper, *better[:1]], key=lambda ps: ps[0].bound)
        p = plan(sc, strategies[0], seed, budget)
        return JobChoice(sc, pl, paper[0], p, None, len(scored), (pl,), strategies[:1], (), None, rotate, False,
                         search, not sopts.align)
    # the best of the file's orientation and the best turned ones: with rotate the set timed
    # holds the one timed without it, so a turn is never slower on the estimate compared
    chosen = [paper, *[ps for ps in better if ps[0].turn == 0][: FEW - 1],
              *[ps for ps in better if ps[0].turn != 0][: FEW - 1]]
    chosen.sort(key=lambda ps: scored.index(ps))
    if paper[1].n_movers + len(paper[1].stock_initial) > LARGE_MOVES:  # a large job: the least bound only
        chosen = chosen[:1]
    plans: list[tuple[str, Plan]] = []
    index: list[tuple[int, str]] = []
    for k, (pl, sc) in enumerate(chosen):
        for st in strategies:
            plans.append((_label(pl, st, len(chosen) > 1, len(strategies) > 1), plan(sc, st, seed, budget)))
            index.append((k, st))
    won, choice, per_plan = fastest_of(plans, prof, budget)
    times = tuple((k, st, t) for (k, st), t in zip(index, per_plan, strict=True))
    k_won, _ = index[won]
    pl, sc = chosen[k_won]
    hint = None
    if search and not rotate:
        hint = turn_hint(source, dest, sopts, prof, pl.bound, per_plan[won], plans[won][1].strategy, seed, fits)
    return JobChoice(sc, pl, paper[0], choice.plan, choice, len(scored), tuple(p for p, _ in chosen), strategies,
                     times, hint, rotate, True, search, not sopts.align)


def _label(pl: Placement, strategy: str, several: bool, strategies: bool) -> str:
    where = ("paper's alignment" if pl.paper else f"shift {list(pl.alignment.shift)}"
             + (f" turned {90 * pl.turn}°" if pl.turn else "")) if several else ""
    if not where:
        return strategy.upper() if strategies else ""
    return f"{strategy.upper()} at {where}"


def turn_hint(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, prof: MachineProfile, kept_bound: int,
              kept_s: float, strategy: str, seed: int = 0, fits: Callable[[Scene], bool] = lambda _: True
              ) -> TurnHint | None:
    """What the best-scored turned placement would save with ``strategy``, on the estimate the
    kept plan won by (``kept_s``, s; :func:`~pnpcam.order.objective.quick_best_s`); None if no
    turned placement's Eq. 1 bound is below ``kept_bound`` by more than :data:`MIN_GAIN`, or it
    is not faster."""
    cols = max(source.shape[0] * source.shape[1], dest.shape[0] * dest.shape[1])
    turned_ = [ps for ps in placements(source, dest, sopts, (1, 2, 3), min(HINT_SHIFTS, shifts_to_score(4 * cols)))
               if fits(ps[1])]
    if not turned_ or turned_[0][0].bound >= kept_bound * (1 - MIN_GAIN):
        return None
    pl, sc = turned_[0]
    saving = kept_s - quick_best_s(plan(sc, strategy, seed), prof)
    return TurnHint(pl.turn, saving, pl.bound) if saving > 0 else None
