"""``enslsr bench soak``: many client sessions, valid and bad requests, memory over time.

It trains or reuses the bench's small ensemble (as ``bench serve`` does; ``--slsr`` takes
another folder), deploys it itself (:class:`~enslsr.deploy.deployment.Deployment`, a
free loopback port) and sends ``queries`` plan requests from ``sessions`` client sessions
at once. The sessions are opened with Zenoh's default client settings (shared memory left
on, as a user's own client would have it; only the endpoint is given and multicast
scouting is off). Valid requests ask for decoded images; one request in ``bad_every`` is
bad, in turn: not msgpack, another protocol version, a wrong image shape, a float
deadline, an unknown ensemble, a payload just over the 4 MiB limit, and now and then
(``far_every``) one of 48 MiB, which the router drops without a reply. The 48 MiB
requests come from a session of their own, as a misbehaving client's would: the property
measured is that such a client costs the well-behaved sessions nothing. (When they were
sent from the shared sessions, one loaded run lost about 30 requests, 22 of them valid,
none of which reached the aggregator; that the offending session's link was the cause is
likely but not confirmed: a quiet probe kept its link.)

Every process's RSS (``rss_mb``) is read at the start (before any query), after the
first 1000 queries (``after_1000``: only in a run that completes 1000), in the middle
(``middle``: once half the queries asked for are done) and at the end; a sampler reads it
once a second as well. ``rss_peak_mb`` is, per process, the highest of all those
readings. ``rss_growth_mb`` is, per process, the end minus ``after_1000`` (the first
queries warm caches and allocator arenas up), and null in a run of fewer than 1000
queries, which has no such baseline; ``rss_growth_from_start_mb``, the end minus the
start, is there in every run. ``unanswered`` counts valid queries without a
``plan_reply``; ``bad_unexpected`` bad ones whose outcome was not the one the protocol
names. The run is bounded in count (``queries``) and in time (``max_seconds`` > 0: no new
query starts after it). ``bad_every`` or ``far_every`` 0 sends no bad requests, or no
48 MiB ones.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np

from enslsr.defaults import DEFAULT_CMAX
from enslsr.errors import Code, ConfigError, TransportError, check_int
from enslsr.experiments.bench_serve import rss_mb

FAR_BYTES = 48 * 1024 * 1024
MILESTONE = 1000  # rss_growth_mb is measured from here (the after_1000 snapshot)


def _raw(req_map: dict, **over) -> bytes:
    return msgpack.packb({**req_map, **over}, use_bin_type=True)


def requests(ds, n_pairs: int, seed: int, image_side: int) -> tuple[list[bytes], dict]:
    """Valid requests (decoded images) and the bad ones by kind, each with the outcome
    the protocol gives it (an error code, or ``None``: no reply at all)."""
    from enslsr import wire
    from enslsr.wire import PlanRequest

    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(ds.holdout), size=(n_pairs, 2))
    valid = [PlanRequest(ds.holdout[a], ds.holdout[b], 5000, images=True).encode() for a, b in idx]
    base = msgpack.unpackb(valid[0])
    small = wire.pack_array(np.zeros((image_side // 2, image_side // 2, 3), np.uint8))
    bad = {
        "not-msgpack": (b"\xc1\xc1\xc1", Code.BAD_MESSAGE),
        "bad-version": (_raw(base, v=99), Code.BAD_VERSION),
        "bad-image": (_raw(base, start=small), Code.BAD_IMAGE),
        "float-deadline": (_raw(base, deadline_ms=2000.0), Code.BAD_MESSAGE),
        "unknown-ensemble": (valid[0], Code.UNKNOWN_ENSEMBLE),
        "over-size": (
            _raw(base, start=wire.pack_array(np.zeros(wire.MAX_REQUEST_BYTES, np.uint8))),
            Code.TOO_LARGE,
        ),
    }
    return valid, bad


def run_soak(
    *,
    queries: int = 20_000,
    sessions: int = 20,
    members: int = 4,
    slsr: str | None = None,
    cmax: int = DEFAULT_CMAX,
    bad_every: int = 5,
    far_every: int = 2000,
    max_seconds: float = 3600.0,
    secure: bool = False,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Run the soak and return its figures (see the module's docstring)."""
    import zenoh

    from enslsr import wire
    from enslsr.deploy.deployment import scratch
    from enslsr.experiments.bench_serve import ensure_ensemble
    from enslsr.worker.slsr import read_manifest
    from enslsr.worker.workspace import dataset_for, slsr_files

    # before the ensemble is trained or deployed
    for name, value, lo in (
        ("queries", queries, 1),
        ("sessions", sessions, 1),
        ("members", members, 1),
        ("cmax", cmax, 1),
        ("bad_every", bad_every, 0),
        ("far_every", far_every, 0),
    ):
        check_int(name, value, lo)
    if isinstance(max_seconds, bool) or not isinstance(max_seconds, (int, float)):
        raise ConfigError(f"max_seconds must be a number, got {max_seconds!r}", "max_seconds")
    if not max_seconds > 0:  # NaN too
        raise ConfigError(f"max_seconds must be > 0, got {max_seconds!r}", "max_seconds")
    if slsr:
        folder = Path(slsr)
    else:  # the bench's own ensemble, built at the c_max asked for
        folder = ensure_ensemble(members, cmaxes=(cmax,), progress=progress)
    paths = [p for p in slsr_files([folder]) if read_manifest(p).get("cmax") == cmax][:members]
    if len(paths) < members:
        raise ConfigError(  # none at all at the c_max asked for: the c_max is what is wrong
            f"{folder} holds {len(paths)} S-LSRs at c_max {cmax}, not {members}",
            "members" if paths else "cmax",
        )
    ds = dataset_for(folder)
    side = int(ds.holdout.shape[1])
    valid, bad = requests(ds, 64, seed, side)
    kinds = sorted(bad)
    load_before = os.getloadavg()[0]

    with scratch(paths, "bench-soak-", port=0, secure=secure) as dep:
        pids = {"router": dep.router.pid, "aggregator": dep.aggregator.pid}
        pids |= {f"worker-{n}": p.pid for n, p in dep.workers.items()}

        def rss() -> dict:
            return {k: round(rss_mb(v), 1) for k, v in pids.items()}

        snapshots = {"start": rss()}
        sampled = dict(snapshots["start"])  # the sampler's highest readings
        lock = threading.Lock()
        counts = Counter()
        outcomes: dict[str, Counter] = {k: Counter() for k in ["valid", "far-over-size", *kinds]}
        next_query = [0]
        t_end = time.monotonic() + max_seconds
        milestones = snapshot_points(queries)

        def take() -> int | None:
            with lock:
                k = next_query[0]
                if k >= queries or time.monotonic() > t_end:
                    return None
                next_query[0] += 1
                return k

        def finished(kind: str, outcome: str) -> None:
            with lock:
                outcomes[kind][outcome] += 1
                counts["done"] += 1
                names = milestones.get(counts["done"], ())
            for name in names:
                snapshots[name] = rss()

        def config():
            cfg = zenoh.Config()  # Zenoh's defaults (shared memory on), as a user's client
            cfg.insert_json5("mode", '"client"')
            cfg.insert_json5("connect/endpoints", json.dumps([dep.endpoint]))
            cfg.insert_json5("scouting/multicast/enabled", "false")
            if secure:
                auth = json.loads(Path(dep.config("client")).read_text())["transport"]["auth"]
                cfg.insert_json5("transport/auth", json.dumps(auth))
            return cfg

        def ask(s, key: str, payload: bytes, timeout: float) -> str:
            ok, codes = False, []
            for r in s.get(
                key,
                payload=payload,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=timeout,
            ):
                if r.ok is not None:
                    ok = ok or msgpack.unpackb(r.ok.payload.to_bytes()).get("kind") == "plan_reply"
                else:
                    e = wire.decode_error(r.err.payload.to_bytes())
                    # Zenoh's own reply when it gave up (a TransportError) is no answer of
                    # the services: "timeout", not their DEADLINE
                    codes.append("timeout" if isinstance(e, TransportError) else e.code)
            if ok:
                return "plan_reply"
            real = [c for c in codes if c != Code.UNKNOWN_ENSEMBLE]
            return (real or codes or ["no reply"])[0]

        far = _raw(msgpack.unpackb(valid[0]), start=wire.pack_array(np.zeros(FAR_BYTES, np.uint8)))

        rogue = zenoh.open(config())  # the 48 MiB requests' own session
        rogue_lock = threading.Lock()

        def client_loop(i: int) -> None:
            with zenoh.open(config()) as s:
                while (k := take()) is not None:
                    if far_every and k % far_every == far_every // 4:  # off the snapshots
                        with rogue_lock:
                            outcome = ask(rogue, wire.plan_key("default"), far, 6.0)
                        finished("far-over-size", outcome)
                        continue
                    if bad_every and k % bad_every == bad_every - 1:
                        kind = kinds[(k // bad_every) % len(kinds)]
                        payload = bad[kind][0]
                        ens = "nobody" if kind == "unknown-ensemble" else "default"
                        key = wire.plan_key(ens)
                    else:
                        kind, payload = "valid", valid[k % len(valid)]
                        key = wire.plan_key("default")
                    finished(kind, ask(s, key, payload, 6.0))

        t0 = time.perf_counter()
        threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(sessions)]
        sampler_stop = threading.Event()

        def sampler() -> None:
            while not sampler_stop.wait(1.0):
                for k, v in rss().items():
                    sampled[k] = max(sampled[k], v)
                if progress:
                    print(f"[bench soak] {counts['done']}/{queries} queries", flush=True)

        watcher = threading.Thread(target=sampler, daemon=True)
        watcher.start()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        seconds = time.perf_counter() - t0
        sampler_stop.set()
        watcher.join()
        rogue.close()
        snapshots["end"] = rss()
        with dep.client() as c:
            counters = c.status().counters
        alive = {k: p.alive() for k, p in dep.processes().items()}
        expected, n_valid, unanswered, bad_unexpected = _tally(outcomes, bad)
        # the logs stay (their folder in the JSON) only when something went wrong
        dep.keep_state = bool(unanswered or bad_unexpected or not all(alive.values()))
        logs = str(dep.logs) if dep.keep_state else None

    return {
        "queries": counts["done"],
        "sessions": sessions,
        "valid": n_valid,
        "bad": counts["done"] - n_valid,
        "unanswered": unanswered,
        "bad_unexpected": bad_unexpected,
        "outcomes": {k: dict(v) for k, v in outcomes.items()},
        "expected_outcomes": {k: sorted(v) for k, v in expected.items()},
        **memory_figures(snapshots, sampled),
        "aggregator_counters": counters,
        "processes_alive_at_end": alive,
        "logs": logs,
        "members": len(paths),
        "images": True,
        "client_shared_memory": "zenoh default (enabled)",
        "secure": secure,
        "seconds": round(seconds, 1),
        "throughput_qps": round(counts["done"] / seconds, 1),
        "stopped_by_time": counts["done"] < queries,
        "cpus": os.cpu_count(),
        "loadavg_1m_before": round(load_before, 2),
        "loadavg_1m_after": round(os.getloadavg()[0], 2),
    }


def snapshot_points(queries: int) -> dict[int, list[str]]:
    """The snapshots taken as the count of finished queries reaches each key: the middle
    of ``queries``, and ``after_1000`` only in a run of 1000 queries or more (a shorter
    run has no such baseline); one count can take both (2000 queries)."""
    points: dict[int, list[str]] = {max(queries // 2, 1): ["middle"]}
    if queries >= MILESTONE:
        points.setdefault(MILESTONE, []).insert(0, "after_1000")
    return points


SNAPSHOTS = ("start", "after_1000", "middle", "end")


def memory_figures(snapshots: dict[str, dict], sampled: dict[str, float]) -> dict:
    """The memory keys of the result from the RSS snapshots taken (``start`` and ``end``
    always, the others where the run reached them) and the sampler's highest readings:
    the peak is the highest of all of them; the growth from ``after_1000`` is None when
    that snapshot was not taken (see the module docstring)."""
    start, end, base = snapshots["start"], snapshots["end"], snapshots.get("after_1000")
    taken = [snapshots[k] for k in SNAPSHOTS if k in snapshots]
    return {
        "rss_growth_mb": None if base is None else {k: round(end[k] - base[k], 1) for k in end},
        "rss_growth_from_start_mb": {k: round(end[k] - start[k], 1) for k in end},
        "rss_mb": {k: snapshots[k] for k in SNAPSHOTS if k in snapshots},
        "rss_peak_mb": {
            k: max([sampled.get(k, v), *(s[k] for s in taken)]) for k, v in end.items()
        },
    }


def _tally(outcomes: dict, bad: dict) -> tuple[dict, int, int, int]:
    """(expected outcomes per kind, valid queries, valid ones unanswered, bad ones answered
    otherwise than expected)."""
    expected = {k: {v[1]} for k, v in bad.items()} | {"far-over-size": {"no reply", "timeout"}}
    n_valid = sum(outcomes["valid"].values())
    unanswered = n_valid - outcomes["valid"]["plan_reply"]
    bad_unexpected = sum(
        n
        for kind, c in outcomes.items()
        if kind != "valid"
        for o, n in c.items()
        if o not in expected[kind]
    )
    return expected, n_valid, unanswered, bad_unexpected
