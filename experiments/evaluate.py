"""The paper's evaluation protocol.

1000 start/goal pairs from the holdout set (for a directed task, only pairs whose goal is
reachable). A plan is correct when its first node's state is the start's true state, its
last node's the goal's, and every action maps each node's state to the next under the
task's rules; a node's state is the majority true state of its composition. Reported as
percentages: ``any`` (some returned plan correct), ``all`` (plans returned and every one
correct), ``exists`` (plans returned). True states are read here and nowhere else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from enslsr.errors import ConfigError, check_int
from enslsr.plan import Plan
from enslsr.seeding import make_rng
from enslsr.tasks import Task
from enslsr.worker.workspace import name_of

MAX_DRAWS = 200
LARGER_HOLDOUT = "use a dataset with a larger holdout set (data --holdout, data import --holdout)"


@dataclass(frozen=True)
class Verdicts:
    """Per query: was any plan correct, were all correct (and some returned), any returned."""

    any: np.ndarray
    all: np.ndarray
    exists: np.ndarray

    def summary(self) -> dict:
        n = len(self.any)
        pct = (lambda v: round(100.0 * float(np.mean(v)), 2)) if n else (lambda v: 0.0)
        return {"pairs": n, "any": pct(self.any), "all": pct(self.all), "exists": pct(self.exists)}


def check_pairs(pairs, n_holdout: int) -> np.ndarray:
    """``pairs`` as an (n, 2) int64 array of holdout indices in [0, ``n_holdout``), n >= 1;
    else a ConfigError naming what is wrong (negative indices are not read from the end)."""
    arr = np.asarray(pairs)
    if arr.ndim != 2 or arr.shape[1] != 2 or not len(arr):
        raise ConfigError(f"pairs must be an (n, 2) array with n >= 1, got {arr.shape}", "pairs")
    if arr.dtype.kind not in "iu":
        raise ConfigError(f"pairs must hold integer holdout indices, got {arr.dtype}", "pairs")
    if arr.min() < 0 or arr.max() >= n_holdout:
        raise ConfigError(
            f"pairs must index the {n_holdout} holdout observations (0..{n_holdout - 1}), "
            f"got {arr.min()}..{arr.max()}",
            "pairs",
        )
    return arr.astype(np.int64)


def sample_pairs(task: Task, holdout_states: np.ndarray, n_pairs: int, *, seed: int) -> np.ndarray:
    """``n_pairs`` distinct (start, goal) holdout index pairs, start != goal observation;
    for a directed task only pairs whose goal state is reachable from the start state."""
    check_int("pairs", n_pairs, 1)
    rng = make_rng(seed)
    n = len(holdout_states)
    if n < 2:
        raise ConfigError(
            f"the holdout set has {n} observation(s); a start/goal pair needs at least 2"
        )
    if n_pairs > n * (n - 1):
        raise ConfigError(
            f"pairs must be at most {n * (n - 1)} (the ordered pairs of the {n} holdout "
            f"observations), got {n_pairs}; {LARGER_HOLDOUT}",
            "pairs",
        )
    reach = task.reachability
    if 2 * n_pairs > n * (n - 1):  # most of the pairs: draw from all of them at once
        s, g = np.divmod(rng.permutation(n * n), n)
        ok = s != g
        if task.directed:
            ok &= reach[holdout_states[s], holdout_states[g]]
        if ok.sum() < n_pairs:
            raise ConfigError(
                f"the holdout set of {n} observations has {int(ok.sum())} usable start/goal "
                f"pairs, fewer than {n_pairs}; {LARGER_HOLDOUT}",
                "pairs",
            )
        return np.stack([s[ok], g[ok]], axis=1)[:n_pairs].astype(np.int64)
    chosen: dict[tuple[int, int], None] = {}
    for _ in range(MAX_DRAWS):
        cand = rng.integers(n, size=(4 * n_pairs, 2))
        ok = cand[:, 0] != cand[:, 1]
        if task.directed:
            ok &= reach[holdout_states[cand[:, 0]], holdout_states[cand[:, 1]]]
        for s, g in cand[ok]:
            chosen.setdefault((int(s), int(g)))
            if len(chosen) == n_pairs:
                return np.array(list(chosen), dtype=np.int64)
    raise ConfigError(
        f"the holdout set of {n} observations has fewer than {n_pairs} usable "
        f"start/goal pairs; {LARGER_HOLDOUT}",
        "pairs",
    )


def node_states(compositions: Sequence[np.ndarray], obs_states: np.ndarray) -> np.ndarray:
    """Majority true state of each node's composition (ties: the smallest state id)."""
    out = np.empty(len(compositions), dtype=np.int64)
    for k, comp in enumerate(compositions):
        vals, counts = np.unique(obs_states[np.asarray(comp, dtype=np.int64)], return_counts=True)
        out[k] = vals[np.argmax(counts)]
    return out


def plan_correct(
    task: Task, plan: Plan, states_of_nodes: np.ndarray, start: int, goal: int
) -> bool:
    """Whether ``plan`` takes the start's true state to the goal's under the task's rules."""
    seq = states_of_nodes[list(plan.nodes)]
    if seq[0] != start or seq[-1] != goal:
        return False
    return all(
        task.apply_id(int(s), u) == int(t) for s, t, u in zip(seq[:-1], seq[1:], plan.actions)
    )


FAILURES = ("no plan", "wrong start node", "wrong goal node", "illegal edge", "wrong action")


def plan_failure(
    task: Task, plan: Plan, states_of_nodes: np.ndarray, start: int, goal: int
) -> str | None:
    """Why a plan is wrong (None when it is correct): its first or last node has the wrong
    state, an edge joins states no single legal action connects (a spurious edge from a
    mixed node), or an edge joins neighbouring states but its action does something else."""
    seq = states_of_nodes[list(plan.nodes)]
    if seq[0] != start:
        return "wrong start node"
    if seq[-1] != goal:
        return "wrong goal node"
    for s, t, u in zip(seq[:-1], seq[1:], plan.actions, strict=False):
        if task.apply_id(int(s), u) != int(t):
            return "illegal edge" if int(t) not in task.successors[int(s)] else "wrong action"
    return None


def judge_plan_sets(
    task: Task,
    plan_sets: Sequence[Sequence[tuple[Plan, np.ndarray]]],
    starts: np.ndarray,
    goals: np.ndarray,
) -> Verdicts:
    """Judge each query's output set; every plan comes with its own member's node states."""
    n = len(plan_sets)
    v_any, v_all, v_exists = (np.zeros(n, dtype=bool) for _ in range(3))
    for q, plans in enumerate(plan_sets):
        ok = [plan_correct(task, p, ns, int(starts[q]), int(goals[q])) for p, ns in plans]
        v_exists[q] = bool(ok)
        v_any[q] = any(ok)
        v_all[q] = bool(ok) and all(ok)
    return Verdicts(v_any, v_all, v_exists)


def member_plan_sets(
    slsr, holdout: np.ndarray, pairs: np.ndarray, *, max_plans: int = 100, distinct: bool = True
) -> list[list[Plan]]:
    """Every query's plans from one member; the holdout is encoded once, not per query.
    ``distinct=False`` keeps plans that repeat another's actions (for comparisons)."""
    from enslsr.worker.planner import plan_between_nodes, snap_node

    if len(slsr.roadmap.centroids) == 0:
        return [[] for _ in pairs]
    nodes = [snap_node(slsr.roadmap, zz) for zz in slsr.encode(holdout)]
    cache: dict[tuple[int, int], list[Plan]] = {}
    out = []
    for s, g in pairs:
        key = (nodes[s], nodes[g])
        if key not in cache:
            cache[key] = plan_between_nodes(
                slsr.roadmap,
                *key,
                max_plans=max_plans,
                distinct=distinct,
                cells=bool(getattr(slsr, "grid_actions", False)),
            )
        out.append(cache[key])
    return out


def member_node_states(slsrs: Sequence, obs_states: np.ndarray) -> list[np.ndarray]:
    """Each member's node states (majority true state of each node's composition)."""
    return [node_states(s.roadmap.compositions, obs_states) for s in slsrs]


def node_purity(compositions: Sequence[np.ndarray], obs_states: np.ndarray) -> np.ndarray:
    """Whether all the observations of each node show one state."""
    return np.array([len(np.unique(obs_states[np.asarray(c)])) == 1 for c in compositions])


@dataclass(frozen=True)
class NodeReading:
    """What the reader sees in one member's node images: per node, whether the decoded
    image (and the stored observation, when the S-LSR has them) shows the node's state."""

    decoded: np.ndarray  # (nodes,) bool
    observed: np.ndarray | None  # (nodes,) bool
    pure: np.ndarray  # (nodes,) bool

    def summary(self) -> dict:
        def pct(ok):
            return None if ok is None or not len(ok) else round(100.0 * float(np.mean(ok)), 2)

        return {
            "decoded_readable_nodes": pct(self.decoded),
            "decoded_readable_pure_nodes": pct(self.decoded[self.pure]),
            "observed_readable_pure_nodes": (
                None if self.observed is None else pct(self.observed[self.pure])
            ),
            "pure_nodes": pct(self.pure),
        }


def read_nodes(slsr, ds, states_of_nodes: np.ndarray, reader=None) -> NodeReading | None:
    """Read every node image of ``slsr`` with the task's reader (:mod:`.reader`); None for
    a member that renders no images (a test's oracle)."""
    from enslsr.experiments.reader import reader_for

    if not hasattr(slsr, "decode"):
        return None
    obs_states, _ = ds.states()
    reader = reader or reader_for(ds.task, ds.observations.shape[1])
    n = len(slsr.roadmap.centroids)
    pure = node_purity(slsr.roadmap.compositions, obs_states)
    if n == 0:
        empty = np.zeros(0, dtype=bool)
        return NodeReading(empty, empty, empty)
    decoded = np.concatenate(
        [reader.read(slsr.decode(slsr.roadmap.centroids[k : k + 512])) for k in range(0, n, 512)]
    )
    observed = None
    if getattr(slsr, "node_images", None) is not None:
        observed = reader.read(slsr.node_images) == states_of_nodes
    return NodeReading(decoded == states_of_nodes, observed, pure)


@dataclass
class Quality:
    """Plan quality accumulated over queries: for correct plans, actions beyond the true
    shortest sequence and how much of each visual plan the reader recognises; for all
    plans, how many repeat another plan's actions within one member's answer."""

    plans: int = 0
    duplicates: int = 0
    correct: int = 0
    optimal: int = 0
    extra: int = 0
    nodes: int = 0
    read: int = 0
    observed_nodes: int = 0
    observed_read: int = 0
    queries: int = 0
    queries_optimal: int = 0  # queries with at least one correct plan of optimal length

    def summary(self) -> dict:
        def pct(a, b):
            return round(100.0 * a / b, 2) if b else None

        return {
            "optimal": pct(self.optimal, self.correct),
            "any_optimal": pct(self.queries_optimal, self.queries),
            "extra_actions": round(self.extra / self.correct, 3) if self.correct else None,
            "duplicates": pct(self.duplicates, self.plans),
            "readable": pct(self.read, self.nodes),
            "readable_observed": pct(self.observed_read, self.observed_nodes),
        }


@dataclass(frozen=True)
class PlanFacts:
    """Per candidate plan of one query: correct, extra actions (correct ones), duplicate of
    an earlier plan of its member, node images read correctly (decoded, observed)."""

    ok: np.ndarray
    extra: np.ndarray
    duplicate: np.ndarray
    nodes: np.ndarray
    read: np.ndarray  # -1 where the member renders no images
    observed_read: np.ndarray  # -1 where the member stores no observations


@dataclass
class Grid:
    """Verdicts of many methods on the same queries, filled query by query."""

    n: int
    verdicts: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)  # key -> {reason: failed queries}
    quality: dict = field(default_factory=dict)  # key -> Quality
    readings: list | None = None  # per member: its NodeReading

    def record(self, key, q: int, ok: np.ndarray, facts: PlanFacts | None = None, idx=None):
        if key not in self.verdicts:
            self.verdicts[key] = tuple(np.zeros(self.n, dtype=bool) for _ in range(3))
        v_any, v_all, v_exists = self.verdicts[key]
        v_exists[q] = len(ok) > 0
        v_any[q] = bool(np.any(ok))
        v_all[q] = len(ok) > 0 and bool(np.all(ok))
        if facts is not None:
            qual = self.quality.setdefault(key, Quality())
            good = idx[facts.ok[idx]]
            qual.plans += len(idx)
            qual.duplicates += int(facts.duplicate[idx].sum())
            qual.correct += len(good)
            best = facts.extra[good] == 0
            qual.optimal += int(best.sum())
            qual.queries += 1
            qual.queries_optimal += int(best.any())
            qual.extra += int(facts.extra[good].sum())
            shown = good[facts.read[good] >= 0]
            qual.nodes += int(facts.nodes[shown].sum())
            qual.read += int(facts.read[shown].sum())
            seen = good[facts.observed_read[good] >= 0]
            qual.observed_nodes += int(facts.nodes[seen].sum())
            qual.observed_read += int(facts.observed_read[seen].sum())

    def summary(self, key) -> dict:
        quality = self.quality[key].summary() if key in self.quality else {}
        return {**Verdicts(*self.verdicts[key]).summary(), **quality}

    def explain(self, key, reasons: Sequence[str | None]) -> None:
        """Count a failed query under the commonest reason among its wrong plans."""
        counts = self.failures.setdefault(key, dict.fromkeys(FAILURES, 0))
        wrong = [r for r in reasons if r is not None]
        if not reasons:
            counts["no plan"] += 1
        elif wrong:
            counts[max(FAILURES[1:], key=wrong.count)] += 1


def _facts(task, plan_sets, cands, why, ns, readings, start: int, goal: int) -> PlanFacts:
    """The facts of every candidate; two plans repeat each other when their actions pick
    and place on the same cells, step for step (``task.discretize``)."""
    shortest = int(task.distances[start, goal])
    n = len(cands)
    ok = np.array([w is None for w in why], dtype=bool)
    extra = np.zeros(n, dtype=np.int64)
    dup = np.zeros(n, dtype=bool)
    nodes, read, oread = (np.zeros(n, dtype=np.int64) for _ in range(3))
    seen: set = set()
    for p, (i, j) in enumerate(zip(cands.member.tolist(), cands.index.tolist(), strict=True)):
        plan = plan_sets[i][j]
        extra[p] = len(plan.actions) - shortest
        key = (i, tuple(task.discretize(a) for a in plan.actions))
        dup[p] = key in seen
        seen.add(key)
        idx = list(plan.nodes)
        nodes[p] = len(idx)
        reading = readings[i] if readings else None
        read[p] = int(reading.decoded[idx].sum()) if reading else -1
        obs = reading.observed if reading else None
        oread[p] = -1 if obs is None else int(obs[idx].sum())
    return PlanFacts(ok, extra, dup, nodes, read, oread)


def evaluate_grid(
    slsrs: Sequence,
    ds,
    pairs: np.ndarray,
    *,
    subsets: Sequence[Sequence[int]],
    measures: Sequence[str] = ("s",),
    naive: bool = True,
    max_plans: int = 100,
    progress: bool = False,
    explain: Sequence[Sequence[int]] = (),
    read: bool = True,
    distinct: bool = True,
) -> Grid:
    """Single members, the naive ensemble and ENS-LSR (per similarity measure) over member
    ``subsets`` on the same queries, from one planning pass per member.

    For the subsets in ``explain``, ENS-LSR's failed queries are also counted by reason
    (:func:`plan_failure`, or "no plan") in ``grid.failures``. Plan quality (optimal
    length, extra actions, duplicates, readable node images) is recorded for every key;
    ``read=False`` skips the image reading, ``distinct=False`` lets members answer
    repeated action sequences (the planner's behaviour before it dropped them).

    Keys: ``("single", i)``, ``("naive", subset)``, ``("ensemble", measure, subset)`` with
    ``subset`` a tuple of member positions. Per query every candidate plan is judged once
    and each measure's similarity matrix computed once for all subsets; the scores of a
    subset are Algorithm 1 on its rows and columns (the same function the aggregator runs).
    """
    pairs = check_pairs(pairs, len(ds.holdout))
    check_int("max_plans", max_plans, 1)
    from enslsr.aggregator.selection import (
        Candidates,
        argmax_set,
        scores_from_similarity,
        similarity_matrix,
    )

    obs_states, hold_states = ds.states()
    ns = member_node_states(slsrs, obs_states)
    readings = [read_nodes(s, ds, n) for s, n in zip(slsrs, ns, strict=True)] if read else None
    sets = [
        member_plan_sets(s, ds.holdout, pairs, max_plans=max_plans, distinct=distinct)
        for s in slsrs
    ]
    starts, goals = hold_states[pairs[:, 0]], hold_states[pairs[:, 1]]
    subsets = [tuple(int(i) for i in sub) for sub in subsets]
    explain = {tuple(int(i) for i in sub) for sub in explain}
    grid = Grid(len(pairs), readings=readings)
    queries = range(len(pairs))
    if progress:
        from tqdm import tqdm

        queries = tqdm(queries, desc="queries", unit="q")
    for q in queries:
        plan_sets = [sets[i][q] for i in range(len(slsrs))]
        cands = Candidates.from_plans(plan_sets)
        why = [
            plan_failure(ds.task, plan_sets[i][j], ns[i], int(starts[q]), int(goals[q]))
            for i, j in zip(cands.member.tolist(), cands.index.tolist(), strict=True)
        ]
        facts = _facts(ds.task, plan_sets, cands, why, ns, readings, starts[q], goals[q])
        ok = facts.ok
        for i in range(len(slsrs)):
            idx = np.flatnonzero(cands.member == i)
            grid.record(("single", i), q, ok[idx], facts, idx)
        masks = {sub: np.isin(cands.member, sub) for sub in subsets}
        if naive:
            for sub, mask in masks.items():
                idx = np.flatnonzero(mask)
                grid.record(("naive", sub), q, ok[idx], facts, idx)
        for measure in measures:
            sim = similarity_matrix(cands, measure)
            for sub, mask in masks.items():
                idx = np.flatnonzero(mask)
                scores = scores_from_similarity(sim[np.ix_(idx, idx)], cands.member[idx], measure)
                chosen = idx[argmax_set(scores)]
                grid.record(("ensemble", measure, sub), q, ok[chosen], facts, chosen)
                if sub in explain and measure == "s":
                    grid.explain(("ensemble", measure, sub), [why[p] for p in chosen])
    return grid


def evaluate_single(slsr, ds, pairs: np.ndarray, *, max_plans: int = 100) -> dict:
    """The paper's figures and the plan quality of one S-LSR on ``pairs`` of the dataset's
    holdout set, with how readable its node images are."""
    grid = evaluate_grid(
        [slsr], ds, pairs, subsets=[], naive=False, measures=[], max_plans=max_plans
    )
    return {
        "task": ds.task.name,
        "method": "single",
        "member": name_of(slsr),
        **grid.summary(("single", 0)),
        **(grid.readings[0].summary() if grid.readings and grid.readings[0] else {}),
        "cmax": slsr.roadmap.cmax,
        "nodes": int(len(slsr.roadmap.centroids)),
        "edges": int(len(slsr.roadmap.edges)),
        "training_time_s": slsr.manifest.get("training_time_s"),
    }


def evaluate_ensemble(
    slsrs: Sequence,
    ds,
    pairs: np.ndarray,
    *,
    method: str = "ensemble",
    measure: str = "s",
    max_plans: int = 100,
) -> dict:
    """The paper's figures and the plan quality of the naive ensemble or ENS-LSR over all
    of ``slsrs``."""
    if method not in ("ensemble", "naive"):
        raise ConfigError(f"unknown method {method!r}; choose ensemble or naive", "method")
    sub = tuple(range(len(slsrs)))
    grid = evaluate_grid(
        slsrs,
        ds,
        pairs,
        subsets=[sub],
        measures=[measure] if method == "ensemble" else [],
        naive=method == "naive",
        max_plans=max_plans,
    )
    key = ("ensemble", measure, sub) if method == "ensemble" else ("naive", sub)
    out = {
        "task": ds.task.name,
        "method": method,
        "member": "+".join(name_of(s) for s in slsrs),
        **grid.summary(key),
        "members": len(slsrs),
    }
    if method == "ensemble":
        out["similarity"] = measure
    return out


def _hops(adj) -> np.ndarray:
    from scipy.sparse.csgraph import shortest_path

    return shortest_path(adj, method="D", directed=True, unweighted=True)


def _observed_moves(ds, obs_states: np.ndarray) -> np.ndarray:
    """(n_states, n_states) bool: s -> t where a training tuple shows an action from a view
    of s to a view of t (both ways for an undirected task); never s -> s."""
    from scipy.sparse import csr_matrix

    n = ds.task.n_states
    act = np.asarray(ds.a, dtype=bool)
    src = obs_states[np.asarray(ds.i)[act]]
    dst = obs_states[np.asarray(ds.j)[act]]
    if not ds.directed:
        src, dst = np.concatenate([src, dst]), np.concatenate([dst, src])
    seen = csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n)).toarray() > 0
    seen[np.arange(n), np.arange(n)] = False
    return seen


def episode_coverage(ds, episodes, min_node_size: int) -> dict:
    """What the training data allows a closed loop at best, before any perception error.

    ``reachable``: the share (%) of (start, goal) ``episodes`` (state ids or states) whose
    goal the graph of true states joined by the tuples' observed actions reaches from the
    start, in any number of steps. ``reachable_min_node``: the same on the states with at
    least ``min_node_size`` views (observations). A roadmap whose every node is one pure
    scene keeps a scene's node only when that many of its views fall together, so this is
    what such a roadmap reaches at best, built from all of these tuples (each member sees a
    subset of them). Roadmaps whose nodes mix scenes can exceed it where an action seen in
    one scene is also right in the scenes mixed with it, and the loop replans after every
    step. Also the mean number of views per state and how many states have
    ``min_node_size`` of them. Needs the simulator's true states."""
    from scipy.sparse import csr_matrix

    obs_states, _ = ds.states()
    n = ds.task.n_states
    views = np.bincount(np.asarray(obs_states), minlength=n)
    keep = views >= int(min_node_size)

    def sid(x) -> int:
        return int(x) if np.isscalar(x) else ds.task.state_id(x)

    eps = np.asarray([(sid(s), sid(g)) for s, g in episodes], dtype=np.int64).reshape(-1, 2)
    start, goal = eps[:, 0], eps[:, 1]
    out = {
        "episodes": len(eps),
        "min_node_size": int(min_node_size),
        "views_per_state": round(float(views.mean()), 2),
        "states": n,
        "states_min_node": int(keep.sum()),
    }

    def share(graph: np.ndarray, ends_kept) -> float:
        ok = np.isfinite(_hops(csr_matrix(graph.astype(np.float64)))[start, goal]) & ends_kept
        return round(100.0 * float(np.mean(ok)), 1) if len(eps) else 0.0

    seen = _observed_moves(ds, obs_states)
    out["reachable"] = share(seen, True)
    # only the moves between states with a node, and episodes whose both ends have one
    out["reachable_min_node"] = share(
        seen & keep[:, None] & keep[None, :], keep[start] & keep[goal]
    )
    return out


def _roadmap_moves(ds, obs_states: np.ndarray) -> np.ndarray:
    """(n_states, n_states) bool: the edges of the best roadmap a member can build from the
    tuples, one whose every node is one true scene: the edges and mean actions
    ``worker.roadmap.cut_graph`` gives those nodes, plus the edges ``compose_edges`` infers
    from the actions (the same object picked again where it was placed), both ways for an
    undirected task; never s -> s."""
    from enslsr.worker.roadmap import compose_edges, cut_graph

    n = ds.task.n_states
    act = np.asarray(ds.a, dtype=bool)
    pairs = np.stack([np.asarray(ds.i)[act], np.asarray(ds.j)[act]], axis=1)
    spec = ds.action
    obs_states = np.asarray(obs_states, dtype=np.int64)
    g = cut_graph(
        obs_states,
        pairs,
        np.asarray(ds.u)[act],
        directed=ds.directed,
        min_node_size=1,
        reverse=spec.reverse or "none",
    )
    edges = g.edges
    if spec.pick_place and len(edges):
        more, _ = compose_edges(edges, g.edge_actions, directed=ds.directed)
        edges = np.concatenate([edges, more])
    state = np.unique(obs_states)[g.kept]  # cut_graph numbers the sorted labels
    out = np.zeros((n, n), dtype=bool)
    out[state[edges[:, 0]], state[edges[:, 1]]] = True
    if not ds.directed:
        out[state[edges[:, 1]], state[edges[:, 0]]] = True
    out[np.arange(n), np.arange(n)] = False
    return out


def coverage_bound(ds, pairs: np.ndarray) -> dict:
    """How many of the queries' optimal plans the training data can give at all: on the
    graph of true states joined where a training tuple shows an action (``observed``), a
    query's shortest path has the task's optimal length on ``observed`` % of the pairs. The
    best roadmap built from these tuples, with every node one pure scene, reaches this and
    no more. ``composed``: the same after adding, once, every edge s -> t that one legal
    action makes and two observed transitions s -> u -> t join (what composing two
    pick-and-places of one object can add). ``chained``: the same composition repeated as
    often as the roadmap repeats it (``worker.roadmap.COMPOSE_ROUNDS`` rounds, each on the
    edges of the round before: one object moved up to 2**rounds times in a row), the most
    a pure-node roadmap with composed edges can reach. A state pair one legal action apart
    counts whichever objects the two moves carried, so both are upper bounds. ``roadmap``:
    a roadmap of one node per true scene, its edges, actions and compositions made as a
    member's roadmap makes them (:func:`_roadmap_moves`); it composes only moves of one
    object, so where two look-alike objects make a move of the other one legal too
    (harvesting's bunches of one variety), it can lie below ``chained``. That is the most
    any member's roadmap reaches on these tuples. Needs the simulator's true states."""
    from scipy.sparse import csr_matrix

    from enslsr.worker.roadmap import COMPOSE_ROUNDS

    obs_states, hold_states = ds.states()
    seen = _observed_moves(ds, obs_states)
    one = ds.task.distances == 1

    def compose(graph: np.ndarray) -> np.ndarray:
        return graph | (((graph.astype(np.int64) @ graph.astype(np.int64)) > 0) & one)

    composed = compose(seen)
    chained = composed
    for _ in range(COMPOSE_ROUNDS - 1):
        more = compose(chained)
        if np.array_equal(more, chained):
            break
        chained = more
    start, goal = hold_states[pairs[:, 0]], hold_states[pairs[:, 1]]
    opt = ds.task.distances[start, goal]
    out = {"transitions": int(seen.sum()) // (1 if ds.directed else 2)}
    graphs = (
        ("observed", seen),
        ("composed", composed),
        ("chained", chained),
        ("roadmap", _roadmap_moves(ds, obs_states)),
    )
    for name, graph in graphs:
        hops = _hops(csr_matrix(graph.astype(np.float64)))[start, goal]
        out[f"optimal_{name}"] = round(100.0 * float(np.mean(hops == opt)), 1)
    return out
