"""``enslsr data`` (render, ``import``, ``export``), ``enslsr train``, ``enslsr build``:
datasets, mapping modules, S-LSRs."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from enslsr.cli.common import (
    add_output,
    add_render,
    emit,
    png_path,
    positive_int,
    progress,
    render_kwargs,
)
from enslsr.defaults import DEFAULT_CMAX, DEFAULT_VOTE, PRESETS

DEVICE_HELP = "auto (cuda when torch sees one), cpu or cuda"


def add_device(p) -> None:
    from enslsr.defaults import DEVICES

    p.add_argument("--device", choices=DEVICES, default="auto", help=DEVICE_HELP)


def _trainable_size(size: int) -> None:
    """Refuse, before rendering, an image size no mapping module takes (``train`` would)."""
    from enslsr.errors import ConfigError
    from enslsr.worker.model import model_for_size

    try:
        model_for_size(int(size))
    except ConfigError as e:
        raise ConfigError(f"size {size}: no mapping module takes it ({e})", "size") from None


def cmd_data(args) -> int:
    from enslsr.errors import ConfigError
    from enslsr.tasks import dataset as D

    if args.data_command == "import":
        return cmd_import(args)
    if args.data_command == "export":
        return cmd_export(args)
    for name in ("task", "out"):
        if getattr(args, name) is None:
            raise ConfigError(f"{name} is required to render a dataset", name)
    _trainable_size(args.size)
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


def cmd_import(args) -> int:
    from enslsr.errors import ConfigError
    from enslsr.tasks import dataset as D
    from enslsr.tasks.formats import ImportOptions, import_data, parse_grid

    if args.seed is not None and not args.holdout and not args.preview:
        raise ConfigError(
            "seed seeds the --holdout draw and the --preview, and neither is asked for",
            "seed",
        )
    seed = 0 if args.seed is None else args.seed
    opts = ImportOptions(
        size=args.size,
        directed=args.directed,
        holdout=args.holdout,
        holdout_from=args.holdout_from,
        seed=seed,
        action=args.action,
        grid=parse_grid(args.grid) if args.grid else None,
        reverse=args.reverse,
        task=args.task,
        name=args.name,
        render={k: v for k in ("lighting", "contrast") if (v := getattr(args, k)) is not None},
    )
    ds = import_data(args.format, args.source, opts)
    D.save(ds, args.out)
    if args.preview:
        D.preview(ds, args.preview, seed=seed)
    m = ds.manifest
    human = (
        f"{m['task']}: {m['tuples']} tuples ({m['action_tuples']} with an action), "
        f"{m['observations']} observations, {m['holdout']} holdout, {m['size']} px, "
        f"{'directed' if m['directed'] else 'undirected'}, {m['action']['kind']} actions of "
        f"width {m['action']['width']}, {'labelled' if m['labelled'] else 'unlabelled'}; "
        f"wrote {args.out}"
    )
    emit(args, {"out": str(args.out), **m}, human)
    return 0


def cmd_export(args) -> int:
    from enslsr.tasks import dataset as D
    from enslsr.tasks.formats import export_data

    ds = D.load(args.data)
    paths = export_data(args.format, ds, args.out)
    res = {"format": args.format, "written": [str(p) for p in paths], "tuples": ds.n_tuples}
    res |= {"holdout": int(len(ds.holdout)), "labelled": ds.labelled}
    emit(args, res, f"wrote {', '.join(res['written'])}")
    return 0


def cmd_train(args) -> int:
    import torch

    from enslsr.defaults import preset, preset_of
    from enslsr.errors import ConfigError
    from enslsr.tasks import dataset as D
    from enslsr.worker import artifact
    from enslsr.worker.model import model_for_size
    from enslsr.worker.train import TrainConfig
    from enslsr.worker.workspace import train_members

    if args.members < 1:
        raise ConfigError(f"members must be >= 1, got {args.members}", "members")
    if args.steps is not None and args.epochs is not None:
        raise ConfigError("give --steps or --epochs, not both", "steps")
    torch.set_num_threads(args.threads)
    ds = D.load(args.data)
    steps = args.steps
    if steps is None and args.epochs is None:
        # the budget of the preset the data was rendered with (--preset, else recognised
        # from the dataset's render settings)
        # (an imported dataset that follows no simulated task: the default budget)
        task = ds.task.name if ds.task is not None else None
        name = args.preset or (preset_of(task, ds.manifest.get("render", {})) if task else None)
        steps = preset(name, ds.name).get("steps") if name else None
    cfg = TrainConfig(
        subset=args.subset,
        model=model_for_size(ds.manifest["size"], args.arch, width=args.width),
        epochs=args.epochs,
        **({"steps": steps} if steps is not None else {}),
        **({"batch_size": args.batch_size} if args.batch_size is not None else {}),
    )
    rows = []
    for m in range(args.first_member, args.first_member + args.members):
        t0 = time.perf_counter()
        [path] = train_members(
            ds,
            Path(args.out),
            [m],
            seed=args.seed,
            cfg=cfg,
            progress=progress(args),
            device=args.device,
        )
        digest = artifact.read(path, "mapping")["manifest"].get("weights_sha256")
        rows.append(
            {
                "member": m,
                "mapping": str(path),
                "weights_sha256": digest,
                "wall_s": round(time.perf_counter() - t0, 2),
            }
        )
    human = "\n".join(
        f"member {r['member']}: {r['mapping']} (weights {(r['weights_sha256'] or '?')[:12]})"
        for r in rows
    )
    emit(args, {"members": rows}, human)
    return 0


def cmd_build(args) -> int:
    from enslsr.errors import ConfigError
    from enslsr.worker.workspace import dataset_for, load_or_build, name_of, trained_members

    models = Path(args.models)
    members = trained_members(models)
    if not members:
        raise ConfigError(f"no trained members (member-*/mapping.pt) under {models}", "models")
    ds = dataset_for(models, args.data)
    if not ds.a.any():  # nodes and edges come from the action tuples
        raise ConfigError(
            f"{ds.path} holds no action tuple (only pairs without an action), so no roadmap "
            "can have a node or an edge: render or import data with actions",
            "data" if args.data else "models",
        )
    if args.min_node_size > len(ds.observations):
        raise ConfigError(
            f"--min-node-size {args.min_node_size} is more than the dataset's "
            f"{len(ds.observations)} observations: every roadmap would have no node",
            "min_node_size",
        )
    rows = []
    for m in members:
        for c in args.cmax:
            t0 = time.perf_counter()
            slsr = load_or_build(
                models,
                m,
                ds,
                cmax=c,
                min_node_size=args.min_node_size,
                folder=args.out,
                device=args.device,
                merge_rounds=args.merge_rounds,
                vote=args.vote,
            )
            rows.append(
                {
                    "slsr": name_of(slsr),
                    "nodes": slsr.manifest["nodes"],
                    "edges": slsr.manifest["edges"],
                    "components": slsr.roadmap.n_components(),
                    "roadmap_sha256": slsr.manifest.get("roadmap_sha256"),
                    "build_s": round(time.perf_counter() - t0, 2),
                }
            )
    human = "\n".join(
        f"{r['slsr']}: {r['nodes']} nodes, {r['edges']} edges, {r['components']} components"
        f" (roadmap {(r['roadmap_sha256'] or '?')[:12]})"
        for r in rows
    )
    emit(args, {"slsrs": rows}, human)
    empty = [r["slsr"] for r in rows if r["nodes"] == 0]
    if empty:  # written (and listed above) but of no use: say so, and fail the command
        raise ConfigError(
            f"{', '.join(empty)} {'has' if len(empty) == 1 else 'have'} no node: no cluster "
            f"at the cut holds {args.min_node_size} observations; lower --min-node-size",
            "min_node_size",
        )
    return 0


def _register_import(dsub) -> None:
    from enslsr.tasks import TASKS
    from enslsr.tasks.actions import KINDS, REVERSALS
    from enslsr.tasks.formats import FORMATS

    im = dsub.add_parser(
        "import", help="import a dataset: an LSR pickle or a folder (docs/DATA.md)"
    )
    im.add_argument("source", help="the pickle file or the folder")
    im.add_argument("--format", choices=FORMATS, required=True)
    im.add_argument("--out", required=True, help="the dataset folder to write")
    im.add_argument("--size", type=int, default=None, help="resize images to PX x PX")
    im.add_argument(
        "--directed",
        action="store_const",
        const=True,
        default=None,
        help="the roadmaps are directed graphs (default: undirected, or the folder's)",
    )
    im.add_argument(
        "--undirected", dest="directed", action="store_const", const=False, help=argparse.SUPPRESS
    )
    im.add_argument(
        "--holdout",
        type=int,
        default=0,
        help="set N observations apart for evaluation (seeded draw of tuples)",
    )
    im.add_argument(
        "--holdout-from", default=None, help="a pickle whose observations are the holdout"
    )
    im.add_argument(
        "--seed", type=int, default=None, help="seed of the --holdout draw and the --preview (0)"
    )
    im.add_argument(
        "--action",
        choices=KINDS,
        default=None,
        help="what the actions are: grid or image pick-and-places, or a plain vector "
        "(default: the folder's dataset.json, else grid)",
    )
    im.add_argument("--grid", default=None, help="COLSxROWS of grid actions (default: inferred)")
    im.add_argument(
        "--reverse",
        choices=REVERSALS,
        default=None,
        help="how a vector action is walked back on an undirected edge",
    )
    for name in ("lighting", "contrast"):
        im.add_argument(
            f"--{name}",
            type=float,
            default=None,
            help=f"the {name} the --task data was rendered with (a pickle does not say; "
            "default: dataset.json's, else the task's own)",
        )
    im.add_argument(
        "--task",
        choices=sorted(TASKS),
        default=None,
        help="the labels are this simulated task's state ids: judge plans by its rules",
    )
    im.add_argument("--name", default=None, help="the dataset's name (default: the file's)")
    im.add_argument(
        "--preview", type=png_path, default=None, help="write a contact sheet PNG of sample tuples"
    )
    add_output(im)  # --quiet too: accepted like every data command's, nothing to hide

    ex = dsub.add_parser("export", help="export a dataset to the folder or LSR pickle format")
    ex.add_argument("--format", choices=FORMATS, required=True)
    ex.add_argument("--data", required=True, help="the dataset folder")
    ex.add_argument(
        "--out", required=True, help="the folder, or the pickle (holdout: NAME.holdout.pkl)"
    )
    add_output(ex)


def register(sub) -> None:
    d = sub.add_parser(
        "data", help="render a simulated dataset, or import / export one (data import --help)"
    )
    d.add_argument("--task", choices=["stacking", "harvesting"], default=None)
    d.add_argument("--tuples", type=int, default=None, help="default: 2500 / 5000 as in the paper")
    d.add_argument("--holdout", type=int, default=1000, help="holdout observations")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default=None)
    d.add_argument("--size", type=int, default=64, help="image side in pixels")
    d.add_argument(
        "--action-fraction", type=float, default=0.7, help="share of tuples with an action (a = 1)"
    )
    d.add_argument(
        "--preview", type=png_path, default=None, help="write a contact sheet PNG of sample tuples"
    )
    add_render(d)
    add_output(d)
    d.set_defaults(fn=cmd_data, data_command=None)
    _register_import(
        d.add_subparsers(dest="data_command", required=False, metavar="{import,export}")
    )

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
        help="optimizer steps per member, as whole passes over the tuples (the nearest "
        "number of epochs, at least one; default: the preset's; paper: 3000 stacking, "
        "2400 harvesting)",
    )
    t.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="training budget of this preset (default: the preset the data was rendered with)",
    )
    t.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="tuples per optimizer step, 2 or more (default 64)",
    )
    t.add_argument("--subset", type=float, default=0.85)
    t.add_argument("--width", type=int, default=32, help="channels of the first convolution")
    t.add_argument(
        "--arch",
        choices=["auto", "conv", "resnet"],
        default="auto",
        help="the mapping module: auto (conv below 128 px, residual from 128), conv, resnet",
    )
    t.add_argument("--threads", type=positive_int, default=2)
    add_device(t)
    add_output(t)
    t.set_defaults(fn=cmd_train)

    b = sub.add_parser("build", help="build one S-LSR per (mapping module, c_max)")
    b.add_argument("--models", required=True, help="the models folder of `enslsr train`")
    b.add_argument(
        "--cmax",
        type=int,
        nargs="+",
        default=[DEFAULT_CMAX],
        help=f"one S-LSR per value (default {DEFAULT_CMAX}; the paper's q1: 20)",
    )
    b.add_argument(
        "--min-node-size",
        type=int,  # checked by the roadmap's settings, in one line
        default=1,
        help="observations a cluster needs to become a node (the paper's folding run: 4)",
    )
    b.add_argument(
        "--merge-rounds",
        type=int,
        default=0,
        help="also join nodes by action, in this many rounds (1: shorter plans, but members "
        "that confuse objects get worse; default 0: off). The files keep their names: give "
        "--out to keep the default ones",
    )
    b.add_argument(
        "--vote",
        type=int,
        default=DEFAULT_VOTE,
        help=f"a query snaps to the node its K nearest training observations vote for, each "
        f"with weight 1/distance (default {DEFAULT_VOTE}; 0: the nearest centroid, the "
        "published rule)",
    )
    b.add_argument("--data", default=None, help="default: the dataset the models were trained on")
    b.add_argument("--out", default=None, help="folder of the S-LSR files (default MODELS/slsr)")
    add_device(b)
    add_output(b, progress=False)
    b.set_defaults(fn=cmd_build)
