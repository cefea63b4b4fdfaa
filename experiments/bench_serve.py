"""``enslsr bench serve``: the distributed ensemble over Zenoh against the in-process one.

Both run on the same S-LSRs and the same queries in the same run. At concurrency 1 the two
alternate query by query, so background load on the machine hits both alike; the figure is
``ratio_p50`` = distributed p50 / in-process p50. Then the distributed ensemble runs at
each further concurrency for throughput. Worker memory is each worker process's RSS.
Plans travel without images on both sides (the in-process ensemble decodes nothing), so
both do the same work. The default ensemble is trained once (the real architecture on a
small stacking dataset, 3 epochs) and cached under ``runs/bench-serve``; its roadmaps are
smaller than those of the experiments' members, so a plan is cheaper.
``--slsr runs/stacking/ens/slsr`` measures the experiments' own members.

Before anything starts, a busy loop probes the machine for pauses (time the process was
not running although it wanted to): on a shared virtual machine those pauses, not the
system, make most of the tail, and the in-process figures show them too.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from enslsr.defaults import DEFAULT_CMAX
from enslsr.errors import ConfigError, check_int

CACHE = Path("runs/bench-serve")


def ensure_ensemble(
    members: int,
    root: Path = CACHE,
    *,
    cmaxes: tuple[int, ...] = (DEFAULT_CMAX,),
    preset_name: str = "paper",
    progress: bool = True,
) -> Path:
    """A folder of ``members`` S-LSRs: ceil(members / len(cmaxes)) mapping modules (32 px
    stacking in the preset's rendering, 400 tuples, width 32, 3 epochs), each built at
    every c_max of ``cmaxes`` (10 modules x c_max 1, 5, 10 is the paper's 30-member
    ensemble)."""
    from enslsr.defaults import RENDER_KEYS, preset
    from enslsr.tasks import dataset as D
    from enslsr.worker.model import ModelConfig
    from enslsr.worker.train import TrainConfig
    from enslsr.worker.workspace import SLSR_DIR, load_or_build, train_members

    render = {k: v for k, v in preset(preset_name, "stacking").items() if k in RENDER_KEYS}
    data, models = root / f"data-{preset_name}", root / f"models-{preset_name}"
    if (data / "manifest.json").is_file():
        ds = D.load(data)
    else:
        ds = D.generate("stacking", 400, 200, seed=0, size=32, progress=progress, **render)
        D.save(ds, data)
    cfg = TrainConfig(model=ModelConfig(image_size=32, width=32), epochs=3)
    modules = -(-members // len(cmaxes))
    train_members(ds, models, range(modules), seed=0, cfg=cfg, progress=progress)
    for m in range(modules):
        for c in cmaxes:
            load_or_build(models, m, ds, cmax=c)
    return models / SLSR_DIR


def _proc_mb(pid: int, name: str, field: str) -> float:
    """The kB field ``field`` of /proc/PID/``name``, in MB; nan when it cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/{name}").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def rss_mb(pid: int) -> float:
    """Resident set size of a process, in MB."""
    return _proc_mb(pid, "status", "VmRSS")


def pss_mb(pid: int) -> float:
    """Proportional set size: each shared page divided among the processes mapping it, so
    the sum over processes is the memory they use together (RSS counts a shared library
    once per process)."""
    return _proc_mb(pid, "smaps_rollup", "Pss")


def check_counts(**counts) -> None:
    """Refuse a count below 1 (an integer, or each of a tuple of them: ``concurrency``,
    ``cmax``): a ConfigError naming the setting."""
    for name, value in counts.items():
        for v in value if isinstance(value, (tuple, list)) else (value,):
            check_int(name, v, 1)
        if isinstance(value, (tuple, list)) and not value:
            raise ConfigError(f"{name} needs at least one value", name)


def _pct(xs: list[float], q: float) -> float:
    return round(float(np.percentile(xs, q)), 3) if xs else float("nan")


def run_bench(
    *,
    members: int = 10,
    queries: int = 200,
    slsr: str | None = None,
    concurrency: tuple[int, ...] = (1, 4),
    warmup: int = 20,
    seed: int = 0,
    cmax: int | tuple[int, ...] = DEFAULT_CMAX,
    members_per_worker: int = 1,
    progress: bool = True,
) -> dict:
    """Latency and throughput of the distributed ensemble, with the in-process baseline;
    ``cmax``: the c_max (or several) of the S-LSRs served; ``members_per_worker``: S-LSRs
    per worker process (consecutive files: one mapping module's c_max variants). Both sides
    encode a query once per mapping module (in-process: :func:`plan_choice`; a worker: the
    members it hosts)."""
    import torch

    from enslsr.aggregator.ensemble import plan_ensemble
    from enslsr.deploy.deployment import scratch
    from enslsr.runtime.threads import single_thread_blas
    from enslsr.worker.slsr import SLSR, share_mappings
    from enslsr.worker.workspace import dataset_for, slsr_files

    cmaxes = (cmax,) if isinstance(cmax, int) else tuple(cmax)
    # before the ensemble is trained or deployed
    check_counts(members=members, queries=queries, concurrency=tuple(concurrency), cmax=cmaxes)
    check_counts(members_per_worker=members_per_worker)
    check_int("warmup", warmup, 0)
    torch.set_num_threads(1)  # as each worker; tiny models gain nothing from more
    single_thread_blas()  # as the aggregator, so the baseline's BLAS does not spin either
    load_before = os.getloadavg()[0]  # other jobs on the machine, before ours start
    folder = Path(slsr) if slsr else ensure_ensemble(members, cmaxes=cmaxes, progress=progress)
    loaded = [(p, SLSR.load(p)) for p in slsr_files([folder])]
    chosen = [(p, s) for p, s in loaded if s.roadmap.cmax in cmaxes][:members]
    if len(chosen) < members:
        at = " or ".join(map(str, cmaxes))
        raise ConfigError(  # none at all at the c_max asked for: the c_max is what is wrong
            f"{folder} holds {len(chosen)} S-LSRs at c_max {at}, not {members}",
            "members" if chosen else "cmax",
        )
    pauses = machine_pauses()  # before anything is deployed (and once the folder is fine)
    paths, slsrs = [p for p, _ in chosen], [s for _, s in chosen]
    share_mappings(slsrs)  # one copy of each mapping module's weights, as in a worker
    ds = dataset_for(folder)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(ds.holdout), size=(warmup + queries, 2))
    qs = [(ds.holdout[a], ds.holdout[b]) for a, b in idx]

    with scratch(paths, "bench-serve-", port=0, members_per_worker=members_per_worker) as dep:
        with dep.client() as client:
            pids = {"router": dep.router.pid, "aggregator": dep.aggregator.pid}
            pids |= {f"w{k}": p.pid for k, p in enumerate(dep.workers.values())}
            res = _measure(client, slsrs, qs, warmup, concurrency, plan_ensemble, progress, pids)
        res.update(transport_floor(dep, queries, res["process_plan_max_p50_ms"], res))
        rss = {k: rss_mb(p) for k, p in pids.items()}
        worker_rss = [v for k, v in rss.items() if k.startswith("w")]
        res.update(
            {
                "members": members,
                "members_per_worker": members_per_worker,
                "workers": len(worker_rss),
                "queries": queries,
                "worker_rss_mb": round(float(np.mean(worker_rss)), 1),
                "worker_rss_mb_total": round(float(np.sum(worker_rss)), 1),
                "aggregator_rss_mb": round(rss["aggregator"], 1),
                "inprocess_rss_mb": round(rss_mb(os.getpid()), 1),
                "cpus": os.cpu_count(),
                "loadavg_1m_before": round(load_before, 2),
                "loadavg_1m_after": round(os.getloadavg()[0], 2),
                "images": False,
                "cmax": list(cmaxes),
                "rss_mb_total": round(sum(rss.values()), 1),
                "pss_mb_total": round(sum(pss_mb(p) for p in pids.values()), 1),
                **pauses,
            }
        )
        return res


def transport_floor(dep, queries: int, plan_p50_ms: float, res: dict) -> dict:
    """The transport's floor in the same run: bare gets of one hop (client -> echo) and two
    (client -> relay -> echo), replies the size of a typical plan reply, through the
    deployment's router and again between peers connected directly on loopback (no router:
    what the router's hops cost); and the limit ``slowest worker process's plan p50 +
    two-hop floor`` (through the router, as the system runs; a process plans its members in
    turn: their plan times add up) against which the distributed p50 is put."""
    from enslsr.deploy.process import free_port

    one, two = _floor(Path(dep.logs), queries, router=dep.endpoint)
    one_d, two_d = _floor(Path(dep.logs), queries, direct=(free_port(), free_port()))
    two_p50 = _pct(two, 50)
    limit = round(plan_p50_ms + two_p50, 3)
    return {
        "floor_one_hop_p50_ms": _pct(one, 50),
        "floor_two_hop_p50_ms": two_p50,
        "floor_direct_one_hop_p50_ms": _pct(one_d, 50),
        "floor_direct_two_hop_p50_ms": _pct(two_d, 50),
        "router_two_hop_ms": round(two_p50 - _pct(two_d, 50), 3),  # the router's share
        "limit_p50_ms": limit,  # slowest process's plan time + the two-hop floor
        "distributed_over_limit": round(res["distributed_p50_ms"] / limit, 3),
        "distributed_minus_limit_ms": round(res["distributed_p50_ms"] - limit, 3),
    }


def _floor(logs: Path, queries: int, *, router: str | None = None, direct=None):
    """(one-hop, two-hop) get times in ms: through the router at ``router``, or with
    ``direct`` (echo, relay) loopback ports, the peers listening there and the relay and
    this session connected straight to them."""
    from enslsr.deploy.process import spawn, wait_port, wait_until
    from enslsr.runtime import floor
    from enslsr.runtime.transport import open_session, zenoh_config

    tag = "" if direct is None else "-direct"
    common = ["bench", "floor-peer", "--reply-bytes", "2048"]
    if direct is None:
        argv = {role: [*common, "--role", role, "--connect", router] for role in floor.ROLES}
        config = zenoh_config("client", connect=[router])
    else:
        echo, relay = (f"tcp/127.0.0.1:{port}" for port in direct)
        argv = {
            "echo": [*common, "--role", "echo", "--listen", echo],
            "relay": [*common, "--role", "relay", "--listen", relay, "--connect", echo],
        }
        config = zenoh_config("peer", connect=[echo, relay])
    peers = []
    session = None
    try:
        for role in floor.ROLES:  # the echo first: the relay connects to it
            log = logs / f"floor-{role}{tag}.log"
            peers.append(spawn(f"floor-{role}{tag}", argv[role], log, owned=True))
            if direct is not None and not wait_port(direct[floor.ROLES.index(role)], 30):
                raise ConfigError(f"the floor's {role}{tag} peer did not start ({logs})")
        session = open_session(config, f"bench floor{tag}")
        for role in floor.ROLES:
            if not wait_until(lambda role=role: floor.ready(session, role), 30):
                raise ConfigError(f"the floor's {role}{tag} peer did not start (see {logs})")
        floor.measure(session, floor.KEY_RELAY, 20)  # warm both paths
        one = floor.measure(session, floor.KEY_ECHO, queries)
        two = floor.measure(session, floor.KEY_RELAY, queries)
    finally:
        if session is not None:
            session.close()
        for p in peers:
            p.stop()
    return one, two


def machine_pauses(seconds: float = 3.0, over_ms: float = 2.0) -> dict:
    """Pauses a busy loop sees on this otherwise idle machine: how often per second one
    lasts over ``over_ms``, the longest, and the loop's time lost to them."""
    gaps: list[float] = []
    last = t0 = time.perf_counter()
    while (now := time.perf_counter()) - t0 < seconds:
        if now - last > over_ms / 1e3:
            gaps.append((now - last) * 1e3)
        last = now
    return {
        "machine_pauses_per_s": round(len(gaps) / seconds, 2),
        "machine_pause_max_ms": round(max(gaps, default=0.0), 2),
        "machine_paused_fraction": round(sum(gaps) / 1e3 / seconds, 4),
    }


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _measure(client, slsrs, qs, warmup, concurrency, plan_ensemble, progress, pids) -> dict:

    def remote(q):
        t = time.perf_counter()
        r = client.plan(*q, deadline=10.0, images=False, max_plans=100)
        return (time.perf_counter() - t) * 1e3, r

    for q in qs[:warmup]:
        remote(q)
        plan_ensemble(slsrs, *q, max_plans=100, images=False)
    dist, local, same, parts = [], [], 0, []
    for k, q in enumerate(qs[warmup:]):
        order = (0, 1) if k % 2 == 0 else (1, 0)  # alternate who goes first
        for who in order:
            if who == 0:
                ms, r = remote(q)
                dist.append(ms)
            else:
                t = time.perf_counter()
                want = plan_ensemble(slsrs, *q, max_plans=100, images=False)
                local.append((time.perf_counter() - t) * 1e3)
        t = r.timings_ms
        parts.append(
            (
                t["total"],
                t["fanout"],
                t["member_plan_max"],
                t["member_wait_max"],
                t.get("process_plan_max", t["member_plan_max"]),
            )
        )
        got = [(p.member, p.index, p.plan.actions.tobytes()) for p in r.plans]
        same += got == [(c.member, c.index, c.plan.actions.tobytes()) for c in want]
    if progress:
        print(f"[bench serve] concurrency 1 done ({len(dist)} queries)", flush=True)
    out = {
        "distributed_p50_ms": _pct(dist, 50),
        "distributed_p99_ms": _pct(dist, 99),
        "inprocess_p50_ms": _pct(local, 50),
        "inprocess_p99_ms": _pct(local, 99),
        "ratio_p50": round(_pct(dist, 50) / _pct(local, 50), 3),
        "distributed_p99_over_p50": round(_pct(dist, 99) / _pct(dist, 50), 2),
        "inprocess_p99_over_p50": round(_pct(local, 99) / _pct(local, 50), 2),
        "identical_selections": f"{same}/{len(dist)}",
    }
    names_ = ("aggregator_total", "aggregator_fanout", "member_plan_max", "member_queue_max")
    names_ += ("process_plan_max",)  # a packed worker's members' plan times, added
    for name, col in zip(names_, np.array(parts).T):
        out[f"{name}_p50_ms"] = round(float(np.median(col)), 3)
    tput = {}
    for c in concurrency:
        lat: list[float] = []
        lock = threading.Lock()

        def one(q, lat=lat, lock=lock):
            ms, _ = remote(q)
            with lock:
                lat.append(ms)

        cpu0, t0 = {k: _cpu_s(v) for k, v in pids.items()}, time.perf_counter()
        with ThreadPoolExecutor(c) as pool:
            list(pool.map(one, qs[warmup:]))
        wall = time.perf_counter() - t0
        if c == 1:  # CPU spent per query, to see what the 2-core machine had to absorb
            cpu = {k: (_cpu_s(v) - cpu0[k]) * 1e3 / len(lat) for k, v in pids.items()}
            workers = sum(v for k, v in cpu.items() if k.startswith("w"))
            out["cpu_ms_per_query_workers"] = round(workers, 2)
            out["cpu_ms_per_query_aggregator"] = round(cpu["aggregator"], 2)
            out["cpu_ms_per_query_router"] = round(cpu["router"], 2)
        tput[c] = round(len(lat) / wall, 1)
        out[f"c{c}_p50_ms"], out[f"c{c}_p99_ms"] = _pct(lat, 50), _pct(lat, 99)
        out[f"c{c}_throughput_qps"] = tput[c]
        if progress:
            print(f"[bench serve] concurrency {c}: {tput[c]} queries/s", flush=True)
    t0, cpu0 = time.perf_counter(), time.process_time()
    for q in qs[warmup:]:
        plan_ensemble(slsrs, *q, max_plans=100, images=False)
    n = len(qs) - warmup
    out["inprocess_throughput_qps"] = round(n / (time.perf_counter() - t0), 1)
    out["cpu_ms_per_query_inprocess"] = round((time.process_time() - cpu0) * 1e3 / n, 2)
    out["throughput_qps"] = max(tput.values())
    out |= _wake_cost(slsrs[0], qs[warmup:])
    return out


def _wake_cost(slsr, qs, idle_s: float = 0.01) -> dict:
    """CPU of one member's plan back to back, after ``idle_s`` of sleep before each plan (as
    a worker plans once per query and sleeps between queries), after the same gap spun and
    after the sleep with every core kept busy (``bench_wake``). Measured here, in one
    process without Zenoh, so the difference is the machine's, not the transport's; likewise
    for a plain Python loop, to show that it is not torch's either."""
    from enslsr.experiments.bench_wake import python_work, wake_cost

    def plan(q):
        slsr.plan(*q, images=False, max_plans=100)

    return wake_cost(plan, qs, "member_plan", idle_s=idle_s) | wake_cost(
        lambda _: python_work(), qs, "python_loop", idle_s=idle_s
    )
