"""The in-process ensemble: every member plans, Algorithm 1 selects (or the naive union).

The Zenoh aggregator and the experiments both end in :func:`select_plans`, so the
distributed system selects exactly what the experiments measure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aggregator.selection import naive, select

METHODS = ("ensemble", "naive")


@dataclass(frozen=True)
class Chosen:
    """One selected plan: its member's position in the input, the plan, and its score."""

    member: int
    index: int
    plan: object
    score: float | None  # None for the naive ensemble (no scores)


def select_plans(
    plan_sets: Sequence[Sequence], *, method: str = "ensemble", measure: str = "s"
) -> list[Chosen]:
    """The output set P* for one query from the members' candidate plans (in member order,
    then plan order)."""
    if method == "naive":
        return [Chosen(i, j, plan_sets[i][j], None) for i, j in naive(plan_sets)]
    if method != "ensemble":
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    sel = select(plan_sets, measure)
    return [Chosen(i, j, plan_sets[i][j], float(sel.scores[i][j])) for i, j in sorted(sel.selected)]


def plan_ensemble(
    slsrs: Sequence,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    method: str = "ensemble",
    measure: str = "s",
    max_plans: int = 100,
    decode: bool = False,
) -> list[Chosen]:
    """Plan with every S-LSR in turn (sequentially, in this process) and select."""
    sets = [
        [vp.plan for vp in s.plan(start, goal, decode=False, max_plans=max_plans)] for s in slsrs
    ]
    chosen = select_plans(sets, method=method, measure=measure)
    if decode:
        from worker.slsr import VisualPlan

        chosen = [
            Chosen(
                c.member,
                c.index,
                VisualPlan(c.plan, slsrs[c.member].decode(c.plan.latents)),
                c.score,
            )
            for c in chosen
        ]
    return chosen
