"""The plan strip: pick-and-place marks for grid and image actions, printed plain vectors."""

from __future__ import annotations

import numpy as np
from PIL import Image

from enslsr.client.strip import action_text, render_plans
from enslsr.tasks import get_task
from enslsr.tasks.actions import ActionSpec

S = 32
SCALE = 2


def _sheet(kind, actions: np.ndarray, tmp_path, name: str) -> np.ndarray:
    k = len(actions)
    imgs = np.full((k + 1, S, S, 3), 128, np.uint8)
    start = goal = np.full((S, S, 3), 128, np.uint8)
    out = render_plans(kind, start, goal, [(imgs, actions, "plan")], tmp_path / name, scale=SCALE)
    return np.asarray(Image.open(out).convert("RGB"))


def _marked(sheet: np.ndarray, colour) -> bool:
    return bool(np.all(sheet == np.array(colour, np.uint8), axis=-1).any())


def test_vector_actions_are_printed_not_drawn(tmp_path):
    from enslsr.client.strip import PICK

    acts = np.array([[0.5, -1.25, 3.0, 0.0, 2.0, 7.5], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]])
    vec = _sheet(ActionSpec("vector", 6, reverse="negate"), acts, tmp_path, "v.png")
    grid = _sheet(get_task("stacking"), np.array([[0, 0, 1, 0], [1, 0, 2, 0]]), tmp_path, "g.png")
    assert not _marked(vec, PICK) and _marked(grid, PICK)
    assert vec.shape[0] > grid.shape[0]  # room for the printed vectors
    # text under the first decoded tile (column 1) is dark ink
    band = vec[6 + 12 + S * SCALE + 2 :, 6 + (S * SCALE + 6) : 6 + 2 * (S * SCALE + 6)]
    assert (band.sum(axis=-1) < 200).any()
    assert action_text(acts[0]) == "u = (0.5, -1.25, 3, 0, 2, 7.5)"


def test_image_coordinate_pick_and_place_is_drawn(tmp_path):
    from enslsr.client.strip import PICK, PLACE

    spec = ActionSpec("image", 4, image_size=(256, 256))
    sheet = _sheet(spec, np.array([[30.0, 40.0, 200.0, 220.0]]), tmp_path, "i.png")
    assert _marked(sheet, PICK) and _marked(sheet, PLACE)
