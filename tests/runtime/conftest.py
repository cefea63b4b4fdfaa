"""Runtime test set-up: a tiny real ensemble (5 S-LSRs in seconds) and a process cluster.

Every process is started with ``python -m enslsr.cli`` (spawned, never forked), on
loopback endpoints with free ports, and stopped by its own PID when the test ends.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from client.api import Client
from enslsr.cli import main as cli_main
from enslsr.cli_runtime import free_port, wait_port
from tasks import dataset as D

N_MEMBERS = 5


@pytest.fixture(scope="session")
def ensemble(tmp_path_factory):
    """(dataset, folder of 5 S-LSRs) trained on 60 tuples at 32 px, 2 epochs, width 4."""
    root = tmp_path_factory.mktemp("ensemble")
    data, models = root / "D", root / "M"
    common = ["--quiet"]
    assert (
        cli_main(
            [
                "data",
                "--task",
                "stacking",
                "--tuples",
                "60",
                "--holdout",
                "60",
                "--size",
                "32",
                "--seed",
                "0",
                "--out",
                str(data),
                *common,
            ]
        )
        == 0
    )
    assert (
        cli_main(
            [
                "train",
                "--data",
                str(data),
                "--members",
                str(N_MEMBERS),
                "--seed",
                "0",
                "--out",
                str(models),
                "--epochs",
                "2",
                "--width",
                "4",
                "--threads",
                "1",
                *common,
            ]
        )
        == 0
    )
    assert cli_main(["build", "--models", str(models), "--cmax", "20"]) == 0
    extra = ["--cmax", "5", "10", "--out", str(models / "extra")]  # S-LSRs sharing mappings
    assert cli_main(["build", "--models", str(models), *extra]) == 0
    return D.load(data), models / "slsr"


class Cluster:
    """A router, an aggregator and workers as separate processes, all on one loopback port."""

    def __init__(self, logs: Path, ensemble: str = "default") -> None:
        self.logs, self.ensemble = logs, ensemble
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.start("router", ["router", "--listen", self.endpoint])
        assert wait_port(self.port, 20), self.log("router")

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.logs / f"{name}.log", "ab")
        p = subprocess.Popen(
            [sys.executable, "-m", "enslsr.cli", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        log.close()
        self.procs[name] = p
        return p

    def aggregator(self, *extra: str) -> subprocess.Popen:
        return self.start(
            "aggregator",
            ["aggregator", "--ensemble", self.ensemble, "--connect", self.endpoint, *extra],
        )

    def worker(self, slsr: Path, member: str | None = None, *extra: str) -> subprocess.Popen:
        member = member or slsr.stem
        return self.start(
            member,
            [
                "worker",
                "--slsr",
                str(slsr),
                "--member-id",
                member,
                "--ensemble",
                self.ensemble,
                "--connect",
                self.endpoint,
                *extra,
            ],
        )

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def kill(self, name: str, sig: int) -> None:
        os.kill(self.procs[name].pid, sig)

    def stop(self, name: str, sig: int = signal.SIGTERM, timeout: float = 15) -> int:
        p = self.procs.pop(name)
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            os.kill(p.pid, sig)
            try:
                return p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                return p.wait(timeout)
        return p.returncode

    def wait_members(self, client, want: set[str], timeout: float = 60) -> dict:
        """Block until the aggregator's roster (with member info) is exactly ``want``."""
        t_end = time.monotonic() + timeout
        have: set[str] = set()
        while time.monotonic() < t_end:
            try:
                st = client.status(timeout=1.0)
                have = {i.member for i in st["members"]}
                if have == want:
                    return st
            except Exception:
                pass
            time.sleep(0.1)
        raise AssertionError(f"roster {sorted(have)} != {sorted(want)}")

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
        with Client(c.endpoint) as client:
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
