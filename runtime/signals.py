"""Stopping a service: SIGINT, SIGTERM and SIGHUP set a flag that the main loop polls;
a process started for its parent's lifetime only stops when the parent goes."""

from __future__ import annotations

import os
import signal
import time

PARENT_ENV = "ENSLSR_PARENT_PID"  # set for a process that must not outlive its parent
PR_SET_PDEATHSIG = 1


def stop_signals() -> tuple[int, ...]:
    """The signals that stop a command or a service: SIGINT, SIGTERM and, unless this
    process was started to ignore it (``nohup``), SIGHUP (its terminal closed)."""
    hup = () if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN else (signal.SIGHUP,)
    return (signal.SIGINT, signal.SIGTERM, *hup)


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
    """Have the kernel send ``sig`` to this process when the one that started it exits,
    even by SIGKILL (Linux ``PR_SET_PDEATHSIG``; elsewhere nothing, False), and send it
    now if that parent is already gone."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent_pid:  # it went before the request took hold
        os.kill(os.getpid(), sig)
    return True


def inherit_parent_death() -> None:
    """Honour :data:`PARENT_ENV` (set by the process that spawned this one), once."""
    pid = os.environ.pop(PARENT_ENV, None)
    if pid and pid.isdigit():
        die_with_parent(int(pid))


class StopSignal:
    """Set by SIGINT, SIGTERM or SIGHUP (or by :meth:`set`); the services' main loops poll it.

    The handler only assigns a bool: a handler that took a lock (``threading.Event.set``)
    can deadlock when a second signal lands while the first handler holds that lock.
    """

    def __init__(self) -> None:
        self._set = False

    def install(self) -> StopSignal:
        self._signals = stop_signals()
        for sig in self._signals:
            signal.signal(sig, self._handler)
        return self

    def release(self) -> None:
        """Ignore the stop signals from now on: the service has stopped and is exiting. At
        interpreter exit Python puts the default action back for signals with a Python
        handler, so a late signal of a storm would otherwise kill the exiting process."""
        for sig in getattr(self, "_signals", (signal.SIGINT, signal.SIGTERM)):
            signal.signal(sig, signal.SIG_IGN)

    def __enter__(self) -> StopSignal:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def _handler(self, *_: object) -> None:
        self._set = True

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, poll_s: float = 0.1) -> None:
        """Block until set (checked every ``poll_s`` seconds)."""
        while not self._set:
            time.sleep(poll_s)
