"""Log set-up of the service processes: one line per event on stderr."""

from __future__ import annotations

import logging
import sys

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
