"""The ``enslsr`` command line: thin wrappers around the project's functions.

Every subcommand turns a project error into one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from enslsr import cli_runtime
from enslsr.errors import ConfigError, EnslsrError, InputError

TRAIN_INFO = "train.json"


def _cmd_data(args) -> int:
    from tasks import dataset as D

    ds = D.generate(
        args.task,
        args.tuples,
        args.holdout,
        seed=args.seed,
        size=args.size,
        action_fraction=args.action_fraction,
        progress=not args.quiet,
        lighting=args.lighting,
        contrast=args.contrast,
    )
    D.save(ds, args.out)
    if args.preview:
        D.preview(ds, args.preview, seed=args.seed)
    print(json.dumps({"out": str(args.out), **ds.manifest}))
    return 0


def _cmd_train(args) -> int:
    import torch

    from tasks import dataset as D
    from worker.model import ModelConfig
    from worker.train import TrainConfig, train_member

    torch.set_num_threads(args.threads)
    ds = D.load(args.data)
    cfg = TrainConfig(
        subset=args.subset,
        model=ModelConfig(image_size=ds.manifest["size"], width=args.width),
        epochs=args.epochs,
        **({"steps": args.steps} if args.steps is not None else {}),
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    info = {
        "data": str(Path(args.data).resolve()),
        "dataset_fingerprint": ds.fingerprint,
        "task": ds.task.name,
        "seed": args.seed,
    }
    (out / TRAIN_INFO).write_text(json.dumps(info, indent=2) + "\n")
    for m in range(args.first_member, args.first_member + args.members):
        t0 = time.perf_counter()
        path = train_member(
            ds, out / f"member-{m:02d}", member=m, seed=args.seed, cfg=cfg, progress=not args.quiet
        )
        print(
            json.dumps(
                {"member": m, "mapping": str(path), "wall_s": round(time.perf_counter() - t0, 2)}
            )
        )
    return 0


def _models_dataset(models: Path, data: str | None):
    from tasks import dataset as D

    if data is None:
        info_path = models / TRAIN_INFO
        if not info_path.is_file():
            raise ConfigError(f"{models} has no {TRAIN_INFO}; pass --data DIR")
        data = json.loads(info_path.read_text())["data"]
    return D.load(data)


def _cmd_build(args) -> int:
    from worker.slsr import build_slsr

    models = Path(args.models)
    ds = _models_dataset(models, args.data)
    mappings = sorted(models.glob("member-*/mapping.pt"))
    if not mappings:
        raise ConfigError(f"no trained members (member-*/mapping.pt) under {models}")
    out = Path(args.out) if args.out else models / "slsr"
    for mp in mappings:
        for c in args.cmax:
            t0 = time.perf_counter()
            slsr = build_slsr(mp, ds, cmax=c, min_node_size=args.min_node_size)
            path = slsr.save(out / f"{slsr.name}.slsr")
            print(
                json.dumps(
                    {
                        "slsr": str(path),
                        "nodes": slsr.manifest["nodes"],
                        "edges": slsr.manifest["edges"],
                        "components": slsr.roadmap.n_components(),
                        "build_s": round(time.perf_counter() - t0, 2),
                    }
                )
            )
    return 0


def read_png(path: str) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (OSError, UnidentifiedImageError) as e:
        raise InputError(f"cannot read image {path}: {e}") from e


def _cmd_plan(args) -> int:
    if args.slsr is None:  # ask the running ensemble over Zenoh
        from enslsr.cli_runtime import plan_remote

        return plan_remote(args)
    from client.strip import render_plans
    from tasks import get_task
    from worker.slsr import SLSR

    slsr = SLSR.load(args.slsr)
    start, goal = read_png(args.start), read_png(args.goal)
    plans = slsr.plan(start, goal, max_plans=args.max_plans)
    task = get_task(slsr.manifest["task"])
    rows = [
        (vp.images, vp.actions, f"{slsr.name} plan {k + 1}/{len(plans)}: {len(vp.actions)} actions")
        for k, vp in enumerate(plans)
    ]
    render_plans(task, start, goal, rows, args.out)
    print(
        json.dumps(
            {
                "out": str(args.out),
                "plans": len(plans),
                "actions": [vp.actions.round(2).tolist() for vp in plans],
            }
        )
    )
    return 0


def _print_result(res: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(res))
    else:
        print(
            f"{res['task']:<11} {res['method']:<8} {res['member']:<10} pairs={res['pairs']} "
            f"any={res['any']:.1f}% all={res['all']:.1f}% exists={res['exists']:.1f}%"
        )


def _cmd_evaluate(args) -> int:
    import torch

    from aggregator.selection import MEASURES
    from experiments.evaluate import evaluate_ensemble, evaluate_single, sample_pairs
    from tasks import dataset as D
    from worker.slsr import SLSR

    if args.similarity not in MEASURES:
        raise ConfigError(
            f"unknown --similarity {args.similarity!r}; choose one of {', '.join(MEASURES)}"
        )
    if args.method == "single" and args.similarity != "s":
        raise ConfigError("--similarity applies to --method ensemble only")
    torch.set_num_threads(args.threads)
    ds = D.load(args.data)
    _, hold_states = ds.states()
    pairs = sample_pairs(ds.task, hold_states, args.pairs, seed=args.seed)
    if args.method == "single":
        for path in args.slsr:
            slsr = SLSR.load(path, dataset_fingerprint=ds.fingerprint)
            _print_result(evaluate_single(slsr, ds, pairs), args.json)
        return 0
    slsrs = [SLSR.load(path, dataset_fingerprint=ds.fingerprint) for path in args.slsr]
    res = evaluate_ensemble(slsrs, ds, pairs, method=args.method, measure=args.similarity)
    _print_result(res, args.json)
    return 0


def _cmd_experiment(args) -> int:
    import torch

    from experiments.questions import run, table

    torch.set_num_threads(args.threads)
    res = run(
        args.experiment,
        args.task,
        runs=args.runs,
        out=args.out,
        members=args.members,
        seed=args.seed,
        pairs=args.pairs,
        progress=not args.quiet,
        scale={"lighting": args.lighting, "contrast": args.contrast, "steps": args.steps},
    )
    print(json.dumps(res) if args.json else table(res))
    return 0


def _cmd_bench_select(args) -> int:
    from experiments.bench_select import run_bench

    if args.members < 1 or args.plans < 1 or args.repeats < 1:
        raise ConfigError("--members, --plans and --repeats must be >= 1")
    res = run_bench(members=args.members, plans=args.plans, repeats=args.repeats, seed=args.seed)
    print(json.dumps(res) if args.json else "\n".join(f"{k:>20}: {v}" for k, v in res.items()))
    return 0


def _cmd_bench(args) -> int:
    from experiments.bench_roadmap import member_latent_map, run_bench

    latent_map = member_latent_map(args.models)
    if latent_map is None and args.models:
        raise ConfigError(f"{args.models} holds no trained 2500-tuple stacking member")
    if latent_map is None:
        res = run_bench(cmax=args.cmax, seed=args.seed)
    else:
        *arrays, directed = latent_map
        res = run_bench(*arrays, directed=directed, cmax=args.cmax, seed=args.seed)
    print(json.dumps(res) if args.json else "\n".join(f"{k:>20}: {v}" for k, v in res.items()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="enslsr", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("data", help="render a simulated dataset")
    d.add_argument("--task", choices=["stacking", "harvesting"], required=True)
    d.add_argument("--tuples", type=int, default=None, help="default: 2500 / 5000 as in the paper")
    d.add_argument("--holdout", type=int, default=1000, help="holdout observations")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", required=True)
    d.add_argument("--size", type=int, default=64, help="image side in pixels")
    d.add_argument(
        "--action-fraction", type=float, default=0.7, help="share of tuples with an action (a = 1)"
    )
    d.add_argument("--preview", default=None, help="write a contact sheet PNG of sample tuples")
    d.add_argument(
        "--lighting", type=float, default=None, help="scale of the random lighting (default 1.0)"
    )
    d.add_argument(
        "--contrast",
        type=float,
        default=None,
        help="how far apart the object colours are, (0, 1] (default 1.0; lower is harder)",
    )
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(fn=_cmd_data)

    t = sub.add_parser("train", help="train the mapping modules of an ensemble's members")
    t.add_argument("--data", required=True)
    t.add_argument("--members", type=int, default=1)
    t.add_argument("--first-member", type=int, default=0)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True)
    t.add_argument("--epochs", type=int, default=None, help="default: from --steps")
    t.add_argument(
        "--steps", type=int, default=None, help="optimizer steps per member (default 2400)"
    )
    t.add_argument("--subset", type=float, default=0.85)
    t.add_argument("--width", type=int, default=32, help="channels of the first convolution")
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(fn=_cmd_train)

    b = sub.add_parser("build", help="build one S-LSR per (mapping module, c_max)")
    b.add_argument("--models", required=True)
    b.add_argument("--cmax", type=int, nargs="+", default=[20])
    b.add_argument("--min-node-size", type=int, default=1)
    b.add_argument("--data", default=None, help="default: the dataset the models were trained on")
    b.add_argument("--out", default=None, help="default: MODELS/slsr")
    b.set_defaults(fn=_cmd_build)

    pl = sub.add_parser("plan", help="plan from a start to a goal image")
    pl.add_argument("--slsr", default=None, help="plan with this S-LSR here (default: over Zenoh)")
    pl.add_argument("--connect", default=None, help="router endpoint (tcp/127.0.0.1:7447)")
    pl.add_argument("--ensemble", default="default", help="ensemble name (over Zenoh)")
    pl.add_argument("--deadline", type=float, default=2.0, help="seconds (over Zenoh)")
    pl.add_argument("--config", default=None, help="Zenoh JSON5 config (over Zenoh)")
    pl.add_argument("--start", required=True)
    pl.add_argument("--goal", required=True)
    pl.add_argument("--out", required=True)
    pl.add_argument("--max-plans", type=int, default=100)
    pl.set_defaults(fn=_cmd_plan)

    e = sub.add_parser("evaluate", help="the paper's evaluation on holdout pairs")
    e.add_argument("--data", required=True)
    e.add_argument("--slsr", nargs="+", action="extend", required=True)
    e.add_argument("--pairs", type=int, default=1000)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--method", choices=["single", "naive", "ensemble"], default="single")
    e.add_argument(
        "--similarity",
        default="s",
        help="ENS-LSR similarity: s (= s^u + s^n), su, sn, su_eucl, su_edit, sn_indiv",
    )
    e.add_argument("--json", action="store_true")
    e.add_argument("--threads", type=int, default=2)
    e.set_defaults(fn=_cmd_evaluate)

    x = sub.add_parser("experiment", help="the paper's experiments q1, q2, q3 (resumable)")
    x.add_argument("experiment", choices=["q1", "q2", "q3"])
    x.add_argument("--task", choices=["stacking", "harvesting"], required=True)
    x.add_argument("--runs", default="runs", help="cache of data, members and S-LSRs")
    x.add_argument("--out", default="results", help="where JSON, table and plot go")
    x.add_argument(
        "--lighting",
        type=float,
        default=None,
        help="scale of the random lighting of a new dataset (default 1.0; a harder task)",
    )
    x.add_argument(
        "--contrast",
        type=float,
        default=None,
        help="object colour contrast of a new dataset, (0, 1] (default 1.0; lower is harder)",
    )
    x.add_argument(
        "--steps", type=int, default=None, help="optimizer steps per member (default 2400)"
    )
    x.add_argument("--members", type=int, default=10)
    x.add_argument("--pairs", type=int, default=1000)
    x.add_argument("--seed", type=int, default=0)
    x.add_argument("--threads", type=int, default=2)
    x.add_argument("--json", action="store_true")
    x.add_argument("--quiet", action="store_true")
    x.set_defaults(fn=_cmd_experiment)

    be = sub.add_parser("bench", help="benchmarks that print JSON")
    bsub = be.add_subparsers(dest="bench", required=True)
    br = bsub.add_parser("roadmap", help="our roadmap build against the published procedure")
    br.add_argument("--json", action="store_true")
    br.add_argument(
        "--models",
        default=None,
        help="a trained stacking models folder (default: runs/stacking/ens if "
        "cached, else a synthetic clustered latent map)",
    )
    br.add_argument("--cmax", type=int, default=20)
    br.add_argument("--seed", type=int, default=0)
    br.set_defaults(fn=_cmd_bench)
    bs = bsub.add_parser("select", help="vectorised Algorithm 1 against a loop transcription")
    bs.add_argument("--json", action="store_true")
    bs.add_argument("--members", type=int, default=10)
    bs.add_argument("--plans", type=int, default=50, help="candidate plans per member")
    bs.add_argument("--repeats", type=int, default=5)
    bs.add_argument("--seed", type=int, default=0)
    bs.set_defaults(fn=_cmd_bench_select)
    cli_runtime.register(sub, bsub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except EnslsrError as e:
        print(f"enslsr {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
