"""Command-line side of the Zenoh runtime: worker, aggregator, router, deploy, bench serve.

``register`` adds the subcommands to the main ``enslsr`` parser. ``deploy`` runs a whole
ensemble on one machine: a router, the aggregator and one worker per S-LSR, each its own
process (spawned, never forked) with its own log file, recorded by PID and start time in
a state file so ``deploy status/add/remove/down`` act on exactly those processes.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from enslsr import wire
from enslsr.errors import ConfigError, EnslsrError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
STATE_FILE = "deploy.json"


def _logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


# ---------------------------------------------------------------------------- services


def _cmd_worker(args) -> int:
    from worker.service import WorkerConfig, main

    _logging(args.log_level)
    cfg = WorkerConfig(
        slsr=args.slsr,
        ensemble=args.ensemble,
        connect=args.connect or [DEFAULT_ENDPOINT],
        config_file=args.config,
        member_id=args.member_id,
        lease_ms=args.lease_ms,
        queue_size=args.queue,
        threads=args.threads,
    )
    return main(cfg)


def _cmd_aggregator(args) -> int:
    from aggregator.service import AggregatorConfig, main

    _logging(args.log_level)
    cfg = AggregatorConfig(
        ensemble=args.ensemble,
        connect=args.connect or [DEFAULT_ENDPOINT],
        config_file=args.config,
        fingerprint=args.fingerprint,
        workers=args.workers,
        queue_size=args.queue,
    )
    return main(cfg)


def _cmd_router(args) -> int:

    _logging(args.log_level)
    stop = wire.StopSignal().install()
    listen = args.listen or ([] if args.config else [DEFAULT_ENDPOINT])
    cfg = wire.zenoh_config(
        "router", listen=listen, connect=args.connect or [], config_file=args.config
    )
    with wire.open_session(cfg, f"router cannot listen on {listen}"):
        print(f"router ready: listen={','.join(listen)}", flush=True)
        stop.wait()
    return 0


def plan_remote(args) -> int:
    """``enslsr plan`` without ``--slsr``: ask the aggregator over Zenoh, write the strip."""
    from client.api import Client
    from client.strip import render_plans
    from enslsr.cli import read_png
    from tasks import get_task

    start, goal = read_png(args.start), read_png(args.goal)
    connect = [args.connect] if args.connect else ([] if args.config else [DEFAULT_ENDPOINT])
    with Client(connect, ensemble=args.ensemble, config_file=args.config) as c:
        res = c.plan(start, goal, deadline=args.deadline, max_plans=args.max_plans)
        tasks = {i.task for i in c.status().get("members", [])}
    task = get_task(tasks.pop() if len(tasks) == 1 else "stacking")
    rows = [
        (
            p.images,
            p.actions,
            f"{p.member} plan {p.index + 1}: {len(p.actions)} actions, "
            f"score {p.score if p.score is None else round(p.score, 2)}",
        )
        for p in res.plans
        if p.images is not None
    ]
    render_plans(task, start, goal, rows, args.out)
    print(
        json.dumps(
            {
                "out": str(args.out),
                "plans": len(res.plans),
                "members": [p.member for p in res.plans],
                "answered": res.answered,
                "missing": res.missing,
                "actions": [p.actions.round(2).tolist() for p in res.plans],
                "timings_ms": res.timings_ms,
            }
        )
    )
    return 0


# ---------------------------------------------------------------------------- processes


def _start_time(pid: int) -> str | None:
    """The kernel's start time of ``pid`` (guards against a recycled PID), None if gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return None if fields[0] == "Z" else fields[19]


def spawn(argv: list[str], log_path: Path) -> dict:
    """Start ``python -m enslsr.cli ARGV`` in its own session, output to ``log_path``."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        p = subprocess.Popen(
            [sys.executable, "-m", "enslsr.cli", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    return {"pid": p.pid, "start": _start_time(p.pid), "log": str(log_path), "argv": argv}


def alive(rec: dict) -> bool:
    return rec.get("start") is not None and _start_time(rec["pid"]) == rec["start"]


def stop_process(rec: dict, timeout: float = 10.0) -> None:
    """SIGTERM the recorded process (only if it is still the one we started), then SIGKILL."""
    if not alive(rec):
        return
    os.kill(rec["pid"], signal.SIGTERM)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and alive(rec):
        _reap(rec["pid"])
        time.sleep(0.05)
    if alive(rec):
        os.kill(rec["pid"], signal.SIGKILL)
    _reap(rec["pid"])


def _reap(pid: int) -> None:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


# ---------------------------------------------------------------------------- deploy


def _state_path(args) -> Path:
    return Path(args.state) / STATE_FILE


def _load_state(args) -> dict:
    path = _state_path(args)
    if not path.is_file():
        raise ConfigError(f"no deployment recorded in {path}; run `enslsr deploy up` first")
    return json.loads(path.read_text())


def _save_state(args, state: dict) -> None:
    path = _state_path(args)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=2) + "\n")
    os.replace(tmp, path)


def _worker_argv(state: dict, slsr: str, member: str) -> list[str]:
    return [
        "worker",
        "--slsr",
        str(Path(slsr).resolve()),
        "--member-id",
        member,
        "--ensemble",
        state["ensemble"],
        "--connect",
        state["endpoint"],
    ]


def _status(state: dict, timeout: float = 2.0) -> dict:
    from client.api import Client

    try:
        with Client(state["endpoint"], ensemble=state["ensemble"]) as c:
            return c.status(timeout=timeout)
    except wire.RemoteError as e:
        return {"error": str(e), "members": []}


def _wait_members(state: dict, want: set[str], gone: set[str], timeout: float) -> dict:
    t_end = time.monotonic() + timeout
    st: dict = {}
    while time.monotonic() < t_end:
        st = _status(state)
        have = {i.member for i in st.get("members", [])}
        if want <= have and not (gone & have):
            return st
        time.sleep(0.2)
    raise EnslsrError(
        f"members not ready after {timeout:.0f} s: want {sorted(want)}, have "
        f"{sorted(i.member for i in st.get('members', []))}; see logs under "
        f"{Path(state['state']) / 'logs'}"
    )


def _cmd_deploy_up(args) -> int:
    path = _state_path(args)
    if path.is_file() and alive(json.loads(path.read_text()).get("router", {})):
        raise ConfigError(f"a deployment is running ({path}); `enslsr deploy down` first")
    slsrs = sorted(Path(args.ensemble).glob("*.slsr"))
    if not slsrs:
        raise ConfigError(f"no *.slsr files in {args.ensemble}; build some with `enslsr build`")
    if args.members is not None:
        if not 1 <= args.members <= len(slsrs):
            raise ConfigError(f"--members {args.members}: {args.ensemble} holds {len(slsrs)}")
        slsrs = slsrs[: args.members]
    port = args.port or free_port()
    if wait_port(port, 0.1):
        raise ConfigError(f"port {port} is taken; pass --port 0 for a free one")
    logs = Path(args.state) / "logs"
    endpoint = f"tcp/127.0.0.1:{port}"
    state = {"ensemble": args.name, "endpoint": endpoint, "state": str(args.state)}
    state["workers"] = {}
    state["router"] = spawn(["router", "--listen", endpoint], logs / "router.log")
    _save_state(args, state)
    try:
        if not wait_port(port, 15) or not alive(state["router"]):
            raise EnslsrError(f"the router did not listen on {endpoint}; see {logs}/router.log")
        agg = ["aggregator", "--ensemble", args.name, "--connect", endpoint]
        state["aggregator"] = spawn(agg, logs / "aggregator.log")
        for p in slsrs:
            member = wire.check_name(p.stem, "member")
            rec = spawn(_worker_argv(state, str(p), member), logs / f"worker-{member}.log")
            state["workers"][member] = {**rec, "slsr": str(p.resolve())}
        _save_state(args, state)
        st = _wait_members(state, set(state["workers"]), set(), args.timeout)
    except BaseException:
        _teardown(state)
        path.unlink(missing_ok=True)
        raise
    print(json.dumps({"endpoint": endpoint, "ensemble": args.name, **_summary(state, st)}))
    return 0


def _summary(state: dict, st: dict) -> dict:
    return {
        "router": alive(state.get("router", {})),
        "aggregator": alive(state.get("aggregator", {})),
        "workers": {m: alive(r) for m, r in state["workers"].items()},
        "live_members": sorted(i.member for i in st.get("members", [])),
        "counters": st.get("counters", {}),
        **({"error": st["error"]} if "error" in st else {}),
    }


def _cmd_deploy_status(args) -> int:
    state = _load_state(args)
    summary = _summary(state, _status(state))
    print(json.dumps({"endpoint": state["endpoint"], "ensemble": state["ensemble"], **summary}))
    healthy = summary["router"] and summary["aggregator"] and all(summary["workers"].values())
    return 0 if healthy and set(summary["live_members"]) == set(state["workers"]) else 1


def _teardown(state: dict) -> None:
    for rec in state.get("workers", {}).values():
        stop_process(rec)
    for name in ("aggregator", "router"):
        if name in state:
            stop_process(state[name])


def _cmd_deploy_down(args) -> int:
    state = _load_state(args)
    _teardown(state)
    _state_path(args).unlink(missing_ok=True)
    print(json.dumps({"stopped": ["router", "aggregator", *state.get("workers", {})]}))
    return 0


def _cmd_deploy_add(args) -> int:
    state = _load_state(args)
    member = wire.check_name(args.member_id or Path(args.slsr).stem, "member")
    if member in state["workers"] and alive(state["workers"][member]):
        raise ConfigError(f"member {member} already runs (pid {state['workers'][member]['pid']})")
    logs = Path(state["state"]) / "logs"
    rec = spawn(_worker_argv(state, args.slsr, member), logs / f"worker-{member}.log")
    state["workers"][member] = {**rec, "slsr": str(Path(args.slsr).resolve())}
    _save_state(args, state)
    st = _wait_members(state, {member}, set(), args.timeout)
    print(json.dumps({"added": member, "pid": rec["pid"], **_summary(state, st)}))
    return 0


def _cmd_deploy_remove(args) -> int:
    state = _load_state(args)
    if args.member not in state["workers"]:
        raise ConfigError(f"no member {args.member}; running: {sorted(state['workers'])}")
    rec = state["workers"].pop(args.member)
    stop_process(rec)
    _save_state(args, state)
    st = _wait_members(state, set(), {args.member}, args.timeout)
    print(json.dumps({"removed": args.member, **_summary(state, st)}))
    return 0


def _cmd_bench_serve(args) -> int:
    from experiments.bench_serve import run_bench

    res = run_bench(
        members=args.members,
        queries=args.queries,
        models=args.models,
        concurrency=tuple(args.concurrency),
        cmax=args.cmax,
        progress=not args.json,
    )
    print(json.dumps(res) if args.json else "\n".join(f"{k:>24}: {v}" for k, v in res.items()))
    return 0


# ---------------------------------------------------------------------------- parser


def _transport(p, *, ensemble: bool = True) -> None:
    p.add_argument(
        "--connect", action="append", default=None, help=f"router endpoint ({DEFAULT_ENDPOINT})"
    )
    p.add_argument("--config", default=None, help="a Zenoh JSON5 config file (TLS, ACL, ...)")
    if ensemble:
        p.add_argument("--ensemble", default=wire.DEFAULT_ENSEMBLE, help="ensemble name")
    p.add_argument("--log-level", default="info")


def register(sub, bench_sub) -> None:
    """Add ``worker``, ``aggregator``, ``router``, ``deploy`` and ``bench serve``."""
    w = sub.add_parser("worker", help="serve S-LSRs as ensemble members over Zenoh")
    w.add_argument(
        "--slsr", nargs="+", action="extend", required=True, help="one member per S-LSR file"
    )
    w.add_argument("--member-id", default=None, help="default: the S-LSR's name (m00-c20)")
    w.add_argument("--lease-ms", type=int, default=2000, help="declared gone after this if hung")
    w.add_argument("--queue", type=int, default=32, help="waiting queries before OVERLOADED")
    w.add_argument("--threads", type=int, default=1, help="torch threads")
    _transport(w)
    w.set_defaults(fn=_cmd_worker)

    a = sub.add_parser("aggregator", help="gather member plans over Zenoh and select")
    a.add_argument("--fingerprint", default=None, help="dataset fingerprint members must have")
    a.add_argument("--workers", type=int, default=8, help="queries handled at once")
    a.add_argument("--queue", type=int, default=64, help="waiting queries before OVERLOADED")
    _transport(a)
    a.set_defaults(fn=_cmd_aggregator)

    r = sub.add_parser("router", help="a Zenoh router (no multicast scouting)")
    r.add_argument("--listen", action="append", default=None, help=DEFAULT_ENDPOINT)
    _transport(r, ensemble=False)
    r.set_defaults(fn=_cmd_router)

    d = sub.add_parser("deploy", help="run a router, the aggregator and workers on this machine")
    dsub = d.add_subparsers(dest="deploy", required=True)
    state_help = "folder of the deployment's state file and logs"
    up = dsub.add_parser("up", help="start router, aggregator, one worker per S-LSR")
    up.add_argument("--ensemble", required=True, help="folder of *.slsr files")
    up.add_argument("--members", type=int, default=None, help="first N S-LSRs (default all)")
    up.add_argument("--name", default=wire.DEFAULT_ENSEMBLE, help="ensemble name on the wire")
    up.add_argument("--port", type=int, default=7447, help="router port (0: a free one)")
    up.set_defaults(fn=_cmd_deploy_up)
    st = dsub.add_parser("status", help="processes and live members (exit 1 if unhealthy)")
    st.set_defaults(fn=_cmd_deploy_status)
    dn = dsub.add_parser("down", help="stop every process of the deployment")
    dn.set_defaults(fn=_cmd_deploy_down)
    ad = dsub.add_parser("add", help="start one more worker")
    ad.add_argument("--slsr", required=True)
    ad.add_argument("--member-id", default=None)
    ad.set_defaults(fn=_cmd_deploy_add)
    rm = dsub.add_parser("remove", help="stop one worker")
    rm.add_argument("--member", required=True)
    rm.set_defaults(fn=_cmd_deploy_remove)
    for p in (up, st, dn, ad, rm):
        p.add_argument("--state", default="runs/deploy", help=state_help)
        p.add_argument("--timeout", type=float, default=120.0, help="health check limit (s)")

    bs = bench_sub.add_parser("serve", help="distributed vs in-process ensemble latency")
    bs.add_argument("--members", type=int, default=10)
    bs.add_argument("--queries", type=int, default=200, help="queries per concurrency level")
    bs.add_argument("--concurrency", type=int, nargs="+", default=[1, 4])
    bs.add_argument("--models", default=None, help="folder of *.slsr (default: a cached one)")
    bs.add_argument("--cmax", type=int, default=20, help="use the folder's *-cN.slsr members")
    bs.add_argument("--json", action="store_true")
    bs.set_defaults(fn=_cmd_bench_serve)
