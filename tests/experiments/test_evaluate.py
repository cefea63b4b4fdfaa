"""The evaluation protocol: query pairs, node states, plan judging, and an oracle check."""

from __future__ import annotations

import re

import networkx as nx
import numpy as np
import pytest

from enslsr.errors import ConfigError
from enslsr.experiments.evaluate import (
    Verdicts,
    judge_plan_sets,
    node_states,
    plan_correct,
    sample_pairs,
)
from enslsr.tasks import dataset as D
from enslsr.tasks import get_task
from enslsr.worker.planner import Plan, plan_paths
from enslsr.worker.roadmap import COMPOSE_ROUNDS, RoadmapConfig, build_roadmap

STACKING = get_task("stacking")
HARVESTING = get_task("harvesting")


def random_holdout(task, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(task.n_states, size=n).astype(np.int64)


@pytest.mark.parametrize("task", [STACKING, HARVESTING], ids=lambda t: t.name)
def test_sample_pairs_are_distinct_proper_and_reachable(task):
    hold = random_holdout(task, 40, seed=1)
    pairs = sample_pairs(task, hold, 100, seed=0)
    assert pairs.shape == (100, 2) and pairs.dtype == np.int64
    assert len({tuple(p) for p in pairs.tolist()}) == 100
    assert (pairs[:, 0] != pairs[:, 1]).all()
    assert pairs.min() >= 0 and pairs.max() < len(hold)
    assert task.reachability[hold[pairs[:, 0]], hold[pairs[:, 1]]].all()


def test_harvesting_pairs_skip_unreachable_goals():
    hold = random_holdout(HARVESTING, 40, seed=1)
    reach = HARVESTING.reachability[hold[:, None], hold[None, :]]
    assert not reach[~np.eye(40, dtype=bool)].all()  # some goals cannot be reached
    pairs = sample_pairs(HARVESTING, hold, int(reach.sum() - 40), seed=0)  # every usable one
    assert reach[pairs[:, 0], pairs[:, 1]].all()


@pytest.mark.parametrize("task", [STACKING, HARVESTING], ids=lambda t: t.name)
def test_sample_pairs_deterministic_per_seed(task):
    hold = random_holdout(task, 30, seed=2)
    a, b = sample_pairs(task, hold, 25, seed=4), sample_pairs(task, hold, 25, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, sample_pairs(task, hold, 25, seed=5))


def test_sample_pairs_can_use_every_ordered_pair():
    pairs = sample_pairs(STACKING, np.array([0, 1, 2]), 6, seed=0)
    assert sorted(map(tuple, pairs.tolist())) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]


@pytest.mark.parametrize(
    "task, hold, n, words",
    [
        (STACKING, np.array([0, 1, 2]), 7, "pairs must be at most 6"),
        (STACKING, np.array([5]), 1, "has 1 observation"),
        (STACKING, np.array([], dtype=np.int64), 1, "has 0 observation"),
        (HARVESTING, np.array([0, 0]), 3, "pairs must be at most 2"),
    ],
    ids=["stacking-3-obs", "stacking-1-obs", "empty", "harvesting-2-obs"],
)
def test_too_small_a_holdout_is_a_config_error(task, hold, n, words):
    with pytest.raises(ConfigError, match=words):
        sample_pairs(task, hold, n, seed=0)


def test_more_pairs_than_the_holdout_has_fails_at_once():
    """Far more pairs than exist is refused before any drawing (it once drew for minutes);
    nearly all of them are drawn from the whole set, each once."""
    with pytest.raises(ConfigError, match="pairs must be at most 999000") as e:
        sample_pairs(STACKING, np.arange(1000) % STACKING.n_states, 10**6, seed=0)
    assert e.value.field == "pairs"
    pairs = sample_pairs(STACKING, np.arange(30), 30 * 29, seed=0)
    assert len({tuple(p) for p in pairs.tolist()}) == 30 * 29


@pytest.mark.parametrize("n", [0, -5])
def test_pairs_must_be_positive(n):
    with pytest.raises(ConfigError, match=f"pairs must be an integer >= 1, got {n}"):
        sample_pairs(STACKING, np.arange(10), n, seed=0)


def test_node_states_are_the_majority_smallest_on_ties():
    obs_states = np.array([7, 7, 8, 5, 2, 9, 4, 4, 3, 3])
    comps = [np.array([0, 1, 2]), np.array([3, 4]), np.array([5]), np.array([6, 7, 8, 9, 2])]
    np.testing.assert_array_equal(node_states(comps, obs_states), [7, 2, 9, 3])
    assert node_states([], obs_states).shape == (0,)


# -- plans on the stacking task -------------------------------------------------------------

S0 = STACKING.states[0]
A01 = STACKING.actions(S0)[0]
S1 = STACKING.apply(S0, A01)
A12 = next(a for a in STACKING.actions(S1) if STACKING.apply(S1, a) != S0)
S2 = STACKING.apply(S1, A12)
ID0, ID1, ID2 = (STACKING.state_id(s) for s in (S0, S1, S2))
OTHER = next(a for a in STACKING.actions(S0) if STACKING.apply(S0, a) != S1)
ILLEGAL = next(
    (px, py, rx, ry)
    for px in range(4)
    for py in range(4)
    for rx in range(4)
    for ry in range(4)
    if STACKING.apply(S0, (px, py, rx, ry)) is None
)


def make_plan(nodes, actions) -> Plan:
    k = len(nodes)
    return Plan(
        tuple(nodes),
        np.zeros((k, 12), np.float32),
        np.asarray(actions, np.float32).reshape(-1, 4),
        tuple(np.array([n]) for n in nodes),
    )


NS = np.array([ID0, ID1, ID2, ID0])  # node k shows state NS[k]; node 3 is a second node of S0


def test_the_fixture_states_are_a_two_step_walk():
    assert len({ID0, ID1, ID2}) == 3
    assert STACKING.apply(S0, OTHER) not in (None, S1)
    assert STACKING.apply(S0, ILLEGAL) is None


@pytest.mark.parametrize(
    "nodes, actions, start, goal, ok",
    [
        ((0, 1), [A01], ID0, ID1, True),
        ((0, 1, 2), [A01, A12], ID0, ID2, True),
        ((1, 0), [np.r_[A01[2:], A01[:2]]], ID1, ID0, True),
        ((0, 1), [np.asarray(A01) + 0.3], ID0, ID1, True),  # mean actions round to cells
        ((0, 1), [A01], ID2, ID1, False),
        ((0, 1), [A01], ID0, ID2, False),
        ((0, 1), [ILLEGAL], ID0, ID1, False),
        ((0, 1), [OTHER], ID0, ID1, False),
        ((0, 1, 2), [A12, A01], ID0, ID2, False),
        ((0,), np.zeros((0, 4)), ID0, ID0, True),
        ((0, 3), [A01], ID0, ID0, False),
        ((0,), np.zeros((0, 4)), ID0, ID1, False),
    ],
    ids=[
        "correct",
        "correct-2-steps",
        "correct-reversed",
        "rounded-action",
        "wrong-start",
        "wrong-goal",
        "illegal-action",
        "action-to-another-state",
        "actions-swapped",
        "zero-length-start-is-goal",
        "self-loop-action",
        "zero-length-start-not-goal",
    ],
)
def test_plan_correct(nodes, actions, start, goal, ok):
    assert plan_correct(STACKING, make_plan(nodes, actions), NS, start, goal) is ok


def test_judge_any_all_exists_including_an_empty_set():
    good = make_plan((0, 1), [A01])
    bad = make_plan((0, 1), [OTHER])
    other_member = np.array([ID2, ID1, ID2, ID0])  # good's nodes mean other states here
    sets = [
        [(good, NS)],
        [(good, NS), (bad, NS)],
        [(bad, NS)],
        [],
        [(good, other_member)],
        [(good, NS), (good, NS)],
    ]
    v = judge_plan_sets(STACKING, sets, np.full(6, ID0), np.full(6, ID1))
    assert v.any.tolist() == [True, True, False, False, False, True]
    assert v.all.tolist() == [True, False, False, False, False, True]
    assert v.exists.tolist() == [True, True, True, False, True, True]
    assert v.summary() == {"pairs": 6, "any": 50.0, "all": 33.33, "exists": 83.33}


def test_judge_nothing_at_all():
    v = judge_plan_sets(STACKING, [], np.zeros(0, int), np.zeros(0, int))
    assert v.summary() == {"pairs": 0, "any": 0.0, "all": 0.0, "exists": 0.0}
    assert Verdicts(np.array([True]), np.array([False]), np.array([True])).summary() == {
        "pairs": 1,
        "any": 100.0,
        "all": 0.0,
        "exists": 100.0,
    }


def test_oracle_latent_space_plans_almost_always_correctly():
    """A perfect embedding (one random code per true state, tiny noise) must make the
    roadmap, the planner and the judge agree: nearly every query planned and correct."""
    ds = D.generate("stacking", 1000, 200, seed=0, size=16, action_fraction=0.9)
    obs_states, hold_states = ds.states()
    rng = np.random.default_rng(1)
    code = rng.normal(size=(STACKING.n_states, 12))
    z = code[obs_states] + rng.normal(0, 1e-3, size=(len(obs_states), 12))
    z_hold = code[hold_states] + rng.normal(0, 1e-3, size=(len(hold_states), 12))
    act = ds.a.astype(bool)
    pairs_obs = np.stack([ds.i[act], ds.j[act]], axis=1)
    truth = nx.Graph(
        zip(obs_states[pairs_obs[:, 0]].tolist(), obs_states[pairs_obs[:, 1]].tolist(), strict=True)
    )
    cmax = nx.number_connected_components(truth)  # the oracle knows how many islands
    roadmap = build_roadmap(
        z, np.arange(len(z)), pairs_obs, ds.u[act], directed=False, config=RoadmapConfig(cmax=cmax)
    )
    ns = node_states(roadmap.compositions, obs_states)
    for node, comp in enumerate(roadmap.compositions):  # pure nodes: one true state each
        assert (obs_states[comp] == ns[node]).all()
    queries = sample_pairs(STACKING, hold_states, 200, seed=0)
    sets = [[(p, ns) for p in plan_paths(roadmap, z_hold[s], z_hold[g])] for s, g in queries]
    res = judge_plan_sets(
        STACKING, sets, hold_states[queries[:, 0]], hold_states[queries[:, 1]]
    ).summary()
    assert res["pairs"] == 200
    assert res["all"] >= 95.0 and res["exists"] >= 95.0, res
    assert res["all"] <= res["any"] <= res["exists"]


def test_plan_failure_reasons():
    from enslsr.experiments.evaluate import plan_failure

    task = STACKING
    s0 = 0
    s1 = task.successors[s0][0]
    act = next(
        a
        for a in task.actions(task.states[s0])
        if task._index[task.apply(task.states[s0], a)] == s1
    )
    far = next(t for t in range(task.n_states) if t != s0 and t not in task.successors[s0])
    ns = np.array([s0, s1, far])
    good = make_plan([0, 1], [act])
    assert plan_failure(task, good, ns, s0, s1) is None
    assert plan_failure(task, good, ns, s1, s1) == "wrong start node"
    assert plan_failure(task, good, ns, s0, far) == "wrong goal node"
    assert plan_failure(task, make_plan([0, 2], [act]), ns, s0, far) == "illegal edge"
    other = next(
        a
        for a in task.actions(task.states[s0])
        if task._index[task.apply(task.states[s0], a)] != s1
    )
    assert plan_failure(task, make_plan([0, 1], [other]), ns, s0, s1) == "wrong action"


class _Tuples:
    """What coverage_bound reads of a dataset: the task, tuples (i, j, a) with their action
    vectors (the task's own action from view i's state to view j's, zeros for a no-action
    tuple) and true states."""

    def __init__(self, task, obs_states, i, j, a, hold_states):
        from enslsr.tasks.actions import spec_of_task

        self.task, self.directed, self.action = task, task.directed, spec_of_task(task)
        self.i, self.j, self.a = np.asarray(i), np.asarray(j), np.asarray(a)
        obs = np.asarray(obs_states)
        self.u = np.array(
            [
                _action(task, int(obs[x]), int(obs[y])) if act else (0, 0, 0, 0)
                for x, y, act in zip(self.i, self.j, self.a, strict=True)
            ],
            dtype=np.float32,
        ).reshape(-1, 4)
        self._states = (obs, np.asarray(hold_states))

    def states(self):
        return self._states


def _action(task, s: int, t: int):
    """The task's action that takes state s to state t."""
    return next(u for u in task.actions(task.states[s]) if task.apply_id(s, np.array(u)) == t)


def _random_moves(task, n: int, p_action: float, *, seed: int):
    """n random legal moves (start state, end state) of ``task``, each shown as an action
    with probability ``p_action`` (else as a no-action pair)."""
    rng = np.random.default_rng(seed)
    movable = np.array([s for s in range(task.n_states) if task.successors[s]])
    starts = rng.choice(movable, size=n)
    ends = np.array([rng.choice(task.successors[s]) for s in starts])
    return starts, ends, rng.random(n) < p_action


def test_coverage_bound_counts_a_detour_the_data_forces_and_composing_removes():
    from enslsr.experiments.evaluate import coverage_bound

    t = STACKING
    d = t.distances
    s0, s1, s2 = next(
        (a, b, c)
        for a in range(t.n_states)
        for b in t.successors[a]
        for c in t.successors[b]
        if c != a and d[a, c] == 1
    )
    ds = _Tuples(t, [s0, s1, s1, s2], [0, 2], [1, 3], [1, 1], [s0, s1, s2])
    out = coverage_bound(ds, np.array([[0, 2], [0, 1]]))
    # s0 -> s2 is one action but the data only shows it through s1
    assert out == {
        "transitions": 2,
        "optimal_observed": 50.0,
        "optimal_composed": 100.0,
        "optimal_chained": 100.0,
        "optimal_roadmap": 100.0,
    }


def test_coverage_bound_chains_compositions_as_the_roadmap_does():
    """One bunch carried three times in a row, s0 -> s1 -> s2 -> s3 with s0 and s3 one
    action apart: composing two moves once still leaves s0 -> s3 two steps; composing the
    compositions (the roadmap's rounds) makes it one. (Stacking has no such chain: with
    the other boxes in place a box has one spot per column, so a third move returns it.)"""
    from enslsr.experiments.evaluate import coverage_bound

    t = HARVESTING
    d = t.distances
    chain = next(
        (a, b, c, e)
        for a in range(t.n_states)
        for b in t.successors[a]
        for c in t.successors[b]
        if c != a and d[a, c] == 1
        for e in t.successors[c]
        if e not in (a, b) and d[a, e] == 1 and d[b, e] == 1
    )
    s0, s1, s2, s3 = chain
    ds = _Tuples(t, [s0, s1, s1, s2, s2, s3], [0, 2, 4], [1, 3, 5], [1, 1, 1], [s0, s3])
    out = coverage_bound(ds, np.array([[0, 1]]))
    assert out["optimal_observed"] == 0.0
    assert out["optimal_composed"] == 0.0  # s0 -> s2 and s1 -> s3 added, s0 -> s3 not
    assert out["optimal_chained"] == 100.0
    assert out["optimal_roadmap"] == 100.0  # the roadmap's three rounds compose it too


def test_coverage_bound_roadmap_composes_moves_of_one_object_only():
    """Bunch X moved from p to q, then a look-alike bunch Y from r into p: the scene is
    that of Y moved from r to q, one action, so ``chained`` counts s0 -> s2 as one step.
    A roadmap composes only where the second move picks what the first placed, so its
    bound keeps the detour."""
    from enslsr.experiments.evaluate import coverage_bound

    t = HARVESTING
    s0, s1, s2 = next(
        (a, b, c)
        for a in range(t.n_states)
        for b in t.successors[a]
        for c in t.successors[b]
        if c != a
        and t.distances[a, c] == 1
        and _action(t, b, c)[2:] == _action(t, a, b)[:2]  # places where the first picked
    )
    ds = _Tuples(t, [s0, s1, s1, s2], [0, 2], [1, 3], [1, 1], [s0, s2])
    out = coverage_bound(ds, np.array([[0, 1]]))
    assert out["optimal_chained"] == 100.0
    assert out["optimal_roadmap"] == 0.0


@pytest.mark.parametrize("task", [STACKING, HARVESTING], ids=lambda t: t.name)
def test_coverage_bound_matches_networkx_on_random_tuples(task):
    from enslsr.experiments.evaluate import coverage_bound

    starts, ends, a = _random_moves(task, 400, 0.8, seed=3)
    obs = np.concatenate([starts, ends])
    hold = random_holdout(task, 60, seed=4)
    pairs = sample_pairs(task, hold, 100, seed=5)
    out = coverage_bound(_Tuples(task, obs, np.arange(400), np.arange(400, 800), a, hold), pairs)
    g = nx.DiGraph() if task.directed else nx.Graph()
    g.add_nodes_from(range(task.n_states))
    g.add_edges_from(zip(starts[a].tolist(), ends[a].tolist(), strict=True))

    def share(graph):
        hits = 0
        for p, q in pairs:
            s, e = int(hold[p]), int(hold[q])
            try:
                hits += nx.shortest_path_length(graph, s, e) == task.distances[s, e]
            except nx.NetworkXNoPath:
                pass
        return round(100.0 * hits / len(pairs), 1)

    def composed(graph):  # every one-action edge two steps of graph join, added once
        more = graph.copy()
        for s in graph.nodes:
            for u in graph.successors(s) if task.directed else graph.neighbors(s):
                for e in graph.successors(u) if task.directed else graph.neighbors(u):
                    if e != s and task.distances[s, e] == 1:
                        more.add_edge(s, e)
        return more

    assert out["optimal_observed"] == share(g)
    h = composed(g)
    assert out["optimal_composed"] == share(h)
    assert out["optimal_composed"] >= out["optimal_observed"]
    for _ in range(COMPOSE_ROUNDS - 1):  # the roadmap's later rounds, on the edges so far
        h = composed(h)
    assert out["optimal_chained"] == share(h)
    assert out["optimal_chained"] >= out["optimal_composed"]

    # the roadmap's bound: one node per state, one object carried on in each composition
    # (the second move picks where the first placed), rounds as the roadmap runs them
    step = {}
    for s, e in zip(starts[a].tolist(), ends[a].tolist(), strict=True):
        u = tuple(_action(task, s, e))
        step.setdefault((s, e), u)
        if not task.directed:
            step.setdefault((e, s), (u[2], u[3], u[0], u[1]))
    for _ in range(COMPOSE_ROUNDS):
        new = {}
        for (s, m), u in step.items():
            for (m2, e), v in step.items():
                if m2 == m and e != s and v[:2] == u[2:] and (s, e) not in step:
                    new.setdefault((s, e), (*u[:2], *v[2:]))
        if not new:
            break
        for (s, e), u in new.items():
            step[s, e] = u
            if not task.directed:
                step.setdefault((e, s), (u[2], u[3], u[0], u[1]))
    r = nx.DiGraph() if task.directed else nx.Graph()
    r.add_nodes_from(range(task.n_states))
    r.add_edges_from(step)
    assert out["optimal_roadmap"] == share(r)
    assert out["optimal_roadmap"] <= out["optimal_chained"]


def test_episode_coverage_drops_scenes_with_fewer_views_than_a_node_needs():
    from enslsr.experiments.evaluate import episode_coverage

    t = STACKING
    s0 = next(s for s in range(t.n_states) if len(t.successors[s]) >= 1)
    s1 = t.successors[s0][0]
    s2 = next(s for s in t.successors[s1] if s != s0)
    far = next(s for s in range(t.n_states) if s not in (s0, s1, s2))
    # views: s0 x3, s1 x2, s2 x1; moves s0 -> s1 -> s2, and a no-action pair of s0
    ds = _Tuples(t, [s0, s1, s1, s2, s0, s0], [0, 2, 4], [1, 3, 5], [1, 1, 0], [])
    episodes = [(s0, s2), (s1, s0), (s0, far), (s2, s2)]
    every = episode_coverage(ds, episodes, 1)
    assert every["reachable"] == every["reachable_min_node"] == 75.0  # all but (s0, far)
    two = episode_coverage(ds, episodes, 2)
    assert two["reachable"] == 75.0
    assert two["reachable_min_node"] == 25.0  # (s1, s0): s2 has one view, far none
    assert two["states_min_node"] == 2 and two["views_per_state"] == round(6 / t.n_states, 2)
    assert episode_coverage(ds, episodes, 4)["reachable_min_node"] == 0.0


@pytest.mark.parametrize("task", [STACKING, HARVESTING], ids=lambda t: t.name)
def test_episode_coverage_matches_networkx_on_random_tuples(task):
    from enslsr.experiments.evaluate import episode_coverage
    from enslsr.experiments.execute import random_episodes

    starts, ends, a = _random_moves(task, 300, 0.7, seed=8)
    obs = np.concatenate([starts, ends])
    ds = _Tuples(task, obs, np.arange(300), np.arange(300, 600), a, [])
    episodes = random_episodes(task, 80, seed=9)
    views = np.bincount(obs, minlength=task.n_states)
    for m in (1, 3):
        g = nx.DiGraph() if task.directed else nx.Graph()
        g.add_nodes_from(s for s in range(task.n_states) if views[s] >= m)
        g.add_edges_from(
            (int(s), int(e))
            for s, e, act in zip(starts, ends, a, strict=True)
            if act and views[s] >= m and views[e] >= m and s != e
        )
        hits = sum(s in g and e in g and nx.has_path(g, s, e) for s, e in episodes)
        out = episode_coverage(ds, episodes, m)
        assert out["reachable_min_node"] == round(100.0 * hits / len(episodes), 1)
    assert out["reachable"] >= out["reachable_min_node"]


def test_episode_coverage_takes_states_or_state_ids():
    from enslsr.experiments.evaluate import episode_coverage

    t = STACKING
    s0 = next(s for s in range(t.n_states) if t.successors[s])
    s1 = t.successors[s0][0]
    ds = _Tuples(t, [s0, s1], [0], [1], [1], [])
    by_id = episode_coverage(ds, [(s0, s1)], 1)
    by_state = episode_coverage(ds, [(t.states[s0], list(t.states[s1]))], 1)
    assert by_id == by_state and by_id["reachable"] == 100.0


@pytest.mark.parametrize(
    "pairs, shown",
    [
        (np.zeros((0, 2), np.int64), "an (n, 2) array with n >= 1"),
        (np.array([0, 1]), "an (n, 2) array"),
        (np.array([[0, 1.0]]), "integer holdout indices"),
        (np.array([[0, -1]]), "got -1..0"),
        (np.array([[0, 10**6]]), "holdout observations"),
    ],
    ids=["empty", "1-d", "float", "negative", "past-the-end"],
)
def test_evaluation_refuses_pairs_that_are_not_holdout_indices(pairs, shown):
    from enslsr.experiments.evaluate import check_pairs

    with pytest.raises(ConfigError, match=re.escape(shown)):
        check_pairs(pairs, 20)
    assert check_pairs(np.array([[0, 19]], np.int32), 20).dtype == np.int64
