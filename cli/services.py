"""``enslsr worker``, ``enslsr aggregator``, ``enslsr router``: the Zenoh services."""

from __future__ import annotations

from enslsr.cli.common import add_transport, endpoints, positive_int
from enslsr.defaults import DEFAULT_ENDPOINT, LEASE_MS


def cmd_worker(args) -> int:
    from enslsr.runtime.logs import setup_logging
    from enslsr.worker.service import WorkerConfig, main
    from enslsr.worker.workspace import slsr_files

    setup_logging(args.log_level)
    cfg = WorkerConfig(
        slsr=[str(p) for p in slsr_files(args.slsr)],
        ensemble=args.ensemble,
        connect=endpoints(args),
        config_file=args.config,
        member=args.member,
        lease_ms=args.lease_ms,
        queue_size=args.queue_size,
        threads=args.threads,
        device=args.device,
    )
    return main(cfg)


def cmd_aggregator(args) -> int:
    from enslsr.aggregator.service import AggregatorConfig, main
    from enslsr.runtime.logs import setup_logging

    setup_logging(args.log_level)
    cfg = AggregatorConfig(
        ensemble=args.ensemble,
        connect=endpoints(args),
        config_file=args.config,
        fingerprint=args.fingerprint,
        workers=args.workers,
        queue_size=args.queue_size,
        lease_ms=args.lease_ms,
    )
    return main(cfg)


def cmd_router(args) -> int:
    from enslsr.runtime.logs import setup_logging
    from enslsr.runtime.router import RouterConfig, serve
    from enslsr.runtime.signals import StopSignal

    setup_logging(args.log_level)
    listen = args.listen or ([] if args.config else [DEFAULT_ENDPOINT])
    cfg = RouterConfig(listen=listen, connect=args.connect or [], config_file=args.config)
    with StopSignal() as stop:
        return serve(cfg, stop)


def _common(p, *, ensemble: bool = True, connect_help: str | None = None) -> None:
    add_transport(p, ensemble=ensemble, connect_help=connect_help)
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


def register(sub) -> None:
    w = sub.add_parser("worker", help="serve S-LSRs as ensemble members over Zenoh")
    w.add_argument(
        "--slsr",
        nargs="+",
        action="extend",
        required=True,
        help="S-LSR files or folders; one member per S-LSR",
    )
    w.add_argument("--member", default=None, help="member id (default: the S-LSR's, e.g. m00-c10)")
    w.add_argument(
        "--lease-ms", type=int, default=LEASE_MS, help="declared gone after this if hung"
    )
    w.add_argument("--queue-size", type=int, default=32, help="waiting queries before OVERLOADED")
    w.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    w.add_argument(
        "--device",
        choices=["auto", "cpu", "cuda"],
        default="auto",
        help="where the encoder and decoder run (auto: cuda when torch sees one)",
    )
    _common(w)
    w.set_defaults(fn=cmd_worker)

    a = sub.add_parser("aggregator", help="gather member plans over Zenoh and select")
    a.add_argument("--fingerprint", default=None, help="dataset fingerprint members must have")
    a.add_argument("--workers", type=int, default=8, help="queries handled at once")
    a.add_argument("--queue-size", type=int, default=64, help="waiting queries before OVERLOADED")
    a.add_argument("--lease-ms", type=int, default=LEASE_MS)
    _common(a)
    a.set_defaults(fn=cmd_aggregator)

    r = sub.add_parser("router", help="a Zenoh router (no multicast scouting)")
    r.add_argument(
        "--listen", action="append", default=None, help=f"repeatable ({DEFAULT_ENDPOINT})"
    )
    _common(
        r,
        ensemble=False,
        connect_help="another host's router to join, repeatable (default: none)",
    )
    r.set_defaults(fn=cmd_router)
