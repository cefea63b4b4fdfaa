"""The in-process ensemble: every member plans, Algorithm 1 selects (or the naive union).

The Zenoh aggregator and the experiments both end in :func:`choose` (or
:func:`select_plans`, its plans alone), so the distributed system selects exactly what the
experiments measure and reports the same agreement.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from enslsr.aggregator.selection import agreement, naive, select
from enslsr.defaults import DEFAULT_METHOD, METHODS
from enslsr.errors import ConfigError
from enslsr.plan import Plan, SelectedPlan, avoided_actions


def select_plans(
    members: Sequence[str],
    plan_sets: Sequence[Sequence[Plan]],
    *,
    method: str = DEFAULT_METHOD,
    measure: str = "s",
) -> list[SelectedPlan]:
    """The output set P* for one query from each member's candidate plans, in member
    order, then plan order (``members[i]`` proposed ``plan_sets[i]``)."""
    if len(members) != len(plan_sets):
        raise ConfigError(f"{len(members)} member names for {len(plan_sets)} plan lists")
    if method == "naive":
        return [SelectedPlan(members[i], j, None, plan_sets[i][j]) for i, j in naive(plan_sets)]
    if method != "ensemble":
        raise ConfigError(f"unknown method {method!r}; choose one of {METHODS}", "method")
    sel = select(plan_sets, measure)
    return [
        SelectedPlan(members[i], j, float(sel.scores[i][j]), plan_sets[i][j])
        for i, j in sorted(sel.selected)
    ]


@dataclass(frozen=True)
class Choice:
    """An ensemble's answer to one query: the output set P* and how far the members that
    answered agree on it (:func:`aggregator.selection.agreement`, None for unbounded
    measures)."""

    plans: list[SelectedPlan]
    agreement: float | None


# A first action within this of an avoided one in every value (max norm) is that action:
# the loop rounds each value to a cell, so this is "rounds to the same cells". Not the
# Euclidean SAME_ACTION_TOL of same_actions (plan equality), which would let a fractional
# mean action through that the loop executes as the avoided one.
AVOID_TOLERANCE = 0.5


def starts_with(plan: Plan, avoid: np.ndarray, tolerance: float = AVOID_TOLERANCE) -> bool:
    """Whether ``plan``'s first action is one of ``avoid`` (K, A): every value within
    ``tolerance`` (:data:`AVOID_TOLERANCE`)."""
    a = np.asarray(plan.actions, dtype=np.float64)
    if a.ndim != 2 or not len(a) or not len(avoid):
        return False
    if a.shape[1] != avoid.shape[1]:
        raise ConfigError(
            f"avoided actions have {avoid.shape[1]} values, the plans' actions {a.shape[1]}",
            "avoid_first",
        )
    return bool((np.abs(avoid - a[0]).max(axis=1) <= tolerance).any())


def choose(
    members: Sequence[str],
    plan_sets: Sequence[Sequence[Plan]],
    *,
    method: str = DEFAULT_METHOD,
    measure: str = "s",
    avoid_first: Sequence[Sequence[float]] = (),
    tolerance: float = AVOID_TOLERANCE,
) -> Choice:
    """:func:`select_plans` with the agreement of the selected set; every member listed
    answered (an empty plan list is an answer: no path).

    ``avoid_first``: actions no plan may begin with (:func:`starts_with`); the candidates
    that do are dropped before Algorithm 1 (or the union) runs over the rest, as if their
    members had not proposed them. A closed loop passes the pick-and-place it has just
    executed: done again at once it can do nothing (its pick cell is empty now, or the
    scene did not change because it was illegal). Selected plans keep their index in
    their member's own list."""
    if len(members) != len(plan_sets):
        raise ConfigError(f"{len(members)} member names for {len(plan_sets)} plan lists")
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; choose one of {METHODS}", "method")
    kept = [list(range(len(s))) for s in plan_sets]
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, (int, float))
        or not (0 <= tolerance < float("inf"))
    ):
        raise ConfigError(f"tolerance must be a finite number >= 0, got {tolerance!r}", "tolerance")
    if len(avoid_first):
        avoid = avoided_actions(avoid_first)
        kept = [
            [j for j, p in enumerate(s) if not starts_with(p, avoid, tolerance)] for s in plan_sets
        ]
        plan_sets = [[s[j] for j in k] for s, k in zip(plan_sets, kept, strict=True)]
    sel = select(plan_sets, measure)
    pairs = naive(plan_sets) if method == "naive" else sorted(sel.selected)
    scores = [float(sel.scores[i][j]) for i, j in pairs]
    plans = [
        SelectedPlan(members[i], kept[i][j], None if method == "naive" else c, plan_sets[i][j])
        for (i, j), c in zip(pairs, scores, strict=True)
    ]
    return Choice(plans, agreement(scores, len(members), measure))


def plan_ensemble(
    slsrs: Sequence,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    method: str = DEFAULT_METHOD,
    measure: str = "s",
    max_plans: int = 100,
    images: bool | str = "both",
) -> list[SelectedPlan]:
    """Plan with every S-LSR in turn (sequentially, in this process) and select, members
    ordered by id as the aggregator orders them; only the selected plans get their images
    (``images``: see :meth:`SLSR.render`; "both" by default, as :meth:`SLSR.plan` and
    ``Client.plan``; False for none)."""
    return plan_choice(
        slsrs, start, goal, method=method, measure=measure, max_plans=max_plans, images=images
    ).plans


def plan_choice(
    slsrs: Sequence,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    method: str = DEFAULT_METHOD,
    measure: str = "s",
    max_plans: int = 100,
    images: bool | str = "both",
) -> Choice:
    """:func:`plan_ensemble` with the agreement of the selected set (:func:`choose`). S-LSRs
    that share a mapping module encode the two images once (a worker hosting several does
    the same, :class:`~enslsr.worker.slsr.LatentCodes`)."""
    from enslsr.worker.slsr import LatentCodes
    from enslsr.worker.workspace import member_names

    if not slsrs:
        raise ConfigError("no S-LSRs to plan with", "slsrs")
    # members sorted by id, as the aggregator sorts them, so the selected set comes in the
    # same order in this process and over Zenoh (a seeded draw from it picks the same plan)
    by_name = dict(sorted(zip(member_names(slsrs), slsrs, strict=True), key=lambda t: t[0]))
    codes = LatentCodes(size=1)
    sets = [
        s.plan(start, goal, images=False, max_plans=max_plans, codes=codes)
        for s in by_name.values()
    ]
    choice = choose(list(by_name), sets, method=method, measure=measure)
    if not images:
        return choice
    chosen = [
        SelectedPlan(c.member, c.index, c.score, by_name[c.member].render([c.plan], images)[0])
        for c in choice.plans
    ]
    return Choice(chosen, choice.agreement)
