"""Experiment q4 over Zenoh: the random episodes through a deployment, clean and under faults.

The 30 S-LSRs of q4 (default data size) are served by workers hosting several S-LSRs each
(``members_per_worker``), behind one router and the aggregator on loopback; the loop asks
through the client. The same episodes run twice: once clean, once while a worker is
killed, another stopped (SIGSTOP) and resumed, and a member added. Every episode must end,
and the success rate should stay close to the clean run's.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from enslsr.deploy.deployment import Deployment
from enslsr.errors import ConfigError
from enslsr.experiments import execute as X
from enslsr.experiments.q4 import (
    EPISODES,
    MIN_NODE_SIZE,
    RECORD_VERSION,
    episodes_digest,
    members,
)

# Faults injected while the fault run's episodes run, at these fractions of the episodes
# (at the first step after the first query of the episode, so mid-episode): a worker
# killed, another stopped (SIGSTOP) and later resumed, one member added.
FAULTS = (("kill", 0.2), ("stop", 0.4), ("resume", 0.6), ("add", 0.8))
EXTRA_CMAX = 20  # the member added mid-run: mapping module 0 at this c_max


class FaultPlan:
    """The fault schedule of one run, fired from the loop's ``on_step`` hook."""

    def __init__(self, dep, n_episodes: int, extra: Path, t0: float) -> None:
        names = sorted(dep.workers)
        if len(names) < 2:
            raise ConfigError("the fault run needs at least two workers", "members_per_worker")
        self.dep, self.extra, self.t0 = dep, extra, t0
        self.victims = {"kill": names[0], "stop": names[1], "resume": names[1]}
        self.pending = [(f, int(round(frac * n_episodes))) for f, frac in FAULTS]
        self.events: list[dict] = []

    def __call__(self, episode: int, step: int) -> None:
        import signal

        while self.pending and episode >= self.pending[0][1] and step >= 1:
            fault, _ = self.pending.pop(0)
            event = {"fault": fault, "episode": episode, "step": step}
            if fault == "add":
                proc = self.dep.start_worker([self.extra])  # joins while the episodes go on
                event |= {"worker": proc.name, "members": [self.extra.stem]}
            else:
                name = self.victims[fault]
                sig = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "resume": signal.SIGCONT}
                event |= {"worker": name, "members": self.dep.members[name]}
                event["sent"] = self.dep.signal(name, sig[fault])
            event["t_s"] = round(time.perf_counter() - self.t0, 2)
            self.events.append(event)


def fault_run(
    paths,
    extra: Path,
    env,
    episodes: list,
    *,
    seed: int,
    cfg: X.LoopConfig,
    state: Path,
    members_per_worker: int = 5,
    deadline: float = 5.0,
    progress: bool = False,
    judge=None,
) -> dict:
    """Deploy ``paths`` on loopback, run ``episodes`` through the client clean and then with
    the faults (``extra``: the S-LSR added mid-run), bring everything down; summaries,
    fault events and both runs' records (plans judged with ``judge`` as in
    :func:`experiments.execute.run_episode`)."""
    n = len(episodes)
    res: dict = {"members": len(paths), "members_per_worker": members_per_worker}
    res["deadline_s"] = deadline
    t0 = time.perf_counter()
    # owned: a killed run takes its deployment with it, so the same command resumes
    dep = Deployment.up(paths, state, port=0, members_per_worker=members_per_worker, owned=True)
    try:
        res["workers"] = len(dep.workers)
        with dep.client() as client:
            planner = X.RemotePlanner(client, "ensemble", deadline=deadline)
            run = lambda hook, label: X.run_episodes(  # noqa: E731
                env,
                planner,
                episodes,
                seed=seed,
                cfg=cfg,
                progress=progress,
                label=label,
                on_step=hook,
                judge=judge,
            )
            clean = run(None, "zenoh clean")
            faults = FaultPlan(dep, n, extra, time.perf_counter())
            faulty = run(faults, "zenoh faults")
            for fault, _ in list(faults.pending):  # an episode set too short to reach them
                faults.events.append({"fault": fault, "fired": False})
            st = dep.roster()
            res["live_after"] = sorted(i.member for i in st.members) if st else []
    finally:
        dep.down()
    res["run_s"] = round(time.perf_counter() - t0, 1)
    res["fault_events"] = faults.events
    for name, recs in (("clean", clean), ("faults", faulty)):
        s = X.summarize(recs)
        s["queries_with_missing"] = int(sum(sum(m > 0 for m in r["missing"]) for r in recs))
        s["query_errors"] = int(sum(len(r["query_errors"]) for r in recs))
        s["ended"] = len(recs) == n and all(r["stop"] in X.STOPS for r in recs)
        answered = [k for r in recs for k in r["answered"]]
        s["answered"] = {"min": min(answered, default=0), "max": max(answered, default=0)}
        s["answered"]["last"] = answered[-1] if answered else 0
        res[name] = s
    res["success_gap"] = round(res["faults"]["success"] - res["clean"]["success"], 2)
    res["records"] = {"clean": clean, "faults": faulty}
    return res


def run(
    task: str,
    *,
    runs="runs",
    out="results",
    members_n: int = 10,
    seed: int = 0,
    episodes: int = EPISODES,
    max_steps: int = X.DEFAULT_MAX_STEPS,
    members_per_worker: int = 5,
    deadline: float = 5.0,
    progress: bool = True,
    scale: dict | None = None,
) -> dict:
    """The random episodes of q4 (default data size) through a deployment of the 30 S-LSRs
    and the client, once clean and once with faults injected; writes the summary to
    results/q4-TASK-zenoh.{json,md} and every step's record to the run's q4 cache."""
    from enslsr.worker.workspace import load_or_build, slsr_path

    cfg = X.LoopConfig(max_steps=max_steps)
    ds, models, slsrs, paths = members(task, runs, members_n, seed, progress, scale)
    load_or_build(models, 0, ds, cmax=EXTRA_CMAX, min_node_size=MIN_NODE_SIZE)
    extra = slsr_path(models, 0, EXTRA_CMAX, MIN_NODE_SIZE)
    env = X.make_env(task, ds.manifest["size"], render=ds.task.render_params)
    eps = X.random_episodes(ds.task, episodes, seed)
    cache = Path(models).parent / "q4"
    res: dict = {"task": task, "experiment": "q4-zenoh", "seed": seed, "episodes": episodes}
    res["max_steps"] = max_steps
    res |= fault_run(
        paths,
        extra,
        env,
        eps,
        judge=ds.states()[0],
        seed=seed,
        cfg=cfg,
        state=cache / "deploy",
        members_per_worker=members_per_worker,
        deadline=deadline,
        progress=progress,
    )
    records = res.pop("records")
    local = _in_process(cache / "ensemble-random.json", cfg, eps)
    if local is not None:  # the in-process ensemble on the same episodes, when q4 ran them
        same = lambda r: {k: v for k, v in r.items() if k not in ("latency_ms", "missing")}  # noqa: E731
        res["clean_equals_in_process"] = [same(r) for r in records["clean"]] == [
            same(r) for r in local
        ]
        res["in_process_success"] = X.summarize(local)["success"]
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    stem = outdir / f"q4-{task}-zenoh"
    # the per-step records (hundreds of kB) stay in the run's cache; results/ gets the summary
    records_path = cache / f"zenoh-records-{episodes_digest(eps)[:12]}.json"
    records_path.write_text(json.dumps(records) + "\n")
    res["records_file"] = str(records_path)
    stem.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")
    stem.with_suffix(".md").write_text(zenoh_table(res) + "\n")
    return res


def _in_process(path: Path, cfg: X.LoopConfig, episodes: list) -> list[dict] | None:
    """q4's cached in-process ENS-LSR records of the same episodes and loop, if any."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    key = saved.get("key", {})
    if key.get("record") != RECORD_VERSION or key.get("loop") != cfg.key():
        return None
    if key.get("episodes") != episodes_digest(episodes):
        return None
    return saved["records"]


def zenoh_table(res: dict) -> str:
    lines = [
        f"{res['episodes']} random episodes over Zenoh, {res['members']} members in "
        f"{res.get('workers', '?')} workers, deadline {res['deadline_s']} s",
        "",
        "| run | % success | wrong plans executed | query p50 ms | p90 ms | max ms "
        "| queries with a member missing | query errors | every episode ended |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("clean", "faults"):
        s = res[name]
        lat = s["latency_ms"]
        lines.append(
            f"| {name} | {s['success']:.1f} | {s['wrong_plans']} | {lat['p50']} | {lat['p90']} "
            f"| {lat['max']} "
            f"| {s['queries_with_missing']} | {s['query_errors']} | {s['ended']} |"
        )
    lines += [
        "",
        "Faults: "
        + "; ".join(
            f"{e['fault']} {e.get('worker', '')} {e.get('members', '')} at episode "
            f"{e.get('episode', '-')} step {e.get('step', '-')}"
            for e in res["fault_events"]
        ),
    ]
    if "clean_equals_in_process" in res:
        lines.append(
            "Clean run step for step equal to the in-process ensemble: "
            f"{res['clean_equals_in_process']} "
            f"(in-process success {res['in_process_success']:.1f} %)"
        )
    return "\n".join(lines)
