"""Three hosts for real: network namespaces joined by virtual Ethernet links.

Host A runs router-a and the aggregator; hosts B and C each run a router and two workers.
The routers link over mutual TLS with the shipped deploy/hosts configs (certificates from
make-certs.sh), every process logs in with its role's password, and a client on host A
asks again and again (tests/runtime/ns_probe.py). Cutting C's link (``ip link set down``)
while queries run: C's members are listed missing and every query is still answered,
within its deadline, by the others; once their leases have expired and the link is back,
C's members rejoin by themselves within 10 s. Then B's link turns lossy (tc netem) and
every query is still answered.

Needs root and ``ip netns`` (skipped otherwise, saying why). Namespace and link names are
unique per run, and the namespaces are deleted however the test ends.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from enslsr.deploy.process import SERVICE_ENV, wait_until
from tests.runtime.conftest import pairs

HOSTS = Path(__file__).resolve().parents[2] / "deploy" / "hosts"
PROBE = Path(__file__).resolve().parent / "ns_probe.py"
DEADLINE_MS = 2000
REJOIN_S = 10.0


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def netns_unavailable() -> str | None:
    """Why this machine cannot run the test, None when it can."""
    if os.geteuid() != 0:
        return "needs root (network namespaces)"
    if shutil.which("ip") is None or shutil.which("openssl") is None:
        return "needs the ip and openssl commands"
    probe = f"enslsr-probe-{uuid.uuid4().hex[:6]}"
    r = ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    ip("netns", "del", probe, check=False)
    return None


pytestmark = pytest.mark.skipif(
    (why := netns_unavailable()) is not None, reason=why or "network namespaces available"
)


class Net:
    """Three namespaces A, B, C; links A-B (10.250.1.0/24) and A-C (10.250.2.0/24)."""

    def __init__(self) -> None:
        run = uuid.uuid4().hex[:6]
        self.ns = {h: f"ens{run}{h}" for h in "abc"}
        self.link = {h: (f"e{run}a{h}", f"e{run}{h}a") for h in "bc"}  # (A side, far side)
        self.addr = {"b": ("10.250.1.1", "10.250.1.2"), "c": ("10.250.2.1", "10.250.2.2")}

    def up(self) -> None:
        for ns in self.ns.values():
            ip("netns", "add", ns)
            ip("-n", ns, "link", "set", "lo", "up")
        for h, (near, far) in self.link.items():
            ip("link", "add", near, "netns", self.ns["a"], "type", "veth", "peer", far,
               "netns", self.ns[h])  # fmt: skip
            for ns, dev, addr in ((self.ns["a"], near, self.addr[h][0]),
                                  (self.ns[h], far, self.addr[h][1])):  # fmt: skip
                ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                ip("-n", ns, "link", "set", dev, "up")

    def set_link(self, host: str, state: str) -> None:
        ip("-n", self.ns["a"], "link", "set", self.link[host][0], state)

    def down(self) -> None:
        for ns in self.ns.values():  # deleting a namespace removes its end of each link
            ip("netns", "del", ns, check=False)


class Probe:
    """The client on host A, its JSON lines collected by a reader thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.lines = proc, []
        self._lock = threading.Lock()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            with self._lock:
                self.lines.append(json.loads(raw))

    def since(self, k: int) -> list[dict]:
        with self._lock:
            return list(self.lines[k:])

    def count(self) -> int:
        with self._lock:
            return len(self.lines)


@pytest.fixture(scope="module")
def hosts(ensemble, tmp_path_factory):
    ds, folder = ensemble
    slsrs = sorted(folder.glob("*.slsr"))[:4]
    members = {"b": [p.stem for p in slsrs[:2]], "c": [p.stem for p in slsrs[2:4]]}
    root = tmp_path_factory.mktemp("netns")
    net = Net()
    procs: list[tuple[str, subprocess.Popen]] = []

    def start(host: str, name: str, argv: list, **kw) -> subprocess.Popen:
        cmd = ["ip", "netns", "exec", net.ns[host], sys.executable, *map(str, argv)]
        log = open(root / f"{name}.log", "wb")
        p = subprocess.Popen(
            cmd,
            cwd=root,
            stdout=kw.get("stdout", log),
            stderr=log,
            start_new_session=True,
            env={**os.environ, **SERVICE_ENV},
            text=kw.get("text", False),
        )
        procs.append((name, p))
        return p

    try:
        net.up()
        a_addrs = ",".join(net.addr[h][0] for h in "bc")
        certs = [HOSTS / "make-certs.sh", "certs", f"router-a={a_addrs}", "router-b=10.250.1.2"]
        subprocess.run(certs, cwd=root, check=True)
        shutil.copy(HOSTS / "users.txt.example", root / "users.txt")
        cli = ["-m", "enslsr.cli"]
        start("a", "router-a", [*cli, "router", "--config", HOSTS / "router-a.json5"])
        for h in "bc":  # host C runs a copy of host B's config, as deploy/README says
            tls = f"tls/{net.addr[h][0]}:7448"
            argv = [*cli, "router", "--config", HOSTS / "router-b.json5", "--connect", tls]
            start(h, f"router-{h}", argv)
        start("a", "aggregator", [*cli, "aggregator", "--config", HOSTS / "aggregator.json5"])
        for h in "bc":
            for p in slsrs[:2] if h == "b" else slsrs[2:4]:
                argv = [*cli, "worker", "--config", HOSTS / "worker.json5", "--slsr", p]
                start(h, f"worker-{p.stem}", argv)
        qs = pairs(ds, 16, seed=90)
        np.savez(root / "pairs.npz", starts=[s for s, _ in qs], goals=[g for _, g in qs])
        probe_argv = [PROBE, HOSTS / "client.json5", root / "pairs.npz"]
        probe_argv += ["--deadline", DEADLINE_MS / 1e3]
        probe = Probe(start("a", "probe", probe_argv, stdout=subprocess.PIPE, text=True))
        everyone = sorted(members["b"] + members["c"])

        def all_answer():
            return any(r.get("answered") == everyone for r in probe.since(0))

        assert wait_until(all_answer, 180, interval=0.2), (
            f"never all members answering; logs in {root}: {probe.since(0)[-3:]}"
        )
        yield net, probe, members, root
    finally:
        for _, p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for _, p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(15)
        net.down()


def answered_in_time(lines: list[dict]) -> bool:
    return all(r["ok"] and r["total_ms"] <= DEADLINE_MS for r in lines)


def test_a_cut_host_is_missing_the_others_answer_and_it_rejoins(hosts):
    net, probe, members, root = hosts
    cut, kept = set(members["c"]), set(members["b"])
    k = probe.count()
    net.set_link("c", "down")
    # while C's members are still live (their lease runs), each query lists them missing
    listed = lambda: any(cut <= set(r.get("missing", [])) for r in probe.since(k))  # noqa: E731
    assert wait_until(listed, 30, interval=0.1), probe.since(k)[-3:]
    # once their leases expire they are gone from the roster: the replies name only B's
    gone = lambda: any(r.get("answered") == sorted(kept) and not r.get("missing")  # noqa: E731
                       for r in probe.since(k))  # fmt: skip
    assert wait_until(gone, 60, interval=0.1), probe.since(k)[-3:]
    during = probe.since(k)
    assert len(during) >= 2 and answered_in_time(during), [r for r in during if not r["ok"]]
    assert all(kept <= set(r["answered"]) for r in during), during

    k = probe.count()
    net.set_link("c", "up")
    t_restore = time.time()
    back = lambda: any(r.get("answered") == sorted(cut | kept) for r in probe.since(k))  # noqa: E731
    assert wait_until(back, REJOIN_S, interval=0.05), (
        f"C's members did not rejoin within {REJOIN_S} s: {probe.since(k)[-3:]}; logs in {root}"
    )
    after = probe.since(k)
    assert answered_in_time(after)
    t_back = next(r["t"] for r in after if r.get("answered") == sorted(cut | kept))
    summary = {
        "queries_while_cut": len(during),
        "listed_missing": sum(cut <= set(r["missing"]) for r in during),
        "max_total_ms_while_cut": max(r["total_ms"] for r in during),
        "rejoined_after_s": round(t_back - t_restore, 2),
    }
    print(f"[netns] {json.dumps(summary)}")


def test_a_lossy_link_still_answers_every_query(hosts):
    net, probe, members, root = hosts
    everyone = sorted(members["b"] + members["c"])
    dev = net.link["b"][1]
    netem = ["netns", "exec", net.ns["b"], "tc", "qdisc", "add", "dev", dev, "root", "netem"]
    r = subprocess.run(
        ["ip", *netem, "loss", "5%", "delay", "20ms"], capture_output=True, text=True
    )
    if r.returncode != 0:
        why = r.stderr.strip()
        pytest.skip(f"tc netem is not available in this kernel (CONFIG_NET_SCH_NETEM): {why}")
    try:
        k = probe.count()
        assert wait_until(lambda: len(probe.since(k)) >= 30, 180, interval=0.2)
        lossy = probe.since(k)[:30]
        assert answered_in_time(lossy), [r for r in lossy if not r["ok"]]
        complete = sum(r["answered"] == everyone for r in lossy)
        assert complete >= len(lossy) // 2, lossy  # B's members answer through the loss
    finally:
        subprocess.run(["ip", "netns", "exec", net.ns["b"], "tc", "qdisc", "del", "dev", dev,
                        "root"], capture_output=True)  # fmt: skip
