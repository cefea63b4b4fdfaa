"""``enslsr deploy up|status|add|remove|down``: an ensemble on this machine."""

from __future__ import annotations

from pathlib import Path

from enslsr.cli.common import add_output, emit, port_number
from enslsr.defaults import DEFAULT_ENSEMBLE, DEFAULT_PORT


def _human(st: dict) -> str:
    workers = ", ".join(f"{n}{'' if up else ' (down)'}" for n, up in st["workers"].items())
    line = (
        f"endpoint {st['endpoint']} ensemble {st['ensemble']}: router "
        f"{'up' if st['router'] else 'down'}, aggregator {'up' if st['aggregator'] else 'down'}"
        f"; workers {workers or 'none'}; live members {', '.join(st['live_members']) or 'none'}"
    )
    if st.get("not_live"):
        line += f"; not live {', '.join(st['not_live'])}"
    if st.get("excluded"):
        line += f"; excluded (other data) {', '.join(st['excluded'])}"
    if st.get("error"):
        line += f"; {st['error']}"
    if not st["aggregator"] and st.get("aggregator_answers"):
        line += (
            "\nan aggregator this deployment did not start answers: `deploy restart` "
            "starts the recorded one once that one is stopped"
        )
    if not all([st["router"], st["aggregator"], *st["workers"].values()]):
        line += "\n`enslsr deploy restart` starts again what is down"
    if st.get("secure"):
        line += f"\nsecure: clients connect with --config {st['client_config']}"
    else:
        line += "\nnot secure: anyone who reaches the router can serve or steer plans (--secure)"
    return line


def cmd_up(args) -> int:
    from enslsr.deploy.deployment import Deployment
    from enslsr.errors import ConfigError
    from enslsr.worker.workspace import slsr_files

    paths = slsr_files(args.slsr)
    if args.members is not None:
        if not 1 <= args.members <= len(paths):
            raise ConfigError(
                f"members must be in [1, {len(paths)}] (the S-LSRs given), got {args.members}",
                "members",
            )
        paths = paths[: args.members]
    dep = Deployment.up(
        paths,
        args.state,
        ensemble=args.ensemble,
        port=args.port,
        members_per_worker=args.members_per_worker,
        timeout=args.timeout,
        secure=args.secure,
    )
    st = dep.status()
    emit(args, st, _human(st))
    return 0


def cmd_status(args) -> int:
    from enslsr.deploy.deployment import Deployment

    dep = Deployment.load(args.state)
    st = dep.status()
    emit(args, st, _human(st))
    return 0 if dep.healthy(st) else 1


def cmd_add(args) -> int:
    from enslsr.deploy.deployment import Deployment

    dep = Deployment.load(args.state)
    proc = dep.add(args.slsr, args.member, timeout=args.timeout)
    st = dep.status()
    emit(args, {"added": proc.name, "pid": proc.pid, **st}, _human(st))
    return 0


def cmd_remove(args) -> int:
    from enslsr.deploy.deployment import Deployment

    dep = Deployment.load(args.state)
    gone = dep.remove(args.member, timeout=args.timeout)
    st = dep.status()
    note = f"removed {args.member}\n"
    if gone != [args.member]:
        note = f"removed {', '.join(gone)}: they shared {args.member}'s worker process\n"
    emit(args, {"removed": gone, **st}, note + _human(st))
    return 0


def cmd_down(args) -> int:
    from enslsr.deploy.deployment import STATE_FILE, Deployment

    record = Path(args.state) / STATE_FILE
    if not record.is_file():  # already down: a clean-up script may run it twice
        emit(
            args,
            {"stopped": [], "gone": []},
            f"nothing to stop: no deployment recorded in {record}",
        )
        return 0
    dep = Deployment.load(args.state)
    done = dep.down()
    human = f"stopped {', '.join(done['stopped']) or 'nothing'}"
    if done["gone"]:
        human += f"; already ended: {', '.join(done['gone'])}"
    emit(args, done, human)
    return 0


def cmd_restart(args) -> int:
    from enslsr.deploy.deployment import Deployment

    dep = Deployment.load(args.state)
    started = dep.restart(args.names, timeout=args.timeout)
    st = dep.status()
    note = f"started {', '.join(started)}\n" if started else "nothing was down\n"
    emit(args, {"restarted": started, **st}, note + _human(st))
    return 0


def cmd_configs(args) -> int:
    """Copy the multi-host config templates (deploy/README.md) out of the installed package."""
    import shutil

    import enslsr.deploy
    from enslsr.errors import ConfigError

    src = Path(enslsr.deploy.__file__).parent / "hosts"
    files = sorted(
        f for f in src.iterdir() if f.is_file() and f.suffix in {".json5", ".sh", ".example"}
    )
    out = Path(args.out)
    taken = [f.name for f in files if (out / f.name).exists()]
    if taken and not args.force:
        raise ConfigError(f"{out} already holds {', '.join(taken)}; --force overwrites", "out")
    out.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copyfile(f, out / f.name)
        (out / f.name).chmod(0o755 if f.suffix == ".sh" else 0o644)
    names = [f.name for f in files]
    emit(args, {"out": str(out), "files": names}, f"wrote {', '.join(names)} to {out}")
    return 0


def register(sub) -> None:
    d = sub.add_parser("deploy", help="run a router, the aggregator and workers on this machine")
    dsub = d.add_subparsers(dest="deploy", required=True)
    up = dsub.add_parser("up", help="start router, aggregator and the workers, wait until live")
    up.add_argument(
        "--slsr", nargs="+", action="extend", required=True, help="S-LSR files or folders"
    )
    up.add_argument("--members", type=int, default=None, help="the first N S-LSRs (default all)")
    up.add_argument("--members-per-worker", type=int, default=1, help="S-LSRs per process")
    up.add_argument("--ensemble", default=DEFAULT_ENSEMBLE, help="ensemble name on the wire")
    up.add_argument(
        "--port", type=port_number, default=DEFAULT_PORT, help="router port (0: a free one)"
    )
    up.add_argument(
        "--secure",
        action="store_true",
        help="fresh credentials per role (client, worker, aggregator) in STATE/secure/ and "
        "router access control that admits each role only its part of the protocol",
    )
    up.set_defaults(fn=cmd_up)
    st = dsub.add_parser("status", help="processes and live members (exit 1 if unhealthy)")
    st.set_defaults(fn=cmd_status)
    dn = dsub.add_parser("down", help="stop every process of the deployment")
    dn.set_defaults(fn=cmd_down)
    ad = dsub.add_parser("add", help="start one more member")
    ad.add_argument("--slsr", required=True, help="an S-LSR file")
    ad.add_argument("--member", default=None, help="member id (default: the file's name)")
    ad.set_defaults(fn=cmd_add)
    rs = dsub.add_parser(
        "restart",
        help="start again recorded processes that are down (all of them, or the NAMEs: "
        "router, aggregator, a worker or a member), with their recorded settings",
    )
    rs.add_argument("names", nargs="*", metavar="NAME")
    rs.set_defaults(fn=cmd_restart)
    rm = dsub.add_parser(
        "remove",
        help="stop one member (with the others its worker hosts, under --members-per-worker)",
    )
    rm.add_argument("--member", required=True)
    rm.set_defaults(fn=cmd_remove)
    for p in (up, st, dn, ad, rs, rm):
        p.add_argument(
            "--state",
            default="runs/deploy",
            help="folder of the state file and logs (default runs/deploy, under the current "
            "folder)",
        )
        p.add_argument("--timeout", type=float, default=120.0, help="health check limit (s)")
        add_output(p, progress=False)
    cf = dsub.add_parser(
        "configs",
        help="copy the multi-host config templates (routers over TLS, role users) to --out",
    )
    cf.add_argument("--out", required=True, help="folder to write them to")
    cf.add_argument("--force", action="store_true", help="overwrite files already there")
    cf.set_defaults(fn=cmd_configs)
    add_output(cf, progress=False)
