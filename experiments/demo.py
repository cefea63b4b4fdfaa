"""``make demo``: data -> a small trained ensemble -> roadmaps -> ``deploy up`` -> a client
query over Zenoh -> the plan PNG -> ``deploy down``, plus the in-process evaluation summary.

Every step is cached in the output folder (dataset, members with per-epoch checkpoints,
S-LSR artifacts, the evaluation), so a second run takes seconds. Sized to finish in under
10 minutes on 2 cores the first time: 3 members trained for ``DEMO_STEPS`` optimizer
steps of ``DEMO_BATCH`` tuples each, on the demo's own render settings (``DEMO_RENDER``).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import torch

from enslsr.defaults import DEFAULT_CMAX, preset
from enslsr.errors import ConfigError, check_int
from enslsr.experiments.evaluate import evaluate_ensemble, evaluate_single, sample_pairs
from enslsr.files import write_text
from enslsr.tasks import dataset as D
from enslsr.worker.train import TrainConfig, is_trained
from enslsr.worker.workspace import (
    load_or_build,
    member_dir,
    name_of,
    slsr_path,
    train_members,
    write_train_info,
)

# The demo's own settings, sized for its first run to fit 10 minutes on 2 cores: 1800
# optimizer steps of 32 tuples per member (the experiments train 3000 stacking steps of 64)
# and, on stacking, a random lighting range of x1.4 instead of the paper preset's x1.6.
# The same passes over the data as the 900 steps of 64 tuples the demo took before, in
# about the same time, but twice the updates: on seeds 0, 1 and 2 ENS-LSR went from 45.3,
# 8.0 and 16.7 % all to 100.0, 93.7 and 56.0 (results/run_demo_seeds.sh; a scratch trial
# of a doubled learning rate instead gave 62.0, 32.3 and 34.3, and x1.6 with 1800 steps of
# 32 gave 16.7 on seed 0). Harvesting keeps the paper preset's grape contrast; there the
# default budget gives members right on 37.7, 6.0 and 3.7 % of the pairs (ENS-LSR 14.7,
# naive 3.3; at 900 steps of 64: 0.3, 0.3 and 1.3, both ensembles 0.0), so `--task
# harvesting` wants the experiments' budget (`--steps 2400 --batch-size 64`), and more
# than 10 minutes.
DEMO_STEPS = 1800
DEMO_BATCH = 32
DEMO_RENDER = {
    "stacking": {"lighting": 1.4},
    "harvesting": {k: v for k, v in preset("paper", "harvesting").items() if k != "steps"},
}


def _train_one(job: tuple) -> int:
    """One member in its own process, on one thread (see :func:`train_side_by_side`)."""
    data_dir, models, member, seed, cfg = job
    torch.set_num_threads(1)
    ds = D.load(data_dir)
    train_members(ds, Path(models), [member], seed=seed, cfg=cfg, progress=False, redo_stale=True)
    return member


def _same_task(models: Path, task: str) -> None:
    """Refuse a models folder of another task's demo (training would replace its members)."""
    from enslsr.worker.workspace import TRAIN_INFO

    try:
        had = json.loads((models / TRAIN_INFO).read_text()).get("task")
    except (OSError, ValueError, AttributeError):  # none yet, or unreadable: trained anew
        return
    if had is not None and had != task:
        raise ConfigError(
            f"{models} holds the members of a {had} demo, not {task}; use another --out folder",
            "out",
        )


def _silent(*_args, **_kw) -> None:
    """``print``'s stand-in when the demo runs without progress output."""


def train_side_by_side(
    data_dir: Path,
    ds,
    models: Path,
    members: int,
    *,
    seed: int,
    steps: int,
    batch_size: int = DEMO_BATCH,
    say=print,
):
    """Train (or reuse) the members in parallel processes of one thread each: on two cores
    three single-thread trainers get through about 1.7 times the steps of one trainer on
    two threads (the small network scales poorly across threads). Members already trained
    with these settings are reused without starting a process; a single member left to
    train is trained here."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    cfg = TrainConfig(steps=steps, batch_size=batch_size)
    write_train_info(models, ds, seed)
    todo = [
        m
        for m in range(members)
        if not is_trained(ds, member_dir(models, m), member=m, seed=seed, cfg=cfg)
    ]
    if not todo:
        return
    if len(todo) == 1:
        train_members(ds, models, todo, seed=seed, cfg=cfg, progress=False, redo_stale=True)
        say(f"[demo] member {todo[0]} trained", flush=True)
        return
    jobs = [(str(data_dir), str(models), m, seed, cfg) for m in todo]
    # a process pool that fails loudly when a trainer dies (a multiprocessing.Pool waits
    # for ever); on an interrupt (SIGINT, SIGTERM) or an error its trainers are terminated
    # instead of training on unowned, and checkpoints let the next run resume them
    pool = ProcessPoolExecutor(
        len(jobs), get_context("spawn"), initializer=_trainer_init, initargs=(os.getpid(),)
    )
    try:
        for done in as_completed([pool.submit(_train_one, j) for j in jobs]):
            say(f"[demo] member {done.result()} trained", flush=True)
    except BaseException:
        _terminate(pool)
        raise
    pool.shutdown()


def _terminate(pool) -> None:
    """Stop a process pool's workers now (``terminate_workers`` from Python 3.14 on; before
    it, the pool's own process table)."""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    procs = list(getattr(pool, "_processes", {}).values())
    for p in procs:
        p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(10)


def _trainer_init(demo_pid: int) -> None:
    """In each trainer process: leave Ctrl-C to the demo, which stops the pool, and stop
    when the demo's process exits however it exits (SIGKILL, a closed terminal), as the
    pool can stop its trainers only while the demo runs; a checkpoint keeps the steps."""
    import signal

    from enslsr.runtime.signals import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(demo_pid)


def evaluation(out: Path, ds, slsrs: list, *, pairs: int, seed: int) -> dict:
    """The single members, the naive ensemble and ENS-LSR on ``pairs`` holdout pairs;
    reused from ``out/evaluation.json`` when it was made from S-LSRs of the same manifests
    (their training run, its losses and time, the roadmap settings), on the same pairs
    (so a second demo run takes seconds; delete the file to evaluate again, e.g. after an
    update of the evaluation code)."""
    key = {
        "slsrs": [
            hashlib.sha1(json.dumps(s.manifest, sort_keys=True, default=str).encode()).hexdigest()
            for s in slsrs
        ],
        "dataset": ds.fingerprint,
        "pairs": pairs,
        "seed": seed,
    }
    cache = out / "evaluation.json"
    try:
        kept = json.loads(cache.read_text())
    except (OSError, ValueError):  # none yet, or cut short: evaluate (again)
        kept = {}
    if isinstance(kept, dict) and kept.get("key") == key:
        return kept["results"]
    _, hold_states = ds.states()
    query = sample_pairs(ds.task, hold_states, pairs, seed=seed)
    results = {
        "single": [evaluate_single(s, ds, query) for s in slsrs],
        "naive": evaluate_ensemble(slsrs, ds, query, method="naive"),
        "ensemble": evaluate_ensemble(slsrs, ds, query),
    }
    write_text(cache, json.dumps({"key": key, "results": results}) + "\n")
    return results


def run(
    out: Path,
    *,
    task: str = "stacking",
    tuples: int = 2500,
    members: int = 3,
    seed: int = 0,
    cmax: int = DEFAULT_CMAX,
    pairs: int = 300,
    steps: int = DEMO_STEPS,
    batch_size: int = DEMO_BATCH,
    render: dict | None = None,
    distributed: bool = True,
    holdout: int = D.DEFAULT_HOLDOUT,
    progress: bool = True,
) -> dict:
    """``render``: the dataset's render settings (see :func:`tasks.dataset.generate`; None
    or a missing key: the task's own). ``holdout``: holdout images of a new dataset.
    ``progress``: the "[demo]" lines and the rendering's progress bar (on stdout and
    stderr); off, the demo prints nothing itself."""
    for name, value in (("tuples", tuples), ("members", members), ("steps", steps)):
        check_int(name, value, 1)
    check_int("batch_size", batch_size, 2)
    if render:  # the range checks of the settings come before any comparison with a cache
        from enslsr.tasks import get_task

        get_task(task, **{k: v for k, v in render.items() if v is not None})
    torch.set_num_threads(2)
    say = print if progress else _silent
    t0 = time.perf_counter()
    phases: dict[str, float] = {}  # seconds per step of this run (a cached step: about 0)

    def lap(name: str, since: float) -> float:
        now = time.perf_counter()
        phases[name] = round(now - since, 1)
        return now

    render = {k: v for k, v in (render or {}).items() if v is not None}
    models = out / "models"
    _same_task(models, task)  # before anything of this run is rendered or written
    data_dir = out / f"data-{task}"
    if (data_dir / "manifest.json").is_file():
        ds = D.load(data_dir)
        for key, value in render.items():
            if float(getattr(ds.task, key)) != float(value):
                raise ConfigError(
                    f"{data_dir} was rendered with {key} {getattr(ds.task, key)}, not {value}; "
                    "use another --out folder",
                    "out",
                )
        if ds.n_tuples != tuples:
            raise ConfigError(
                f"{data_dir} holds {ds.n_tuples} tuples, not {tuples}; use another --out folder",
                "out",
            )
        if ds.manifest.get("seed") != seed:
            raise ConfigError(
                f"{data_dir} was rendered with seed {ds.manifest.get('seed')}, not {seed}; "
                "use another --out folder",
                "out",
            )
    else:
        say(f"[demo] rendering {tuples} {task} tuples -> {data_dir}", flush=True)
        ds = D.generate(task, tuples, holdout, seed=seed, progress=progress, **render)
        D.save(ds, data_dir)
        D.preview(ds, out / "preview.png", seed=seed)
    t = lap("data", t0)
    say(f"[demo] {members} mapping modules (cached after the first run)", flush=True)
    train_side_by_side(
        data_dir, ds, models, members, seed=seed, steps=steps, batch_size=batch_size, say=say
    )
    t = lap("train", t)
    slsrs = []
    for m in range(members):
        slsr = load_or_build(models, m, ds, cmax=cmax)
        say(
            f"[demo] {name_of(slsr)}: {slsr.manifest['nodes']} nodes, {slsr.manifest['edges']} "
            f"edges, {slsr.roadmap.n_components()} components",
            flush=True,
        )
        slsrs.append(slsr)
    t = lap("roadmaps", t)
    summary = {
        "task": task,
        "render": ds.task.render_params,
        "steps": steps,
        "batch_size": batch_size,
        "pairs": pairs,
        "cmax": cmax,
        **evaluation(out, ds, slsrs, pairs=pairs, seed=seed),
    }
    t = lap("evaluate", t)
    if distributed:
        from enslsr.experiments.demo_distributed import run as run_distributed

        used = [slsr_path(models, m, cmax) for m in range(members)]  # the evaluated ones
        summary["distributed"] = run_distributed(out, used, say=say)
    else:
        from enslsr.aggregator.ensemble import plan_ensemble
        from enslsr.client.strip import plan_rows, render_plans
        from enslsr.experiments.demo_distributed import far_pair

        s, g = far_pair(ds, seed)
        start, goal = ds.holdout[s], ds.holdout[g]
        chosen = plan_ensemble(slsrs, start, goal, images="both")
        summary["plan_png"] = str(
            render_plans(ds.task, start, goal, plan_rows(chosen), out / "plan.png")
        )
    lap("zenoh" if distributed else "plan", t)
    summary["phases_s"] = phases
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def report(summary: dict) -> str:
    """The demo's summary for a person: single members, the naive ensemble, ENS-LSR."""
    lines = [f"on {summary['pairs']} holdout pairs, c_max {summary['cmax']}:"]
    for r in summary["single"]:
        lines.append(
            f"  single {r['member']:<8} % all {r['all']:5.1f}   % exists {r['exists']:5.1f}"
        )
    for name, key in (("naive ensemble", "naive"), ("ENS-LSR", "ensemble")):
        r = summary[key]
        lines.append(f"  {name:<15} % all {r['all']:5.1f}   % exists {r['exists']:5.1f}")
    ens, nai = summary["ensemble"]["all"], summary["naive"]["all"]
    lines.append(f"  ENS-LSR {'above' if ens > nai else 'not above'} the naive ensemble")
    d = summary.get("distributed")
    if d:
        lines.append(
            f"over Zenoh: {len(d['answered'])} members answered ({', '.join(d['answered'])}), "
            f"{d['plans']} plan{'' if d['plans'] == 1 else 's'} in {d['query_ms']} ms; "
            f"picture {d['plan_png']}"
        )
    elif "plan_png" in summary:
        lines.append(f"picture {summary['plan_png']}")
    steps = ", ".join(f"{k} {v}" for k, v in summary.get("phases_s", {}).items())
    lines.append(f"{summary['wall_s']} s" + (f" ({steps})" if steps else ""))
    return "\n".join(lines)
