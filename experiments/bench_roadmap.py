"""Roadmap build benchmark: our exact one-linkage sweep against the published procedure.

Both builds run on the same latent map in the same process; both count edges and
components with the one shared helper (``worker.roadmap.cut_graph``), so only the search
strategy and the per-evaluation linkage differ.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.cluster.hierarchy import fcluster
from scipy.optimize import minimize_scalar

from enslsr.defaults import DEFAULT_CMAX
from enslsr.errors import ConfigError, check_int
from enslsr.worker.roadmap import RoadmapConfig, build_roadmap, compute_linkage, cut_graph

# the synthetic map's tuples: two points each, and both builds hold the single linkage of
# every point (n^2 / 2 distances; the published one recomputes it at each evaluation),
# so time and memory grow with the square: 2500 (the default) take about half a minute
MAX_TUPLES = 10_000


def check_tuples(n_tuples) -> int:
    """``n_tuples`` if it is a synthetic map's size, 1 to :data:`MAX_TUPLES`; else a
    ConfigError naming ``tuples``."""
    return check_int("tuples", n_tuples, 1, MAX_TUPLES, " (the linkage grows with the square)")


def synthetic_latent_map(
    n_tuples: int = 2500,
    *,
    n_states: int = 288,
    dim: int = 12,
    seed: int = 0,
    action_fraction: float = 0.7,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """A clustered latent map like a trained stacking member (deterministic for the seed).

    ``n_states`` Gaussian centres in [0, 0.5]^dim (L1 distances between centres about 2,
    within a state about 0.07, so the published [0, 3] search range spans every cut), 1% of
    the points noisy outliers. Each tuple is two observations (rows 2t, 2t+1): an action
    tuple joins two states adjacent in a fixed random sparse connected state graph, with one
    action per state pair (pick/place reversed the other way); a no-action tuple joins two
    points of one state. Returns (latents, obs_ids, pairs, actions, directed=False), pairs
    and actions holding the action tuples only.
    """
    check_int("tuples", n_tuples, 1)
    if n_states < 2 or dim < 1 or not 0.0 <= action_fraction <= 1.0:
        raise ValueError("need n_states >= 2, dim >= 1, action_fraction in [0, 1]")
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 0.5, size=(n_states, dim))
    # random spanning tree plus extra random edges: a connected sparse state graph
    perm = rng.permutation(n_states)
    graph = {
        tuple(sorted((int(perm[i]), int(perm[rng.integers(0, i)])))) for i in range(1, n_states)
    }
    while len(graph) < int(1.5 * n_states):
        a, b = rng.choice(n_states, size=2, replace=False)
        graph.add((int(min(a, b)), int(max(a, b))))
    state_edges = np.array(sorted(graph), dtype=np.int64)
    edge_action = rng.integers(0, 3, size=(len(state_edges), 4)).astype(np.float64)
    is_action = rng.random(n_tuples) < action_fraction
    states = np.zeros((n_tuples, 2), dtype=np.int64)
    actions = np.zeros((n_tuples, 4))
    e = rng.integers(0, len(state_edges), size=n_tuples)
    forward = rng.random(n_tuples) < 0.5
    states[:, 0] = np.where(forward, state_edges[e, 0], state_edges[e, 1])
    states[:, 1] = np.where(forward, state_edges[e, 1], state_edges[e, 0])
    actions[:] = np.where(
        forward[:, None],
        edge_action[e],
        np.concatenate([edge_action[e, 2:], edge_action[e, :2]], axis=1),
    )
    same = rng.integers(0, n_states, size=n_tuples)
    states[~is_action] = same[~is_action, None]
    point_state = states.reshape(-1)
    noise = rng.normal(0.0, 0.005, size=(len(point_state), dim))
    outlier = rng.random(len(point_state)) < 0.01
    noise[outlier] *= 12.0
    latents = (centres[point_state] + noise).astype(np.float32)
    obs_ids = np.arange(len(point_state), dtype=np.int64)
    rows = np.flatnonzero(is_action)
    pairs = np.stack([2 * rows, 2 * rows + 1], axis=1).astype(np.int64)
    return latents, obs_ids, pairs, actions[rows].astype(np.float32), False


def published_build(
    latents: np.ndarray,
    obs_ids: np.ndarray,
    pairs: np.ndarray,
    actions: np.ndarray,
    *,
    directed: bool,
    cmax: int,
    min_node_size: int,
) -> dict:
    """The published threshold search: a bounded scalar minimiser over x in [0, 3] of
    -(edges at x), +inf above cmax components, with the linkage recomputed at every
    evaluation, then the graph at the result. [0, 3] is kept as published although it is
    only meaningful for their latent scale (our synthetic map is scaled to match).
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    evaluations = 0

    def graph_at(x: float):
        z = compute_linkage(latents)
        return cut_graph(
            fcluster(z, x, "distance"),
            pairs,
            actions,
            directed=directed,
            min_node_size=min_node_size,
        )

    def objective(x: float) -> float:
        nonlocal evaluations
        evaluations += 1
        g = graph_at(float(x))
        return np.inf if g.n_components > cmax else -float(len(g.edges))

    with np.errstate(invalid="ignore"):  # inf plateaus give Brent's parabola NaN steps
        res = minimize_scalar(objective, bounds=(0.0, 3.0), method="bounded")
    g = graph_at(float(res.x))
    return {
        "threshold": float(res.x),
        "edges": len(g.edges),
        "components": g.n_components,
        "evaluations": evaluations,
    }


def run_bench(
    latents: np.ndarray | None = None,
    obs_ids: np.ndarray | None = None,
    pairs: np.ndarray | None = None,
    actions: np.ndarray | None = None,
    *,
    directed: bool = False,
    n_tuples: int = 2500,
    cmax: int = DEFAULT_CMAX,
    min_node_size: int = 1,
    seed: int = 0,
) -> dict:
    """Time our build and the published build on one map (synthetic unless latents given)."""
    source = "member"
    config = RoadmapConfig(  # checks cmax and min_node_size before the map is made
        cmax=cmax, min_node_size=min_node_size, compose=False, merge_evidence=False
    )
    if latents is None:
        check_tuples(n_tuples)
        latents, obs_ids, pairs, actions, directed = synthetic_latent_map(n_tuples, seed=seed)
        source = "synthetic"
    elif obs_ids is None or pairs is None or actions is None:
        raise ValueError("with latents, obs_ids, pairs and actions must be given too")
    t0 = time.perf_counter()
    ours = build_roadmap(
        latents,
        obs_ids,
        pairs,
        actions,
        directed=directed,
        config=config,
    )
    t1 = time.perf_counter()
    published = published_build(
        latents, obs_ids, pairs, actions, directed=directed, cmax=cmax, min_node_size=min_node_size
    )
    t2 = time.perf_counter()
    ours_s, published_s = t1 - t0, t2 - t1
    return {
        "ours_s": ours_s,
        "published_s": published_s,
        "ratio": published_s / ours_s if ours_s > 0 else float("inf"),
        "edges_ours": int(len(ours.edges)),
        "edges_published": int(published["edges"]),
        "components_ours": int(ours.n_components()),
        "cmax": int(cmax),
        "source": source,
        "points": int(len(latents)),
        "evaluations_published": int(published["evaluations"]),
    }


DEFAULT_MODELS = Path("runs/stacking/ens")  # the q1 ensemble (results/run_experiments.sh)


def member_latent_map(models: str | Path | None = None):
    """The latent map of a cached trained stacking member (2500 tuples), or None.

    Returns (latents, obs_ids, pairs, actions, directed) like ``synthetic_latent_map``.
    """
    from enslsr.worker import workspace
    from enslsr.worker.slsr import SLSR, load_mapping

    models = Path(models) if models is not None else DEFAULT_MODELS
    try:
        members = workspace.trained_members(models)
        ds = workspace.dataset_for(models) if members else None
    except ConfigError:
        return None
    if ds is None or ds.task.name != "stacking" or ds.n_tuples != 2500:
        return None
    model, manifest = load_mapping(workspace.mapping_path(models, members[0]))
    latents = SLSR(model, None, manifest).encode(ds.observations)  # type: ignore[arg-type]
    act = ds.a.astype(bool)
    return (
        latents,
        np.arange(len(latents), dtype=np.int64),
        np.stack([ds.i[act], ds.j[act]], axis=1),
        ds.u[act],
        False,
    )
