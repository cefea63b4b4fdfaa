"""One helper for every randomness source: an explicit seed gives a numpy Generator."""

from __future__ import annotations

import numpy as np

from enslsr.errors import check_int

# Seeds are 32-bit: a seed and an index are combined as SeedSequence([seed, index]), and
# numpy splits a larger int into 32-bit words, so seed s + h * 2**32 with index 0 would
# give the stream of seed s with index h (another member's weights, another episode).
SEED_MAX = 2**32 - 1


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as an int in [0, 2**32 - 1], else a ConfigError naming ``name``."""
    return check_int(name, seed, 0, SEED_MAX, " (seeds are 32-bit)")


def make_rng(seed: int | np.random.Generator) -> np.random.Generator:
    """Return a numpy Generator for ``seed`` (an int in [0, 2**32 - 1], or a Generator
    passed through)."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(check_seed(seed))
