"""Roadmap build: the exact sweep against brute force, pruning, orientation, serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enslsr.worker.roadmap import (
    Roadmap,
    RoadmapConfig,
    build_roadmap,
    compute_linkage,
    cut_thresholds,
    evaluate_cut,
    reverse_action,
    select_cut,
    sweep_cuts,
)

FAST = settings(max_examples=60, deadline=None)
THOROUGH = settings(max_examples=200, deadline=None)


def clustered_map(
    seed: int,
    k: int,
    sizes: list[int],
    *,
    directed: bool,
    sep: float = 10.0,
    connected: bool = True,
    tuples_per_edge: int = 2,
):
    """k Gaussian clusters on a line (spacing sep) joined along a random state graph."""
    rng = np.random.default_rng(seed)
    d = 3
    centres = np.zeros((k, d))
    centres[:, 0] = sep * rng.permutation(k)
    centres[:, 1:] = rng.uniform(0, 1, size=(k, d - 1))
    truth = np.repeat(np.arange(k), sizes)
    latents = centres[truth] + rng.normal(0, 0.05, size=(len(truth), d))
    obs_ids = 1000 + rng.permutation(len(truth)) * 3  # dataset-wide ids, not row numbers
    state_edges = {(int(rng.integers(0, i)), i) for i in range(1, k)} if connected else set()
    for _ in range(k):
        a, b = rng.choice(k, size=2, replace=False)
        state_edges.add((int(min(a, b)), int(max(a, b))))
    state_edges = sorted(state_edges)
    edge_action = {e: rng.integers(0, 3, size=4).astype(float) for e in state_edges}
    rows_of = [np.flatnonzero(truth == s) for s in range(k)]
    pairs, actions = [], []
    for e in state_edges:
        for _ in range(tuples_per_edge):
            a, b, u = e[0], e[1], edge_action[e]
            if rng.random() < 0.5:
                a, b, u = b, a, reverse_action(u)
            pairs.append((rng.choice(rows_of[a]), rng.choice(rows_of[b])))
            actions.append(u)
    for s in range(k):  # tuples inside one state: self-loops, must add nothing
        pairs.append((rng.choice(rows_of[s]), rng.choice(rows_of[s])))
        actions.append(rng.integers(0, 3, size=4).astype(float))
    return (
        latents,
        obs_ids,
        np.array(pairs, dtype=np.int64),
        np.array(actions),
        truth,
        state_edges,
        edge_action,
    )


def brute_best(z, pairs, *, directed, min_node_size, cmax):
    """Best (edges, components, threshold) over every distinct cut, evaluated from scratch."""
    best = None
    for t in cut_thresholds(z):
        e, c = evaluate_cut(z, pairs, t, directed=directed, min_node_size=min_node_size)
        if c <= cmax and (best is None or (-e, c, t) < (-best[0], best[1], best[2])):
            best = (e, c, float(t))
    return best


random_maps = st.tuples(
    st.integers(0, 2**32 - 1),
    st.integers(2, 30),
    st.integers(1, 3),
    st.integers(0, 2),
    st.booleans(),
    st.integers(1, 4),
)


@THOROUGH
@given(random_maps)
def test_sweep_equals_brute_force_at_every_cut(params):
    seed, n, d, decimals, directed, m = params
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)).round(decimals)  # rounding makes ties and zero heights
    pairs = rng.integers(0, n, size=(int(rng.integers(0, 3 * n)), 2))
    z = compute_linkage(x)
    thr, edges, comps = sweep_cuts(z, pairs, directed=directed, min_node_size=m)
    np.testing.assert_array_equal(thr, cut_thresholds(z))
    for t, e, c in zip(thr, edges, comps, strict=True):
        assert (e, c) == evaluate_cut(z, pairs, t, directed=directed, min_node_size=m)


clustered_params = st.tuples(
    st.integers(0, 2**32 - 1),
    st.integers(2, 7),
    st.booleans(),
    st.integers(1, 3),
    st.integers(1, 4),
    st.booleans(),
)


@THOROUGH
@given(clustered_params, st.data())
def test_build_is_exact_optimum_and_well_formed(params, data):
    seed, k, directed, m, cmax, connected = params
    sizes = data.draw(st.lists(st.integers(1, 5), min_size=k, max_size=k))
    lat, ids, pairs, acts, *_ = clustered_map(
        seed,
        k,
        sizes,
        directed=directed,
        sep=data.draw(st.sampled_from([0.3, 1.0, 10.0])),
        connected=connected,
    )
    rm = build_roadmap(
        lat,
        ids,
        pairs,
        acts,
        directed=directed,
        config=RoadmapConfig(cmax=cmax, min_node_size=m, compose=False, merge_evidence=False),
    )
    z = compute_linkage(lat)
    best = brute_best(z, pairs, directed=directed, min_node_size=m, cmax=cmax)
    assert (len(rm.edges), rm.n_components(), rm.threshold) == best
    assert rm.n_components() <= cmax
    # rebuilt from scratch at the chosen threshold: same count as the sweep
    assert evaluate_cut(z, pairs, rm.threshold, directed=directed, min_node_size=m)[0] == len(
        rm.edges
    )
    assert not np.any(rm.edges[:, 0] == rm.edges[:, 1])  # no self-loops
    keys = (
        [tuple(e) for e in rm.edges.tolist()]
        if directed
        else [tuple(sorted(e)) for e in rm.edges.tolist()]
    )
    assert len(set(keys)) == len(keys)  # one edge per (ordered/unordered) pair
    # pruning: every node has >= min_node_size observations and at least one edge
    assert all(len(c) >= m for c in rm.compositions)
    assert set(rm.edges.ravel().tolist()) == set(range(len(rm.centroids)))
    # compositions partition a subset of the ids, sorted, and centroids are their means
    allc = np.concatenate(rm.compositions) if rm.compositions else np.zeros(0, int)
    assert len(np.unique(allc)) == len(allc) and set(allc) <= set(ids.tolist())
    row_of = {int(i): r for r, i in enumerate(ids)}
    for c, cen in zip(rm.compositions, rm.centroids, strict=True):
        assert np.all(np.diff(c) > 0)
        np.testing.assert_allclose(cen, lat[[row_of[int(i)] for i in c]].mean(0), atol=1e-5)
    assert int(rm.edge_counts.sum()) <= len(pairs)


@FAST
@given(clustered_params, st.data())
def test_undirected_actions_are_oriented(params, data):
    """Giving any tuple backwards (reversed action) changes nothing in an undirected map."""
    seed, k, _, m, cmax, connected = params
    sizes = data.draw(st.lists(st.integers(1, 4), min_size=k, max_size=k))
    lat, ids, pairs, acts, *_ = clustered_map(seed, k, sizes, directed=False, connected=connected)
    flip = np.random.default_rng(seed + 1).random(len(pairs)) < 0.5
    pairs2 = np.where(flip[:, None], pairs[:, ::-1], pairs)
    acts2 = np.where(flip[:, None], reverse_action(acts), acts)
    cfg = RoadmapConfig(cmax=cmax, min_node_size=m, compose=False, merge_evidence=False)
    a = build_roadmap(lat, ids, pairs, acts, directed=False, config=cfg)
    b = build_roadmap(lat, ids, pairs2, acts2, directed=False, config=cfg)
    np.testing.assert_array_equal(a.edges, b.edges)
    np.testing.assert_array_equal(a.edge_counts, b.edge_counts)
    np.testing.assert_allclose(a.edge_actions, b.edge_actions, atol=1e-6)
    assert a.threshold == b.threshold


@FAST
@given(st.integers(0, 2**32 - 1), st.integers(2, 8), st.integers(1, 5), st.booleans())
def test_well_separated_clusters_recovered_exactly(seed, k, m, directed):
    lat, ids, pairs, acts, truth, state_edges, edge_action = clustered_map(
        seed, k, [m] * k, directed=directed, tuples_per_edge=1
    )
    rm = build_roadmap(
        lat,
        ids,
        pairs,
        acts,
        directed=directed,
        config=RoadmapConfig(cmax=1, min_node_size=m, compose=False, merge_evidence=False),
    )
    want = sorted(tuple(np.sort(ids[truth == s]).tolist()) for s in range(k))
    assert sorted(tuple(c.tolist()) for c in rm.compositions) == want
    state_of = {int(i): int(truth[r]) for r, i in enumerate(ids)}
    node_state = [state_of[int(c[0])] for c in rm.compositions]
    if not directed:
        assert len(rm.edges) == len(state_edges)
        for (u, v), act in zip(rm.edges.tolist(), rm.edge_actions, strict=True):
            a, b = node_state[u], node_state[v]
            want_act = edge_action[(a, b)] if a < b else reverse_action(edge_action[(b, a)])
            np.testing.assert_allclose(act, want_act)


def test_directed_keeps_both_directions_undirected_merges_them():
    lat = np.array([[0.0], [0.1], [5.0], [5.1]])
    ids = np.arange(4)
    pairs = np.array([[0, 2], [3, 1], [1, 2]])
    u = np.array([1.0, 2.0, 3.0, 4.0])
    acts = np.stack([u, reverse_action(u), u + 2])
    cfg = RoadmapConfig(cmax=1, min_node_size=2, merge_evidence=False)
    d = build_roadmap(lat, ids, pairs, acts, directed=True, config=cfg)
    assert sorted(map(tuple, d.edges.tolist())) == [(0, 1), (1, 0)]
    e01 = d.edges.tolist().index([0, 1])
    np.testing.assert_allclose(d.edge_actions[e01], (u + u + 2) / 2)
    assert d.edge_counts[e01] == 2
    un = build_roadmap(lat, ids, pairs, acts, directed=False, config=cfg)
    assert un.edges.tolist() == [[0, 1]] and un.edge_counts.tolist() == [3]
    np.testing.assert_allclose(un.edge_actions[0], (3 * u + 2) / 3)


def test_pruning_drops_small_and_isolated_nodes():
    # clusters: A (2 points), B (2), C (1 point, an outlier linked to A), D (2, no edges)
    lat = np.array([[0.0], [0.1], [10.0], [10.1], [20.0], [40.0], [40.1]])
    pairs = np.array([[0, 2], [3, 1], [1, 4], [5, 6]])
    acts = np.ones((4, 4))
    rm = build_roadmap(
        lat,
        np.arange(7),
        pairs,
        acts,
        directed=False,
        config=RoadmapConfig(cmax=1, min_node_size=2, merge_evidence=False),
    )
    assert [c.tolist() for c in rm.compositions] == [[0, 1], [2, 3]]
    assert rm.edge_counts.tolist() == [2]
    assert rm.edges.tolist() == [[0, 1]]


def test_no_action_tuples_give_an_empty_roadmap():
    lat = np.random.default_rng(0).normal(size=(6, 2))
    rm = build_roadmap(lat, np.arange(6), np.zeros((0, 2), int), np.zeros((0, 4)), directed=False)
    assert rm.centroids.shape == (0, 2) and len(rm.edges) == 0 and rm.n_components() == 0


def test_select_cut_tie_breaks_and_raises_when_nothing_fits():
    assert select_cut(np.array([3, 5, 5, 5]), np.array([9, 2, 1, 1]), 2) == 2
    with pytest.raises(ValueError, match="cmax=1"):
        select_cut(np.array([1, 2]), np.array([3, 4]), 1)


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"cmax": 0}, "cmax"),
        ({"min_node_size": 0}, "min_node_size"),
        ({"cmax": 2.5}, "cmax"),
        ({"metric": ""}, "metric"),
        ({"vote": -1}, "vote"),
        ({"vote": True}, "vote"),
    ],
)
def test_config_validation(kw, word):
    with pytest.raises(ValueError, match=word):
        RoadmapConfig(**kw)


def test_input_validation_names_the_bad_value():
    lat = np.zeros((4, 2))
    lat[:, 0] = np.arange(4)
    ids, pairs, acts = np.arange(4), np.array([[0, 1]]), np.ones((1, 4))
    bad = [
        ((lat[0], ids, pairs, acts), "latents"),
        ((np.where(lat == 1, np.nan, lat), ids, pairs, acts), "latents"),
        ((lat, ids[:3], pairs, acts), "obs_ids"),
        ((lat, np.zeros(4, int), pairs, acts), "obs_ids"),
        ((lat, ids, np.array([[0, 4]]), acts), "pairs"),
        ((lat, ids, np.array([[0, 1.0]]), acts), "pairs"),
        ((lat, ids, pairs, np.ones((2, 4))), "actions"),
        ((lat, ids, pairs, np.full((1, 4), np.inf)), "actions"),
    ]
    for args, word in bad:
        with pytest.raises(ValueError, match=word):
            build_roadmap(*args, directed=False)


def _sample_roadmap(directed: bool = False) -> Roadmap:
    lat, ids, pairs, acts, *_ = clustered_map(3, 5, [3, 2, 4, 3, 2], directed=directed)
    return build_roadmap(
        lat, ids, pairs, acts, directed=directed, config=RoadmapConfig(cmax=2, min_node_size=2)
    )


@pytest.mark.parametrize("directed", [False, True])
def test_arrays_round_trip(directed):
    rm = _sample_roadmap(directed)
    back = Roadmap.from_arrays(rm.to_arrays())
    assert (back.directed, back.cmax, back.threshold) == (rm.directed, rm.cmax, rm.threshold)
    for f in ("centroids", "edges", "edge_actions", "edge_counts"):
        np.testing.assert_array_equal(getattr(back, f), getattr(rm, f))
    assert [c.tolist() for c in back.compositions] == [c.tolist() for c in rm.compositions]
    npz = {k: np.asarray(v) for k, v in rm.to_arrays().items()}  # as np.load would give
    assert Roadmap.from_arrays(npz).edges.tolist() == rm.edges.tolist()
    assert back.vote == rm.vote == RoadmapConfig().vote
    np.testing.assert_array_equal(back.member_latents, rm.member_latents)


def test_the_vote_keeps_each_composed_observation_latent_in_composition_order():
    lat, ids, pairs, acts, *_ = clustered_map(3, 5, [3, 2, 4, 3, 2], directed=False)
    assert not np.array_equal(np.sort(ids), ids)  # observation ids in another order than rows
    rm = build_roadmap(lat, ids, pairs, acts, directed=False, config=RoadmapConfig(cmax=2))
    row_of = {int(o): r for r, o in enumerate(ids)}
    want = np.concatenate([lat[[row_of[int(o)] for o in c]] for c in rm.compositions])
    np.testing.assert_array_equal(rm.member_latents, want.astype(np.float32))
    tree, nodes = rm.voters()
    np.testing.assert_array_equal(tree.data, rm.member_latents.astype(np.float64))
    assert nodes.tolist() == [k for k, c in enumerate(rm.compositions) for _ in c]
    off = build_roadmap(lat, ids, pairs, acts, directed=False, config=RoadmapConfig(cmax=2, vote=0))
    assert off.vote == 0 and off.member_latents is None and off.voters() is None
    d = off.to_arrays()
    assert "vote" not in d and "member_latents" not in d  # as roadmaps written before it
    assert Roadmap.from_arrays(d).voters() is None
    assert "vote" not in RoadmapConfig(vote=0).to_dict()  # their identity is kept
    assert RoadmapConfig(vote=3).to_dict()["vote"] == 3


@pytest.mark.parametrize(
    "value, word",
    [(np.zeros((3, 2), np.float32), "member_latents"), (np.int64(0), "vote")],
)
def test_from_arrays_refuses_a_malformed_vote(value, word):
    d = _sample_roadmap().to_arrays()
    d["vote" if word == "vote" else "member_latents"] = value
    with pytest.raises(ValueError, match=word):
        Roadmap.from_arrays(d)
    d = _sample_roadmap().to_arrays()
    d["member_latents"] = np.full_like(d["member_latents"], np.nan)
    with pytest.raises(ValueError, match="member_latents"):
        Roadmap.from_arrays(d)


@pytest.mark.parametrize(
    "field, value",
    [
        ("edges", None),
        ("edges", np.array([[0, 99]])),
        ("edges", np.zeros((1, 3), int)),
        ("centroids", np.zeros((2, 2), int)),
        ("comp_ptr", np.array([0, 1])),
        ("edge_counts", np.zeros(1, int)),
        ("cmax", 0),
        ("directed", 1.5),
        ("edge_actions", np.zeros((0, 4))),
    ],
)
def test_from_arrays_refuses_malformed(field, value):
    d = _sample_roadmap().to_arrays()
    if value is None:
        del d[field]
    else:
        d[field] = value
    with pytest.raises(ValueError, match=field):
        Roadmap.from_arrays(d)


def test_square_symmetric_codes_are_clustered_as_codes_without_a_warning():
    import warnings

    from scipy.cluster.hierarchy import linkage

    from enslsr.worker.roadmap import compute_linkage

    codes = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 3.0], [2.0, 3.0, 0.0]])  # looks like a D
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        z = compute_linkage(codes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = linkage(codes, method="average", metric="cityblock")  # scipy warns here
    np.testing.assert_array_equal(z, want)


def test_reverse_action_by_swap_or_negation():
    u = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]])
    assert reverse_action(u, "swap").tolist() == [[4.0, 5.0, 6.0, 1.0, 2.0, 3.0]]
    assert reverse_action(u, "negate").tolist() == [(-u[0]).tolist()]
    with pytest.raises(ValueError, match="cannot be walked backwards"):
        reverse_action(u, "none")


def _three_clusters():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    latents = np.concatenate([c + 0.01 * rng.standard_normal((4, 2)) for c in centres])
    return latents, np.arange(12)


@pytest.mark.parametrize("reverse", ["negate", "swap"])
def test_vector_actions_walk_back_their_own_way(reverse):
    latents, ids = _three_clusters()
    pairs = np.array([[4, 0], [8, 4]])  # observation 4 -> 0, 8 -> 4
    u = np.array([[1, 2, 3, 4, 5, 6], [0, 1, 0, 1, 0, 1]], np.float64)
    cfg = RoadmapConfig(cmax=5)
    rm = build_roadmap(
        latents, ids, pairs, u, directed=False, config=cfg, pick_place=False, reverse=reverse
    )
    assert rm.action_dim == 6

    def node(obs: int) -> int:
        return next(k for k, c in enumerate(rm.compositions) if obs in c.tolist())

    np.testing.assert_allclose(rm.step_action(node(4), node(0)), u[0])
    np.testing.assert_allclose(rm.step_action(node(0), node(4)), reverse_action(u[0], reverse))
    back = Roadmap.from_arrays({k: np.asarray(v) for k, v in rm.to_arrays().items()})
    assert back.reverse == reverse
    np.testing.assert_allclose(back.step_action(node(0), node(4)), reverse_action(u[0], reverse))


def test_plain_vectors_are_never_composed():
    latents, ids = _three_clusters()
    pairs = np.array([[0, 4], [4, 8]])
    u = np.array([[0, 0, 1, 0], [1, 0, 2, 0]], np.float64)
    cfg = RoadmapConfig(cmax=5, compose=True)
    composed = build_roadmap(latents, ids, pairs, u, directed=True, config=cfg)
    plain = build_roadmap(latents, ids, pairs, u, directed=True, config=cfg, pick_place=False)
    assert len(plain.edges) == 2 and len(composed.edges) > len(plain.edges)


def test_an_undirected_roadmap_needs_a_way_back():
    latents, ids = _three_clusters()
    with pytest.raises(ValueError, match="reverse"):
        build_roadmap(
            latents, ids, np.array([[0, 4]]), np.ones((1, 3)), directed=False, reverse="none"
        )
