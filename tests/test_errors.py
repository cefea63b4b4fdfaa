"""``check_int``: the one range check of integer settings, and its message."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.errors import ConfigError, check_int


def test_integers_in_range_come_back_as_int():
    assert check_int("n", 3, 1) == 3
    assert check_int("n", np.int64(5), 1, 5) == 5 and type(check_int("n", np.int8(2), 0)) is int


@pytest.mark.parametrize(
    "value, high, shown",
    [
        (0, None, "n must be an integer >= 1, got 0"),
        (True, None, "n must be an integer >= 1, got True"),
        (2.0, None, "n must be an integer >= 1, got 2.0"),
        ("3", None, "n must be an integer >= 1, got '3'"),
        (11, 10, "n must be an integer in [1, 10] (why), got 11"),
        (0, 10, "n must be an integer in [1, 10] (why), got 0"),
    ],
)
def test_the_message_names_the_setting_the_range_and_the_value(value, high, shown):
    with pytest.raises(ConfigError) as e:
        check_int("n", value, 1, high, " (why)" if high else "")
    assert str(e.value) == shown and e.value.field == "n"


def test_seeds_are_32_bit_everywhere_they_are_combined():
    from enslsr.experiments.execute import episode_seeds
    from enslsr.seeding import SEED_MAX, make_rng
    from enslsr.worker.train import member_seed

    assert SEED_MAX == 2**32 - 1
    assert member_seed(SEED_MAX, 0) != member_seed(SEED_MAX, 1)
    assert episode_seeds(SEED_MAX, 3) != episode_seeds(SEED_MAX, 4)
    assert make_rng(SEED_MAX).integers(10) == np.random.default_rng(SEED_MAX).integers(10)
    # unchanged below 2**32: the committed members and episodes stay reproducible
    assert member_seed(0, 1) == int(np.random.SeedSequence([0, 1]).generate_state(1)[0])
    for call in (
        lambda: member_seed(2**32, 0),  # would be member_seed(0, 1)
        lambda: episode_seeds(2**32 + 1, 0),  # would be episode_seeds(1, 1)
        lambda: make_rng(2**32),
        lambda: make_rng(-1),
        lambda: member_seed(0, -1),
    ):
        with pytest.raises(ConfigError, match=r"must be an integer in \[0, 4294967295\]|>= 0"):
            call()
