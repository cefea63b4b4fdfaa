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
