"""One helper for every randomness source: an explicit seed gives a numpy Generator."""

from __future__ import annotations

import numpy as np

from enslsr.errors import ConfigError


def make_rng(seed: int | np.random.Generator) -> np.random.Generator:
    """Return a numpy Generator for ``seed`` (an int >= 0, or a Generator passed through)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.default_rng(int(seed))
