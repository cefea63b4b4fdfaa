"""``enslsr demo``: the main job on built-in defaults (what ``make demo`` runs)."""

from __future__ import annotations

from pathlib import Path

from enslsr.cli.common import add_output, add_render, emit, progress, render_kwargs


def cmd_demo(args) -> int:
    from enslsr.experiments.demo import DEMO_BATCH, DEMO_RENDER, DEMO_STEPS, report, run

    summary = run(
        Path(args.out),
        task=args.task,
        tuples=args.tuples,
        members=args.members,
        seed=args.seed,
        steps=DEMO_STEPS if args.steps is None else args.steps,  # 0 is refused, not the default
        batch_size=DEMO_BATCH if args.batch_size is None else args.batch_size,
        render=render_kwargs(args, args.task, own=DEMO_RENDER[args.task]),
        distributed=not args.in_process,
        progress=progress(args) and not args.json,  # --json: the one JSON line only
    )
    emit(args, summary, report(summary))
    return 0


def register(sub) -> None:
    d = sub.add_parser("demo", help="data, a small ensemble, a plan over Zenoh, a picture")
    d.add_argument("--out", default="demo-out", help="the demo's own cache and outputs")
    d.add_argument("--task", default="stacking", choices=["stacking", "harvesting"])
    d.add_argument("--tuples", type=int, default=2500)
    d.add_argument("--members", type=int, default=3)
    d.add_argument(
        "--steps", type=int, default=None, help="training steps per member (default 1800)"
    )
    d.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="tuples per training step, 2 or more (default 32)",
    )
    d.add_argument("--seed", type=int, default=0)
    add_render(d, own="the demo's own: stacking lighting x1.4, harvesting as paper")
    d.add_argument("--in-process", action="store_true", help="skip the Zenoh deployment")
    add_output(d)
    d.set_defaults(fn=cmd_demo)
