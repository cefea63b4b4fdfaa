"""SIGTERM or SIGINT to a command that started processes of its own (a benchmark's
deployment, the demo's trainers): they stop with it, and it says "interrupted"."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from enslsr.deploy.process import start_time, wait_until


def children(pid: int) -> dict[int, str]:
    """The live child processes of ``pid``, each with its kernel start time (from /proc):
    a PID alone may be reused by another process once its own has ended."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] not in "ZX":
                out[int(d.name)] = fields[19]
    return out


def alive(pid: int, started: str) -> bool:
    """Whether the process ``pid`` that started at ``started`` still runs."""
    return start_time(pid) == started


def start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "enslsr.cli", *argv],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(cwd)},
    )


def interrupt_when(proc: subprocess.Popen, want: int, sig: int) -> dict[int, str]:
    """Once ``proc`` has ``want`` children, send it ``sig``; its children at that moment."""
    try:

        def enough():
            kids = children(proc.pid)
            return kids if len(kids) >= want else None

        kids = wait_until(enough, 300, 0.2)
        assert kids, "the command never started its processes"
        proc.send_signal(sig)
        proc.wait(120)
        return kids
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def gone(kids: dict[int, str]) -> None:
    """All of ``kids`` end (the test kills any left, by PID and start time, then fails)."""
    try:
        assert wait_until(lambda: not any(alive(*k) for k in kids.items()), 60, 0.2), "left"
    finally:
        for k in kids.items():
            if alive(*k):
                os.kill(k[0], signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_bench_serve_brings_its_deployment_down_when_interrupted(ensemble, tmp_path, sig):
    _, folder = ensemble
    argv = ["bench", "serve", "--members", "2", "--cmax", "20", "--slsr", str(folder)]
    proc = start([*argv, "--queries", "5000", "--concurrency", "1", "--quiet"], tmp_path)
    kids = interrupt_when(proc, 4, sig)  # a router, the aggregator and two workers
    gone(kids)
    err = proc.stderr.read()
    assert proc.returncode == 128 + sig and "enslsr bench: interrupted" in err, err
    assert "Traceback" not in err, err


def test_the_demo_stops_its_trainers_when_terminated(tmp_path):
    argv = ["demo", "--out", str(tmp_path / "d"), "--in-process", "--tuples", "300"]
    proc = start([*argv, "--steps", "100000", "--members", "3"], tmp_path)
    kids = interrupt_when(proc, 3, signal.SIGTERM)  # three trainers (and spawn's tracker)
    gone(kids)
    err = proc.stderr.read()
    assert proc.returncode == 128 + signal.SIGTERM and "interrupted" in err, err
