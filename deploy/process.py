"""Process supervision for deployments on one machine.

Every service runs as its own program (``python -m enslsr.cli ...``), started in its own
session (spawned, never forked: a forked Zenoh session delivers nothing) with its output
in a log file. A :class:`Process` records the PID together with the kernel's start time
of that PID, so a recycled PID is never signalled, and it can be saved to and loaded from
a state file by another command.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from enslsr.runtime.signals import PARENT_ENV
from enslsr.runtime.transport import MMAP_THRESHOLD

T = TypeVar("T")
# unbuffered logs; the C allocator maps blocks of 256 KiB and more on their own and returns
# them when freed (see enslsr.runtime.transport.limit_heap_growth), in every process
SERVICE_ENV = {"PYTHONUNBUFFERED": "1", "MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD)}


def start_time(pid: int) -> str | None:
    """The kernel's start time of ``pid`` (clock ticks since boot), None if it is gone or
    a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return None if fields[0] in ("Z", "X") else fields[19]


@dataclass
class Process:
    """One process this machine's deployment started, identified by PID and start time."""

    name: str
    pid: int
    start: str | None
    log: str
    argv: list[str]
    _popen: subprocess.Popen | None = field(default=None, repr=False, compare=False)

    def alive(self) -> bool:
        """Still running, and still the process we started (not a recycled PID)."""
        if self._popen is not None and self._popen.poll() is not None:
            return False
        return self.start is not None and start_time(self.pid) == self.start

    def send(self, sig: int) -> bool:
        """Send ``sig`` if the process is still ours; False when it is gone."""
        if not self.alive():
            return False
        os.kill(self.pid, sig)
        return True

    def wait(self, timeout: float) -> int | None:
        """Wait until it exits; its exit status when it is our child, else None. Raises
        TimeoutError when it still runs after ``timeout`` seconds."""
        if self._popen is not None:
            try:
                return self._popen.wait(timeout)
            except subprocess.TimeoutExpired:
                raise TimeoutError(f"{self.name} (pid {self.pid}) still runs") from None
        if wait_until(lambda: not self.alive(), timeout) is None:
            raise TimeoutError(f"{self.name} (pid {self.pid}) still runs")
        return None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int | None:
        """Stop it with ``sig`` (resumed first, should it be stopped), SIGKILL after
        ``timeout`` seconds; its exit status when known."""
        if self.alive():
            try:
                os.kill(self.pid, signal.SIGCONT)
                os.kill(self.pid, sig)
            except ProcessLookupError:  # it exited meanwhile
                pass
        elif self._popen is None:
            return None
        try:
            return self.wait(timeout)
        except TimeoutError:
            self.send(signal.SIGKILL)
            return self.wait(timeout)

    def to_dict(self) -> dict:
        return {"name": self.name, "pid": self.pid, "start": self.start, "log": self.log}

    @classmethod
    def from_dict(cls, d: dict) -> Process:
        return cls(str(d["name"]), int(d["pid"]), d.get("start"), str(d.get("log", "")), [])


def spawn(
    name: str, argv: list[str], log_path: Path, *, env: dict | None = None, owned: bool = False
) -> Process:
    """Start ``python -m enslsr.cli ARGV`` in its own session, output appended to
    ``log_path``; ``owned``: it stops (SIGTERM) when this process exits, however it exits
    (the command line honours :data:`~enslsr.runtime.signals.PARENT_ENV`)."""
    if owned:
        env = {**(env or {}), PARENT_ENV: str(os.getpid())}
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        p = subprocess.Popen(
            [sys.executable, "-m", "enslsr.cli", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, **SERVICE_ENV, **(env or {})},
        )
    return Process(name, p.pid, start_time(p.pid), str(log_path), list(argv), p)


def wait_until(condition: Callable[[], T], timeout: float, interval: float = 0.05) -> T | None:
    """Poll ``condition`` until it returns something truthy (returned) or ``timeout``
    seconds pass (None)."""
    t_end = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= t_end:
            return None
        time.sleep(interval)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    """Something accepts connections on 127.0.0.1:``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_port(port: int, timeout: float) -> bool:
    return wait_until(lambda: port_open(port), timeout) is not None
