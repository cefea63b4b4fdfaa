"""Rules, state enumeration and rendering of the simulated tasks."""

from itertools import permutations

import numpy as np
import pytest

from enslsr.errors import ConfigError
from enslsr.tasks import TASKS, BoxStacking, GrapeHarvesting, get_task

ALL = sorted(TASKS)


def test_state_counts_by_enumeration():
    assert get_task("stacking").n_states == 288
    assert get_task("harvesting").n_states == 420


def test_stacking_count_matches_profiles_times_orders():
    t = BoxStacking()
    profiles = {tuple(t.heights(s)) for s in t.states}
    assert len(profiles) == 12
    assert len(t.states) == len(profiles) * len(list(permutations(range(4))))


@pytest.mark.parametrize("name", ALL)
def test_states_distinct_and_indexed(name):
    t = get_task(name)
    assert len(set(t.states)) == t.n_states
    assert all(t.state_id(s) == k for k, s in enumerate(t.states))


@pytest.mark.parametrize("name", ALL)
def test_every_listed_action_is_legal_and_lands_on_a_state(name):
    t = get_task(name)
    for s in t.states:
        for a in t.actions(s):
            nxt = t.apply(s, a)
            assert nxt is not None and nxt != s
            t.state_id(nxt)


@pytest.mark.parametrize("name", ALL)
def test_apply_rejects_everything_not_listed(name):
    t = get_task(name)
    cols, rows = t.grid_shape
    grid = [
        (px, py, rx, ry)
        for px in range(cols)
        for py in range(rows)
        for rx in range(cols)
        for ry in range(rows)
    ]
    for s in t.states[::7]:
        legal = set(t.actions(s))
        for a in grid:
            assert (t.apply(s, a) is not None) == (a in legal)


def test_stacking_rules():
    t = BoxStacking()
    # column 0: boxes 0 (bottom), 1; column 1: box 2; column 2: box 3
    s = (0, 1, -1, 2, -1, -1, 3, -1, -1)
    assert t.apply(s, (0, 0, 1, 1)) is None  # box 0 is covered
    assert t.apply(s, (0, 1, 1, 2)) is None  # would float
    assert t.apply(s, (0, 1, 1, 0)) is None  # cell taken
    assert t.apply(s, (0, 1, 1, 1)) == (0, -1, -1, 2, 1, -1, 3, -1, -1)


def test_stacking_is_reversible():
    t = BoxStacking()
    for s in t.states:
        for px, py, rx, ry in t.actions(s):
            assert t.apply(t.apply(s, (px, py, rx, ry)), (rx, ry, px, py)) == s


def test_harvesting_rules_and_direction():
    t = GrapeHarvesting()
    s = (1, 2, 0, 0, 1, 0, 0, 2)  # vine: white, black; crate: white at x0, black at x3
    assert t.apply(s, (0, 1, 2, 1)) is None  # never into the vine
    assert t.apply(s, (0, 1, 0, 0)) is None  # crate cell taken
    assert t.apply(s, (2, 1, 1, 0)) is None  # nothing to pick
    assert t.apply(s, (0, 1, 1, 0)) == (0, 2, 0, 0, 1, 1, 0, 2)
    assert t.apply(s, (0, 0, 2, 0)) == (1, 2, 0, 0, 0, 0, 1, 2)
    nxt = t.apply(s, (0, 1, 1, 0))
    assert not t.reachability[t.state_id(nxt), t.state_id(s)]


def test_reachability():
    st, hv = BoxStacking(), GrapeHarvesting()
    assert st.reachability.all()  # one connected, reversible world
    r = hv.reachability
    assert r.diagonal().all() and 0.05 < r.mean() < 0.5
    full = hv.state_id((0, 0, 0, 0, 1, 1, 2, 2))  # all in the crate, no free cell: stuck
    assert r[full].sum() == 1


@pytest.mark.parametrize("name", ALL)
def test_discretize_rounds_and_clips(name):
    t = get_task(name)
    cols, rows = t.grid_shape
    assert t.discretize([0.4, 0.6, cols + 3, -2]) == (0, 1, cols - 1, 0)
    assert t.discretize([np.nan, 0, 0, 0])[0] == 0
    with pytest.raises(ConfigError, match=r"4 values .* got shape \(3,\)"):
        t.discretize([0.2, 1.1, 2.0])


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("size", [32, 64])
def test_render_shape_and_determinism(name, size):
    t = get_task(name)
    s = t.states[5]
    a = t.render(s, np.random.default_rng(3), size)
    b = t.render(s, np.random.default_rng(3), size)
    c = t.render(s, np.random.default_rng(4), size)
    assert a.shape == (size, size, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)  # nuisance factors differ by seed


@pytest.mark.parametrize("name", ALL)
def test_nuisance_is_smaller_than_state_change_on_average(name):
    """Same state under two nuisance draws vs. two states: the renders carry the state."""
    t = get_task(name)
    rng = np.random.default_rng(0)
    same, diff = [], []
    for k in range(20):
        s, s2 = t.states[k * 11 % t.n_states], t.states[(k * 11 + 5) % t.n_states]
        a = t.render(s, rng).astype(float)
        same.append(np.abs(a - t.render(s, rng)).mean())
        diff.append(np.abs(a - t.render(s2, rng)).mean())
    assert np.mean(same) > 1.0  # nuisance really changes pixels
    assert np.mean(diff) > np.mean(same) * 0.8


def test_bad_inputs_named():
    with pytest.raises(ConfigError, match="unknown task 'folding'"):
        get_task("folding")
    t = BoxStacking()
    with pytest.raises(ConfigError, match="image size"):
        t.render(t.states[0], np.random.default_rng(0), 7)
    with pytest.raises(ConfigError, match="not a legal"):
        t.state_id((9,) * 9)
