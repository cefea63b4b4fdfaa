"""Stopping a service: SIGINT/SIGTERM set a flag that the main loop polls."""

from __future__ import annotations

import signal
import time


class StopSignal:
    """Set by SIGINT/SIGTERM (or by :meth:`set`); the services' main loops poll it.

    The handler only assigns a bool: a handler that took a lock (``threading.Event.set``)
    can deadlock when a second signal lands while the first handler holds that lock.
    """

    def __init__(self) -> None:
        self._set = False

    def install(self) -> StopSignal:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)
        return self

    def release(self) -> None:
        """Ignore SIGINT/SIGTERM from now on: the service has stopped and is exiting. At
        interpreter exit Python puts the default action back for signals with a Python
        handler, so a late signal of a storm would otherwise kill the exiting process."""
        for sig in (signal.SIGINT, signal.SIGTERM):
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
