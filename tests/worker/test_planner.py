"""Planner on toy roadmaps: all shortest paths, orientation, directed edges, edge cases."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enslsr.errors import InputError
from enslsr.worker.planner import nearest_node, plan_paths, snap_node
from enslsr.worker.roadmap import Roadmap, reverse_action


def toy(edges: list[tuple[int, int]], n: int, *, directed: bool = False) -> Roadmap:
    """Roadmap with node i at centroid (i, 0) and edge e carrying action (e, e+.1, e+.2, e+.3)."""
    cent = np.zeros((n, 2), dtype=np.float32)
    cent[:, 0] = np.arange(n) * 10
    acts = np.array(
        [[e, e + 0.1, e + 0.2, e + 0.3] for e in range(len(edges))], dtype=np.float32
    ).reshape(-1, 4)
    return Roadmap(
        directed,
        1,
        0.5,
        cent,
        [np.array([100 + i]) for i in range(n)],
        np.array(edges, dtype=np.int64).reshape(-1, 2),
        acts,
        np.ones(len(edges), dtype=np.int64),
    )


def at(node: int) -> np.ndarray:
    return np.array([node * 10 + 1.0, 0.5])


DIAMOND = [(0, 2), (0, 1), (1, 3), (2, 3), (3, 4)]


def test_all_shortest_paths_in_lexicographic_order():
    plans = plan_paths(toy(DIAMOND, 5), at(0), at(4))
    assert [p.nodes for p in plans] == [(0, 1, 3, 4), (0, 2, 3, 4)]
    p = plans[1]
    np.testing.assert_array_equal(p.latents, toy(DIAMOND, 5).centroids[[0, 2, 3, 4]])
    assert p.actions.shape == (3, 4) and p.actions.dtype == np.float32
    np.testing.assert_allclose(p.actions[0], [0, 0.1, 0.2, 0.3])  # edge 0 walked forwards
    assert [c.tolist() for c in p.compositions] == [[100], [102], [103], [104]]


def test_walking_an_undirected_edge_backwards_reverses_pick_and_place():
    rm = toy(DIAMOND, 5)
    (back,) = [p for p in plan_paths(rm, at(4), at(0)) if p.nodes == (4, 3, 2, 0)]
    np.testing.assert_allclose(back.actions[0], reverse_action(rm.edge_actions[4]))
    np.testing.assert_allclose(back.actions[2], [0.2, 0.3, 0.0, 0.1])


def test_directed_edges_are_respected():
    rm = toy([(0, 1), (1, 2), (2, 0)], 3, directed=True)
    assert [p.nodes for p in plan_paths(rm, at(0), at(2))] == [(0, 1, 2)]
    (p,) = plan_paths(rm, at(2), at(1))
    assert p.nodes == (2, 0, 1)
    np.testing.assert_allclose(p.actions, rm.edge_actions[[2, 0]])
    assert plan_paths(toy([(0, 1)], 2, directed=True), at(1), at(0)) == []


def test_no_path_start_equals_goal_and_empty_roadmap():
    rm = toy([(0, 1), (2, 3)], 4)
    assert plan_paths(rm, at(0), at(3)) == []
    (same,) = plan_paths(rm, at(2), at(2) + 0.2)
    assert same.nodes == (2,) and same.actions.shape == (0, 4) and same.latents.shape == (1, 2)
    assert plan_paths(toy([], 0), np.zeros(2), np.zeros(2)) == []


def test_max_plans_caps_and_keeps_the_first_in_order():
    # a ladder of 4 diamonds in series: 2**4 shortest paths
    edges = []
    for i in range(4):
        a, b, c, d = 3 * i, 3 * i + 1, 3 * i + 2, 3 * i + 3
        edges += [(a, b), (a, c), (b, d), (c, d)]
    rm = toy(edges, 13)
    everything = plan_paths(rm, at(0), at(12))
    assert len(everything) == 16
    assert [p.nodes for p in plan_paths(rm, at(0), at(12), max_plans=5)] == [
        p.nodes for p in everything[:5]
    ]
    with pytest.raises(ValueError, match="max_plans"):
        plan_paths(rm, at(0), at(12), max_plans=0)


def test_nearest_node_is_l1():
    rm = Roadmap(
        False,
        1,
        0.0,
        np.array([[3.0, 0.0], [2.0, 2.0]], dtype=np.float32),
        [np.array([0]), np.array([1])],
        np.zeros((0, 2), np.int64),
        np.zeros((0, 4), np.float32),
        np.zeros(0, np.int64),
    )
    # from the origin: L1 distances 3 vs 4 pick node 0, L2 (9 vs 8) would pick node 1
    assert nearest_node(rm, np.zeros(2)) == 0


@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros((1, 2)), np.array([np.nan, 0.0]), np.array(["a", "b"])]
)
def test_bad_latents_are_refused(bad):
    rm = toy(DIAMOND, 5)
    with pytest.raises(ValueError, match="z_start"):
        plan_paths(rm, bad, at(0))
    with pytest.raises(ValueError, match="z_goal"):
        plan_paths(rm, at(0), bad)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 9), st.booleans(), st.integers(1, 6))
def test_matches_networkx_all_shortest_paths(seed, n, directed, cap):
    rng = np.random.default_rng(seed)
    g = nx.gnp_random_graph(n, 0.35, seed=int(seed % 1000), directed=directed)
    edges = sorted(g.edges()) if directed else sorted(tuple(sorted(e)) for e in g.edges())
    rm = toy(edges, n, directed=directed)
    s, t = (int(v) for v in rng.integers(0, n, size=2))
    plans = plan_paths(rm, at(s), at(t), max_plans=cap)
    try:
        want = sorted(tuple(p) for p in nx.all_shortest_paths(rm.graph(), s, t))
    except nx.NetworkXNoPath:
        want = []
    assert [p.nodes for p in plans] == want[:cap]
    for p in plans:
        for (u, v), act in zip(zip(p.nodes, p.nodes[1:], strict=False), p.actions, strict=True):
            e = edges.index((u, v)) if (u, v) in edges else edges.index((v, u))
            fwd = rm.edge_actions[e]
            np.testing.assert_allclose(act, fwd if edges[e] == (u, v) else reverse_action(fwd))


@pytest.mark.parametrize("table", [True, False], ids=["hop-table", "search-per-goal"])
def test_hops_to_matches_networkx_with_and_without_the_table(monkeypatch, table):
    import enslsr.worker.roadmap as R

    if not table:  # as a roadmap over HOP_TABLE_MAX_NODES nodes does
        monkeypatch.setattr(R, "HOP_TABLE_MAX_NODES", 0)
    for seed in range(25):
        directed = bool(seed % 2)
        g = nx.gnp_random_graph(12, 0.2, seed=seed, directed=directed)
        rm = toy(sorted(g.edges()), 12, directed=directed)
        back = rm.graph().reverse() if directed else rm.graph()
        for goal in range(12):
            want = nx.single_source_shortest_path_length(back, goal)
            got = rm.hops_to(goal)
            assert {v: int(h) for v, h in enumerate(got) if h != R.UNREACHABLE} == want
        assert (rm._hop_table is not None) == table


@pytest.mark.parametrize("block", [256, 5])
def test_longest_route_is_a_longest_shortest_path(monkeypatch, block):
    """What a member's warm-up plans along (the decoder shapes of its longest plans)."""
    import enslsr.worker.roadmap as R

    monkeypatch.setattr(R, "HOP_BLOCK_ROWS", block)  # 5: the table read in several blocks
    for seed in range(25):
        directed = bool(seed % 2)
        g = nx.gnp_random_graph(12, 0.2, seed=seed, directed=directed)
        rm = toy(sorted(g.edges()), 12, directed=directed)
        u, v, hops = rm.longest_route()
        lengths = dict(nx.all_pairs_shortest_path_length(rm.graph()))
        assert hops == max(d for row in lengths.values() for d in row.values())
        assert lengths[u][v] == hops  # a path from u to v of that many edges
    assert toy([], 3).longest_route()[2] == 0


def test_longest_route_without_the_table_is_a_route(monkeypatch):
    import enslsr.worker.roadmap as R

    monkeypatch.setattr(R, "HOP_TABLE_MAX_NODES", 0)  # one search, as on a huge roadmap
    for seed in range(10):
        g = nx.gnp_random_graph(12, 0.3, seed=seed)
        rm = toy(sorted(g.edges()), 12)
        u, v, hops = rm.longest_route()
        assert nx.shortest_path_length(rm.graph(), u, v) == hops
        assert rm._hop_table is None


def voting(vote: int) -> Roadmap:
    """Two nodes of one scene seen from either side: node 0, a lone view at (0, 0); node
    1, four views at 4-5.5 and a stray one at 20 (centroid 7.8). A query at 3 lies nearer
    node 0's centroid (3 against 4.8) but among node 1's views."""
    views = np.array([[0, 0], [4, 0], [4.5, 0], [5, 0], [5.5, 0], [20, 0]], dtype=np.float32)
    comps = [np.array([10]), np.array([11, 12, 13, 14, 15])]
    return Roadmap(
        False,
        1,
        0.5,
        np.stack([views[0], views[1:].mean(axis=0)]),
        comps,
        np.zeros((0, 2), np.int64),
        np.zeros((0, 4), np.float32),
        np.zeros(0, np.int64),
        vote=vote,
        member_latents=views,
    )


def test_snap_votes_for_the_node_of_the_views_around_the_query():
    q = np.array([3.0, 0.0])
    assert nearest_node(voting(0), q) == 0
    assert snap_node(voting(0), q) == 0  # vote 0: the centroid rule
    # weights 1/1 + 1/1.5 + 1/2 + 1/2.5 (node 1) outweigh 1/3 (node 0)
    assert snap_node(voting(5), q) == 1
    assert [p.nodes for p in plan_paths(voting(5), q, np.array([8.0, 0.0]))] == [(1,)]


def test_snap_keeps_an_observation_on_the_query_decisive():
    """A view the query sits on decides alone, however many views of another node are near
    (an unweighted majority of 5 would say node 1)."""
    assert snap_node(voting(5), np.array([0.0, 0.0])) == 0
    assert snap_node(voting(5), np.array([0.2, 0.0])) == 0
    assert snap_node(voting(5), np.array([5.0, 0.0])) == 1


def test_snap_ties_go_to_the_nearest_voter_and_k_caps_at_the_views():
    rm = voting(50)  # more voters than views: every view votes
    assert snap_node(rm, np.array([3.0, 0.0])) == 1
    even = Roadmap(
        False,
        1,
        0.5,
        np.array([[-1.0, 0.0], [1.0, 0.0]], dtype=np.float32),
        [np.array([0]), np.array([1])],
        np.zeros((0, 2), np.int64),
        np.zeros((0, 4), np.float32),
        np.zeros(0, np.int64),
        vote=2,
        member_latents=np.array([[-1.0, 0.0], [1.0, 0.0]], dtype=np.float32),
    )
    assert snap_node(even, np.zeros(2)) == 0  # equal weights: the lower row is "nearer"
    assert snap_node(even, np.array([0.01, 0.0])) == 1


def test_snap_refuses_bad_latents_like_the_centroid_rule():
    with pytest.raises(InputError, match="z must have shape"):
        snap_node(voting(5), np.zeros(3))
    with pytest.raises(InputError, match="finite"):
        snap_node(voting(5), np.array([np.inf, 0.0]))
