"""Selection benchmark: our vectorised Algorithm 1 against a direct loop transcription.

``enslsr bench select --json`` builds realistic candidates (m members x plans per member,
plan lengths and node compositions drawn like those of trained stacking roadmaps: each
member clusters the same observations of a hidden state chain differently, and a share of
its plans take a wrong turn), runs both implementations on the same candidates in one run,
and reports their times, ratio and whether they select the same plans.

The loop transcription compares every candidate with every other member's, so its time
grows with the square of members x plans (10 x 50: about 10 s on one core; 30 x 50:
about 2 minutes): the bench refuses more than :data:`MAX_MEMBERS` members,
:data:`MAX_PLANS` plans per member, :data:`MAX_CANDIDATES` candidates in all and
:data:`MAX_REPEATS` repeats; it needs 2 members at least (Algorithm 1 scores a plan
against the other members' plans: with one, every score is 0).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from enslsr.aggregator.selection import TIE_TOL, select
from enslsr.errors import ConfigError, check_int
from enslsr.seeding import make_rng

MAX_MEMBERS = 50  # Algorithm 1 on tens of members (the paper's ensemble: 30)
MAX_PLANS = 100
MAX_CANDIDATES = 2500  # members x plans: the loop's time grows with its square
MAX_REPEATS = 100


def algorithm1_loop(plan_sets) -> list[tuple[int, int]]:
    """Algorithm 1 line by line: Python loops, sets for compositions, s = s^u + s^n."""

    def preprocess_actions(p):
        return [float(x) for x in np.asarray(p.actions, dtype=np.float64).ravel()]

    def preprocess_nodes(p):
        out = set()
        for comp in p.compositions:
            out.update(int(x) for x in np.asarray(comp).ravel())
        return out

    def action_sim(a, b):
        n = max(len(a), len(b))
        a = a + [0.0] * (n - len(a))
        b = b + [0.0] * (n - len(b))
        na = math.sqrt(sum(x * x for x in a))
        nb = math.sqrt(sum(x * x for x in b))
        if na == 0 or nb == 0:
            cos = 1.0 if na == nb else 0.0
        else:
            cos = max(-1.0, min(1.0, sum(x * y for x, y in zip(a, b, strict=True)) / (na * nb)))
        return 0.5 * (1.0 + cos)

    def node_sim(a, b):
        union = len(a | b)
        return len(a & b) / union if union else 0.0

    scores = {}
    for i, plans_i in enumerate(plan_sets):
        for j, p in enumerate(plans_i):
            au, an = preprocess_actions(p), preprocess_nodes(p)
            c = 0.0
            for k, plans_k in enumerate(plan_sets):
                if k == i or not plans_k:
                    continue
                s = []
                for q in plans_k:
                    bu, bn = preprocess_actions(q), preprocess_nodes(q)
                    s.append(action_sim(au, bu) + node_sim(an, bn))
                c += max(s)
            scores[(i, j)] = c
    if not scores:
        return []
    top = max(scores.values())
    return [key for key, v in scores.items() if v >= top - TIE_TOL]


@dataclass(frozen=True)
class _Plan:
    actions: np.ndarray
    compositions: tuple


def synthetic_candidates(
    *, members: int = 10, plans: int = 50, states: int = 288, obs_per_state: int = 17, seed: int = 0
) -> list[list[_Plan]]:
    """Candidate sets shaped like real ones (see the module docstring)."""
    rng = make_rng(seed)
    obs = rng.permutation(states * obs_per_state).reshape(states, obs_per_state)
    action_of = rng.integers(0, 3, size=(states, states, 4)).astype(np.float32)
    true_len = int(rng.integers(3, 9))
    route = rng.choice(states, size=true_len + 1, replace=False)
    out = []
    for _ in range(members):
        # this member's clustering: each state split into 1-3 nodes
        nodes_of = []
        for s in range(states):
            cuts = np.sort(rng.choice(np.arange(1, obs_per_state), int(rng.integers(0, 3)), False))
            nodes_of.append(np.split(obs[s], cuts))
        member_plans = []
        for _ in range(plans):
            path = list(route)
            if rng.random() < 0.3:  # a wrong turn: detour or shortcut through other states
                k = int(rng.integers(1, len(path) - 1)) if len(path) > 2 else 1
                path[k:k] = rng.choice(states, size=int(rng.integers(0, 3)), replace=False).tolist()
            comps = tuple(nodes_of[s][int(rng.integers(len(nodes_of[s])))] for s in path)
            acts = np.array([action_of[a, b] for a, b in zip(path, path[1:], strict=False)])
            acts = acts + rng.normal(0, 0.05, acts.shape).astype(np.float32)
            member_plans.append(_Plan(acts.reshape(-1, 4), comps))
        out.append(member_plans)
    return out


def check_settings(members: int, plans: int, repeats: int) -> None:
    """Refuse counts the bench cannot use (see the module docstring): a ConfigError
    naming the setting."""
    check_int("members", members, 2, MAX_MEMBERS)
    check_int("plans", plans, 1, MAX_PLANS)
    check_int("repeats", repeats, 1, MAX_REPEATS)
    if members * plans > MAX_CANDIDATES:
        raise ConfigError(
            f"plans {plans} with {members} members is {members * plans} candidates, over "
            f"the bound of {MAX_CANDIDATES} (the loop's time grows with the square)",
            "plans",
        )


def run_bench(*, members: int = 10, plans: int = 50, repeats: int = 5, seed: int = 0) -> dict:
    check_settings(members, plans, repeats)
    cands = synthetic_candidates(members=members, plans=plans, seed=seed)
    ours = []
    for _ in range(repeats):
        t = time.perf_counter()
        sel = select(cands)
        ours.append(time.perf_counter() - t)
    t = time.perf_counter()
    ref = algorithm1_loop(cands)
    loop_s = time.perf_counter() - t
    ours_s = float(np.median(ours))
    return {
        "members": members,
        "plans_per_member": plans,
        "ours_ms": round(1000 * ours_s, 3),
        "loop_ms": round(1000 * loop_s, 3),
        "ratio": round(loop_s / ours_s, 1),
        "identical": sorted(sel.selected) == sorted(ref),
        "selected": len(sel.selected),
    }
