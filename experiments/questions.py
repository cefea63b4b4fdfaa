"""The paper's three experiments on one task, each resumable, writing JSON + Markdown + PNG.

* ``q1``: ten mapping modules (own seed, own 85 % of the tuples), c_max 10 (the project's
  default, DEFAULT_CMAX; the paper's q1 uses 20); for m = 3..10
  (the first m members): % all of ENS-LSR, the naive ensemble and the single members
  (mean, min, max).
* ``q2``: one mapping module (member 0) at c_max in {1, 10, 20, ..., 90}: % all and
  % exists of each S-LSR and of ENS-LSR over all ten.
* ``q3``: the similarity ablation (s^u, s^u_eucl, s^u_edit, s^n, s^n_indiv, s^n + s^u)
  over m = 3..10 with the q1 members.
* ``cmax``: the q1 ensemble with every member at each c_max of CMAX_SWEEP (how the default
  was chosen).

Every step caches its output under ``runs/<task>/`` (dataset, trained members with
per-epoch checkpoints, S-LSR artifacts), so an interrupted run continues where it stopped.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from enslsr.defaults import DEFAULT_CMAX, DEFAULT_VOTE
from enslsr.errors import ConfigError, check_int
from enslsr.worker.workspace import name_of

log = logging.getLogger("enslsr.experiments")

CMAX = DEFAULT_CMAX  # q1, q3 and quality (q2 sweeps its own; the cmax experiment CMAX_SWEEP)
Q2_CMAX = (1, 10, 20, 30, 40, 50, 60, 70, 80, 90)
CMAX_SWEEP = (1, 5, 10, 20, 30)  # the cmax experiment: the q1 ensemble at each of these
Q3_MEASURES = ("su", "su_eucl", "su_edit", "sn", "sn_indiv", "s")
LABELS = {
    "s": "s^n + s^u (ENS-LSR)",
    "su": "s^u",
    "su_eucl": "s^u_eucl",
    "su_edit": "s^u_edit",
    "sn": "s^n",
    "sn_indiv": "s^n_indiv",
}
DATA_SEED = 1  # the dataset seed of results/run_single.sh


SCALE = {
    "tuples": None,
    "holdout": 1000,
    "size": 64,
    "epochs": None,
    "width": 32,
    "lighting": None,  # None: the task's own lighting range
    "contrast": None,  # None: the task's own object colours
    "noise": None,  # None: the task's own pixel noise
    "jitter": None,  # None: the task's own position offsets
    "harsh": None,  # None: no harsh-lighting images
    "harsh_lighting": None,  # None: the default scale of harsh images
    "steps": None,  # None: worker.train's default training budget
    "holdout_seed": None,  # None: the dataset's own holdout; else one rendered anew (seeded)
    "cmax": None,  # None: CMAX (q1, q3 and quality; q2 and cmax sweep their own)
}


def _cmax(scale) -> int:
    """The c_max of q1, q3 and quality: ``scale['cmax']`` when given, else CMAX."""
    c = (scale or {}).get("cmax")
    if c is None:
        return CMAX
    return check_int("cmax", c, 1)


def prepare(task: str, runs: Path, members: int, seed: int, progress: bool = True, scale=None):
    """The task's dataset and its trained members (made or resumed), as (ds, models folder).

    ``scale`` overrides the paper-sized defaults (tuples, holdout, size, epochs, width) for
    quick runs and tests, and may set the lighting range and colour contrast of a new dataset
    (``lighting``, ``contrast``) and the members' optimizer steps (``steps``)."""
    sc = {**SCALE, **(scale or {})}
    from enslsr.defaults import RENDER_KEYS
    from enslsr.tasks import dataset as D
    from enslsr.worker.model import ModelConfig
    from enslsr.worker.train import TrainConfig
    from enslsr.worker.workspace import train_members

    data = runs / task / "data"
    if (data / "manifest.json").is_file():
        from enslsr.tasks import get_task

        ds = D.load(data)
        own = get_task(task)  # what a setting left out means: the task's own rendering
        for name in RENDER_KEYS:
            made = float(getattr(ds.task, name))
            want = float(sc[name] if sc[name] is not None else getattr(own, name))
            if made != want:
                raise ConfigError(
                    f"{data} was rendered with {name} {made}, not {want} (these settings); "
                    "use another runs folder",
                    "runs",
                )
        if sc["tuples"] is not None and ds.n_tuples != sc["tuples"]:
            raise ConfigError(
                f"{data} holds {ds.n_tuples} tuples, not {sc['tuples']}; use another runs folder",
                "runs",
            )
    else:
        ds = D.generate(
            task,
            sc["tuples"],
            sc["holdout"],
            seed=DATA_SEED,
            size=sc["size"],
            progress=progress,
            **{name: sc[name] for name in RENDER_KEYS},
        )
        D.save(ds, data)
    cfg = TrainConfig(
        model=ModelConfig(image_size=ds.manifest["size"], width=sc["width"]),
        **({"epochs": sc["epochs"]} if sc["epochs"] else {}),
        **({"steps": sc["steps"]} if sc["steps"] else {}),
    )
    models = runs / task / "ens"
    try:
        train_members(ds, models, range(members), seed=seed, cfg=cfg, progress=progress)
    except ConfigError as e:  # the members' folder is part of the runs folder here
        if e.field != "out":
            raise
        raise ConfigError(
            str(e).replace("train into another folder", "use another runs folder"), "runs"
        ) from None
    if sc["holdout_seed"] is not None:
        ds = fresh_holdout(ds, runs / task / f"holdout-{int(sc['holdout_seed'])}.npz", sc)
    return ds, models


def fresh_holdout(ds, path: Path, sc: dict):
    """``ds`` with its holdout states rendered again from ``sc['holdout_seed']`` (cached)."""
    from enslsr.tasks.holdout import (
        UnreadableHoldout,
        load_holdout,
        render_holdout,
        save_holdout,
        with_holdout,
    )

    if path.is_file():
        try:
            return with_holdout(ds, load_holdout(path, ds))
        except UnreadableHoldout as e:  # not whole (an older run's interrupted write)
            log.warning("%s; rendering it again", e)
    save_holdout(render_holdout(ds, int(sc["holdout_seed"])), path)
    return with_holdout(ds, load_holdout(path, ds))


def slsr_at(models: Path, member: int, ds, cmax: int):
    """The S-LSR of one member at ``cmax``, built once and cached in the models folder."""
    from enslsr.worker.workspace import load_or_build

    return load_or_build(models, member, ds, cmax=cmax)


def _pairs(ds, n_pairs: int, seed: int) -> np.ndarray:
    from enslsr.experiments.evaluate import sample_pairs

    _, hold = ds.states()
    return sample_pairs(ds.task, hold, n_pairs, seed=seed)


def _grid_over_m(task, runs, members, seed, n_pairs, progress, scale, **grid_kw):
    """The q1/q3 set-up: the ten members at c_max (CMAX unless ``scale`` names one),
    evaluated for every m = 3..members."""
    from enslsr.experiments.evaluate import evaluate_grid

    ds, models = prepare(task, runs, members, seed, progress, scale)
    cmax = _cmax(scale)
    slsrs = [slsr_at(models, m, ds, cmax) for m in range(members)]
    ms = list(range(3, members + 1))
    t0 = time.perf_counter()
    grid = evaluate_grid(
        slsrs,
        ds,
        _pairs(ds, n_pairs, seed),
        subsets=[tuple(range(m)) for m in ms],
        progress=progress,
        **grid_kw,
    )
    return slsrs, ms, grid, t0


def run_q1(task, runs, members, seed, n_pairs, progress=True, scale=None) -> dict:
    slsrs, ms, grid, t0 = _grid_over_m(
        task,
        runs,
        members,
        seed,
        n_pairs,
        progress,
        scale,
        measures=["s"],
        explain=[tuple(range(members))],
    )
    single = [grid.summary(("single", i)) for i in range(members)]
    all_single = np.array([s["all"] for s in single])
    ens = [grid.summary(("ensemble", "s", tuple(range(m)))) for m in ms]
    nai = [grid.summary(("naive", tuple(range(m)))) for m in ms]
    out = {
        "task": task,
        "experiment": "q1",
        "cmax": _cmax(scale),
        "pairs": n_pairs,
        "seed": seed,
        "m": ms,
        "ensemble_all": [e["all"] for e in ens],
        "ensemble_any": [e["any"] for e in ens],
        "ensemble_exists": [e["exists"] for e in ens],
        "ensemble_optimal": [e["optimal"] for e in ens],
        "ensemble_extra_actions": [e["extra_actions"] for e in ens],
        "ensemble_duplicates": [e["duplicates"] for e in ens],
        "ensemble_readable": [e["readable"] for e in ens],
        "ensemble_readable_observed": [e["readable_observed"] for e in ens],
        "naive_all": [n["all"] for n in nai],
        "naive_optimal": [n["optimal"] for n in nai],
        "single_mean_all": [round(float(all_single[:m].mean()), 2) for m in ms],
        "single_min_all": [float(all_single[:m].min()) for m in ms],
        "single_best_all": [float(all_single[:m].max()) for m in ms],
        "ensemble_failures": grid.failures.get(("ensemble", "s", tuple(range(members))), {}),
        "single": [
            {
                "member": name_of(s),
                **r,
                "exists_minus_all": round(r["exists"] - r["all"], 2),
                **(reading.summary() if reading else {}),
                "training_time_s": s.manifest.get("training_time_s"),
            }
            for s, r, reading in zip(slsrs, single, grid.readings or [None] * members, strict=True)
        ],
        "eval_s": round(time.perf_counter() - t0, 1),
    }
    return out


def run_q2(task, runs, members, seed, n_pairs, progress=True, scale=None) -> dict:
    from enslsr.experiments.evaluate import evaluate_grid

    ds, models = prepare(task, runs, 1, seed, progress, scale)
    slsrs = [slsr_at(models, 0, ds, c) for c in Q2_CMAX]
    everyone = tuple(range(len(slsrs)))
    t0 = time.perf_counter()
    grid = evaluate_grid(
        slsrs, ds, _pairs(ds, n_pairs, seed), subsets=[everyone], progress=progress
    )
    ens = grid.summary(("ensemble", "s", everyone))
    single = [grid.summary(("single", i)) for i in everyone]
    return {
        "task": task,
        "experiment": "q2",
        "pairs": n_pairs,
        "seed": seed,
        "member": 0,
        "cmax": list(Q2_CMAX),
        "single_all": [s["all"] for s in single],
        "single_exists": [s["exists"] for s in single],
        "single_any": [s["any"] for s in single],
        "ensemble_all": ens["all"],
        "ensemble_exists": ens["exists"],
        "ensemble_any": ens["any"],
        "naive_all": grid.summary(("naive", everyone))["all"],
        "nodes": [int(len(s.roadmap.centroids)) for s in slsrs],
        "edges": [int(len(s.roadmap.edges)) for s in slsrs],
        "eval_s": round(time.perf_counter() - t0, 1),
    }


def run_q3(task, runs, members, seed, n_pairs, progress=True, scale=None) -> dict:
    _, ms, grid, t0 = _grid_over_m(
        task,
        runs,
        members,
        seed,
        n_pairs,
        progress,
        scale,
        measures=list(Q3_MEASURES),
        naive=False,
    )
    return {
        "task": task,
        "experiment": "q3",
        "cmax": _cmax(scale),
        "pairs": n_pairs,
        "seed": seed,
        "m": ms,
        **{
            f"{k}_all": [grid.summary(("ensemble", k, tuple(range(m))))["all"] for m in ms]
            for k in Q3_MEASURES
        },
        "eval_s": round(time.perf_counter() - t0, 1),
    }


# The roadmap and planner options compared by the quality experiment: (name, compose
# pick-and-place edges, join the views of one scene, rounds of the by-action join (0: none),
# merge quantile, distinct action sequences, the snap's vote (0: the nearest centroid));
# the one marked "(default)" is the default
# fmt: off
VOTE = DEFAULT_VOTE
QUALITY_OPTIONS = (
    ("published: shortest paths of the c_max cut", False, False, 0, None, False, 0),
    ("distinct action sequences", False, False, 0, None, True, 0),
    ("+ composed edges", True, False, 0, None, True, 0),
    ("+ composed edges + views of one scene joined", True, True, 0, None, True, 0),
    ("+ views joined + the nearest observation's node (vote of 1)", True, True, 0, None, True, 1),
    ("+ views joined + snap by a vote of 5", True, True, 0, None, True, 5),
    (f"+ views joined + snap by a vote of {VOTE} (default)", True, True, 0, None, True, VOTE),
    ("+ views joined + snap by a vote of 15", True, True, 0, None, True, 15),
    ("+ views joined + vote + actions joined once", True, True, 1, None, True, VOTE),
    ("+ views and actions joined + vote", True, True, 20, None, True, VOTE),
    ("+ composed edges + merged by distance (q 0.99) + vote", True, False, 0, 0.99, True, VOTE),
)

# fmt: on


QUALITY_KEYS = ("any", "all", "exists", "optimal", "extra_actions", "duplicates")


def run_quality(task, runs, members, seed, n_pairs, progress=True, scale=None) -> dict:
    """Plan quality under each roadmap/planner option on the q1 members (at _cmax):
    single members (mean) and ENS-LSR over all of them; the S-LSRs are built in memory."""
    from enslsr.experiments.evaluate import coverage_bound, evaluate_grid
    from enslsr.worker.roadmap import RoadmapConfig, action_join
    from enslsr.worker.slsr import SLSR, build_slsr
    from enslsr.worker.workspace import mapping_path

    ds, models = prepare(task, runs, members, seed, progress, scale)
    cmax = _cmax(scale)
    pairs = _pairs(ds, n_pairs, seed)
    everyone = tuple(range(members))
    rows = []
    t0 = time.perf_counter()
    built, built_for = [], None
    for name, compose, evidence, by_action, merge, distinct, vote in QUALITY_OPTIONS:
        config = RoadmapConfig(
            cmax=cmax,
            compose=compose,
            merge_evidence=evidence,
            merge_quantile=merge,
            vote=vote,
            **action_join(by_action),
        )
        # the vote only acts when a query is planned: rows that differ in it alone (they
        # follow each other) share one build, which keeps the observations' latents
        shared = replace(config, vote=1)
        if shared != built_for:
            built = [build_slsr(mapping_path(models, m), ds, config=shared) for m in everyone]
            built_for = shared
        slsrs = [
            SLSR(
                s.model,
                replace(s.roadmap, vote=vote),
                {**s.manifest, "roadmap_config": config.to_dict()},
                s.node_images,
            )
            for s in built
        ]
        grid = evaluate_grid(slsrs, ds, pairs, subsets=[everyone], distinct=distinct, read=False)
        single = [grid.summary(("single", i)) for i in everyone]
        row = {
            "option": name,
            "compose": compose,
            "merge_evidence": evidence,
            "merge_by_action": config.merge_by_action,
            "merge_rounds": by_action,
            "merge_quantile": merge,
            "distinct": distinct,
            "vote": vote,
        }
        for key, val in (
            ("ensemble", grid.summary(("ensemble", "s", everyone))),
            ("naive", grid.summary(("naive", everyone))),
        ):
            row |= {f"{key}_{k}": val[k] for k in (*QUALITY_KEYS, "any_optimal")}
        for k in QUALITY_KEYS:
            vals = [s[k] for s in single if s[k] is not None]
            row[f"single_mean_{k}"] = round(float(np.mean(vals)), 2) if vals else None
        row["nodes_mean"] = round(float(np.mean([len(s.roadmap.centroids) for s in slsrs])), 1)
        rows.append(row)
    return {
        "task": task,
        "experiment": "quality",
        "cmax": cmax,
        "pairs": n_pairs,
        "seed": seed,
        "members": members,
        "options": rows,
        "coverage": coverage_bound(ds, pairs),
        "eval_s": round(time.perf_counter() - t0, 1),
    }


def run_cmax(task, runs, members, seed, n_pairs, progress=True, scale=None) -> dict:
    """The q1 ensemble (every member) at each c_max of CMAX_SWEEP: ENS-LSR, the naive
    ensemble and the single members, at m = 3 and m = members, with plan quality; what
    the default c_max (enslsr.defaults.DEFAULT_CMAX) was chosen by."""
    from enslsr.experiments.evaluate import evaluate_grid

    ds, models = prepare(task, runs, members, seed, progress, scale)
    pairs = _pairs(ds, n_pairs, seed)
    everyone, first3 = tuple(range(members)), (0, 1, 2)
    rows = []
    t0 = time.perf_counter()
    for c in CMAX_SWEEP:
        slsrs = [slsr_at(models, m, ds, c) for m in everyone]
        grid = evaluate_grid(slsrs, ds, pairs, subsets=[first3, everyone], read=False)
        single = [grid.summary(("single", i)) for i in everyone]
        ens = grid.summary(("ensemble", "s", everyone))
        nai = grid.summary(("naive", everyone))
        alls = np.array([r["all"] for r in single])
        wrong = np.array([r["exists"] - r["all"] for r in single])
        rows.append(
            {
                "cmax": c,
                "ensemble_all": ens["all"],
                "ensemble_exists": ens["exists"],
                "ensemble_optimal": ens["optimal"],
                "ensemble_all_m3": grid.summary(("ensemble", "s", first3))["all"],
                "naive_all": nai["all"],
                "naive_all_m3": grid.summary(("naive", first3))["all"],
                "naive_any_optimal": nai["any_optimal"],
                "single_all": alls.tolist(),
                "single_exists_minus_all": np.round(wrong, 2).tolist(),
                "single_mean_all": round(float(alls.mean()), 2),
                "single_best_all": float(alls.max()),
                "members_with_wrong_plans": int((wrong >= 1.0).sum()),
                "nodes_mean": round(float(np.mean([len(s.roadmap.centroids) for s in slsrs])), 1),
            }
        )
    return {
        "task": task,
        "experiment": "cmax",
        "default_cmax": CMAX,
        "pairs": n_pairs,
        "seed": seed,
        "members": members,
        "rows": rows,
        "eval_s": round(time.perf_counter() - t0, 1),
    }


RUNNERS = {"q1": run_q1, "q2": run_q2, "q3": run_q3, "quality": run_quality, "cmax": run_cmax}


def _num(v, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def table(res: dict) -> str:
    """The result as a Markdown table."""
    exp = res["experiment"]
    if exp == "quality":
        head = (
            "| option | ENS-LSR % all | % exists | optimal % | extra actions | duplicates % "
            "| single mean % all | single optimal % | nodes | some member optimal % |"
        )
        rows = [
            f"| {r['option']} | {r['ensemble_all']:.1f} | {r['ensemble_exists']:.1f} "
            f"| {_num(r['ensemble_optimal'])} | {_num(r['ensemble_extra_actions'], 2)} "
            f"| {_num(r['ensemble_duplicates'])} | {_num(r['single_mean_all'])} "
            f"| {_num(r['single_mean_optimal'])} | {r['nodes_mean']:.0f} "
            f"| {_num(r.get('naive_any_optimal'))} |"
            for r in res["options"]
        ]
        lines = [head, "|---" * 10 + "|", *rows]
        cov = res.get("coverage")
        if cov:  # what the training tuples allow at best (evaluate.coverage_bound)
            lines += [
                "",
                f"Optimal plans the training data allows at best: {cov['optimal_observed']:.1f} % "
                f"of the pairs on its {cov['transitions']} observed transitions, "
                f"{cov['optimal_composed']:.1f} % with any two moves that make one legal "
                f"action composed, {_num(cov.get('optimal_chained'))} % with compositions "
                "repeated as the roadmap repeats them, and "
                f"{_num(cov.get('optimal_roadmap'))} % on a roadmap of one node per scene "
                "that composes as the members' roadmaps do (two moves of one object only): "
                "the most any member reaches.",
            ]
        return "\n".join(lines)
    if exp == "cmax":
        m = res["members"]
        small = m == 3  # m = 3 is the ensemble itself: no second m = 3 column
        head = (
            f"| c_max | ENS-LSR % all (m = {m}) | ENS-LSR optimal % "
            + ("" if small else "| ENS-LSR % all (m = 3) ")
            + f"| naive % all (m = {m if small else f'3 / {m}'}) | single mean % all "
            "| best single % all | members with wrong plans | some member optimal % | nodes |"
        )
        rows = [
            f"| {r['cmax']}{' (default)' if r['cmax'] == res['default_cmax'] else ''} "
            f"| {r['ensemble_all']:.1f} | {_num(r['ensemble_optimal'])} "
            + ("" if small else f"| {r['ensemble_all_m3']:.1f} ")
            + "| "
            + ("" if small else f"{r['naive_all_m3']:.1f} / ")
            + f"{r['naive_all']:.1f} | {r['single_mean_all']:.1f} | {r['single_best_all']:.1f} "
            f"| {r['members_with_wrong_plans']} of {m} | {_num(r['naive_any_optimal'])} "
            f"| {r['nodes_mean']:.0f} |"
            for r in res["rows"]
        ]
        return "\n".join([head, "|---" * (9 if small else 10) + "|", *rows])
    if exp == "q1":
        head = (
            "| m | ENS-LSR % all | naive % all | single mean | single min | single max "
            "| ENS-LSR optimal % | ENS-LSR extra actions |"
        )
        rows = [
            f"| {m} | {e:.1f} | {n:.1f} | {a:.1f} | {lo:.1f} | {hi:.1f} "
            f"| {_num(o)} | {_num(x, 2)} |"
            for m, e, n, a, lo, hi, o, x in zip(
                res["m"],
                res["ensemble_all"],
                res["naive_all"],
                res["single_mean_all"],
                res["single_min_all"],
                res["single_best_all"],
                res.get("ensemble_optimal", [None] * len(res["m"])),
                res.get("ensemble_extra_actions", [None] * len(res["m"])),
                strict=True,
            )
        ]
        members = [
            "| member | % all | % exists - % all | optimal % | decoded readable % | "
            "observed readable % |",
            "|---|---|---|---|---|---|",
        ] + [
            f"| {r['member']} | {r['all']:.1f} | {_num(r.get('exists_minus_all'))} "
            f"| {_num(r.get('optimal'))} | {_num(r.get('decoded_readable_pure_nodes'))} "
            f"| {_num(r.get('observed_readable_pure_nodes'))} |"
            for r in res["single"]
        ]
        return "\n".join([head, "|---" * 8 + "|", *rows, "", *members])
    if exp == "q2":
        cols = ["ENS-LSR", *(f"c_max={c}" for c in res["cmax"])]
        return "\n".join(
            [
                "| " + res["task"] + " | " + " | ".join(cols) + " |",
                "|---" * (len(cols) + 1) + "|",
                "| % all | "
                + " | ".join(f"{v:.1f}" for v in [res["ensemble_all"], *res["single_all"]])
                + " |",
                "| % exists | "
                + " | ".join(f"{v:.1f}" for v in [res["ensemble_exists"], *res["single_exists"]])
                + " |",
            ]
        )
    head = "| m | " + " | ".join(LABELS[k] for k in Q3_MEASURES) + " |"
    rows = [
        f"| {m} | " + " | ".join(f"{res[k + '_all'][t]:.1f}" for k in Q3_MEASURES) + " |"
        for t, m in enumerate(res["m"])
    ]
    return "\n".join([head, "|---" * (len(Q3_MEASURES) + 1) + "|", *rows])


def plot(res: dict, path: Path) -> None:
    """A PNG in the style of the paper's figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    exp = res["experiment"]
    if exp == "quality":
        x = np.arange(len(res["options"]))
        ens = [r["ensemble_all"] for r in res["options"]]
        opt = [r["ensemble_optimal"] or 0.0 for r in res["options"]]
        ax.bar(x - 0.2, ens, 0.4, color="tab:blue", label="ENS-LSR % all")
        ax.bar(x + 0.2, opt, 0.4, color="tab:green", label="ENS-LSR % optimal length")
        ax.set_xticks(x, [str(k + 1) for k in x])
        ax.set_xlabel("option (see the table)")
    elif exp == "q1":
        m = res["m"]
        # naive first and wider, so ENS-LSR stays visible where the two coincide
        ax.plot(m, res["naive_all"], "s-", color="tab:orange", lw=4, ms=9, label="naive ensemble")
        ax.plot(m, res["ensemble_all"], "o-", color="tab:blue", label="ENS-LSR")
        ax.plot(m, res["single_mean_all"], "o", color="tab:red", label="single S-LSRs (mean)")
        ax.fill_between(
            m,
            res["single_min_all"],
            res["single_best_all"],
            color="tab:red",
            alpha=0.2,
            label="single S-LSRs (min-max)",
        )
        ax.set_xlabel("number of S-LSRs m")
    elif exp == "cmax":
        x = np.arange(len(res["rows"]))
        for key, style, label in (
            ("ensemble_all", "o-", "ENS-LSR % all"),
            ("ensemble_optimal", "^-", "ENS-LSR % optimal length"),
            ("single_mean_all", "s--", "single mean % all"),
            ("naive_all", "x:", "naive % all"),
        ):
            ax.plot(x, [r[key] or 0.0 for r in res["rows"]], style, label=label)
        ax.set_xticks(x, [str(r["cmax"]) for r in res["rows"]])
        ax.set_xlabel("c_max (every member)")
    elif exp == "q2":
        x = np.arange(len(res["cmax"]))
        ax.bar(x - 0.2, res["single_all"], 0.4, color="tab:red", label="S-LSR % all")
        ax.bar(x + 0.2, res["single_exists"], 0.4, color="tab:gray", label="S-LSR % exists")
        ax.axhline(res["ensemble_all"], color="tab:blue", label="ENS-LSR % all")
        ax.axhline(res["ensemble_exists"], color="tab:blue", ls="--", label="ENS-LSR % exists")
        ax.set_xticks(x, [str(c) for c in res["cmax"]])
        ax.set_xlabel("c_max")
    else:
        for k, style in zip(Q3_MEASURES, ["o-", "s-", "^-", "v-", "D-", "o-"], strict=True):
            ax.plot(res["m"], res[k + "_all"], style, label=LABELS[k], lw=2.5 if k == "s" else 1.2)
        ax.set_xlabel("number of S-LSRs m")
    ax.set_ylabel("%")
    ax.set_title(f"{exp} {res['task']}")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run(
    experiment: str,
    task: str,
    *,
    runs="runs",
    out="results",
    members: int = 10,
    seed: int = 0,
    pairs: int = 1000,
    progress: bool = True,
    scale: dict | None = None,
) -> dict:
    """Run one experiment (resuming cached steps) and write its JSON, table and plot."""
    if experiment not in RUNNERS:
        raise ConfigError(
            f"unknown experiment {experiment!r}; choose one of {sorted(RUNNERS)}", "experiment"
        )
    if members < 3:
        raise ConfigError(f"members must be >= 3 (m runs from 3), got {members}", "members")
    _cmax(scale)  # a bad c_max is refused before any data or member is made
    res = RUNNERS[experiment](task, Path(runs), members, seed, pairs, progress, scale)
    holdout_seed = (scale or {}).get("holdout_seed")
    if holdout_seed is not None:
        res["holdout_seed"] = int(holdout_seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "" if holdout_seed is None else f"-holdout-{int(holdout_seed)}"
    stem = out / f"{experiment}-{task}{suffix}"
    stem.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")
    stem.with_suffix(".md").write_text(table(res) + "\n")
    plot(res, stem.with_suffix(".png"))
    return res
