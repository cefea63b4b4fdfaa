"""Judging plans from state labels (imported datasets without a simulated task's rules)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from enslsr.experiments.labels import LabelRules, sample_label_pairs


def _ds(directed: bool):
    # observations 0..5 with labels; action tuples 0 -> 1 (label 0 -> 1), 2 -> 3 (1 -> 2)
    obs = np.array([0, 1, 1, 2, 2, 0])
    hold = np.array([0, 1, 2, 0])
    return SimpleNamespace(
        states=lambda: (obs, hold),
        a=np.array([1, 1, 0], np.uint8),
        i=np.array([0, 2, 4]),
        j=np.array([1, 3, 3]),
        directed=directed,
    )


def _plan(*nodes):
    return SimpleNamespace(nodes=tuple(nodes))


def test_transitions_seen_in_the_data_judge_plans():
    rules = LabelRules.from_dataset(_ds(directed=True))
    node_labels = np.array([0, 1, 2, 0])  # roadmap node -> majority label
    assert rules.correct(_plan(0, 1, 2), node_labels, 0, 2)
    assert not rules.correct(_plan(0, 2), node_labels, 0, 2)  # 0 -> 2 never seen
    assert not rules.correct(_plan(2, 1, 0), node_labels, 2, 0)  # directed: no way back
    assert not rules.correct(_plan(0, 1), node_labels, 0, 2)  # ends elsewhere
    assert rules.correct(_plan(3), node_labels, 0, 0)
    assert rules.distances[0, 2] == 2 and rules.distances[2, 0] == -1


def test_undirected_data_go_both_ways():
    rules = LabelRules.from_dataset(_ds(directed=False))
    assert rules.correct(_plan(2, 1, 0), np.array([0, 1, 2]), 2, 0)
    assert rules.distances[2, 0] == 2


def test_pairs_only_where_the_goal_label_is_reachable():
    rules = LabelRules.from_dataset(_ds(directed=True))
    hold = np.array([0, 1, 2, 0])
    pairs = sample_label_pairs(rules, hold, 5, seed=0)
    assert len(pairs)
    for s, g in pairs:
        assert rules.reachability[hold[s], hold[g]]
