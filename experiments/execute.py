"""Closed-loop execution, the paper's folding protocol: observe, plan, act, observe again.

Each step of an episode asks a planner for the selected plans from the current observation
to the goal image, draws one of them at random (seeded), maps its first latent action to
the environment's action (``Task.discretize``) and executes it. An episode stops when the
drawn plan has no action left (the current observation and the goal fall in the same node:
``reached``), when no plan comes back (``no plan``), when the agreement stays below the
required minimum (``no confident plan``), when the planner keeps failing (``no answer``),
or after ``max_steps`` actions (``max steps``). Success means the true final state equals
the goal state, whatever the reason for stopping.

An episode's record (JSON-ready): ``success``, ``stop``, ``steps`` (actions executed),
``queries`` and ``replans`` (queries after the first, second looks included),
``plan_switches`` (steps whose drawn plan was not the rest of the previous one), the
executed ``actions`` with their ``legal`` flags and the ``members`` whose plans were drawn,
``illegal`` / ``illegal_actions``, ``detours`` (legal actions that did not bring the true
goal distance down), ``dead_ends`` (legal actions after which the goal is unreachable),
``plan_failures`` / ``wrong_plans`` (with the members' true observation states: why each
executed plan was wrong by the open-loop evaluation's criterion, None when correct; the
count of wrong ones), ``distances`` (true distance to the goal before each
action and after the last), ``false_stop`` (stopped as reached away from the goal), and per
query ``latency_ms``, ``agreement``, ``answered`` and ``missing`` (member counts) and the
codes of failed queries (``query_errors``).

Planners: :class:`InProcessPlanner` (one S-LSR, or the ensemble / the naive union of
several, in this process) and :class:`RemotePlanner` (the ensemble over Zenoh through a
:class:`~enslsr.client.api.Client` handed in). This module never imports Zenoh.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from enslsr.errors import ConfigError, RemoteError, TransportError, check_int
from enslsr.plan import SelectedPlan
from enslsr.seeding import check_seed, make_rng
from enslsr.wire.limits import DEFAULT_MAX_PLANS, MAX_AVOID

REACHED, NO_PLAN, NOT_CONFIDENT = "reached", "no plan", "no confident plan"
NO_ANSWER, MAX_STEPS = "no answer", "max steps"
STOPS = (REACHED, NO_PLAN, NOT_CONFIDENT, NO_ANSWER, MAX_STEPS)
LOOP_METHODS = ("ensemble", "naive", "single")
DEFAULT_MAX_STEPS = 20


@dataclass(frozen=True)
class Answer:
    """What a planner said for one observation: the selected plans, their agreement, and
    which members answered or were missing (remote planners)."""

    plans: list[SelectedPlan]
    agreement: float | None
    answered: tuple[str, ...] = ()
    missing: tuple[str, ...] = ()


class Planner(Protocol):
    name: str

    def __call__(self, observation: np.ndarray, goal: np.ndarray, avoid_first=()) -> Answer: ...


class InProcessPlanner:
    """S-LSRs planning in this process: ``method`` ``ensemble`` (Algorithm 1), ``naive``
    (every plan of every member) or ``single`` (exactly one S-LSR, all of its plans),
    members ordered by id as the aggregator orders them. The same answer as
    :func:`aggregator.ensemble.plan_choice`, with each observation encoded once per mapping
    module (S-LSRs that share one share its latent codes). Answers are memoised by image
    content (``cache`` entries), so repeated runs of the same seeded episodes plan each
    observation once."""

    def __init__(
        self,
        slsrs: Sequence,
        method: str = "ensemble",
        *,
        max_plans: int = DEFAULT_MAX_PLANS,
        cache: int = 4096,
    ) -> None:
        from enslsr.worker.workspace import member_names, name_of

        if method not in LOOP_METHODS:
            raise ConfigError(f"unknown method {method!r}; choose one of {LOOP_METHODS}", "method")
        if not slsrs:
            raise ConfigError("no S-LSRs to plan with", "slsr")
        if method == "single" and len(slsrs) != 1:
            raise ConfigError(f"method single plans with one S-LSR, got {len(slsrs)}", "slsr")
        # ordered by member id, as the aggregator orders them, so both draw the same plans
        self.slsrs = sorted(slsrs, key=name_of)
        self.method = method
        self.max_plans = check_int("max_plans", max_plans, 1)
        self.names = member_names(self.slsrs)
        self.name = self.names[0] if method == "single" else f"{method}-{len(self.slsrs)}"
        self._cache: OrderedDict[bytes, Answer] = OrderedDict()
        self._cache_size = check_int("cache", cache, 0)

    def __call__(self, observation: np.ndarray, goal: np.ndarray, avoid_first=()) -> Answer:
        from enslsr.aggregator.ensemble import choose
        from enslsr.worker.slsr import LatentCodes

        key = hashlib.sha1(np.ascontiguousarray(observation).tobytes())
        key.update(np.ascontiguousarray(goal).tobytes())
        key.update(repr([list(map(float, a)) for a in avoid_first]).encode())
        k = key.digest()
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        method = "ensemble" if self.method == "single" else self.method
        codes = LatentCodes(size=1)  # S-LSRs sharing a mapping module encode once
        sets = [
            s.plan(observation, goal, images=False, max_plans=self.max_plans, codes=codes)
            for s in self.slsrs
        ]
        choice = choose(self.names, sets, method=method, avoid_first=avoid_first)
        out = Answer(choice.plans, choice.agreement, tuple(self.names))
        self._cache[k] = out
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return out

    def images(self, chosen: SelectedPlan) -> np.ndarray:
        """The decoded images of a plan one of these S-LSRs proposed."""
        return self.slsrs[self.names.index(chosen.member)].decode(chosen.plan.latents)


class RemotePlanner:
    """The ensemble over Zenoh: ``client`` is an open :class:`~enslsr.client.api.Client`."""

    def __init__(
        self,
        client,
        method: str = "ensemble",
        *,
        deadline: float = 2.0,
        max_plans: int = DEFAULT_MAX_PLANS,
        images: bool = False,
    ) -> None:
        if method not in ("ensemble", "naive"):
            raise ConfigError(f"method {method!r} is not served over Zenoh; use ensemble or naive")
        self.client, self.method, self.deadline = client, method, deadline
        self.max_plans, self.with_images = max_plans, images
        self.name = f"zenoh-{method}"

    def __call__(self, observation: np.ndarray, goal: np.ndarray, avoid_first=()) -> Answer:
        reply = self.client.plan(
            observation,
            goal,
            deadline=self.deadline,
            max_plans=self.max_plans,
            images=self.with_images,
            method=self.method,
            avoid_first=avoid_first,
        )
        return Answer(reply.plans, reply.agreement, tuple(reply.answered), tuple(reply.missing))

    def images(self, chosen: SelectedPlan) -> np.ndarray | None:
        return chosen.plan.images


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the loop; every value has a default."""

    max_steps: int = DEFAULT_MAX_STEPS  # actions executed at most
    min_agreement: float = 0.0  # below it a step looks again, then stops (0: never)
    confidence_retries: int = 2  # fresh observations taken when the agreement is too low
    query_retries: int = 2  # fresh observations taken when the planner fails
    # no plan may begin with one of the last ``no_repeat`` pick-and-places executed (0: off)
    no_repeat: int = 0

    def key(self) -> dict:
        """The settings as a cache key: ``no_repeat`` only when on, so episode records
        cached before the option existed keep matching the loop that made them."""
        d = asdict(self)
        if not d["no_repeat"]:
            del d["no_repeat"]
        return d

    def __post_init__(self) -> None:
        for name in ("max_steps", "confidence_retries", "query_retries", "no_repeat"):
            v = getattr(self, name)
            lo = 1 if name == "max_steps" else 0
            hi = MAX_AVOID if name == "no_repeat" else None
            check_int(name, v, lo, hi)
        a = self.min_agreement
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 <= a <= 1.0:
            raise ConfigError(f"min_agreement must be in [0, 1], got {a!r}", "min_agreement")


@dataclass
class Trace:
    """What an episode looked like, for strips: the observation each executed step was
    planned from, the plan drawn there (with its images when the planner can give them),
    and the final observation and goal."""

    observations: list[np.ndarray] = field(default_factory=list)
    plans: list[SelectedPlan] = field(default_factory=list)
    images: list[np.ndarray | None] = field(default_factory=list)
    goal: np.ndarray | None = None
    final: np.ndarray | None = None


def episode_seeds(seed: int, episode: int) -> tuple[int, int]:
    """(environment seed, plan-draw seed) of episode ``episode`` of a run seeded ``seed``."""
    entropy = [check_seed(seed), check_seed(episode, "episode")]
    a, b = np.random.SeedSequence(entropy).generate_state(2)
    return int(a), int(b)


def _ask(env, planner: Planner, obs, goal, cfg: LoopConfig, rec: dict, avoid=()):
    """One step's query, looking again (bounded) when the planner fails or its agreement is
    too low; (answer or None, the observation it answers, stop reason or None). ``avoid``:
    first actions no plan may have (the planner drops them before selecting)."""
    errors = confident_misses = 0
    while True:
        t0 = time.perf_counter()
        try:
            # a planner is asked to avoid only when there is something to avoid
            ans = planner(obs, goal, avoid_first=avoid) if len(avoid) else planner(obs, goal)
        except (RemoteError, TransportError) as e:
            rec["latency_ms"].append(round((time.perf_counter() - t0) * 1e3, 3))
            rec["query_errors"].append(e.code)
            errors += 1
            if errors > cfg.query_retries:
                return None, obs, NO_ANSWER
            obs = env.observe()
            continue
        rec["latency_ms"].append(round((time.perf_counter() - t0) * 1e3, 3))
        rec["agreement"].append(ans.agreement)
        rec["answered"].append(len(ans.answered))
        rec["missing"].append(len(ans.missing))
        if not ans.plans:
            return ans, obs, NO_PLAN
        low = ans.agreement is not None and ans.agreement < cfg.min_agreement
        if not low:
            return ans, obs, None
        confident_misses += 1
        if confident_misses > cfg.confidence_retries:
            return ans, obs, NOT_CONFIDENT
        obs = env.observe()


def run_episode(
    env,
    planner: Planner,
    *,
    seed: int,
    episode: int = 0,
    start=None,
    goal=None,
    cfg: LoopConfig | None = None,
    trace: Trace | None = None,
    on_step: Callable[[int, int], None] | None = None,
    judge: np.ndarray | None = None,
) -> dict:
    """One closed-loop episode on ``env`` (a :class:`~enslsr.tasks.env.TaskEnv`); the
    record is JSON-ready. ``on_step(episode, step)`` runs before every step's query (fault
    injection); ``trace`` collects the images when given; ``judge``, the true state of
    every training observation of the members' dataset, has every executed plan judged
    by the paper's criterion (:func:`plan_verdict`)."""
    cfg = cfg or LoopConfig()
    env_seed, pick_seed = episode_seeds(seed, episode)
    pick = make_rng(pick_seed)
    options = {k: v for k, v in (("start", start), ("goal", goal)) if v is not None}
    obs, info = env.reset(seed=env_seed, options=options)
    goal_img = info["goal_image"]
    rec: dict = {
        "episode": episode,
        "start": list(info["state"]),
        "goal": list(info["goal_state"]),
        "distances": [info["distance"]],
        "actions": [],
        "legal": [],
        "members": [],
        "latency_ms": [],
        "agreement": [],
        "answered": [],
        "missing": [],
        "query_errors": [],
        "plan_switches": 0,
        "plan_failures": [] if judge is not None else None,
    }
    if trace is not None:
        trace.goal = goal_img
    rest: list[tuple[int, ...]] | None = None  # the remaining actions of the last plan
    stop = MAX_STEPS
    for step in range(cfg.max_steps):
        if on_step is not None:
            on_step(episode, step)
        last = rec["actions"][-cfg.no_repeat :] if cfg.no_repeat else []
        ans, obs, why = _ask(env, planner, obs, goal_img, cfg, rec, last)
        if why is not None:
            stop = why
            break
        chosen = ans.plans[int(pick.integers(len(ans.plans)))]
        actions = [env.task.discretize(a) for a in chosen.plan.actions]
        if not actions:
            stop = REACHED
            break
        if rest is not None and actions != rest:
            rec["plan_switches"] += 1
        rest = actions[1:]
        if judge is not None:
            here, there = env.task.state_id(env.state), env.task.state_id(env.goal)
            rec["plan_failures"].append(plan_verdict(env.task, chosen.plan, judge, here, there))
        if trace is not None:
            trace.observations.append(obs)
            trace.plans.append(chosen)
            trace.images.append(planner.images(chosen) if hasattr(planner, "images") else None)
        obs, _, _, _, info = env.step(np.array(actions[0]))
        rec["actions"].append(list(actions[0]))
        rec["legal"].append(info["legal"])
        rec["members"].append(chosen.member)
        rec["distances"].append(info["distance"])
    if trace is not None:
        trace.final = obs
    return _finish(rec, env, stop)


def plan_verdict(task, plan, obs_states: np.ndarray, state: int, goal: int) -> str | None:
    """Why a drawn plan is wrong from the true ``state`` to the true ``goal`` (None when it
    is correct), by the open-loop evaluation's criterion: node states are the majority true
    states of the nodes' compositions (the plan's own, so remote plans are judged alike)."""
    from enslsr.experiments.evaluate import node_states, plan_failure

    nodes = np.asarray(plan.nodes, dtype=np.int64)
    by_node = np.zeros(int(nodes.max()) + 1, dtype=np.int64)
    by_node[nodes] = node_states(plan.compositions, obs_states)
    return plan_failure(task, plan, by_node, state, goal)


def _finish(rec: dict, env, stop: str) -> dict:
    d = rec["distances"]
    steps = list(zip(rec["legal"], d[:-1], d[1:], strict=True))
    success = bool(env.state == env.goal)
    failures = rec["plan_failures"]
    rec |= {
        "success": success,
        "stop": stop,
        "steps": len(rec["actions"]),
        "queries": len(rec["latency_ms"]),
        "replans": max(len(rec["latency_ms"]) - 1, 0),
        "illegal": int(sum(not x for x in rec["legal"])),
        "illegal_actions": [a for a, ok in zip(rec["actions"], rec["legal"]) if not ok],
        # legal actions that did not bring the goal closer (a longer way round, or worse)
        "detours": int(sum(ok and (after < 0 or after >= before) for ok, before, after in steps)),
        # legal actions after which the goal cannot be reached any more (directed tasks)
        "dead_ends": int(sum(ok and after < 0 <= before for ok, before, after in steps)),
        "wrong_plans": None if failures is None else int(sum(f is not None for f in failures)),
        "false_stop": stop == REACHED and not success,
        "final_distance": d[-1],
        "shortest": d[0],
    }
    return rec


def run_episodes(
    env,
    planner: Planner,
    episodes: Sequence[tuple],
    *,
    seed: int,
    cfg: LoopConfig | None = None,
    progress: bool = False,
    on_step: Callable[[int, int], None] | None = None,
    label: str = "",
    first: int = 0,
    judge: np.ndarray | None = None,
) -> list[dict]:
    """Run each (start, goal) episode (states, state ids or None to draw) in turn, numbered
    from ``first`` (an episode's number picks its seeds); ``judge`` as for
    :func:`run_episode`."""
    it = enumerate(episodes, start=first)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(episodes), desc=label or planner.name, leave=False)
    return [
        run_episode(
            env,
            planner,
            seed=seed,
            episode=e,
            start=s,
            goal=g,
            cfg=cfg,
            on_step=on_step,
            judge=judge,
        )
        for e, (s, g) in it
    ]


def make_env(task: str, size: int, *, render: dict | None = None):
    """The environment of ``task`` at the members' image ``size``, rendering with the
    members' dataset settings ``render`` (a manifest's ``render``: lighting, contrast and
    the other settings by name; None: the task's own)."""
    from enslsr.tasks.env import TaskEnv

    return TaskEnv(task, size=size, **(render or {}))


def random_episodes(task, n: int, seed: int) -> list[tuple[int, int]]:
    """n (start id, goal id) pairs: the start uniform over the task's states, the goal
    uniform over the states reachable from it other than itself."""
    check_int("episodes", n, 1)
    rng = make_rng(seed)
    out = []
    while len(out) < n:  # bounded: every stacking state and most harvesting ones qualify
        s = int(rng.integers(task.n_states))
        reach = np.flatnonzero(task.reachability[s])
        reach = reach[reach != s]
        if len(reach):
            out.append((s, int(reach[rng.integers(len(reach))])))
    return out


def illegal_repeats(record: dict) -> int:
    """How many of an episode's illegal actions repeat the illegal action tried just before
    (an illegal pick-and-place leaves the scene as it was, so a replan that selects the same
    plan again tries it again)."""
    acts, legal = record["actions"], record["legal"]
    return sum(
        1
        for i in range(1, len(acts))
        if not legal[i] and not legal[i - 1] and list(acts[i]) == list(acts[i - 1])
    )


def summarize(records: Sequence[dict]) -> dict:
    """Success and cost figures of a set of episode records (rates in percent)."""
    n = len(records)
    if n == 0:
        return {"episodes": 0}
    lat = np.array([x for r in records for x in r["latency_ms"]], dtype=np.float64)
    pct = lambda k: round(100.0 * sum(bool(r[k]) for r in records) / n, 2)  # noqa: E731
    judged = all(r["wrong_plans"] is not None for r in records)
    return {
        "episodes": n,
        "success": pct("success"),
        "wrong_plan_episodes": round(100.0 * sum(r["wrong_plans"] > 0 for r in records) / n, 2)
        if judged
        else None,
        "wrong_plans": int(sum(r["wrong_plans"] for r in records)) if judged else None,
        "illegal_actions": int(sum(r["illegal"] for r in records)),
        "illegal_repeats": int(sum(illegal_repeats(r) for r in records)),
        "detours": int(sum(r["detours"] for r in records)),
        "dead_ends": int(sum(r["dead_ends"] for r in records)),
        "false_stops": int(sum(r["false_stop"] for r in records)),
        "mean_steps": round(float(np.mean([r["steps"] for r in records])), 2),
        "mean_extra_steps": round(
            float(np.mean([r["steps"] - r["shortest"] for r in records if r["success"]] or [0])),
            2,
        ),
        "queries": int(sum(r["queries"] for r in records)),
        "stops": dict(sorted(Counter(r["stop"] for r in records).items())),
        "latency_ms": {
            "p50": round(float(np.percentile(lat, 50)), 3) if lat.size else None,
            "p90": round(float(np.percentile(lat, 90)), 3) if lat.size else None,
            "max": round(float(lat.max()), 3) if lat.size else None,
            "mean": round(float(lat.mean()), 3) if lat.size else None,
        },
    }
