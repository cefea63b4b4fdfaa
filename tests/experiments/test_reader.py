"""The task-aware reader reads real renders without error, under the tasks' nuisance and
harder render settings, and refuses what is no legal scene."""

from __future__ import annotations

import numpy as np
import pytest

from enslsr.experiments.reader import StateReader
from enslsr.tasks import get_task

SETTINGS = [
    ("stacking", {}),
    ("harvesting", {}),
    ("stacking", {"lighting": 1.6}),
    ("harvesting", {"contrast": 0.78}),
]


@pytest.mark.parametrize("name, kw", SETTINGS, ids=lambda v: str(v))
def test_every_real_render_is_read_as_its_state(name, kw):
    task = get_task(name, **kw)
    reader = StateReader.fit(task, 64, n=400)
    rng = np.random.default_rng(123)  # not the reader's calibration seed
    states = rng.integers(task.n_states, size=300)
    images = np.stack([task.render(task.states[s], rng, 64) for s in states])
    assert np.array_equal(reader.read(images), states)


def test_an_image_of_no_legal_scene_reads_as_minus_one():
    """The empty scene holds no box at all, which is no stacking state (four boxes)."""
    task = get_task("stacking")
    reader = StateReader.fit(task, 64, n=300)
    blank = (task.empty_scene(64) * 255 + 0.5).astype(np.uint8)
    assert (reader.cell_values(blank) == -1).all()
    assert reader.read(blank).tolist() == [-1]
