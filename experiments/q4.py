"""Experiment q4: closed-loop execution, the paper's folding protocol (its Table II) in
simulation.

The paper's construction: ten mapping modules x c_max {1, 5, 10} at minimum node size 4,
30 S-LSRs. Each step executes the first action of a plan drawn at random from the selected
set, observes again and replans (:mod:`experiments.execute`). Compared: ENS-LSR, the naive
ensemble (every plan of every member) and each of the 30 S-LSRs alone (the best one and
the mean). Episodes: 5 fixed goals from one start x 5 repetitions (Table II's 5 folds x 5),
and 200 random start/goal pairs. Two data sizes: the default one (the q1 members of the
same runs folder, ``runs/TASK/ens``) and 562 training tuples (the folding run's; its own
runs folder, ``runs/tuples-562/TASK``). Abstention: ENS-LSR again on the random episodes
with a minimum agreement. Every set of episodes is cached under ``.../TASK/q4/`` with the
settings that made it, so an interrupted run resumes and a rerun recomputes nothing.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from enslsr.errors import ConfigError, check_int
from enslsr.experiments import execute as X
from enslsr.files import write_text

CMAXES = (1, 5, 10)
MIN_NODE_SIZE = 4
SCARCE_TUPLES = 562
EPISODES = 200
REPETITIONS = 5
THRESHOLDS = (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
FIXED_FIRST = 100_000  # episode numbers of the fixed-goal runs (their own seeds)
RECORD_VERSION = 2  # of the cached episode records; older caches are recomputed
PAPER_TABLE_II = {"ENS-LSR (paper, folding)": [5, 5, 4, 5, 3], "ACE-LSR (paper)": [4, 5, 3, 4, 4]}

# One start and five goals of growing length per task, like the folds from a spread
# T-shirt: stacking goals 2, 4, 5, 6 and 8 actions away; harvesting 1, 2, 3 bunches
# picked, all four in place, all four sorted by colour (4 actions).
FIXED = {
    "stacking": (
        (0, 1, -1, 2, 3, -1, -1, -1, -1),
        (
            (-1, -1, -1, 2, 3, -1, 1, 0, -1),
            (2, -1, -1, -1, -1, -1, 1, 0, 3),
            (2, -1, -1, 3, -1, -1, 1, 0, -1),
            (-1, -1, -1, 3, 2, -1, 1, 0, -1),
            (2, 1, 0, 3, -1, -1, -1, -1, -1),
        ),
    ),
    "harvesting": (
        (1, 2, 1, 2, 0, 0, 0, 0),
        (
            (1, 2, 1, 0, 0, 0, 0, 2),
            (0, 2, 1, 0, 1, 0, 0, 2),
            (0, 0, 1, 0, 1, 2, 0, 2),
            (0, 0, 0, 0, 1, 2, 1, 2),
            (0, 0, 0, 0, 1, 1, 2, 2),
        ),
    ),
}


def fixed_episodes(task: str, repetitions: int = REPETITIONS) -> list[tuple]:
    start, goals = FIXED[task]
    return [(start, g) for g in goals for _ in range(repetitions)]


def members(task, runs, n_members, seed, progress, scale, tuples=None):
    """(dataset, the 30 S-LSRs, their files): the q1 members of ``runs`` (or of the runs
    folder of ``tuples`` training tuples) at c_max 1, 5, 10 and min node size 4, trained or
    built where missing."""
    from enslsr.experiments.questions import prepare
    from enslsr.worker.workspace import load_or_build, slsr_path

    folder = Path(runs) if tuples is None else Path(runs) / f"tuples-{tuples}"
    sc = dict(scale or {}) if tuples is None else {**(scale or {}), "tuples": tuples}
    ds, models = prepare(task, folder, n_members, seed, progress, sc)
    grid = [(m, c) for m in range(n_members) for c in CMAXES]
    slsrs = [load_or_build(models, m, ds, cmax=c, min_node_size=MIN_NODE_SIZE) for m, c in grid]
    paths = [slsr_path(models, m, c, MIN_NODE_SIZE) for m, c in grid]
    return ds, models, slsrs, paths


def _cached(path: Path, key: dict, run) -> list[dict] | None:
    """The records of one set of episodes: from ``path`` when it was made with ``key``, else
    ``run()`` (None from ``run``: another shard's set, not computed here)."""
    if path.is_file():
        try:
            saved = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            saved = {}
        if saved.get("key") == key:
            return saved["records"]
    records = run()
    if records is None:
        return None
    write_text(path, json.dumps({"key": key, "records": records}) + "\n")  # shards side by side
    return records


def episodes_digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _best(summaries: dict) -> str:
    """The single S-LSR with the highest success (ties: the first name)."""
    return max(sorted(summaries), key=lambda n: summaries[n]["success"])


def per_goal(records: list[dict], repetitions: int) -> list[int]:
    """Successes per fixed goal (out of ``repetitions``)."""
    return [
        int(sum(r["success"] for r in records[g * repetitions : (g + 1) * repetitions]))
        for g in range(len(records) // repetitions)
    ]


def run_size(
    task, ds, slsrs, cache: Path, *, seed, episodes, repetitions, cfg, progress, shard=None
):
    """Every method on the random and the fixed episodes at one data size. ``shard`` (i, n):
    compute only the i-th of every n sets of episodes not cached yet, and return None (the
    summary is made by a run without ``shard`` once every shard is done)."""
    from enslsr.worker.workspace import name_of

    env = X.make_env(task, ds.manifest["size"], render=ds.task.render_params)
    sets = {
        "random": (X.random_episodes(ds.task, episodes, seed), 0),
        "fixed": (fixed_episodes(task, repetitions), FIXED_FIRST),
    }
    judge = ds.states()[0]  # every executed plan judged against the true states
    base = {
        "record": RECORD_VERSION,
        "fingerprint": ds.fingerprint,
        "seed": seed,
        "render": ds.task.render_params,
        "size": ds.manifest["size"],
    }

    # every set of episodes numbered in a fixed order, for ``shard``; the random and the
    # fixed sets (200 against 25 episodes) counted apart, so each shard gets half of each
    jobs = {which: iter(range(1 << 30)) for which in sets}
    incomplete = []

    def run(planner, label, which, loop):
        eps, first = sets[which]
        mine = shard is None or next(jobs[which]) % shard[1] == shard[0]
        key = {
            **base,
            "planner": planner.name,
            "loop": loop.key(),
            "episodes": episodes_digest(eps),
        }
        key |= {"members": planner.names, "max_plans": planner.max_plans}
        records = _cached(
            cache / f"{label}-{which}.json",
            key,
            lambda: (
                X.run_episodes(
                    env,
                    planner,
                    eps,
                    seed=seed,
                    cfg=loop,
                    progress=progress,
                    label=label,
                    first=first,
                    judge=judge,
                )
                if mine
                else None
            ),
        )
        if records is None:
            incomplete.append(f"{label}-{which}")
        return records

    from enslsr.experiments.evaluate import episode_coverage

    out: dict = {"tuples": int(ds.n_tuples), "members": [name_of(s) for s in slsrs]}
    # what these tuples allow at best, before any perception error (evaluate.episode_coverage)
    out["coverage"] = {w: episode_coverage(ds, eps, MIN_NODE_SIZE) for w, (eps, _) in sets.items()}
    recs: dict = {}
    ens = X.InProcessPlanner(slsrs, "ensemble")
    for method, planner in (("ensemble", ens), ("naive", X.InProcessPlanner(slsrs, "naive"))):
        recs[method] = {w: run(planner, method, w, cfg) for w in sets}
    single = {}
    for s in slsrs:
        p = X.InProcessPlanner([s], "single")
        single[p.name] = {w: run(p, f"single-{p.name}", w, cfg) for w in sets}
    abstaining = {
        a: recs["ensemble"]["random"]
        if a == cfg.min_agreement
        else run(ens, f"ensemble-a{a:g}", "random", replace(cfg, min_agreement=a))
        for a in THRESHOLDS
    }
    if shard is not None:
        return {"tuples": int(ds.n_tuples), "left_to_other_shards": incomplete}, ens, env, sets
    rand = {m: X.summarize(recs[m]["random"]) for m in recs}
    single_rand = {n: X.summarize(r["random"]) for n, r in single.items()}
    best = _best(single_rand)
    fixed_single = np.array([per_goal(r["fixed"], repetitions) for r in single.values()])
    out |= {
        "ensemble_success": rand["ensemble"]["success"],
        "naive_success": rand["naive"]["success"],
        "single_best_success": single_rand[best]["success"],
        "single_best": best,
        "single_mean_success": round(
            float(np.mean([s["success"] for s in single_rand.values()])), 2
        ),
        "random": {**rand, "single": single_rand},
        "fixed": {
            "ensemble": per_goal(recs["ensemble"]["fixed"], repetitions),
            "naive": per_goal(recs["naive"]["fixed"], repetitions),
            "single_best": per_goal(single[best]["fixed"], repetitions),
            "single_mean": [round(float(v), 2) for v in fixed_single.mean(axis=0)],
        },
    }
    out["abstention"] = []
    for a, records in abstaining.items():
        s = X.summarize(records)
        out["abstention"].append(
            {
                "min_agreement": a,
                "success": s["success"],
                "wrong_plan_episodes": s["wrong_plan_episodes"],
                "wrong_plans": s["wrong_plans"],
                "illegal_actions": s["illegal_actions"],
                "false_stops": s["false_stops"],
                "not_confident": round(
                    100.0 * s["stops"].get(X.NOT_CONFIDENT, 0) / s["episodes"], 2
                ),
            }
        )
    return out, ens, env, sets


def strip(task, ens, env, sets, path: Path, *, seed, repetitions, cfg, goal: int = 4) -> Path:
    """The episode strip of ENS-LSR's first repetition of fixed goal ``goal`` (0-based)."""
    trace = X.Trace()
    eps, first = sets["fixed"]
    start, g = eps[goal * repetitions]
    rec = X.run_episode(
        env,
        ens,
        seed=seed,
        episode=first + goal * repetitions,
        start=start,
        goal=g,
        cfg=cfg,
        trace=trace,
    )
    return render_episode(env.task, trace, rec, path)


def render_episode(task, trace: X.Trace, rec: dict, out: Path, *, scale: int = 2) -> Path:
    """A PNG: one row per executed step (the observation the step planned from, with the
    executed action drawn on it, then the decoded images of the plan drawn at that step),
    a last row with the final observation beside the goal."""
    from PIL import Image, ImageDraw

    from enslsr.client.strip import draw_action

    def tile(img):
        im = Image.fromarray(np.asarray(img, dtype=np.uint8))
        return im.resize((im.width * scale, im.height * scale), Image.NEAREST)

    s = trace.goal.shape[0] * scale
    pad, head = 6, 12
    rows = len(trace.plans) + 1
    widest = max([2] + [1 + len(p.plan.actions) + 1 + 1 for p in trace.plans])
    sheet = Image.new("RGB", (pad + widest * (s + pad), pad + rows * (s + head + pad)), "white")
    draw = ImageDraw.Draw(sheet)
    for t, (obs, chosen, images) in enumerate(zip(trace.observations, trace.plans, trace.images)):
        y = pad + t * (s + head + pad)
        a = rec["agreement"][min(t, len(rec["agreement"]) - 1)]
        legal = "" if rec["legal"][t] else " (illegal)"
        draw.text(
            (pad, y),
            f"step {t + 1}: {chosen.member} plan {chosen.index + 1}, "
            f"{len(chosen.plan.actions)} actions left"
            + ("" if a is None else f", agreement {a:.2f}")
            + f"; executed {tuple(rec['actions'][t])}{legal}",
            fill=(0, 0, 0),
        )
        first = tile(obs)
        draw_action(first, task, chosen.plan.actions[0])
        sheet.paste(first, (pad, y + head))
        for k, im in enumerate([] if images is None else images):
            im = tile(im)
            if k < len(chosen.plan.actions):
                draw_action(im, task, chosen.plan.actions[k])
            sheet.paste(im, (pad + (k + 1) * (s + pad), y + head))
        x = pad + (len(chosen.plan.actions) + 2) * (s + pad)
        sheet.paste(tile(trace.goal), (x, y + head))
    y = pad + (rows - 1) * (s + head + pad)
    verdict = "goal reached" if rec["success"] else "goal not reached"
    draw.text((pad, y), f"final: {verdict} (stop: {rec['stop']}); goal", fill=(0, 0, 0))
    sheet.paste(tile(trace.final), (pad, y + head))
    sheet.paste(tile(trace.goal), (pad + s + pad, y + head))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out


def run(
    task: str,
    *,
    runs="runs",
    out="results",
    members_n: int = 10,
    seed: int = 0,
    episodes: int = EPISODES,
    repetitions: int = REPETITIONS,
    max_steps: int = X.DEFAULT_MAX_STEPS,
    scarce: int | None = SCARCE_TUPLES,
    progress: bool = True,
    scale: dict | None = None,
    shard: tuple[int, int] | None = None,
) -> dict:
    """q4 on one task (resuming cached steps); writes results/q4-TASK.{json,md,png} and the
    episode strip results/q4-TASK-strip.png. ``scarce`` None (or 0) skips the run on
    ``scarce`` training tuples. ``shard`` (i, n): one of n processes sharing the work (each
    computes every n-th set of episodes into the shared cache, writes no results); a run
    without ``shard`` then finds every set cached and writes the results. Start the shards
    once the members are trained and built, or each trains and builds them too."""
    if task not in FIXED:
        raise ConfigError(f"unknown task {task!r}; choose one of {sorted(FIXED)}", "task")
    if shard is not None:
        i, n = shard
        if not (isinstance(i, int) and isinstance(n, int) and n >= 1 and 0 <= i < n):
            raise ConfigError(f"shard must be I/N with 0 <= I < N, got {i}/{n}", "shard")
    checks = (("members", members_n, 2), ("repetitions", repetitions, 1), ("episodes", episodes, 1))
    if scarce == 0:  # the command line's way of saying: no scarce-data run
        scarce = None
    if scarce is not None:
        checks += (("scarce_tuples", scarce, 1),)
    for name, v, lo in checks:
        check_int(name, v, lo)
    cfg = X.LoopConfig(max_steps=max_steps)
    t0 = time.perf_counter()
    kw = dict(seed=seed, episodes=episodes, repetitions=repetitions, cfg=cfg, progress=progress)
    kw["shard"] = shard
    res: dict = {
        "task": task,
        "experiment": "q4",
        "seed": seed,
        "episodes": episodes,
        "repetitions": repetitions,
        "max_steps": max_steps,
        "cmax": list(CMAXES),
        "min_node_size": MIN_NODE_SIZE,
        "mapping_modules": members_n,
        "fixed_start": list(FIXED[task][0]),
        "fixed_goals": [list(g) for g in FIXED[task][1]],
        "paper_table_ii": PAPER_TABLE_II,
    }
    ds, models, slsrs, _ = members(task, runs, members_n, seed, progress, scale)
    default, ens, env, sets = run_size(task, ds, slsrs, Path(models).parent / "q4", **kw)
    sizes = {"default": default}
    if scarce is not None:
        ds_s, models_s, slsrs_s, _ = members(task, runs, members_n, seed, progress, scale, scarce)
        sizes["scarce"], *_ = run_size(task, ds_s, slsrs_s, Path(models_s).parent / "q4", **kw)
    if shard is not None:  # the cache is filled; the results are the assembling run's
        res = {"task": task, "experiment": "q4", "shard": f"{shard[0]}/{shard[1]}", **sizes}
        res["eval_s"] = round(time.perf_counter() - t0, 1)
        return res
    res |= {k: default[k] for k in ("ensemble_success", "single_best_success")}
    res |= {k: default[k] for k in ("single_mean_success", "naive_success")}
    res |= sizes
    res["eval_s"] = round(time.perf_counter() - t0, 1)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    stem = outdir / f"q4-{task}"
    strip(
        task,
        ens,
        env,
        sets,
        stem.with_name(f"q4-{task}-strip.png"),
        seed=seed,
        repetitions=repetitions,
        cfg=cfg,
    )
    stem.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")
    stem.with_suffix(".md").write_text(table(res) + "\n")
    plot(res, stem.with_suffix(".png"))
    return res


def _sizes(res: dict) -> list[tuple[str, dict]]:
    out = [(f"default ({res['default']['tuples']} tuples)", res["default"])]
    if "scarce" in res:
        out.append((f"{res['scarce']['tuples']} tuples", res["scarce"]))
    return out


def table(res: dict) -> str:
    """q4 as Markdown: success on the random episodes, the 5 x 5 table beside the paper's
    Table II, and the abstention trade-off."""
    sizes = _sizes(res)
    reps = res["repetitions"]
    lines = [
        f"Random start/goal episodes ({res['episodes']}), % success",
        "",
        "| method | " + " | ".join(name for name, _ in sizes) + " |",
        "|---" * (len(sizes) + 1) + "|",
    ]
    for label, key in (
        ("ENS-LSR (30 S-LSRs)", "ensemble_success"),
        ("naive ensemble", "naive_success"),
        ("best single S-LSR", "single_best_success"),
        ("mean single S-LSR", "single_mean_success"),
    ):
        lines.append(f"| {label} | " + " | ".join(f"{r[key]:.1f}" for _, r in sizes) + " |")
    if all("coverage" in r for _, r in sizes):
        lines.append(
            "| *bound: goal reachable on the tuples' observed moves, pure nodes of >= "
            f"{res['min_node_size']} views* | "
            + " | ".join(f"*{r['coverage']['random']['reachable_min_node']:.1f}*" for _, r in sizes)
            + " |"
        )
    for name, r in sizes:
        lines += [
            "",
            f"Fixed goals x {reps} repetitions, {name} (beside the paper's Table II, T-shirt "
            "folding)",
            "",
            "| framework | " + " | ".join(f"goal {g + 1}" for g in range(5)) + " | total |",
            "|---" * 7 + "|",
        ]
        rows = [
            ("ENS-LSR", r["fixed"]["ensemble"]),
            ("naive ensemble", r["fixed"]["naive"]),
            (f"best single ({r['single_best']})", r["fixed"]["single_best"]),
        ]
        for label, hits in rows:
            total = 100.0 * sum(hits) / (reps * len(hits))
            lines.append(
                f"| {label} | " + " | ".join(f"{h}/{reps}" for h in hits) + f" | {total:.0f} % |"
            )
        mean = r["fixed"]["single_mean"]
        lines.append(
            "| mean single | "
            + " | ".join(f"{h:.1f}/{reps}" for h in mean)
            + f" | {100.0 * sum(mean) / (reps * len(mean)):.0f} % |"
        )
        for label, hits in res["paper_table_ii"].items():
            lines.append(
                f"| {label} | "
                + " | ".join(f"{h}/5" for h in hits)
                + f" | {100.0 * sum(hits) / 25:.0f} % |"
            )
    for name, r in sizes:
        lines += [
            "",
            f"Abstention, ENS-LSR on the random episodes, {name}",
            "",
            "| min agreement | % success | % episodes executing a wrong plan | wrong plans "
            "executed | illegal actions | false stops | % stopped: no confident plan |",
            "|---|---|---|---|---|---|---|",
        ]
        for a in r["abstention"]:
            lines.append(
                f"| {a['min_agreement']:g} | {a['success']:.1f} | {a['wrong_plan_episodes']:.1f} "
                f"| {a['wrong_plans']} | {a['illegal_actions']} | {a['false_stops']} "
                f"| {a['not_confident']:.1f} |"
            )
    return "\n".join(lines)


def plot(res: dict, path: Path) -> None:
    """Success by method and data size; success and wrong plans executed against the minimum
    agreement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = _sizes(res)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    keys = ("ensemble_success", "naive_success", "single_best_success", "single_mean_success")
    labels = ("ENS-LSR", "naive", "best single", "mean single")
    colors = ("tab:blue", "tab:orange", "tab:red", "tab:pink")
    width = 0.8 / len(keys)
    x = np.arange(len(sizes))
    for k, (key, label, color) in enumerate(zip(keys, labels, colors, strict=True)):
        ax.bar(x + (k - 1.5) * width, [r[key] for _, r in sizes], width, label=label, color=color)
    ax.set_xticks(x, [name for name, _ in sizes])
    ax.set_ylabel("% episodes reaching the goal")
    ax.set_ylim(0, 101)
    ax.set_title(f"q4 {res['task']}: closed loop, {res['episodes']} random episodes")
    ax.legend(fontsize=7, loc="lower left")
    for (name, r), style in zip(sizes, ("-", "--"), strict=False):
        a = [row["min_agreement"] for row in r["abstention"]]
        bx.plot(
            a,
            [row["success"] for row in r["abstention"]],
            "o" + style,
            color="tab:blue",
            label=f"success, {name}",
        )
        bx.plot(
            a,
            [row["wrong_plan_episodes"] for row in r["abstention"]],
            "s" + style,
            color="tab:red",
            label=f"episodes executing a wrong plan, {name}",
        )
    bx.set_xlabel("minimum agreement")
    bx.set_ylabel("%")
    bx.set_ylim(0, 101)
    bx.set_title("ENS-LSR abstention")
    bx.legend(fontsize=6)
    for a in (ax, bx):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
