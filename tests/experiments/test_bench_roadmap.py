"""Roadmap benchmark on a small synthetic map: keys and consistency, no timing claims."""

from __future__ import annotations

import json

import numpy as np

from enslsr.cli import main
from enslsr.experiments.bench_roadmap import published_build, run_bench, synthetic_latent_map
from enslsr.worker.roadmap import RoadmapConfig, build_roadmap

KEYS = {
    "ours_s",
    "published_s",
    "ratio",
    "edges_ours",
    "edges_published",
    "components_ours",
    "cmax",
    "source",
    "points",
    "evaluations_published",
}


def test_synthetic_map_is_deterministic_and_well_formed():
    a = synthetic_latent_map(300, seed=4)
    b = synthetic_latent_map(300, seed=4)
    lat, ids, pairs, acts, directed = a
    for x, y in zip(a[:4], b[:4], strict=True):
        np.testing.assert_array_equal(x, y)
    assert directed is False
    assert lat.shape == (600, 12) and ids.tolist() == list(range(600))
    assert pairs.shape[1] == 2 and acts.shape == (len(pairs), 4)
    assert np.all(pairs[:, 1] == pairs[:, 0] + 1) and np.all(pairs[:, 0] % 2 == 0)
    assert 0.5 < len(pairs) / 300 < 0.9
    assert not np.array_equal(synthetic_latent_map(300, seed=5)[0], lat)


def test_run_bench_small_map_is_consistent():
    r = run_bench(n_tuples=300, cmax=20)
    assert set(r) == KEYS
    assert r["source"] == "synthetic" and r["points"] == 600 and r["cmax"] == 20
    assert r["ours_s"] > 0 and r["published_s"] > 0
    assert abs(r["ratio"] - r["published_s"] / r["ours_s"]) < 1e-9
    assert r["components_ours"] <= 20
    assert r["edges_ours"] >= r["edges_published"]  # exact optimum vs a bounded search
    assert r["evaluations_published"] >= 5


def test_run_bench_on_given_latents_and_published_build():
    lat, ids, pairs, acts, _ = synthetic_latent_map(150, n_states=20, seed=1)
    r = run_bench(lat, ids, pairs, acts, directed=True, cmax=3)
    assert r["source"] == "member" and r["points"] == 300
    ours = build_roadmap(
        lat,
        ids,
        pairs,
        acts,
        directed=True,
        config=RoadmapConfig(cmax=3, compose=False, merge_evidence=False),
    )
    assert r["edges_ours"] == len(ours.edges)
    pub = published_build(lat, ids, pairs, acts, directed=True, cmax=3, min_node_size=1)
    assert set(pub) == {"threshold", "edges", "components", "evaluations"}
    assert 0.0 <= pub["threshold"] <= 3.0 and pub["edges"] == r["edges_published"]


def test_the_command_prints_json(capsys):
    assert (
        main(["bench", "roadmap", "--synthetic", "--tuples", "100", "--cmax", "5", "--json"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert set(out) == KEYS and out["cmax"] == 5
