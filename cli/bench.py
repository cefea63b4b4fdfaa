"""``enslsr bench roadmap|select|serve|soak|wake``: benchmarks against baselines of the same
run, a soak run of the deployed ensemble, and what an idle core costs the next work."""

from __future__ import annotations

from enslsr.cli.common import add_output, emit, positive_int, progress
from enslsr.defaults import DEFAULT_CMAX


def cmd_roadmap(args) -> int:
    from enslsr.errors import ConfigError
    from enslsr.experiments.bench_roadmap import check_tuples, member_latent_map, run_bench
    from enslsr.worker.roadmap import RoadmapConfig

    check_tuples(args.tuples)  # refused even when a member's map makes it moot
    RoadmapConfig(cmax=args.cmax)  # checks --cmax before a member's map is encoded
    latent_map = None if args.synthetic else member_latent_map(args.models)
    if latent_map is None and args.models:
        raise ConfigError(f"{args.models} holds no trained 2500-tuple stacking member", "models")
    if latent_map is None:
        res = run_bench(n_tuples=args.tuples, cmax=args.cmax, seed=args.seed)
    else:
        *arrays, directed = latent_map
        res = run_bench(*arrays, directed=directed, cmax=args.cmax, seed=args.seed)
    emit(args, res)
    return 0


def cmd_select(args) -> int:
    from enslsr.experiments.bench_select import run_bench

    res = run_bench(members=args.members, plans=args.plans, repeats=args.repeats, seed=args.seed)
    emit(args, res)
    return 0


def cmd_serve(args) -> int:
    from enslsr.experiments.bench_serve import run_bench

    res = run_bench(
        members=args.members,
        queries=args.queries,
        slsr=args.slsr,
        concurrency=tuple(args.concurrency),
        cmax=tuple(args.cmax),
        members_per_worker=args.members_per_worker,
        progress=progress(args) and not args.json,
    )
    emit(args, res)
    return 0


def cmd_wake(args) -> int:
    from enslsr.experiments.bench_wake import run_bench

    res = run_bench(runs=args.runs, idle_ms=args.idle_ms)
    human = (
        f"{res['python_loop_cpu_hot_ms']} ms of CPU back to back; after {res['idle_ms']} ms "
        f"asleep {res['python_loop_cpu_after_idle_ms']} ({res['after_idle_over_hot']}x), "
        f"spinning {res['python_loop_cpu_after_spin_ms']} ({res['after_spin_over_hot']}x), "
        f"asleep with every core busy {res['python_loop_cpu_after_idle_cores_busy_ms']} "
        f"({res['after_idle_cores_busy_over_hot']}x)"
    )
    emit(args, res, human)
    return 0


def cmd_floor_peer(args) -> int:
    from enslsr.errors import ConfigError
    from enslsr.runtime.floor import serve_peer
    from enslsr.runtime.logs import setup_logging
    from enslsr.runtime.signals import StopSignal

    if not (args.connect or args.listen):
        raise ConfigError("a floor peer needs --connect (a router) or --listen", "connect")
    setup_logging("INFO")
    with StopSignal() as stop:
        return serve_peer(args.role, args.connect or [], stop, args.reply_bytes, args.listen)


def cmd_soak(args) -> int:
    from enslsr.experiments.bench_soak import run_soak

    res = run_soak(
        queries=args.queries,
        sessions=args.sessions,
        members=args.members,
        slsr=args.slsr,
        cmax=args.cmax,
        bad_every=args.bad_every,
        far_every=args.far_every,
        max_seconds=args.max_seconds,
        secure=args.secure,
        progress=progress(args) and not args.json,
    )
    emit(args, res)
    return 0


def cmd_train(args) -> int:
    import torch

    from enslsr.experiments.bench_train import run_bench

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    res = run_bench(
        args.sizes,
        steps=args.steps,
        warmup=args.warmup,
        batch_size=args.batch_size,
        device=args.device,
        seed=args.seed,
        arch=args.arch,
    )
    human = "\n".join(
        f"{r['size']:>4} px {r['arch']:<6} {r['images_per_s']:>9.1f} images/s "
        f"({r['step_ms']} ms per step of {r['batch_size']} tuples) on {res['device']}"
        for r in res["results"]
    )
    emit(args, res, human)
    return 0


def register(sub) -> None:
    be = sub.add_parser("bench", help="benchmarks that print JSON")
    bsub = be.add_subparsers(dest="bench", required=True)
    br = bsub.add_parser("roadmap", help="our roadmap build against the published procedure")
    br.add_argument(
        "--models",
        default=None,
        help="a trained stacking models folder (default: runs/stacking/ens if "
        "cached, else a synthetic clustered latent map)",
    )
    br.add_argument(
        "--synthetic", action="store_true", help="use the synthetic latent map even if cached"
    )
    br.add_argument(
        "--tuples",
        type=int,
        default=2500,
        help="size of the synthetic map, 1 to 10000 (time and memory grow with its square)",
    )
    br.add_argument("--cmax", type=int, default=DEFAULT_CMAX)
    br.add_argument("--seed", type=int, default=0)
    add_output(br, progress=False)
    br.set_defaults(fn=cmd_roadmap)

    bs = bsub.add_parser("select", help="vectorised Algorithm 1 against a loop transcription")
    bs.add_argument("--members", type=int, default=10, help="ensemble members, 2 to 50")
    bs.add_argument(
        "--plans",
        type=int,
        default=50,
        help="candidate plans per member, 1 to 100, and 2500 candidates in all at most "
        "(the loop transcription's time grows with the square of members x plans)",
    )
    bs.add_argument(
        "--repeats", type=int, default=5, help="timed runs of ours (the median), 1 to 100"
    )
    bs.add_argument("--seed", type=int, default=0)
    add_output(bs, progress=False)
    bs.set_defaults(fn=cmd_select)

    sv = bsub.add_parser("serve", help="distributed vs in-process ensemble latency")
    sv.add_argument("--members", type=int, default=10, help="S-LSRs served (>= 1)")
    sv.add_argument("--queries", type=int, default=200, help="queries per concurrency level (>= 1)")
    sv.add_argument(
        "--concurrency",
        type=int,
        nargs="+",
        default=[1, 4],
        help="queries in flight at once, each level in turn (each >= 1)",
    )
    sv.add_argument(
        "--slsr", default=None, help="a folder of S-LSR files (default: the bench's own ensemble)"
    )
    sv.add_argument(
        "--cmax",
        type=int,
        nargs="+",
        default=[DEFAULT_CMAX],
        help="serve the S-LSRs of these c_max (the bench's own ensemble: each mapping module "
        "at every one, e.g. --members 30 --cmax 1 5 10)",
    )
    sv.add_argument(
        "--members-per-worker",
        type=int,
        default=1,
        help="S-LSRs per worker process, in file order (a mapping module's c_max variants are "
        "neighbours; those in one worker share its weights and each query's encode)",
    )
    add_output(sv)
    sv.set_defaults(fn=cmd_serve)

    wk = bsub.add_parser(
        "wake",
        help="the CPU a millisecond of work takes after its core was idle (bench serve's gap)",
        description="The CPU time of about 1 ms of plain Python work: back to back, after a "
        "sleep of --idle-ms before each run, after the same gap spun, and after the sleep "
        "while spinner processes keep every core busy. Where only the idle sleep costs more, "
        "the machine's idle cores are slow to wake (bench serve's workers sleep between "
        "queries; the in-process ensemble it is compared with never does).",
    )
    wk.add_argument("--runs", type=int, default=200, help="timed runs of each kind, 1 to 100000")
    wk.add_argument("--idle-ms", type=int, default=10, help="the gap before each run, 1 to 1000")
    add_output(wk, progress=False)
    wk.set_defaults(fn=cmd_wake)

    fp = bsub.add_parser(
        "floor-peer", help="bench serve's helper: an echo or relay peer for the transport floor"
    )
    fp.add_argument("--role", choices=["echo", "relay"], required=True)
    fp.add_argument(
        "--connect", action="append", help="router endpoint (or, with --listen, a peer's)"
    )
    fp.add_argument(
        "--listen", action="append", help="run as a Zenoh peer listening here (no router)"
    )
    fp.add_argument("--reply-bytes", type=int, default=1024)
    fp.set_defaults(fn=cmd_floor_peer)

    so = bsub.add_parser(
        "soak",
        help="many default-settings client sessions, valid and bad requests, RSS",
        description="rss_growth_mb: each process's RSS at the end minus after the first 1000 "
        "queries (null in a run of fewer); rss_growth_from_start_mb: the end minus the start; "
        "rss_peak_mb: the highest of every reading (the snapshots and one a second).",
    )
    so.add_argument("--queries", type=int, default=20000, help="requests in all")
    so.add_argument("--sessions", type=int, default=20, help="client sessions at once")
    so.add_argument("--members", type=int, default=4, help="S-LSRs served (>= 1)")
    so.add_argument(
        "--slsr", default=None, help="a folder of S-LSR files (default: the bench's own ensemble)"
    )
    so.add_argument(
        "--cmax",
        type=int,
        default=DEFAULT_CMAX,
        help="serve the folder's S-LSRs of this c_max (the bench's own ensemble: built at it)",
    )
    so.add_argument(
        "--bad-every", type=int, default=5, help="one bad request in this many (0: none)"
    )
    so.add_argument(
        "--far-every", type=int, default=2000, help="one 48 MiB request in this many (0: none)"
    )
    so.add_argument(
        "--max-seconds",
        type=float,
        default=3600.0,
        help="no new request after this many seconds (> 0)",
    )
    so.add_argument("--secure", action="store_true", help="deploy with per-role credentials")
    add_output(so)
    so.set_defaults(fn=cmd_soak)

    bt = bsub.add_parser("train", help="training throughput (images per second) per image size")
    bt.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=[64, 128, 256],
        help="image sides in px, 16 to 512, that the mapping module takes (as data --size)",
    )
    bt.add_argument("--steps", type=int, default=5, help="timed training steps per size, 1 to 1000")
    bt.add_argument("--warmup", type=int, default=1, help="untimed steps first, 0 to 1000")
    bt.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="tuples per step, 2 images each, 2 to 1024 (default 64 on a GPU, 4 on the CPU)",
    )
    bt.add_argument("--arch", choices=["auto", "conv", "resnet"], default="auto")
    bt.add_argument(
        "--device", choices=["auto", "cpu", "cuda"], default="auto", help="auto: cuda if seen"
    )
    bt.add_argument(
        "--threads", type=positive_int, default=None, help="torch threads (default: torch's)"
    )
    bt.add_argument("--seed", type=int, default=0)
    add_output(bt, progress=False)
    bt.set_defaults(fn=cmd_train)
