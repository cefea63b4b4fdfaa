"""Judging plans from state labels: evaluation of datasets without a simulated task's rules.

An imported dataset with state labels (a ``states.csv``, or the pickle's state fields)
knows which labelled scene each observation shows and, from its action tuples, which
label-to-label transitions the data contains: a tuple with ``a = 1`` whose first image
has label s and second label t is a transition s -> t (for an undirected dataset t -> s
as well). A plan is **correct** when its first node's label is the start's, its last
node's the goal's, and each step goes from one node's label to the next node's along a
transition seen in the data; a node's label is the majority label of its composition, as
for the simulated tasks (:func:`experiments.evaluate.node_states`). The actions are not
judged: labels say nothing about them.

Start/goal pairs are drawn as for the simulated tasks (:func:`experiments.evaluate.
sample_pairs`), keeping only pairs whose goal label can be reached from the start's along
seen transitions (no plan could be correct for the others). ``% any / % all / % exists``
mean what they mean there.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace

import numpy as np

from enslsr.errors import ConfigError
from enslsr.experiments.evaluate import (
    Verdicts,
    member_node_states,
    member_plan_sets,
    sample_pairs,
)
from enslsr.plan import Plan
from enslsr.worker.workspace import name_of


@dataclass(frozen=True)
class LabelRules:
    """The transitions between state labels that a dataset's action tuples show."""

    seen: np.ndarray  # (L, L) bool: some action tuple goes from label s to label t
    directed: bool

    @classmethod
    def from_dataset(cls, ds) -> LabelRules:
        obs, hold = ds.states()
        n = int(max(obs.max(initial=-1), hold.max(initial=-1))) + 1
        act = ds.a.astype(bool)
        s, t = obs[ds.i[act]], obs[ds.j[act]]
        seen = np.zeros((n, n), dtype=bool)
        seen[s, t] = True
        if not ds.directed:
            seen[t, s] = True
        return cls(seen, bool(ds.directed))

    @property
    def n_labels(self) -> int:
        return len(self.seen)

    @cached_property
    def distances(self) -> np.ndarray:
        """D[s, g]: the fewest seen transitions from label s to label g (-1: none)."""
        n = self.n_labels
        succ = [np.flatnonzero(row).tolist() for row in self.seen]
        dist = np.full((n, n), -1, dtype=np.int32)
        for s in range(n):
            dist[s, s] = 0
            todo = deque([s])
            while todo:
                u = todo.popleft()
                for v in succ[u]:
                    if dist[s, v] < 0:
                        dist[s, v] = dist[s, u] + 1
                        todo.append(v)
        return dist

    @property
    def reachability(self) -> np.ndarray:
        return self.distances >= 0

    def correct(self, plan: Plan, node_labels: np.ndarray, start: int, goal: int) -> bool:
        """Whether ``plan`` goes from the start's label to the goal's along seen transitions."""
        seq = node_labels[list(plan.nodes)]
        if seq[0] != start or seq[-1] != goal:
            return False
        return bool(np.all(self.seen[seq[:-1], seq[1:]])) if len(seq) > 1 else True


def sample_label_pairs(rules: LabelRules, hold_labels: np.ndarray, n_pairs: int, *, seed: int):
    """``n_pairs`` distinct holdout (start, goal) pairs whose goal label is reachable."""
    view = SimpleNamespace(reachability=rules.reachability, directed=True)
    return sample_pairs(view, hold_labels, n_pairs, seed=seed)


def evaluate_labels(
    slsrs: Sequence,
    ds,
    pairs: np.ndarray,
    *,
    method: str = "single",
    measure: str = "s",
    max_plans: int = 100,
) -> list[dict]:
    """The paper's figures judged from the labels: one row per S-LSR (``single``) or one
    for the naive ensemble or ENS-LSR over all of ``slsrs`` (the aggregator's selection)."""
    from enslsr.aggregator.ensemble import select_plans

    if method not in ("single", "naive", "ensemble"):
        raise ConfigError(f"unknown method {method!r}; choose single, naive or ensemble", "method")
    rules = LabelRules.from_dataset(ds)
    obs, hold = ds.states()
    ns = member_node_states(slsrs, obs)
    sets = [member_plan_sets(s, ds.holdout, pairs, max_plans=max_plans) for s in slsrs]
    starts, goals = hold[pairs[:, 0]], hold[pairs[:, 1]]
    names = [name_of(s) for s in slsrs]

    def verdicts(judged: list[list[bool]]) -> dict:
        ok_any = np.array([any(v) for v in judged], dtype=bool)
        ok_all = np.array([bool(v) and all(v) for v in judged], dtype=bool)
        exists = np.array([bool(v) for v in judged], dtype=bool)
        return Verdicts(ok_any, ok_all, exists).summary()

    def row(member: str, judged, **extra) -> dict:
        return {"task": ds.name, "method": method, "member": member, "judge": "labels"} | (
            verdicts(judged) | extra
        )

    if method == "single":
        return [
            row(
                names[m],
                [
                    [rules.correct(p, ns[m], int(starts[q]), int(goals[q])) for p in sets[m][q]]
                    for q in range(len(pairs))
                ],
                cmax=s.roadmap.cmax,
                nodes=int(len(s.roadmap.centroids)),
                edges=int(len(s.roadmap.edges)),
            )
            for m, s in enumerate(slsrs)
        ]
    index = {n: k for k, n in enumerate(names)}
    judged = []
    for q in range(len(pairs)):
        chosen = select_plans(
            names, [sets[m][q] for m in range(len(slsrs))], method=method, measure=measure
        )
        judged.append(
            [
                rules.correct(c.plan, ns[index[c.member]], int(starts[q]), int(goals[q]))
                for c in chosen
            ]
        )
    extra = {"members": len(slsrs)} | ({"similarity": measure} if method == "ensemble" else {})
    return [row("+".join(names), judged, **extra)]
