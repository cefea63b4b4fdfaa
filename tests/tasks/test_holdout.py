"""A holdout rendered anew: the dataset's holdout states, fresh nuisance, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.errors import DatasetError
from enslsr.tasks import dataset as D
from enslsr.tasks.holdout import load_holdout, render_holdout, save_holdout, with_holdout


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return D.load(
        D.save(D.generate("harvesting", 10, 20, seed=0, size=16), tmp_path_factory.mktemp("d"))
    )


def test_same_states_fresh_draws_and_seeded(ds, tmp_path):
    _, states = ds.states()
    a, b, c = render_holdout(ds, 5), render_holdout(ds, 5), render_holdout(ds, 6)
    assert np.array_equal(a.states, states) and np.array_equal(a.images, b.images)
    assert not np.array_equal(a.images, c.images) and not np.array_equal(a.images, ds.holdout)
    back = load_holdout(save_holdout(a, tmp_path / "h.npz"), ds)
    assert np.array_equal(back.images, a.images) and back.seed == 5
    swapped = with_holdout(ds, back)
    assert swapped.fingerprint == ds.fingerprint and np.array_equal(swapped.holdout, a.images)
    assert np.array_equal(swapped.states()[1], states)
    assert np.array_equal(swapped.states()[0], ds.states()[0])  # training data untouched


def test_a_holdout_of_another_dataset_is_refused(ds, tmp_path):
    other = D.save(D.generate("harvesting", 10, 20, seed=1, size=16), tmp_path / "o")
    path = save_holdout(render_holdout(D.load(other), 1), tmp_path / "h.npz")
    with pytest.raises(DatasetError, match="not of"):
        load_holdout(path, ds)
