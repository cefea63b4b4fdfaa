"""Ensemble evaluation on oracle-like members: the grid agrees with the selection function,
and agreement filters out a corrupted member."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.aggregator.ensemble import select_plans
from enslsr.errors import ConfigError
from enslsr.experiments.evaluate import (
    evaluate_ensemble,
    evaluate_grid,
    member_plan_sets,
    node_states,
    plan_correct,
    sample_pairs,
)
from enslsr.tasks import dataset as D
from enslsr.worker.roadmap import RoadmapConfig, build_roadmap


class OracleMember:
    """An S-LSR stand-in whose encoder is a per-state code (plus noise); ``swap`` corrupts
    its latent space by giving pairs of states each other's codes in the roadmap only."""

    def __init__(self, ds, seed: int, swap: bool = False, cmax: int = 20):
        obs_states, self._hold = ds.states()
        rng = np.random.default_rng(seed)
        code = rng.normal(size=(ds.task.n_states, 8)) * 3
        self._zh = code[self._hold] + rng.normal(0, 1e-3, (len(self._hold), 8))
        z = code[obs_states] + rng.normal(0, 1e-3, (len(obs_states), 8))
        if swap:  # a third of the training observations sit at another state's code
            bad = rng.random(len(z)) < 0.3
            z[bad] = code[rng.integers(ds.task.n_states, size=int(bad.sum()))]
        act = ds.a.astype(bool)
        self.roadmap = build_roadmap(
            z,
            np.arange(len(z)),
            np.stack([ds.i[act], ds.j[act]], axis=1),
            ds.u[act],
            directed=ds.task.directed,
            config=RoadmapConfig(cmax=cmax),
        )
        self.manifest = {"member": seed}

    def encode(self, images):
        assert len(images) == len(self._zh)
        return self._zh


@pytest.fixture(scope="module")
def setup():
    ds = D.generate("stacking", 1200, 150, seed=0, size=16, action_fraction=0.9)
    members = [OracleMember(ds, k) for k in (1, 2, 4)] + [OracleMember(ds, 3, swap=True)]
    _, hold = ds.states()
    pairs = sample_pairs(ds.task, hold, 120, seed=0)
    return ds, members, pairs


def test_grid_ensemble_is_the_selection_function(setup):
    ds, members, pairs = setup
    obs_states, hold = ds.states()
    grid = evaluate_grid(members, ds, pairs, subsets=[(0, 1, 2, 3), (0, 3)], measures=["s", "sn"])
    sets = [member_plan_sets(m, ds.holdout, pairs) for m in members]
    ns = [node_states(m.roadmap.compositions, obs_states) for m in members]
    for sub in [(0, 1, 2, 3), (0, 3)]:
        for measure in ["s", "sn"]:
            ok_all = []
            for q, (s, g) in enumerate(pairs):
                names = [str(i) for i in sub]
                chosen = select_plans(names, [sets[i][q] for i in sub], measure=measure)
                ok = [
                    plan_correct(ds.task, c.plan, ns[int(c.member)], hold[s], hold[g])
                    for c in chosen
                ]
                ok_all.append(bool(ok) and all(ok))
            got = grid.summary(("ensemble", measure, sub))["all"]
            assert got == pytest.approx(100 * np.mean(ok_all), abs=0.01)


def test_agreement_beats_the_corrupted_member_and_the_naive_union(setup):
    ds, members, pairs = setup
    everyone = (0, 1, 2, 3)
    grid = evaluate_grid(members, ds, pairs, subsets=[everyone])
    single = [grid.summary(("single", i))["all"] for i in everyone]
    ens = grid.summary(("ensemble", "s", everyone))["all"]
    naive = grid.summary(("naive", everyone))["all"]
    assert single[3] < min(single[:3]) - 50  # the corruption hurts
    # the union keeps the corrupted member's wrong plans, agreement drops them
    assert ens >= min(single[:3]) and ens > naive + 3


def test_evaluate_ensemble_keys_and_methods(setup):
    ds, members, pairs = setup
    res = evaluate_ensemble(members, ds, pairs, method="ensemble")
    assert {"task", "method", "member", "pairs", "any", "all", "exists"} <= set(res)
    assert res["method"] == "ensemble" and res["similarity"] == "s" and res["pairs"] == 120
    naive = evaluate_ensemble(members, ds, pairs, method="naive")
    assert naive["method"] == "naive" and naive["exists"] >= res["exists"]
    with pytest.raises(ConfigError, match="bogus"):
        evaluate_ensemble(members, ds, pairs, method="bogus")


def test_failures_are_explained_per_query(setup):
    ds, members, pairs = setup
    everyone = (0, 1, 2, 3)
    grid = evaluate_grid(members, ds, pairs, subsets=[everyone], explain=[everyone])
    counts = grid.failures[("ensemble", "s", everyone)]
    failed = round(len(pairs) * (1 - grid.summary(("ensemble", "s", everyone))["all"] / 100))
    assert sum(counts.values()) == failed


def test_plan_quality_matches_a_direct_count(setup):
    """optimal / extra_actions / duplicates of a single member, counted by hand."""
    ds, members, pairs = setup
    obs_states, hold = ds.states()
    grid = evaluate_grid(members[:1], ds, pairs, subsets=[], naive=False, measures=[])
    sets = member_plan_sets(members[0], ds.holdout, pairs)
    ns = node_states(members[0].roadmap.compositions, obs_states)
    correct = optimal = extra = plans = dups = queries_optimal = 0
    for (s, g), ps in zip(pairs, sets):
        seen, any_optimal = set(), False
        for p in ps:
            plans += 1
            key = tuple(ds.task.discretize(a) for a in p.actions)
            dups += key in seen
            seen.add(key)
            if plan_correct(ds.task, p, ns, hold[s], hold[g]):
                correct += 1
                e = len(p.actions) - ds.task.distances[hold[s], hold[g]]
                optimal += e == 0
                extra += e
                any_optimal |= bool(e == 0)
        queries_optimal += any_optimal
    got = grid.summary(("single", 0))
    assert correct > 50
    assert got["optimal"] == pytest.approx(100 * optimal / correct, abs=0.01)
    assert got["extra_actions"] == pytest.approx(extra / correct, abs=1e-3)
    assert got["any_optimal"] == pytest.approx(100 * queries_optimal / len(pairs), abs=0.01)
    assert got["duplicates"] == pytest.approx(100 * dups / plans, abs=0.01) and dups == 0
    assert got["readable"] is None  # the oracle renders no images
