"""Box stacking: four similar-looking boxes in a 3 x 3 grid seen from the front.

State: a tuple of 9 cells, index ``column * 3 + row`` (row 0 at the bottom), each -1
(empty) or a box id 0..3. Rules: one box moves at a time; no floating; one box per cell;
only a box with nothing on top may move. 12 column-height profiles x 4! orders = 288
states. Every action can be undone by its reverse, so the task is undirected.
"""

from __future__ import annotations

from itertools import permutations, product

import numpy as np

from enslsr.tasks.base import Action, State, Task
from enslsr.tasks.render import (
    Lighting,
    check_size,
    downsample,
    fill_rect,
    finish,
    new_canvas,
    pull_colors,
)

COLUMNS = ROWS = 3
N_BOXES = 4
COLUMN_U = (0.23, 0.5, 0.77)  # image x of each column's centre
CELL = 0.26  # width of a cell, as a fraction of the image
BOX = 0.20  # side of a box
FLOOR_V = 0.9  # image y of the floor line
POSITION_NOISE = 0.15  # of a cell, as in the paper

# Wood tones stained a little differently, each with its own surface pattern.
BOX_COLORS = (
    (0.80, 0.42, 0.28),
    (0.50, 0.62, 0.32),
    (0.86, 0.74, 0.36),
    (0.52, 0.46, 0.66),
)
PATTERN_CONTRAST = 0.22


def _pattern(kind: int, h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    period = max(h / 3.5, 2.0)
    if kind == 0:
        p = np.sign(np.sin(2 * np.pi * yy / period))
    elif kind == 1:
        p = np.sign(np.sin(2 * np.pi * xx / period))
    elif kind == 2:
        p = np.sign(np.sin(np.pi * xx / period * 1.4) * np.sin(np.pi * yy / period * 1.4))
    else:
        p = np.sign(np.sin(2 * np.pi * (xx + yy) / (period * 1.3)))
    return p


class BoxStacking(Task):
    name = "stacking"
    directed = False
    grid_shape = (COLUMNS, ROWS)
    cells = tuple((c, r) for c in range(COLUMNS) for r in range(ROWS))
    cell_values = (-1, *range(N_BOXES))

    def _enumerate(self) -> list[State]:
        states = []
        for heights in product(range(ROWS + 1), repeat=COLUMNS):
            if sum(heights) != N_BOXES:
                continue
            for order in permutations(range(N_BOXES)):
                cells = [-1] * (COLUMNS * ROWS)
                k = 0
                for c, h in enumerate(heights):
                    for r in range(h):
                        cells[c * ROWS + r] = order[k]
                        k += 1
                states.append(tuple(cells))
        return states

    @staticmethod
    def heights(state: State) -> list[int]:
        return [sum(state[c * ROWS + r] >= 0 for r in range(ROWS)) for c in range(COLUMNS)]

    def actions(self, state: State) -> list[Action]:
        h = self.heights(state)
        return [
            (c, h[c] - 1, d, h[d])
            for c in range(COLUMNS)
            if h[c] > 0
            for d in range(COLUMNS)
            if d != c and h[d] < ROWS
        ]

    def apply(self, state: State, action: Action) -> State | None:
        px, py, rx, ry = action
        if not all(0 <= v < n for v, n in zip(action, (COLUMNS, ROWS, COLUMNS, ROWS))):
            return None
        h = self.heights(state)
        if px == rx or h[px] == 0 or py != h[px] - 1 or h[rx] >= ROWS or ry != h[rx]:
            return None
        cells = list(state)
        cells[rx * ROWS + ry] = cells[px * ROWS + py]
        cells[px * ROWS + py] = -1
        return tuple(cells)

    def cell_center(self, x: float, y: float) -> tuple[float, float]:
        u = float(np.interp(x, range(COLUMNS), COLUMN_U))
        return u, FLOOR_V - (y + 0.5) * BOX

    # the sky above the highest box, the margins beside the columns, the floor
    reference_regions = (
        (0.0, 0.0, 1.0, FLOOR_V - ROWS * BOX - 0.03),
        (0.0, 0.0, COLUMN_U[0] - BOX / 2 - POSITION_NOISE * CELL - 0.02, FLOOR_V),
        (COLUMN_U[-1] + BOX / 2 + POSITION_NOISE * CELL + 0.02, 0.0, 1.0, FLOOR_V),
        (0.0, FLOOR_V + 0.01, 1.0, 1.0),
    )

    def _scene(self, size: int) -> np.ndarray:
        canvas = new_canvas(size, (0.55, 0.62, 0.70), (0.42, 0.46, 0.52))
        fill_rect(canvas, 0.0, FLOOR_V, 1.0, 1.0, (0.35, 0.33, 0.30))
        return canvas

    def empty_scene(self, size: int = 64) -> np.ndarray:
        return downsample(self._scene(check_size(size)))

    def render(self, state: State, rng: np.random.Generator, size: int = 64) -> np.ndarray:
        size = check_size(size)
        state = self.states[self.state_id(state)]
        canvas = self._scene(size)
        light = Lighting.sample(rng, self.light_strength(rng))
        palette = pull_colors(BOX_COLORS, self.contrast)
        for c in range(COLUMNS):
            for r in range(ROWS):
                box = state[c * ROWS + r]
                if box < 0:
                    continue
                du = rng.uniform(-POSITION_NOISE, POSITION_NOISE) * CELL * self.jitter
                u, v = self.cell_center(c, r)
                u += du
                color = palette[box]

                def paint(h: int, w: int, box=box, color=color) -> np.ndarray:
                    tex = 1.0 + PATTERN_CONTRAST * _pattern(box, h, w)[..., None]
                    img = color * tex
                    b = max(h // 12, 1)
                    img[:b], img[-b:], img[:, :b], img[:, -b:] = (color * 0.55,) * 4
                    return img

                half = BOX / 2
                fill_rect(canvas, u - half, v - half, u + half, v + half, paint)
        return finish(light.apply(canvas), rng, 0.015 * self.noise)
