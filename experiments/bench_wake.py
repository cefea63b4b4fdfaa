"""``enslsr bench wake``: what a core's idle time costs the next millisecond of work.

A worker sleeps between queries; the in-process ensemble plans its members back to back.
On some machines (virtual ones especially) a core that has been idle runs the next work
slower for a while: its clock ramps up again, or the hypervisor lent the physical core to
someone else. This bench times the CPU of about a millisecond of plain Python work (bench
serve does the same with a member's plan) four ways:

- ``hot``: back to back;
- ``after_idle``: after a sleep of ``idle_s`` before each run, nothing else running;
- ``after_spin``: after the same gap spent spinning in the same thread (the core never
  idles, the gap is as long);
- ``after_idle_cores_busy``: after the sleep, while spinner processes (one per core) keep
  every core busy, so the thread sleeps but no core idles.

Where ``after_idle`` alone stands out, the cost is the idle core's, not the process's
caches (they are as cold after the busy-core sleep) nor the gap's length (the spin is as
long). A distributed ensemble on such a machine pays it in each process that wakes for a
query, and the in-process loop it is compared with never does.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager

from enslsr.errors import check_int

SPIN = (  # ends by itself after {s} seconds, or when the bench's process goes
    "import time\nfrom enslsr.runtime.signals import die_with_parent\n"
    "die_with_parent({parent})\nend = time.monotonic() + {s}\n"
    "while time.monotonic() < end:\n    pass\n"
)


def python_work(n: int = 20000) -> int:
    """About a millisecond of interpreter work with no library calls."""
    t = 0
    for i in range(n):
        t += i * i
    return t


def spin(seconds: float) -> None:
    """Keep this thread (and its core) busy for ``seconds``."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


@contextmanager
def busy_cores(n: int, max_s: float):
    """``n`` spinner processes, each ending by itself after ``max_s`` at the latest or when
    this process exits (SIGKILL included), and stopped by their own PIDs when the block
    ends."""
    code = SPIN.format(s=max_s, parent=os.getpid())
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]
    try:
        time.sleep(1.0)  # they are spinning (past their imports) before the first measurement
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


def cpu_ms(work, inputs, before=None) -> float:
    """Mean thread CPU, in ms, of ``work(x)`` over ``inputs``, ``before()`` run ahead of each."""
    total = 0.0
    for x in inputs:
        if before is not None:
            before()
        t = time.thread_time()
        work(x)
        total += time.thread_time() - t
    return round(total * 1e3 / len(inputs), 3)


def wake_cost(work, inputs, prefix: str, *, idle_s: float = 0.01) -> dict:
    """``PREFIX_cpu_hot_ms``, ``PREFIX_cpu_after_idle_ms``, ``PREFIX_cpu_after_spin_ms`` and
    ``PREFIX_cpu_after_idle_cores_busy_ms`` of ``work`` over ``inputs``."""
    out = {
        f"{prefix}_cpu_hot_ms": cpu_ms(work, inputs),
        f"{prefix}_cpu_after_idle_ms": cpu_ms(work, inputs, lambda: time.sleep(idle_s)),
        f"{prefix}_cpu_after_spin_ms": cpu_ms(work, inputs, lambda: spin(idle_s)),
    }
    max_s = 30.0 + len(inputs) * (idle_s + 0.02)  # the spinners' own end, a safety net
    with busy_cores(os.cpu_count() or 1, max_s):
        after = cpu_ms(work, inputs, lambda: time.sleep(idle_s))
    return out | {f"{prefix}_cpu_after_idle_cores_busy_ms": after}


def run_bench(*, runs: int = 200, idle_ms: int = 10) -> dict:
    """The four timings of :func:`python_work` and their ratios to ``hot``."""
    check_int("runs", runs, 1, 100_000)
    check_int("idle_ms", idle_ms, 1, 1000)
    res = wake_cost(lambda _: python_work(), range(runs), "python_loop", idle_s=idle_ms / 1e3)
    hot = res["python_loop_cpu_hot_ms"]
    for k in ("after_idle", "after_spin", "after_idle_cores_busy"):
        res[f"{k}_over_hot"] = round(res[f"python_loop_cpu_{k}_ms"] / hot, 3)
    return res | {"runs": runs, "idle_ms": idle_ms, "cpus": os.cpu_count()}
