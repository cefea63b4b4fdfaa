"""Log set-up of the service processes: one line per event on stderr."""

from __future__ import annotations

import logging
import sys
import threading
import time

from enslsr.errors import ConfigError

LEVELS = ("debug", "info", "warning", "error")


def setup_logging(level: str = "info") -> None:
    if level.lower() not in LEVELS:
        raise ConfigError(f"log level {level!r} is not one of {LEVELS}", "log_level")
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


class Tally:
    """Counts an event and logs it to ``log`` at most once per ``every`` seconds, with how
    many happened since the last line, so a flood leaves a trace but cannot fill the log;
    ``total`` counts them all."""

    def __init__(self, what: str, log: logging.Logger, every: float = 10.0) -> None:
        self.what, self.log, self.every = what, log, every
        self._lock = threading.Lock()
        self._last = -float("inf")
        self._since = 0
        self.total = 0

    def hit(self, detail: str | None = None) -> None:
        now = time.monotonic()
        with self._lock:
            self.total += 1
            self._since += 1
            if now - self._last < self.every:
                return
            n, self._since, self._last = self._since, 0, now
        example = f", e.g. {detail}" if detail else ""
        self.log.warning("%s %d time(s) in the last %.0f s%s", self.what, n, self.every, example)
