"""``enslsr plan``, ``enslsr evaluate``, ``enslsr experiment``: plans and their scores."""

from __future__ import annotations

from pathlib import Path

from enslsr.cli.common import (
    add_output,
    add_render,
    add_transport,
    emit,
    endpoints,
    png_path,
    positive_int,
    preset_steps,
    progress,
    read_png,
    render_kwargs,
    transport_given,
)
from enslsr.defaults import DEFAULT_METHOD, METHODS
from enslsr.files import writable_folder
from enslsr.plan import IMAGE_KINDS


def _strip_kind(manifests: list[dict], width: int | None):
    """What the strip draws: the members' action spec (pick-and-place marks or printed
    vectors); a plain vector spec where the members do not say."""
    from enslsr.errors import ConfigError
    from enslsr.tasks.actions import ActionSpec, spec_of_manifest

    for m in manifests:
        try:
            return spec_of_manifest(m)
        except ConfigError:
            continue
    return ActionSpec("vector", width or 1, reverse="negate")


def _fit(image, size: int | None, what: str, resized: dict):
    """``image`` at the members' ``size``: a square image of another size is resized as
    ``data import --size`` resizes (noted in ``resized``); a non-square one is refused,
    since squeezing it would distort the scene."""
    from enslsr.errors import InputError
    from enslsr.tasks.formats import resize_image

    h, w = image.shape[:2]
    if size is None or (h, w) == (size, size):
        return image
    if h != w:
        raise InputError(
            f"{what} is {w}x{h} px, not square; the members take {size}x{size}: crop it first"
        )
    resized[what] = [int(w), int(h)]
    return resize_image(image, size)


def cmd_plan(args) -> int:
    from enslsr.client.strip import plan_rows, render_plans
    from enslsr.errors import ConfigError

    zenoh_only = ("connect", "config", "deadline", "quorum", "grace")
    if args.slsr and (given := transport_given(args, zenoh_only)):
        flags = ", ".join(f"--{f}" for f in given)
        raise ConfigError(
            f"{flags} plan over Zenoh; --slsr plans in this process: give one or the other",
            given[0],
        )
    start, goal = read_png(args.start), read_png(args.goal)
    resized: dict = {}
    if args.slsr:  # in this process: one S-LSR, or the in-process ensemble of several
        import torch

        from enslsr.aggregator.ensemble import plan_choice
        from enslsr.worker.slsr import SLSR
        from enslsr.worker.workspace import name_of, slsr_files

        # one thread, as a worker plans by default: the decoder's convolutions round
        # differently with more threads (a pixel 1/255 off now and then), so this gives
        # the same decoded images as the ensemble served over Zenoh
        torch.set_num_threads(1)
        slsrs = [SLSR.load(p, device=args.device) for p in slsr_files(args.slsr)]
        size = slsrs[0].cfg.image_size
        start, goal = _fit(start, size, "start", resized), _fit(goal, size, "goal", resized)
        choice = plan_choice(
            slsrs, start, goal, method=args.method, max_plans=args.max_plans, images=args.images
        )
        selected, agreement = choice.plans, choice.agreement
        manifests = [slsrs[0].manifest]
        extra: dict = {"answered": [name_of(s) for s in slsrs], "missing": []}
    else:
        from enslsr.client.api import Client

        with Client(endpoints(args), ensemble=args.ensemble, config_file=args.config) as c:
            infos = {i.member: i for i in c.status().members}  # one look, before and after
            sizes = {i.image_size for i in infos.values()}
            size = sizes.pop() if len(sizes) == 1 else None
            start, goal = _fit(start, size, "start", resized), _fit(goal, size, "goal", resized)
            reply = c.plan(
                start,
                goal,
                deadline=2.0 if args.deadline is None else args.deadline,
                max_plans=args.max_plans,
                method=args.method,
                images=args.images,
                quorum=0 if args.quorum is None else args.quorum,
                grace=0.0 if args.grace is None else args.grace,
            )
        selected, agreement = reply.plans, reply.agreement
        members = [infos[p.member] for p in selected if p.member in infos] or list(infos.values())
        manifests = [{"task": i.task, "action": i.action or None} for i in members]
        extra = {"answered": reply.answered, "missing": reply.missing}
        extra |= {"excluded": reply.excluded, "timings_ms": reply.timings_ms}
    width = next((p.plan.actions.shape[1] for p in selected if p.plan.actions.ndim == 2), None)
    render_plans(_strip_kind(manifests, width), start, goal, plan_rows(selected), args.out)
    res = {
        "out": str(args.out),
        "plans": len(selected),
        "members": [p.member for p in selected],
        "indices": [int(p.index) for p in selected],
        "scores": [None if p.score is None else round(float(p.score), 4) for p in selected],
        "agreement": None if agreement is None else round(float(agreement), 4),
        "actions": [p.plan.actions.round(2).tolist() for p in selected],
        **extra,
        **({"resized_from": resized} if resized else {}),
    }
    emit(args, res, f"{len(selected)} plans from {', '.join(extra['answered'])}; wrote {args.out}")
    return 0


def _result_line(res: dict) -> str:
    return (
        f"{res['task']:<11} {res['method']:<8} {res['member']:<10} pairs={res['pairs']} "
        f"any={res['any']:.1f}% all={res['all']:.1f}% exists={res['exists']:.1f}%"
    )


def cmd_evaluate(args) -> int:
    import torch

    from enslsr.errors import ConfigError, DatasetError
    from enslsr.experiments.evaluate import evaluate_ensemble, evaluate_single, sample_pairs
    from enslsr.tasks import dataset as D
    from enslsr.worker.slsr import SLSR
    from enslsr.worker.workspace import member_names, slsr_files

    if args.method != "ensemble" and args.similarity != "s":
        raise ConfigError(
            f"--similarity {args.similarity} applies to --method ensemble only "
            f"(--method {args.method} uses no similarity)",
            "similarity",
        )
    torch.set_num_threads(args.threads)
    ds = D.load(args.data)
    if args.holdout_seed is not None:
        if ds.task is None:
            raise ConfigError(
                f"{args.data} follows no simulated task: its holdout cannot be rendered anew",
                "holdout_seed",
            )
        from enslsr.tasks.holdout import render_holdout, with_holdout

        ds = with_holdout(ds, render_holdout(ds, args.holdout_seed))
    if not ds.labelled:
        raise DatasetError(
            f"{args.data} has no state labels, and evaluation judges plans by them: import "
            "the data with states.csv or the pickle's state fields"
        )
    judge = args.judge if args.judge != "auto" else ("rules" if ds.task else "labels")
    if judge == "rules" and ds.task is None:
        raise ConfigError(
            f"{args.data} follows no simulated task's rules; judge it by its labels", "judge"
        )
    _, hold_states = ds.states()
    if judge == "labels":
        from enslsr.experiments.labels import LabelRules, evaluate_labels, sample_label_pairs

        pairs = sample_label_pairs(
            LabelRules.from_dataset(ds), hold_states, args.pairs, seed=args.seed
        )
    else:
        pairs = sample_pairs(ds.task, hold_states, args.pairs, seed=args.seed)
    slsrs = [
        SLSR.load(p, dataset_fingerprint=ds.fingerprint, device=args.device)
        for p in slsr_files(args.slsr)
    ]
    member_names(slsrs)
    if judge == "labels":
        results = evaluate_labels(slsrs, ds, pairs, method=args.method, measure=args.similarity)
    elif args.method == "single":
        results = [evaluate_single(s, ds, pairs) for s in slsrs]
    else:
        results = [evaluate_ensemble(slsrs, ds, pairs, method=args.method, measure=args.similarity)]
    emit(
        args,
        results[0] if len(results) == 1 else {"results": results},
        "\n".join(_result_line(r) for r in results),
    )
    return 0


def cmd_q4(args) -> int:
    from enslsr.experiments import q4

    scale = {**render_kwargs(args, args.task), "steps": preset_steps(args, args.task)}
    common = dict(
        runs=args.runs,
        out=args.out,
        members_n=args.members,
        seed=args.seed,
        episodes=args.episodes,
        max_steps=args.max_steps,
        progress=progress(args),
        scale=scale,
    )
    if args.zenoh:
        from enslsr.experiments import q4_zenoh

        res = q4_zenoh.run(
            args.task,
            members_per_worker=args.members_per_worker,
            deadline=args.deadline,
            **common,
        )
        emit(args, res, q4_zenoh.zenoh_table(res))
        return 0
    shard = parse_shard(args.shard) if args.shard else None
    res = q4.run(
        args.task, repetitions=args.repetitions, scarce=args.scarce_tuples, shard=shard, **common
    )
    if shard is not None:
        left = sum(len(res[k]["left_to_other_shards"]) for k in ("default", "scarce") if k in res)
        emit(args, res, f"q4 shard {res['shard']} done; {left} sets of episodes left to others")
        return 0
    emit(args, res, q4.table(res))
    return 0


def parse_shard(text: str) -> tuple[int, int]:
    """``I/N`` (0 <= I < N) as a pair; anything else a ConfigError naming the value."""
    from enslsr.errors import ConfigError

    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ConfigError(f"shard must be I/N (e.g. 0/2), got {text!r}", "shard") from None
    if not (n >= 1 and 0 <= i < n):
        raise ConfigError(f"shard must be I/N with 0 <= I < N, got {text!r}", "shard")
    return i, n


Q4_ZENOH_DEFAULTS = {"members_per_worker": 5, "deadline": 5.0}
Q4_ONLY = ("episodes", "repetitions", "max_steps", "scarce_tuples", "shard")
ZENOH_ONLY = ("members_per_worker", "deadline")


def check_experiment(args) -> None:
    """Refuse, before any work, values out of range and options the chosen experiment
    would ignore; fill in the defaults left as None to tell "given" from "default"."""
    from enslsr.errors import ConfigError, check_int
    from enslsr.experiments.execute import DEFAULT_MAX_STEPS
    from enslsr.experiments.q4 import CMAXES, EPISODES, REPETITIONS, SCARCE_TUPLES

    for name, low in (("steps", 1), ("pairs", 1), ("seed", 0), ("holdout_seed", 0)):
        if getattr(args, name) is not None:
            check_int(name, getattr(args, name), low)
    exp = args.experiment
    given = lambda names: [n for n in names if getattr(args, n) is not None]  # noqa: E731
    if exp != "q4":
        if bad := given(Q4_ONLY + ZENOH_ONLY) + (["zenoh"] if args.zenoh else []):
            raise ConfigError(f"{bad[0]} is an option of q4, not {exp}", bad[0])
        if exp in ("q2", "cmax") and args.cmax is not None:
            raise ConfigError(f"cmax is swept by {exp} itself; leave --cmax out", "cmax")
        args.pairs = 1000 if args.pairs is None else args.pairs
        return
    if bad := given(("pairs", "holdout_seed", "cmax")):
        raise ConfigError(
            f"{bad[0]} is not an option of q4 (it runs episodes, at c_max "
            f"{', '.join(map(str, CMAXES))})",
            bad[0],
        )
    if args.zenoh and (bad := given(("shard", "repetitions", "scarce_tuples"))):
        raise ConfigError(
            f"{bad[0]} does not apply to q4 --zenoh (the random episodes only, in one process)",
            bad[0],
        )
    if not args.zenoh and (bad := given(ZENOH_ONLY)):
        raise ConfigError(f"{bad[0]} applies to q4 --zenoh only", bad[0])
    for name, value in (
        ("episodes", EPISODES),
        ("repetitions", REPETITIONS),
        ("max_steps", DEFAULT_MAX_STEPS),
        ("scarce_tuples", SCARCE_TUPLES),
        *Q4_ZENOH_DEFAULTS.items(),
    ):
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.zenoh and args.members_per_worker >= 1:
        workers = -(-args.members * len(CMAXES) // args.members_per_worker)
        if workers < 3:  # the faults kill one worker and stop another: one must stay
            raise ConfigError(
                f"members_per_worker {args.members_per_worker} puts the {args.members} x "
                f"{len(CMAXES)} S-LSRs in {workers} workers; the fault run needs 3 or more",
                "members_per_worker",
            )


def cmd_experiment(args) -> int:
    import torch

    from enslsr.experiments.questions import run, table

    check_experiment(args)
    writable_folder(Path(args.out))  # a path it cannot write fails now, not after the work
    torch.set_num_threads(args.threads)
    if args.experiment == "q4":
        return cmd_q4(args)
    res = run(
        args.experiment,
        args.task,
        runs=args.runs,
        out=args.out,
        members=args.members,
        seed=args.seed,
        pairs=args.pairs,
        progress=progress(args),
        scale={
            **render_kwargs(args, args.task),
            "steps": preset_steps(args, args.task),
            "holdout_seed": args.holdout_seed,
            "cmax": args.cmax,
        },
    )
    emit(args, res, table(res))
    return 0


def register(sub) -> None:
    from enslsr.aggregator.selection import MEASURES
    from enslsr.defaults import DEFAULT_CMAX, DEVICES
    from enslsr.experiments.execute import DEFAULT_MAX_STEPS
    from enslsr.experiments.q4 import EPISODES, REPETITIONS, SCARCE_TUPLES

    pl = sub.add_parser("plan", help="plan from a start to a goal image")
    pl.add_argument("--start", required=True)
    pl.add_argument("--goal", required=True)
    pl.add_argument(
        "--out", type=png_path, required=True, help="the PNG strip of the selected plans"
    )
    pl.add_argument(
        "--slsr",
        nargs="+",
        action="extend",
        default=None,
        help="plan in this process with these S-LSR files or folders (default: over Zenoh)",
    )
    pl.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD)
    pl.add_argument("--deadline", type=float, default=None, help="seconds (over Zenoh; default 2)")
    pl.add_argument(
        "--quorum",
        type=int,
        default=None,
        help="select once this many members answered and --grace passed (0, the default: "
        "wait for all)",
    )
    pl.add_argument(
        "--grace",
        type=float,
        default=None,
        help="seconds to wait after the quorum (over Zenoh; default 0)",
    )
    pl.add_argument("--max-plans", type=int, default=20, help="candidate plans per member")
    pl.add_argument(
        "--images",
        choices=[k for k in IMAGE_KINDS if k != "none"],
        default="both",
        help="rows of the strip: decoded node images, real node observations, or both",
    )
    pl.add_argument(
        "--device", choices=DEVICES, default="auto", help="with --slsr: auto, cpu or cuda"
    )
    add_transport(pl)
    add_output(pl, progress=False)
    pl.set_defaults(fn=cmd_plan)

    e = sub.add_parser("evaluate", help="the paper's evaluation on holdout pairs")
    e.add_argument("--data", required=True)
    e.add_argument(
        "--slsr", nargs="+", action="extend", required=True, help="S-LSR files or folders"
    )
    e.add_argument("--pairs", type=int, default=1000)
    e.add_argument(
        "--holdout-seed",
        type=int,
        default=None,
        help="query the holdout states rendered anew with this seed (fresh nuisance)",
    )
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--method", choices=["single", *METHODS], default="single")
    e.add_argument(
        "--similarity",
        choices=MEASURES,
        default="s",
        help="ENS-LSR similarity: s (= s^u + s^n), su, sn, su_eucl, su_edit, sn_indiv",
    )
    e.add_argument(
        "--judge",
        choices=["auto", "rules", "labels"],
        default="auto",
        help="judge plans by the simulated task's rules or by the state labels (auto: rules "
        "when the dataset follows a simulated task)",
    )
    e.add_argument("--threads", type=positive_int, default=2)
    e.add_argument("--device", choices=DEVICES, default="auto", help="auto, cpu or cuda")
    add_output(e, progress=False)
    e.set_defaults(fn=cmd_evaluate)

    x = sub.add_parser(
        "experiment",
        help="the paper's experiments q1-q3, closed loop q4, plan quality, the c_max sweep "
        "(resumable)",
    )
    x.add_argument("experiment", choices=["q1", "q2", "q3", "q4", "quality", "cmax"])
    x.add_argument("--task", choices=["stacking", "harvesting"], required=True)
    x.add_argument("--runs", default="runs", help="cache of data, members and S-LSRs")
    x.add_argument("--out", default="results", help="where JSON, table and plot go")
    add_render(x)
    x.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimizer steps per member (default: the preset's; paper: 3000 stacking, "
        "2400 harvesting)",
    )
    x.add_argument(
        "--holdout-seed",
        type=int,
        default=None,
        help="evaluate on the holdout states rendered anew with this seed (fresh nuisance)",
    )
    x.add_argument(
        "--cmax",
        type=int,
        default=None,
        help=f"c_max of q1, q3 and quality (default {DEFAULT_CMAX}; the paper's q1: 20)",
    )
    x.add_argument("--members", type=int, default=10)
    x.add_argument("--pairs", type=int, default=None, help="holdout pairs (default 1000)")
    x.add_argument("--seed", type=int, default=0)
    x.add_argument("--threads", type=positive_int, default=2)
    q = x.add_argument_group("q4 (closed loop)")
    q.add_argument(
        "--episodes", type=int, default=None, help=f"random start/goal episodes ({EPISODES})"
    )
    q.add_argument(
        "--repetitions", type=int, default=None, help=f"runs of each fixed goal ({REPETITIONS})"
    )
    q.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help=f"actions per episode at most ({DEFAULT_MAX_STEPS})",
    )
    q.add_argument(
        "--scarce-tuples",
        type=int,
        default=None,
        help=f"training tuples of the scarce-data run (its own runs folder; 0: skip it; "
        f"{SCARCE_TUPLES})",
    )
    q.add_argument(
        "--zenoh",
        action="store_true",
        help="the random episodes over a deployment, clean and with faults injected",
    )
    q.add_argument(
        "--shard",
        default=None,
        metavar="I/N",
        help="one of N processes sharing q4's episodes (0/2 and 1/2 on two cores); each "
        "fills the cache and writes no results; a run without --shard then writes them",
    )
    q.add_argument(
        "--members-per-worker",
        type=int,
        default=None,
        help=f"S-LSRs per worker (--zenoh; {Q4_ZENOH_DEFAULTS['members_per_worker']})",
    )
    q.add_argument(
        "--deadline",
        type=float,
        default=None,
        help=f"seconds per query (--zenoh; {Q4_ZENOH_DEFAULTS['deadline']})",
    )
    add_output(x)
    x.set_defaults(fn=cmd_experiment)
