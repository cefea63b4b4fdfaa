"""The worker process: serves one or more S-LSRs over Zenoh, one ensemble member each.

Each member holds a liveliness token (so the aggregator learns it joined or left), a
queryable for candidate plans and one for its :class:`~enslsr.wire.MemberInfo`. Zenoh's
callback puts each query in the process's planning queue (a member with ``queue_size``
queries waiting answers OVERLOADED at once); one planning thread per process
plans the queries in turn, replies and drops them, and members of one mapping module share
its weights and each query's encode. No Zenoh callback ever blocks. SIGINT and SIGTERM
withdraw the tokens first, so the aggregator stops waiting for this process, then close the
session.

:func:`answer` is the pure part (bytes in, reply bytes out) and is tested without Zenoh.
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import threading
import time
from dataclasses import dataclass, field

from enslsr import wire
from enslsr.defaults import DEFAULT_ENDPOINT, DEFAULT_ENSEMBLE, LEASE_MS
from enslsr.errors import Code, ConfigError, InputError, RemoteError, WireError, check_int
from enslsr.runtime.logs import Tally
from enslsr.runtime.signals import StopSignal
from enslsr.runtime.transport import (
    WORKER_MMAP_THRESHOLD,
    WORKER_TRIM_THRESHOLD,
    limit_heap_growth,
    log_router_links,
    open_session,
    token_held,
    zenoh_config,
)
from enslsr.wire import MemberInfo, MemberReply, PlanRequest

log = logging.getLogger("enslsr.worker")


@dataclass
class WorkerConfig:
    """Settings of one worker process; every value has a default except the S-LSR paths."""

    slsr: list[str]
    ensemble: str = DEFAULT_ENSEMBLE
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    config_file: str | None = None
    member: str | None = None  # default: the S-LSR's name (m00-c20); one S-LSR only
    lease_ms: int = LEASE_MS  # a hung worker is declared gone after this
    queue_size: int = 32  # queries waiting per member before OVERLOADED
    threads: int = 1  # torch threads per process
    device: str = "cpu"  # where the encoder and decoder run: cpu, cuda or auto

    def __post_init__(self) -> None:
        from enslsr.defaults import DEVICES

        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {DEVICES}, got {self.device!r}", "device")
        if not self.slsr:
            raise ConfigError("a worker needs at least one S-LSR file", "slsr")
        if self.member is not None and len(self.slsr) != 1:
            raise ConfigError(
                f"a member id names one member, but {len(self.slsr)} S-LSRs were given", "member"
            )
        for name, what in ((self.ensemble, "ensemble"), (self.member, "member")):
            if name is not None:
                try:
                    wire.check_name(name, what)
                except WireError as e:
                    raise ConfigError(e.message, what) from None
        for name, lo in (("queue_size", 1), ("lease_ms", 100), ("threads", 1)):
            check_int(name, getattr(self, name), lo)


def _action_of(manifest: dict) -> dict:
    """The action spec the S-LSR records (older ones: their simulated task's), as a map."""
    from enslsr.tasks.actions import spec_of_manifest

    try:
        return spec_of_manifest(manifest).to_dict()
    except ConfigError:
        return {}


def member_info(slsr, member: str, ensemble: str) -> MemberInfo:
    """The facts the aggregator needs to decide whether this member belongs to its ensemble."""
    m = slsr.manifest
    return MemberInfo(
        member=member,
        ensemble=ensemble,
        task=str(m.get("task", "")),
        dataset_fingerprint=str(slsr.fingerprint),
        cmax=int(slsr.roadmap.cmax),
        mapping_id=str(m.get("mapping_id", f"m{m.get('member', 0):02d}")),
        image_size=int(slsr.cfg.image_size),
        latent_dim=int(slsr.cfg.latent_dim),
        nodes=int(m.get("nodes", len(slsr.roadmap.centroids))),
        edges=int(m.get("edges", len(slsr.roadmap.edges))),
        pid=os.getpid(),
        host=socket.gethostname(),
        action=_action_of(m),
    )


def answer(
    slsr, info: MemberInfo, payload: bytes, waited_ms: float = 0.0, codes=None
) -> tuple[bool, bytes]:
    """Plan one request: ``(True, member reply)`` or ``(False, error reply)``, never raises.
    ``codes`` (:class:`~enslsr.worker.slsr.LatentCodes`): the latent codes this process's
    members share, so members of one mapping module encode a query once."""
    qid = ""
    try:
        req = PlanRequest.decode(payload)
        qid = req.query_id
        if waited_ms >= req.deadline_ms:
            raise RemoteError(Code.DEADLINE, f"queued {waited_ms:.0f} ms, over the deadline")
        start = wire.check_image(req.start, "start", info.image_size)
        goal = wire.check_image(req.goal, "goal", info.image_size)
        t0, c0 = time.perf_counter(), time.thread_time()
        plans = slsr.plan(start, goal, images=req.images, max_plans=req.max_plans, codes=codes)
        ms, cpu_ms = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        return True, MemberReply(info, plans, ms, qid, waited_ms, cpu_ms).encode()
    except (WireError, RemoteError) as e:
        log.warning("%s query %r: %s %s", info.member, qid, e.code, e.message)
        return False, wire.error_reply(e.code, e.message, qid, info.member)
    except InputError as e:
        log.warning("%s query %r: BAD_IMAGE %s", info.member, qid, e)
        return False, wire.error_reply(Code.BAD_IMAGE, str(e), qid, info.member)
    except Exception as e:  # a bug must not kill the member; say so to the caller
        log.exception("%s query %r failed", info.member, qid)
        return False, wire.error_reply(Code.INTERNAL, f"{type(e).__name__}: {e}", qid, info.member)


WARM_MAX_NODES = 64  # plans up to this many nodes have their decoder shapes warmed up


def warm_up(slsr) -> None:
    """What a first query would pay once, paid before the member joins: torch's start-up in
    the planning thread (its thread pool is per thread), one encode, the planner's hop
    table and the snap's k-d tree, a decode of every batch size a plan of this roadmap can
    have (torch prepares its convolution kernels per input shape, about 15 ms each the
    first time, measured), and the images of a plan along the roadmap's longest route."""
    import numpy as np

    size = slsr.cfg.image_size
    start = goal = np.zeros((size, size, 3), np.uint8)
    cents = slsr.roadmap.centroids
    try:
        if len(cents):
            u, v, hops = slsr.roadmap.longest_route()
            if slsr.node_images is not None:
                start, goal = slsr.node_images[u], slsr.node_images[v]
            for k in range(1, min(hops + 1, WARM_MAX_NODES) + 1):  # a plan of k nodes
                slsr.decode(cents[np.arange(k) % len(cents)])
        for _ in range(2):  # as a query asks: every image kind, the default plan count
            slsr.plan(start, goal, images="both", max_plans=wire.DEFAULT_MAX_PLANS)
    except Exception as e:  # an empty roadmap fails here and in every query alike
        log.warning("warm-up plan failed: %s", e)


class Member:
    """One served S-LSR: its token and queryables. Its queries wait in the process's
    :class:`Planner` queue; at most ``queue_size`` of them, then OVERLOADED.

    The queryables use callbacks, not channels drained by threads of our own: an idle
    thread iterating a channel wakes to poll (about 0.24 ms of CPU a second each, measured)
    and competes with the planner for the interpreter; a callback runs only when a query
    comes, and ours only queue it or answer at once (never block, never plan)."""

    def __init__(self, session, slsr, info: MemberInfo, cfg: WorkerConfig, planner) -> None:
        import zenoh

        self.slsr, self.info, self.session, self.planner = slsr, info, session, planner
        self.key = wire.member_plan_key(info.ensemble, info.member)
        self.room = threading.BoundedSemaphore(cfg.queue_size)  # one per waiting query
        self.maxsize = cfg.queue_size
        self.overloaded = Tally(f"{info.member}: queue full, answered OVERLOADED", log)
        self.info_body = info.encode()
        self.served = 0  # before the queryables: a query may come at once
        self.plan_q = session.declare_queryable(self.key, zenoh.handlers.Callback(self._on_plan))
        self.info_q = session.declare_queryable(
            wire.member_info_key(info.ensemble, info.member),
            zenoh.handlers.Callback(self._on_info),
        )
        self.token = session.liveliness().declare_token(
            wire.member_token_key(info.ensemble, info.member)
        )

    def _on_plan(self, query) -> None:
        if self.room.acquire(blocking=False):
            self.planner.work.put((self, query, time.perf_counter()))
            return
        self.overloaded.hit()
        with query:
            msg = f"member {self.info.member} has {self.maxsize} queries waiting"
            query.reply_err(wire.error_reply(Code.OVERLOADED, msg, "", self.info.member))

    def _on_info(self, query) -> None:
        with query:
            query.reply(str(query.key_expr), self.info_body)

    def serve(self, query, t_in: float) -> None:
        """Plan and answer one query; the payload and the reply are freed on return."""
        try:
            with query:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                waited = (time.perf_counter() - t_in) * 1e3
                ok, body = answer(self.slsr, self.info, payload, waited, self.planner.codes)
                if ok:
                    query.reply(self.key, body, express=True)
                else:
                    query.reply_err(body)
        finally:
            self.room.release()
        self.served += 1

    def withdraw(self) -> None:
        """Leave the ensemble: token first (the aggregator stops waiting), then queryables."""
        self.token.undeclare()
        self.plan_q.undeclare()
        self.info_q.undeclare()


class Planner:
    """The process's planning thread: it warms every S-LSR up, then plans its members'
    queries one at a time, first come first served, as the in-process ensemble plans its
    members one after another. One thread, not one per member: members of one process
    competing for the interpreter lock cost about twice the CPU of planning in turn
    (measured with 15 members per process). The members share their latent codes."""

    def __init__(self, slsrs, threads_torch: int) -> None:
        from enslsr.worker.slsr import LatentCodes

        self.slsrs, self.threads_torch = slsrs, threads_torch
        self.codes = LatentCodes()  # a mapping module's members encode a query once
        self.work: queue.Queue = queue.Queue()  # bounded per member (Member.room)
        self.warm = threading.Event()  # set once every S-LSR has warmed up
        self.thread = threading.Thread(target=self._run, name="planner", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import torch

        torch.set_num_threads(self.threads_torch)  # OpenMP settings are per thread
        try:
            for s in self.slsrs:
                warm_up(s)
        finally:
            self.warm.set()
        while (item := self.work.get()) is not None:
            member, query, t_in = item
            item = None  # an idle planner holds no query (nor its payload)
            member.serve(query, t_in)
            query = None

    def stop(self) -> None:
        """Plan what is queued, then end the thread."""
        self.work.put(None)
        self.thread.join(timeout=30)


def serve(cfg: WorkerConfig, stop: StopSignal, ready: threading.Event | None = None) -> int:
    """Load the S-LSRs, join the ensemble, serve until ``stop`` is set."""
    import torch

    from enslsr.runtime.threads import blas_threads, single_thread_blas
    from enslsr.worker.slsr import SLSR, share_mappings
    from enslsr.worker.workspace import name_of

    torch.set_num_threads(cfg.threads)
    single_thread_blas()  # idle BLAS threads would spin on the cores the other members need
    log.info("BLAS threads: %s", blas_threads())
    # replies with images must not fragment the heaps; the encoder's blocks stay in them
    limit_heap_growth(threshold=WORKER_MMAP_THRESHOLD, trim_threshold=WORKER_TRIM_THRESHOLD)
    slsrs = [SLSR.load(p, device=cfg.device) for p in cfg.slsr]
    names = [cfg.member or name_of(s) for s in slsrs]
    if len(set(names)) != len(names):
        raise ConfigError(f"two S-LSRs share a member name: {names}", "slsr")
    shared = share_mappings(slsrs)  # c_max variants of one mapping module: one copy of it
    if shared:
        log.info("%d S-LSRs share %d mapping modules", len(slsrs), len(slsrs) - shared)
    zcfg = zenoh_config(
        "client", connect=cfg.connect, config_file=cfg.config_file, lease_ms=cfg.lease_ms
    )
    with open_session(zcfg, f"worker cannot reach {cfg.connect}") as session:
        links = log_router_links(session, log)  # noqa: F841 (kept while it serves)
        for name in names:
            key = wire.member_token_key(cfg.ensemble, name)
            if token_held(session, key, wait_s=cfg.lease_ms / 1000 + 1.0):
                raise ConfigError(f"member {name} already serves ensemble {cfg.ensemble}", "member")
        planner = Planner(slsrs, cfg.threads)
        planner.warm.wait()  # members join (tokens) once a first query costs what others do
        members = [
            Member(session, s, member_info(s, n, cfg.ensemble), cfg, planner)
            for s, n in zip(slsrs, names)
        ]
        log.info("serving %s in ensemble %s (pid %d)", names, cfg.ensemble, os.getpid())
        print(f"worker ready: {' '.join(names)} ensemble={cfg.ensemble}", flush=True)
        if ready is not None:
            ready.set()
        stop.wait()
        for m in members:
            m.withdraw()
        planner.stop()
        served = sum(m.served for m in members)
        overloaded = sum(m.overloaded.total for m in members)
        log.info("stopped after %d queries (%d answered OVERLOADED)", served, overloaded)
    return 0


def main(cfg: WorkerConfig) -> int:
    with StopSignal() as stop:
        return serve(cfg, stop)
