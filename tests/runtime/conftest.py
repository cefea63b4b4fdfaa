"""Runtime test set-up: a tiny real ensemble (5 S-LSRs in seconds) and a process cluster.

The cluster is a :class:`~enslsr.deploy.deployment.Deployment` (the library the command
line and the demo use): every process is its own program, on a loopback endpoint with a
free port, stopped by its own recorded PID when the test ends.
"""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from enslsr.cli import main as cli_main
from enslsr.client.api import Client
from enslsr.deploy.deployment import Deployment
from enslsr.deploy.process import Process, wait_until
from enslsr.errors import RemoteError, TransportError
from enslsr.tasks import dataset as D

N_MEMBERS = 5


@pytest.fixture(scope="session")
def ensemble(tmp_path_factory):
    """(dataset, folder of 5 S-LSRs) trained on 60 tuples at 32 px, 2 epochs, width 4."""
    root = tmp_path_factory.mktemp("ensemble")
    data, models = root / "D", root / "M"
    argv = ["data", "--task", "stacking", "--tuples", "60", "--holdout", "60", "--size", "32"]
    assert cli_main([*argv, "--seed", "0", "--out", str(data), "--quiet"]) == 0
    train = ["train", "--data", str(data), "--members", str(N_MEMBERS), "--seed", "0"]
    train += ["--out", str(models), "--epochs", "2", "--width", "4", "--threads", "1"]
    assert cli_main([*train, "--quiet"]) == 0
    assert cli_main(["build", "--models", str(models), "--cmax", "20"]) == 0
    extra = ["--cmax", "5", "10", "--out", str(models / "extra")]  # S-LSRs sharing mappings
    assert cli_main(["build", "--models", str(models), *extra]) == 0
    return D.load(data), models / "slsr"


def foreign_slsr(root: Path) -> Path:
    """An S-LSR built on another dataset (seed 9) than the ``ensemble`` fixture's."""
    data, models = root / "foreign-D", root / "foreign-M"
    argv = ["data", "--task", "stacking", "--tuples", "30", "--holdout", "5", "--size", "32"]
    assert cli_main([*argv, "--seed", "9", "--out", str(data), "--quiet"]) == 0
    train = ["train", "--data", str(data), "--out", str(models), "--epochs", "1"]
    assert cli_main([*train, "--width", "4", "--threads", "1", "--quiet"]) == 0
    assert cli_main(["build", "--models", str(models), "--cmax", "20"]) == 0
    return models / "slsr" / "m00-c20.slsr"


# Seconds a test's client may take to reach a router that is up: the clients' fail-fast
# default (3 s) is too short while several workers import torch on two busy cores.
UP_S = 30.0


class Cluster:
    """A router, an aggregator and workers as separate processes, on one loopback port."""

    def __init__(self, logs: Path, ensemble: str = "default") -> None:
        self.dep = Deployment(logs, ensemble=ensemble, port=0)
        self.ensemble, self.endpoint, self.port = ensemble, self.dep.endpoint, self.dep.port
        self.logs = self.dep.logs
        self.procs: dict[str, Process] = {}
        self.procs["router"] = self.dep.start_router()

    def aggregator(self, *extra: str) -> Process:
        self.procs["aggregator"] = self.dep.start_aggregator(*extra)
        return self.procs["aggregator"]

    def worker(self, slsr: Path, member: str | None = None, *extra: str) -> Process:
        name = member or slsr.stem
        self.dep.workers.pop(name, None), self.dep.members.pop(name, None)
        self.procs[name] = self.dep.start_worker([slsr], name, *extra)
        return self.procs[name]

    def start(self, name: str, argv: list[str]) -> Process:
        """Any other ``enslsr`` process, logged as ``name``."""
        from enslsr.deploy.process import spawn

        self.procs[name] = spawn(name, argv, self.logs / f"{name}.log")
        return self.procs[name]

    def log(self, name: str) -> str:
        proc = self.procs.get(name)
        path = Path(proc.log) if proc else self.logs / f"{name}.log"
        return path.read_text(errors="replace")

    def kill(self, name: str, sig: int) -> None:
        assert self.procs[name].send(sig), f"{name} is not running"

    def running(self, name: str) -> bool:
        return name in self.procs and self.procs[name].alive()

    def stop(self, name: str, sig: int = signal.SIGTERM, timeout: float = 15) -> int | None:
        proc = self.procs.pop(name)
        self.dep.workers.pop(name, None), self.dep.members.pop(name, None)
        return proc.stop(sig, timeout)

    def wait_members(self, client, want: set[str], timeout: float = 60):
        """Block until the aggregator's roster (with member info) is exactly ``want``."""
        seen: list = []

        def exact():
            try:
                st = client.status(timeout=1.0)
            except (RemoteError, TransportError):
                return None
            seen[:] = [i.member for i in st.members]
            return st if set(seen) == want else None

        st = wait_until(exact, timeout, interval=0.1)
        assert st is not None, f"roster {sorted(seen)} != {sorted(want)}"
        return st

    def close(self) -> None:
        for name in [n for n in self.procs if n != "router"] + ["router"]:
            if name in self.procs:
                self.stop(name)


@pytest.fixture(scope="module")
def up(ensemble, tmp_path_factory):
    """(dataset, S-LSR paths, cluster, client) with all five members live, one cluster per
    test module."""
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))
    c = Cluster(tmp_path_factory.mktemp("logs"))
    try:
        c.aggregator()
        for p in paths:
            c.worker(p)
        with Client(c.endpoint, connect_timeout=UP_S) as client:
            c.wait_members(client, {p.stem for p in paths})
            yield ds, paths, c, client
    finally:
        c.close()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def pairs(ds, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (start, goal) holdout image pairs."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(ds.holdout), size=(n, 2))
    return [(ds.holdout[a], ds.holdout[b]) for a, b in idx]


def race_two_aggregators(
    monkeypatch, connect: list[str], config_file: str | None, client_file: str | None = None
) -> None:
    """Start two aggregators of ensemble ``race`` at once with the look for a serving one
    skipped (the race made certain): the one with the higher session id must stop for the
    other's claim, the other keep serving alone (a client with ``client_file`` sees one
    status reply), and a third started with the look refuse.
    """
    import time
    from concurrent.futures import ThreadPoolExecutor

    from enslsr import wire
    from enslsr.aggregator.service import Aggregator, AggregatorConfig
    from enslsr.errors import ConfigError
    from enslsr.runtime.signals import StopSignal
    from enslsr.runtime.transport import open_session, zenoh_config

    monkeypatch.setattr(Aggregator, "_refuse_if_served", lambda self: None)
    cfg = AggregatorConfig(ensemble="race", connect=connect, config_file=config_file)
    zcfg = zenoh_config("client", connect=connect, config_file=config_file)
    sessions = [open_session(zcfg, "race") for _ in "ab"]
    stops = [StopSignal(), StopSignal()]
    aggs: list = []
    try:
        with ThreadPoolExecutor(2) as pool:  # both start at once
            aggs += pool.map(lambda i: Aggregator(sessions[i], cfg, stops[i]), (0, 1))
        assert wait_until(lambda: any(s.is_set() for s in stops), 10, interval=0.05)
        time.sleep(0.5)  # the winner must not stop for the loser's claim
        low, high = sorted(aggs, key=lambda a: a.zid)
        assert high.superseded == low.zid and stops[aggs.index(high)].is_set()
        assert low.superseded is None and not stops[aggs.index(low)].is_set()
        aggs.remove(high)
        high.close()
        ccfg = zenoh_config("client", connect=connect, config_file=client_file)
        with open_session(ccfg, "race client") as user:
            replies = list(user.get(wire.status_key("race"), timeout=2.0))
        assert [r.ok is not None for r in replies] == [True]  # one aggregator answers
        assert wire.Status.decode(replies[0].ok.payload.to_bytes()).ensemble == "race"
        monkeypatch.undo()  # a third, started with the look, sees the claim and refuses
        with pytest.raises(ConfigError, match="another aggregator already serves"):
            Aggregator(sessions[1], cfg)
    finally:
        for a in aggs:
            a.close()
        for s in sessions:
            s.close()
