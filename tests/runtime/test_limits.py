"""Bounded memory with real processes: a request far over the size limit is dropped by
the router (Zenoh's own low-pass filter) before the aggregator holds it; the Python client
refuses to send one; clients with Zenoh's default shared-memory settings make the router
and the aggregator map no shared memory (a router with Zenoh's defaults does: the positive
control)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from enslsr import wire
from enslsr.client.api import Client
from enslsr.deploy.process import free_port, wait_until
from enslsr.errors import Code, WireError
from tests.runtime.conftest import UP_S, Cluster, pairs

FAR = 48 * 1024 * 1024


@pytest.fixture(scope="module")
def small(ensemble, tmp_path_factory):
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))[:2]
    c = Cluster(tmp_path_factory.mktemp("logs"))
    try:
        c.aggregator()
        for p in paths:
            c.worker(p)
        with Client(c.endpoint, connect_timeout=UP_S) as client:
            c.wait_members(client, {p.stem for p in paths})
            yield ds, [p.stem for p in paths], c, client
    finally:
        c.close()


def proc_status(pid: int) -> dict[str, int]:
    """The kB fields of /proc/PID/status (VmRSS, RssShmem, ...)."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if value.strip().endswith("kB"):
            out[key] = int(value.split()[0])
    return out


def shared_maps(pid: int) -> list[str]:
    maps = Path(f"/proc/{pid}/maps").read_text().splitlines()
    return [m for m in maps if "/dev/shm" in m]


def default_session(endpoint: str):
    """A client session with Zenoh's defaults (shared memory on), as a user's own."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(cfg)


def ask(s, payload: bytes) -> list:
    return list(
        s.get(
            wire.plan_key("default"),
            payload=payload,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=5.0,
        )
    )


def test_a_request_far_over_the_limit_never_reaches_the_aggregator(small):
    ds, members, c, client = small
    s, g = pairs(ds, 1)[0]
    valid = wire.PlanRequest(s, g, 5000, images=False).encode()
    m = msgpack.unpackb(wire.PlanRequest(s, g).encode())
    m["start"] = wire.pack_array(np.zeros(FAR, np.uint8))
    far = msgpack.packb(m, use_bin_type=True)
    with default_session(c.endpoint) as user:
        # the positive control: the same session's valid request is answered
        assert [r.ok is not None for r in ask(user, valid)] == [True]
        before = client.status().counters["queries"]
        rss0 = proc_status(c.procs["aggregator"].pid)["VmRSS"]
        for _ in range(3):
            assert ask(user, far) == []  # dropped by the router: no reply at all
        assert [r.ok is not None for r in ask(user, valid)] == [True]
    assert client.status().counters["queries"] == before + 1  # only the valid one arrived
    grown_mb = (proc_status(c.procs["aggregator"].pid)["VmRSS"] - rss0) / 1024
    assert grown_mb < 20, grown_mb  # it never held one of them (48 MiB each)
    assert all(p.alive() for p in c.procs.values())


def test_the_client_refuses_to_send_an_oversized_request(small):
    from enslsr.runtime.transport import MAX_QUERY_PAYLOAD
    from enslsr.wire import PlanRequest

    ds, members, c, client = small
    before = client.status().counters["queries"]
    big = np.zeros((2048, 2048, 3), np.uint8)
    with pytest.raises(WireError) as e:  # the message itself is over the request limit
        PlanRequest(big, big).encode()
    assert e.value.code == Code.TOO_LARGE and "(2048, 2048, 3)" in e.value.message
    assert "4194304-byte limit" in e.value.message
    small_one = np.zeros((32, 32, 3), np.uint8)
    for side in (2048, 300):  # an image side over 256: refused before it is sent
        with pytest.raises(WireError) as e:
            client.plan(np.zeros((side, side, 3), np.uint8), small_one)
        assert e.value.code == Code.TOO_LARGE, e.value
        assert f"start is {side}x{side}; the limit is 256 per side" in e.value.message
    with pytest.raises(WireError) as e:  # not a float image outside [0, 1] either
        client.plan(small_one, np.full((32, 32, 3), 2.0, np.float32))
    assert e.value.code == Code.BAD_IMAGE and "goal" in e.value.message
    # raw bytes the routers would drop unanswered: refused here, not a missing aggregator
    with pytest.raises(WireError) as e:
        client.request(b"\x00" * (MAX_QUERY_PAYLOAD + 1), 2.0)
    assert e.value.code == Code.TOO_LARGE and f"{MAX_QUERY_PAYLOAD}-byte" in e.value.message
    assert client.status().counters["queries"] == before


DEFAULT_ROUTER = """
import json, sys, zenoh
c = zenoh.Config()  # Zenoh's defaults, shared memory on
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(c):
    print("ready", flush=True)
    sys.stdin.read()  # until the test closes our stdin
"""


def exchange(endpoint: str, n: int = 3) -> None:
    """Two default-settings sessions: puts and gets of 100 kB payloads."""
    with default_session(endpoint) as a, default_session(endpoint) as b:
        sub = a.declare_subscriber("probe/shm", zenoh.handlers.FifoChannel(16))
        q = a.declare_queryable("probe/q", lambda q: q.reply("probe/q", b"r" * 100_000))
        assert wait_until(lambda: list(b.get("probe/q", timeout=2.0)), 20)
        for _ in range(n):
            b.put("probe/shm", b"p" * 100_000)
            list(b.get("probe/q", payload=b"z" * 100_000, timeout=5.0))
        assert wait_until(lambda: sub.handler.try_recv() is not None, 10)
        q.undeclare()


def test_default_shared_memory_clients_leave_no_shared_memory_in_our_processes(small):
    ds, members, c, client = small
    # the positive control: a router with Zenoh's defaults maps the clients' segments
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-c", DEFAULT_ROUTER, endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert router.stdout.readline().strip() == "ready"
        exchange(endpoint)
        assert shared_maps(router.pid), "a default router maps no shared memory?"
    finally:
        router.stdin.close()
        router.wait(15)
    # our router and aggregator, the same kind of clients, images decoded
    qs = pairs(ds, 3, seed=7)
    for _ in range(5):
        with default_session(c.endpoint) as user:
            for s, g in qs:  # two or more gets per session
                replies = ask(user, wire.PlanRequest(s, g, 5000, images=True).encode())
                assert [r.ok is not None for r in replies] == [True]
    for name in ("router", "aggregator"):
        pid = c.procs[name].pid
        assert proc_status(pid).get("RssShmem", 0) == 0, name
        assert shared_maps(pid) == [], (name, shared_maps(pid))


def test_heap_growth_is_limited_once_per_process():
    import platform
    import threading

    from enslsr.runtime.transport import limit_heap_growth

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("the allocator settings are glibc's")
    assert limit_heap_growth() and limit_heap_growth()
    assert [t.name for t in threading.enumerate()].count("heap-trim") == 1
