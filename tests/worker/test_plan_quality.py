"""Plan quality on toy roadmaps: distinct action sequences, composed pick-and-place edges
(a detour removed), nodes of one scene merged."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.plan import same_actions
from enslsr.worker.planner import plan_between_nodes, plan_paths
from enslsr.worker.roadmap import (
    Roadmap,
    RoadmapConfig,
    build_roadmap,
    compose_edges,
    merge_clusters,
)


def roadmap(edges, actions, n, *, directed=False) -> Roadmap:
    cent = np.zeros((n, 2), dtype=np.float32)
    cent[:, 0] = np.arange(n) * 10
    return Roadmap(
        directed,
        1,
        0.5,
        cent,
        [np.array([100 + i]) for i in range(n)],
        np.array(edges, dtype=np.int64).reshape(-1, 2),
        np.array(actions, dtype=np.float32).reshape(-1, 4),
        np.ones(len(edges), dtype=np.int64),
    )


def at(node: int) -> np.ndarray:
    return np.array([node * 10 + 1.0, 0.5])


def test_paths_that_repeat_actions_through_other_nodes_are_answered_once():
    # nodes 1 and 2 show one scene: both routes 0 -> {1, 2} -> 3 move the same boxes
    rm = roadmap(
        [(0, 1), (0, 2), (1, 3), (2, 3)],
        [[0, 0, 1, 0], [0, 0, 1, 0.1], [2, 0, 1, 1]] + [[2, 0.1, 1, 1]],
        4,
    )
    every = plan_between_nodes(rm, 0, 3, max_plans=10, distinct=False)
    assert [p.nodes for p in every] == [(0, 1, 3), (0, 2, 3)]
    distinct = plan_paths(rm, at(0), at(3))
    assert [p.nodes for p in distinct] == [(0, 1, 3)]  # the first in node order is kept
    # a different action on one step is a different plan
    rm2 = roadmap(
        [(0, 1), (0, 2), (1, 3), (2, 3)],
        [[0, 0, 1, 0], [0, 0, 2, 0], [2, 0, 1, 1]] + [[2, 0, 1, 1]],
        4,
    )
    assert len(plan_paths(rm2, at(0), at(3))) == 2


def test_grid_plans_are_distinct_in_cells_not_only_within_the_tolerance():
    """Edge actions are means of their tuples': a node that mixes scenes gives (0.4, 0.4,
    1.4, 0.4), 0.8 from (0, 0, 1, 0) and still the same cells. With grid actions the
    member answers the two routes once; other actions keep both, and a different cell on
    one step is a different plan either way."""
    mean = [[0, 0, 1, 0], [0.4, 0.4, 1.4, 0.4], [1, 0, 2, 0], [1, 0, 2, 0]]
    rm = roadmap([(0, 1), (0, 2), (1, 3), (2, 3)], mean, 4)
    assert not same_actions(np.array(mean[:1]), np.array(mean[1:2]))
    assert [p.nodes for p in plan_between_nodes(rm, 0, 3, max_plans=10)] == [(0, 1, 3), (0, 2, 3)]
    [one] = plan_between_nodes(rm, 0, 3, max_plans=10, cells=True)
    assert one.nodes == (0, 1, 3)
    assert [p.nodes for p in plan_paths(rm, at(0), at(3), cells=True)] == [(0, 1, 3)]
    other = [[0, 0, 1, 0], [0.4, 0.4, 1.6, 0.4], [1, 0, 2, 0], [1, 0, 2, 0]]  # cell (2, 0)
    rm2 = roadmap([(0, 1), (0, 2), (1, 3), (2, 3)], other, 4)
    assert len(plan_between_nodes(rm2, 0, 3, max_plans=10, cells=True)) == 2


def test_a_member_with_grid_actions_plans_distinct_cells():
    """SLSR.grid_actions comes from the member's action spec and reaches the planner."""
    from enslsr.worker.slsr import SLSR

    mean = [[0, 0, 1, 0], [0.4, 0.4, 1.4, 0.4], [1, 0, 2, 0], [1, 0, 2, 0]]
    rm = roadmap([(0, 1), (0, 2), (1, 3), (2, 3)], mean, 4)
    grid = SLSR(None, rm, {"action": {"kind": "grid", "width": 4, "grid": [3, 3]}})
    assert grid.grid_actions and len(grid.plan_latent(at(0), at(3))) == 1
    plain = SLSR(None, rm, {"action": {"kind": "vector", "width": 4}})
    assert not plain.grid_actions and len(plain.plan_latent(at(0), at(3))) == 2
    assert not SLSR(None, rm, {}).grid_actions


def test_no_member_answer_repeats_an_action_sequence():
    """A wide random roadmap with many parallel nodes: every answer is distinct."""
    rng = np.random.default_rng(0)
    n, layers = 24, 4
    edges, acts = [], []
    for a in range(n - layers):
        for b in range(a + 1, min(a + 6, n)):
            edges.append((a, b))
            acts.append(rng.integers(0, 2, 4).astype(float))
    rm = roadmap(edges, acts, n)
    for s in range(0, 6):
        for g in range(n - 6, n):
            plans = plan_between_nodes(rm, s, g, max_plans=50)
            for i, p in enumerate(plans):
                assert not any(same_actions(p.actions, q.actions) for q in plans[:i])


def test_composed_edge_removes_a_known_detour():
    """A -> B moves a box from cell (0, 0) to (1, 0); B -> C moves it on to (2, 0). No tuple
    links A and C, so the plan A -> C took two actions; the composed edge takes one."""
    rm = roadmap([(0, 1), (1, 2)], [[0, 0, 1, 0], [1, 0, 2, 0]], 3)
    assert [len(p.actions) for p in plan_paths(rm, at(0), at(2))] == [2]
    more, more_u = compose_edges(rm.edges, rm.edge_actions, directed=False)
    assert more.tolist() == [[0, 2]]
    np.testing.assert_allclose(more_u, [[0, 0, 2, 0]])
    short = roadmap([(0, 1), (1, 2), (0, 2)], [[0, 0, 1, 0], [1, 0, 2, 0], [0, 0, 2, 0]], 3)
    [plan] = plan_paths(short, at(0), at(2))
    assert plan.nodes == (0, 2)
    np.testing.assert_allclose(plan.actions, [[0, 0, 2, 0]])
    np.testing.assert_allclose(plan_paths(short, at(2), at(0))[0].actions, [[2, 0, 0, 0]])


def test_composition_leaves_alone_what_it_must():
    # moving the box there and straight back is no action: nothing is added
    assert len(compose_edges(np.array([[0, 1]]), np.array([[0, 0, 1, 0]]), directed=False)[0]) == 0
    # the second action picks elsewhere: another object, no composition
    edges, acts = np.array([[0, 1], [1, 2]]), np.array([[0, 0, 1, 0], [2, 1, 0, 1]])
    assert len(compose_edges(edges, acts, directed=True)[0]) == 0
    # directed: only along the arrows (C -> B -> A is not there)
    edges, acts = np.array([[0, 1], [1, 2]]), np.array([[0, 0, 1, 0], [1, 0, 2, 0]])
    more, _ = compose_edges(edges, acts, directed=True)
    assert more.tolist() == [[0, 2]]
    # an action vector without pick and place halves is left alone
    assert len(compose_edges(np.array([[0, 1]]), np.zeros((1, 3)), directed=True)[0]) == 0


def test_merge_joins_the_clusters_of_one_scene_and_nothing_else():
    lat = np.array([[0.0, 0], [0.1, 0], [0.3, 0], [0.4, 0], [5, 0], [5.1, 0]])
    labels = np.array([0, 0, 1, 1, 2, 2])  # clusters 0 and 1 are one scene split in two
    merged = merge_clusters(lat, labels, tau=0.5, metric="cityblock")
    assert merged[0] == merged[2] and merged[4] != merged[0]
    assert len(set(merge_clusters(lat, labels, tau=0.1, metric="cityblock"))) == 3


def test_build_merges_split_scenes_and_keeps_the_cut_otherwise():
    """Six scenes in a chain, each rendered as two tight blobs far enough apart that the
    c_max cut splits them: merging at the views' own spread gives one node per scene."""
    rng = np.random.default_rng(1)
    centres = np.arange(6)[:, None] * np.array([[3.0, 0.0]])
    lat, scene = [], []
    for s, c in enumerate(centres):
        for blob in (0.0, 0.35):
            lat.append(c + [blob, 0] + rng.normal(0, 0.02, (4, 2)))
            scene += [s] * 4
    lat, scene = np.concatenate(lat), np.array(scene)
    pairs, acts, same = [], [], []
    for s in range(5):  # action tuples between neighbouring scenes, from both blobs
        a, b = np.flatnonzero(scene == s), np.flatnonzero(scene == s + 1)
        pairs += [(a[0], b[0]), (a[5], b[5])]
        acts += [[s, 0, s + 1, 0]] * 2
    for s in range(6):  # two views of one scene: one in each blob
        a = np.flatnonzero(scene == s)
        same += [(a[0], a[4]), (a[1], a[5]), (a[2], a[6])]
    args = (lat, np.arange(len(lat)), np.array(pairs), np.array(acts, float))
    off = RoadmapConfig(cmax=2, merge_evidence=False)
    split = build_roadmap(*args, directed=False, config=off)
    by_distance = RoadmapConfig(cmax=2, merge_evidence=False, merge_quantile=0.99)
    whole = build_roadmap(*args, directed=False, config=by_distance, same_pairs=same)
    evidence = build_roadmap(*args, directed=False, config=RoadmapConfig(cmax=2), same_pairs=same)
    assert len(split.centroids) > 6
    for roadmap in (whole, evidence):
        assert len(roadmap.centroids) == 6
        for comp in roadmap.compositions:
            assert len(set(scene[comp])) == 1


@pytest.mark.parametrize("q", [0.0, 1.5, True])
def test_merge_quantile_is_checked(q):
    from enslsr.errors import ConfigError

    with pytest.raises(ConfigError, match="merge_quantile"):
        RoadmapConfig(merge_quantile=q)


def test_evidence_joins_split_scenes_and_never_two_scenes():
    """Scene S split into clusters 0 and 1; 2 and 3 are other scenes. The same action from
    cluster 4 leads into 0 and into 1 (one scene then), a no-action pair links 2 with 5,
    and different actions keep 2 and 3 apart."""
    from enslsr.worker.roadmap import merge_by_evidence

    labels = np.array([0, 1, 2, 3, 4, 5])  # one observation per cluster
    pairs = np.array([[4, 0], [4, 1], [4, 2], [4, 3]])
    acts = np.array([[0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 2, 0], [1, 1, 2, 0]], float)
    merged = merge_by_evidence(labels, np.array([[2, 5]]), pairs, acts, directed=True)
    assert merged[0] == merged[1]  # forward determinism
    assert merged[2] == merged[5]  # two views of one scene
    assert len({merged[0], merged[2], merged[3], merged[4]}) == 4  # nothing else joined
    # backwards: one action into one cluster comes from one scene
    back = merge_by_evidence(labels, None, np.array([[0, 4], [1, 4]]), acts[:2], directed=True)
    assert back[0] == back[1]
    # undirected: a tuple counts backwards with its reversed action, so 0 -> 4 and
    # 4 -> 1 (the way back of 1 -> 4 by the reversed action) also say 0 and 1 are one
    rev = np.array([[1, 0, 0, 0]], float)  # the reversed action of (0, 0, 1, 0)
    pairs_u, acts_u = np.array([[0, 4], [4, 1]]), np.concatenate([acts[:1], rev])
    assert merge_by_evidence(labels, None, pairs_u, acts_u, directed=True)[0] != 1
    und = merge_by_evidence(labels, None, pairs_u, acts_u, directed=False)
    assert und[0] == und[1]


def test_merge_rounds_bound_how_far_the_by_action_join_spreads(monkeypatch):
    """The same action from cluster 4 leads into 0 and 1 (joined in round one); the same
    action from 0 and from 1 then leads into 6 and 7, which only a second round joins. A
    build passes its config's rounds on."""
    import enslsr.worker.roadmap as R

    labels = np.arange(8)  # one observation per cluster
    pairs = np.array([[4, 0], [4, 1], [0, 6], [1, 7]])
    acts = np.array([[0, 0, 1, 0], [0, 0, 1, 0], [2, 0, 2, 1], [2, 0, 2, 1]], float)
    once = R.merge_by_evidence(labels, None, pairs, acts, directed=True, rounds=1)
    assert once[0] == once[1] and once[6] != once[7]
    twice = R.merge_by_evidence(labels, None, pairs, acts, directed=True, rounds=2)
    assert twice[0] == twice[1] and twice[6] == twice[7]
    assert len(set(twice.tolist())) == 8 - 2  # and nothing else

    seen, merge = [], R.merge_by_evidence

    def spy(*args, **kw):
        seen.append(kw["rounds"])
        return merge(*args, **kw)

    monkeypatch.setattr(R, "merge_by_evidence", spy)
    lat = np.arange(8, dtype=float)[:, None] * np.array([[5.0, 0.0]])
    for rounds in (1, 3):
        cfg = RoadmapConfig(cmax=1, merge_by_action=True, merge_rounds=rounds)
        build_roadmap(lat, np.arange(8), pairs, acts, directed=True, config=cfg)
    assert seen == [1, 3]


@pytest.mark.parametrize("rounds", [0, -1, 1.5, True])
def test_merge_rounds_is_checked(rounds):
    from enslsr.errors import ConfigError

    with pytest.raises(ConfigError, match="merge_rounds"):
        RoadmapConfig(merge_rounds=rounds)


def test_merge_rounds_names_the_roadmap_only_where_it_acts():
    """S-LSRs built before the option (by-action join off) keep their configuration."""
    assert "merge_rounds" not in RoadmapConfig(merge_rounds=1).to_dict()
    on = RoadmapConfig(merge_by_action=True, merge_rounds=1).to_dict()
    assert on["merge_rounds"] == 1
    assert on != RoadmapConfig(merge_by_action=True).to_dict()


def test_the_default_build_joins_a_scene_split_by_the_cut_from_the_data_alone():
    """A scene whose views the cut splits in two, with no-action pairs across the split:
    the default build gives it one node, far apart in latent space as the halves are."""
    lat = np.array([[0.0, 0], [0.05, 0], [3.0, 0], [3.05, 0], [9.0, 0], [9.05, 0]])
    pairs = np.array([[0, 4], [2, 5]])
    acts = np.array([[0, 0, 1, 0], [0, 0, 1, 0]], float)
    args = (lat, np.arange(6), pairs, acts)
    off = RoadmapConfig(cmax=1, merge_evidence=False, compose=False)
    assert len(build_roadmap(*args, directed=True, config=off).centroids) == 3
    on = build_roadmap(*args, directed=True, config=RoadmapConfig(cmax=1), same_pairs=[[1, 3]])
    assert len(on.centroids) == 2


def _compose_by_loop(edges, actions, *, directed, tol=0.5, rounds=3):
    """compose_edges written as the plain loop its docstring describes (the reference)."""
    from enslsr.worker.roadmap import reverse_action

    h = actions.shape[1] // 2
    step = {}  # (from, to) -> action, each edge then its way back
    for (a, b), u in zip(edges.tolist(), actions):
        step.update({(a, b): u} if directed else {(a, b): u, (b, a): reverse_action(u)})
    added = []
    for _ in range(rounds):
        out = {}
        for (a, b), u in step.items():
            out.setdefault(a, []).append((b, u))
        found = {}
        for (a, b), u1 in step.items():
            for c, u2 in out.get(b, ()):
                if c == a or (a, c) in step or (a, c) in found:
                    continue
                if np.linalg.norm(u1[h:] - u2[:h]) >= tol:
                    continue
                comp = np.concatenate([u1[:h], u2[h:]])
                if np.linalg.norm(comp[:h] - comp[h:]) < tol:
                    continue
                if not directed and (c, a) in found:
                    continue
                found[a, c] = comp
        if not found:
            break
        for (a, c), u in found.items():
            step.update({(a, c): u} if directed else {(a, c): u, (c, a): reverse_action(u)})
        added += found.items()
    # stored as the roadmap stores edges: (low, high) when undirected, the action turned along
    rows = [
        (ac, u) if directed or ac[0] < ac[1] else (ac[::-1], reverse_action(u)) for ac, u in added
    ]
    edges_out = np.array([e for e, _ in rows], dtype=np.int64).reshape(-1, 2)
    return edges_out, np.array([u for _, u in rows]).reshape(-1, 2 * h)


@pytest.mark.parametrize("chunk", [None, 7])
@pytest.mark.parametrize("directed", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compose_edges_equals_the_plain_loop_on_random_grid_roadmaps(
    directed, seed, chunk, monkeypatch
):
    if chunk is not None:  # many small blocks of candidate pairs instead of one
        monkeypatch.setattr("enslsr.worker.roadmap.COMPOSE_CHUNK", chunk)
    rng = np.random.default_rng(seed)
    n = 40
    pairs = {tuple(sorted(p)) if not directed else tuple(p) for p in rng.integers(n, size=(300, 2))}
    edges = np.array([p for p in sorted(pairs) if p[0] != p[1]], dtype=np.int64)
    # pick and place on a 3 x 3 grid of cells, with a little noise: many compositions match
    acts = rng.integers(3, size=(len(edges), 4)).astype(np.float64)
    acts += rng.normal(0, 0.05, size=acts.shape)
    got_e, got_u = compose_edges(edges, acts, directed=directed)
    want_e, want_u = _compose_by_loop(edges, acts, directed=directed)
    assert len(want_e) > 20  # the case composes many edges, over more than one round
    np.testing.assert_array_equal(got_e, want_e)
    np.testing.assert_array_equal(got_u, want_u)
