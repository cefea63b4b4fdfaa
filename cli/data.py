"""``enslsr data``, ``enslsr train``, ``enslsr build``: datasets, mapping modules, S-LSRs."""

from __future__ import annotations

import time
from pathlib import Path

from enslsr.cli.common import add_output, add_render, emit, progress, render_kwargs
from enslsr.defaults import PRESETS


def cmd_data(args) -> int:
    from enslsr.tasks import dataset as D

    ds = D.generate(
        args.task,
        args.tuples,
        args.holdout,
        seed=args.seed,
        size=args.size,
        action_fraction=args.action_fraction,
        progress=progress(args),
        **render_kwargs(args, args.task),
    )
    D.save(ds, args.out)
    if args.preview:
        D.preview(ds, args.preview, seed=args.seed)
    emit(args, {"out": str(args.out), **ds.manifest})
    return 0


def cmd_train(args) -> int:
    import torch

    from enslsr.defaults import preset, preset_of
    from enslsr.tasks import dataset as D
    from enslsr.worker.model import ModelConfig
    from enslsr.worker.train import TrainConfig
    from enslsr.worker.workspace import train_members

    torch.set_num_threads(args.threads)
    ds = D.load(args.data)
    steps = args.steps
    if steps is None and args.epochs is None:
        # the budget of the preset the data was rendered with (--preset, else recognised
        # from the dataset's render settings)
        name = args.preset or preset_of(ds.task.name, ds.manifest.get("render", {}))
        steps = preset(name, ds.task.name).get("steps") if name else None
    cfg = TrainConfig(
        subset=args.subset,
        model=ModelConfig(image_size=ds.manifest["size"], width=args.width),
        epochs=args.epochs,
        **({"steps": steps} if steps is not None else {}),
    )
    rows = []
    for m in range(args.first_member, args.first_member + args.members):
        t0 = time.perf_counter()
        [path] = train_members(
            ds, Path(args.out), [m], seed=args.seed, cfg=cfg, progress=progress(args)
        )
        rows.append(
            {"member": m, "mapping": str(path), "wall_s": round(time.perf_counter() - t0, 2)}
        )
    emit(args, {"members": rows}, "\n".join(f"member {r['member']}: {r['mapping']}" for r in rows))
    return 0


def cmd_build(args) -> int:
    from enslsr.worker.workspace import dataset_for, load_or_build, name_of, trained_members

    models = Path(args.models)
    members = trained_members(models)
    if not members:
        from enslsr.errors import ConfigError

        raise ConfigError(f"no trained members (member-*/mapping.pt) under {models}", "models")
    ds = dataset_for(models, args.data)
    rows = []
    for m in members:
        for c in args.cmax:
            t0 = time.perf_counter()
            slsr = load_or_build(
                models, m, ds, cmax=c, min_node_size=args.min_node_size, folder=args.out
            )
            rows.append(
                {
                    "slsr": name_of(slsr),
                    "nodes": slsr.manifest["nodes"],
                    "edges": slsr.manifest["edges"],
                    "components": slsr.roadmap.n_components(),
                    "build_s": round(time.perf_counter() - t0, 2),
                }
            )
    human = "\n".join(
        f"{r['slsr']}: {r['nodes']} nodes, {r['edges']} edges, {r['components']} components"
        for r in rows
    )
    emit(args, {"slsrs": rows}, human)
    return 0


def register(sub) -> None:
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
    add_render(d)
    add_output(d)
    d.set_defaults(fn=cmd_data)

    t = sub.add_parser("train", help="train the mapping modules of an ensemble's members")
    t.add_argument("--data", required=True)
    t.add_argument("--members", type=int, default=1)
    t.add_argument("--first-member", type=int, default=0)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="the models folder")
    t.add_argument("--epochs", type=int, default=None, help="default: from --steps")
    t.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimizer steps per member (default: the preset's; paper: 3000 stacking, "
        "2400 harvesting)",
    )
    t.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="training budget of this preset (default: the preset the data was rendered with)",
    )
    t.add_argument("--subset", type=float, default=0.85)
    t.add_argument("--width", type=int, default=32, help="channels of the first convolution")
    t.add_argument("--threads", type=int, default=2)
    add_output(t)
    t.set_defaults(fn=cmd_train)

    b = sub.add_parser("build", help="build one S-LSR per (mapping module, c_max)")
    b.add_argument("--models", required=True, help="the models folder of `enslsr train`")
    b.add_argument("--cmax", type=int, nargs="+", default=[20])
    b.add_argument("--min-node-size", type=int, default=1)
    b.add_argument("--data", default=None, help="default: the dataset the models were trained on")
    b.add_argument("--out", default=None, help="folder of the S-LSR files (default MODELS/slsr)")
    add_output(b, progress=False)
    b.set_defaults(fn=cmd_build)
