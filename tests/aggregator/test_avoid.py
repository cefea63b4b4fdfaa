"""Selection that avoids a first action (what a closed loop asks after executing it)."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.aggregator.ensemble import choose, starts_with
from enslsr.errors import ConfigError
from tests.runtime.test_wire import plan as wire_plan


def plan(actions, nodes):
    """A plan whose node i holds the one observation ``nodes[i]``."""
    return wire_plan(actions, [[n] for n in nodes])


A, B = [0, 0, 1, 1], [2, 0, 1, 1]
AGREED = plan([A, B], [1, 2, 3])  # what every member proposes
OTHER = plan([B, A], [1, 4, 3])  # member a's second plan, and member c's


def sets():
    return [[AGREED, OTHER], [AGREED], [AGREED, OTHER]]


def test_without_avoid_the_agreed_plan_is_selected():
    c = choose(["a", "b", "c"], sets())
    assert [(p.member, p.index) for p in c.plans] == [("a", 0), ("b", 0), ("c", 0)]


@pytest.mark.parametrize("method", ["ensemble", "naive"])
def test_avoided_first_actions_are_never_selected_and_indices_stay_the_members(method):
    near = [x + 0.3 for x in A]  # within the tolerance: the same cells
    c = choose(["a", "b", "c"], sets(), method=method, avoid_first=[near])
    assert c.plans and all(not np.allclose(p.plan.actions[0], A) for p in c.plans)
    # the member's own index: member a's OTHER is its plan 1 in what it proposed
    assert ("a", 1) in [(p.member, p.index) for p in c.plans]
    assert all(p.plan is sets()[["a", "b", "c"].index(p.member)][p.index] for p in c.plans)
    # avoiding every first action leaves nothing to select, as if no member had a plan
    assert choose(["a", "b", "c"], sets(), method=method, avoid_first=[A, B]).plans == []


def test_starts_with_uses_the_tolerance_and_refuses_another_width():
    assert starts_with(AGREED, np.array([A], float))
    assert not starts_with(AGREED, np.array([[0, 0, 1, 1.6]]))
    assert not starts_with(plan([], [1]), np.array([A], float))  # no action: nothing to avoid
    with pytest.raises(ConfigError, match="3 values"):
        choose(["a"], [[AGREED]], avoid_first=[[0, 0, 1]])
    with pytest.raises(ConfigError, match="finite"):
        choose(["a"], [[AGREED]], avoid_first=[[0, 0, 1, float("nan")]])


@pytest.mark.parametrize("tolerance", [-1.0, float("nan"), float("inf"), "0.5"])
def test_a_tolerance_that_avoids_nothing_is_refused(tolerance):
    with pytest.raises(ConfigError, match="tolerance must be a finite number >= 0"):
        choose(["a", "b", "c"], sets(), avoid_first=[A], tolerance=tolerance)
