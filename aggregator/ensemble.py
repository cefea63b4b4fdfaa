"""The in-process ensemble: every member plans, Algorithm 1 selects (or the naive union).

The Zenoh aggregator and the experiments both end in :func:`select_plans`, so the
distributed system selects exactly what the experiments measure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from enslsr.aggregator.selection import naive, select
from enslsr.defaults import DEFAULT_METHOD, METHODS
from enslsr.errors import ConfigError
from enslsr.plan import Plan, SelectedPlan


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


def plan_ensemble(
    slsrs: Sequence,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    method: str = DEFAULT_METHOD,
    measure: str = "s",
    max_plans: int = 100,
    images: bool | str = False,
) -> list[SelectedPlan]:
    """Plan with every S-LSR in turn (sequentially, in this process) and select; only the
    selected plans get their images (``images``: see :meth:`SLSR.render`)."""
    from enslsr.worker.workspace import name_of

    by_name = {name_of(s): s for s in slsrs}
    if len(by_name) != len(slsrs):
        raise ConfigError(f"two S-LSRs share a name: {[name_of(s) for s in slsrs]}")
    sets = [s.plan(start, goal, images=False, max_plans=max_plans) for s in slsrs]
    chosen = select_plans(list(by_name), sets, method=method, measure=measure)
    return [
        SelectedPlan(c.member, c.index, c.score, by_name[c.member].render([c.plan], images)[0])
        for c in chosen
    ]
