"""``enslsr execute``: closed-loop episodes in the simulated task (observe, plan, act)."""

from __future__ import annotations

from enslsr.cli.common import (
    add_output,
    add_transport,
    emit,
    endpoints,
    positive_int,
    progress,
    transport_given,
)

DEFAULT_DEADLINE_S = 2.0  # seconds per query over Zenoh


def _dataset(args, slsr_paths, fingerprint: str | None = None):
    """The members' dataset (for its render settings and true states): ``--data``, else
    the dataset the S-LSRs' models folder records; None when neither is known. A dataset
    whose fingerprint is not the members' (``fingerprint``, when known) is refused: it
    would render other scenes and judge plans by other states."""
    from enslsr.errors import ConfigError
    from enslsr.tasks import dataset as D
    from enslsr.worker.workspace import read_train_info

    data = args.data
    if data is None and slsr_paths:
        try:
            data = read_train_info(slsr_paths[0].parent)["data"]
        except ConfigError:
            return None
    if data is None:
        return None
    ds = D.load(data, verify=False)
    if ds.task is None or ds.task.name != args.task:
        raise ConfigError(f"{data} is a {ds.name} dataset, not {args.task}", "data")
    if fingerprint and ds.fingerprint != fingerprint:
        raise ConfigError(
            f"{data} is dataset {ds.fingerprint}, but the members were built on {fingerprint}",
            "data",
        )
    return ds


def _env_and_judge(args, ds, size, manifests=()):
    """The environment (rendering like the dataset, flags overriding), the true states
    that judge executed plans (None without a dataset) and where the render settings came
    from. Without a dataset, the render settings the S-LSRs record (``manifests``: built
    from a simulated task's data they all record one); else (``--connect`` and no
    ``--data``, or S-LSRs built before they recorded it) the environment renders as
    ``enslsr data`` does by default (the default preset), and says so on stderr."""
    import sys

    from enslsr.defaults import DEFAULT_PRESET, RENDER_KEYS, preset
    from enslsr.experiments import execute as X

    recorded = [m.get("render") for m in manifests]
    if ds is not None:
        render, source = dict(ds.task.render_params), str(ds.path)
    elif recorded and recorded[0] is not None and all(r == recorded[0] for r in recorded):
        render, source = dict(recorded[0]), "the S-LSRs' manifests"
    else:
        render = {k: v for k, v in preset(DEFAULT_PRESET, args.task).items() if k in RENDER_KEYS}
        source = f"preset {DEFAULT_PRESET}"
        if progress(args):
            print(
                f"execute: no --data: rendering as the {DEFAULT_PRESET!r} preset, which may "
                "not be the members' dataset; give --data for its rendering and to judge plans",
                file=sys.stderr,
            )
    given = {k: getattr(args, k) for k in ("lighting", "contrast") if getattr(args, k) is not None}
    render |= given
    if given:
        source += " with " + ", ".join(f"--{k} {v}" for k, v in given.items())
    judge = None
    if ds is not None and (ds.path / "states.npz").is_file():
        judge = ds.states()[0]
    env = X.make_env(args.task, size, render=render)
    return env, judge, {"render": dict(env.task.render_params), "render_from": source}


def cmd_execute(args) -> int:
    import torch

    from enslsr.errors import ConfigError
    from enslsr.experiments import execute as X
    from enslsr.tasks import get_task

    torch.set_num_threads(args.threads)
    cfg = X.LoopConfig(
        max_steps=args.max_steps, min_agreement=args.min_agreement, no_repeat=args.no_repeat
    )
    episodes = X.random_episodes(get_task(args.task), args.episodes, args.seed)
    if args.slsr:
        from enslsr.worker.slsr import SLSR
        from enslsr.worker.workspace import one_dataset, slsr_files

        if given := transport_given(args, ("connect", "config", "deadline")):
            flags = ", ".join(f"--{f}" for f in given)
            raise ConfigError(
                f"{flags} plan over Zenoh; --slsr plans in this process: give one or the other",
                given[0],
            )
        paths = slsr_files(args.slsr)
        slsrs = [SLSR.load(p) for p in paths]
        tasks = sorted({s.manifest["task"] for s in slsrs})
        if len(tasks) > 1:
            raise ConfigError(f"the S-LSRs are for several tasks ({', '.join(tasks)})", "slsr")
        if tasks != [args.task]:
            raise ConfigError(f"the S-LSRs are for {tasks[0]}, not {args.task}", "task")
        planner = X.InProcessPlanner(slsrs, args.method, max_plans=args.max_plans)
        fingerprint = one_dataset(zip(paths, (s.manifest for s in slsrs), strict=True))
        ds = _dataset(args, paths, fingerprint)
        manifests = [s.manifest for s in slsrs]
        env, judge, rendering = _env_and_judge(args, ds, slsrs[0].cfg.image_size, manifests)
        records = X.run_episodes(
            env, planner, episodes, seed=args.seed, cfg=cfg, progress=progress(args), judge=judge
        )
    else:
        from enslsr.client.api import Client

        if args.method == "single":
            raise ConfigError("method single plans in this process; give --slsr", "method")
        with Client(endpoints(args), ensemble=args.ensemble, config_file=args.config) as c:
            st = c.status()
            members = st.members
            tasks = sorted({i.task for i in members})
            if tasks and tasks != [args.task]:
                raise ConfigError(f"the ensemble plans {', '.join(tasks)}, not {args.task}", "task")
            sizes = sorted({i.image_size for i in members})
            if len(sizes) != 1:
                raise ConfigError(f"cannot tell the members' image size (seen {sizes})", "connect")
            deadline = DEFAULT_DEADLINE_S if args.deadline is None else args.deadline
            planner = X.RemotePlanner(c, args.method, deadline=deadline, max_plans=args.max_plans)
            ds = _dataset(args, [], st.fingerprint or None)
            env, judge, rendering = _env_and_judge(args, ds, sizes[0])
            records = X.run_episodes(
                env,
                planner,
                episodes,
                seed=args.seed,
                cfg=cfg,
                progress=progress(args),
                judge=judge,
            )
    summary = X.summarize(records)
    res = {
        "task": args.task,
        "method": args.method,
        "planner": planner.name,
        "seed": args.seed,
        "max_steps": args.max_steps,
        "min_agreement": args.min_agreement,
        **rendering,
        **summary,
        "records": records,
    }
    lat = summary["latency_ms"]
    human = (
        f"{args.task} {planner.name}: {summary['success']:.1f}% of {summary['episodes']} "
        f"episodes reached the goal; mean {summary['mean_steps']} steps; stops "
        f"{summary['stops']}; {summary['illegal_actions']} illegal actions"
        + ("" if summary["wrong_plans"] is None else f", {summary['wrong_plans']} wrong plans")
        + (
            f"; {summary['false_stops']} false stops (the planner took the scene for the goal)"
            if summary["false_stops"]
            else ""
        )
        + "; query p50 "
        f"{lat['p50']} ms" + ("" if ds is not None else f"; rendered as {rendering['render_from']}")
    )
    emit(args, res, human)
    return 0


def register(sub) -> None:
    from enslsr.experiments.execute import DEFAULT_MAX_STEPS, LOOP_METHODS
    from enslsr.wire.limits import DEFAULT_MAX_PLANS

    x = sub.add_parser("execute", help="closed-loop episodes: observe, plan, act, replan")
    x.add_argument("--task", choices=["stacking", "harvesting"], required=True)
    x.add_argument("--episodes", type=int, default=10, help="random start/goal episodes")
    x.add_argument(
        "--slsr",
        nargs="+",
        action="extend",
        default=None,
        help="plan in this process with these S-LSR files or folders (default: over Zenoh)",
    )
    x.add_argument("--method", choices=LOOP_METHODS, default="ensemble")
    x.add_argument("--seed", type=int, default=0)
    x.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS, help="actions at most")
    x.add_argument(
        "--min-agreement",
        type=float,
        default=0.0,
        help="refuse plans the members agree on less (0..1); look again, then stop",
    )
    x.add_argument(
        "--no-repeat",
        type=int,
        nargs="?",
        const=1,
        default=0,
        metavar="K",
        help="select among the plans that do not begin with one of the last K pick-and-places "
        "executed (K 1 when not given: done again at once a pick-and-place cannot work, its "
        "pick cell is empty or it was illegal and changed nothing; K 2 also breaks two illegal "
        "actions tried in turn)",
    )
    x.add_argument(
        "--max-plans", type=int, default=DEFAULT_MAX_PLANS, help="candidate plans per member"
    )
    x.add_argument(
        "--deadline",
        type=float,
        default=None,
        help=f"seconds per query (over Zenoh; default {DEFAULT_DEADLINE_S})",
    )
    x.add_argument(
        "--data",
        default=None,
        help="the members' dataset: its render settings, and its true states judge the plans",
    )
    x.add_argument("--lighting", type=float, default=None, help="render lighting range")
    x.add_argument("--contrast", type=float, default=None, help="render colour contrast")
    x.add_argument("--threads", type=positive_int, default=2)
    add_transport(x)
    add_output(x)
    x.set_defaults(fn=cmd_execute)
