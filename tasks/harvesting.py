"""Grape harvesting: four bunches (two white, two black) moved from a vine into a crate.

State: a tuple of 8 cells; cells 0..3 are on the vine (grid x = 0..3, y = 1), cells 4..7
in the crate (x = 0..3, y = 0); each holds 0 (empty), 1 (white) or 2 (black). Bunches of
one colour look alike. Rules: one bunch at a time; one bunch per cell; a bunch may only be
released in a crate cell (vine -> crate, crate -> crate). C(8,2) x C(6,2) = 420 states.
Nothing can go back onto the vine, so the task is directed.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from enslsr.tasks.base import Action, State, Task
from enslsr.tasks.render import (
    Lighting,
    check_size,
    downsample,
    fill_disc,
    fill_rect,
    finish,
    new_canvas,
    pull_colors,
)

N_COLS = 4
VINE_Y, CRATE_Y = 1, 0
CELL = 0.25
VINE_V, CRATE_V = 0.34, 0.77
GRAPE_R = 0.026
WHITE, BLACK = 1, 2
GRAPE_COLORS = {WHITE: (0.80, 0.85, 0.50), BLACK: (0.30, 0.15, 0.34)}
# Two bunch models that differ in grape count, as in the paper: rows of grapes from the stem.
BUNCH_MODELS = ((4, 3, 2, 1), (3, 3, 1))


def _cell(x: int, y: int) -> int:
    return x + (N_COLS if y == CRATE_Y else 0)


def _bunch_offsets(model: tuple[int, ...]) -> np.ndarray:
    pts = []
    for i, n in enumerate(model):
        for k in range(n):
            pts.append(((k - (n - 1) / 2) * 2.0, i * 1.75))
    p = np.asarray(pts, np.float32)
    return p - p.mean(axis=0)


OFFSETS = tuple(_bunch_offsets(m) for m in BUNCH_MODELS)


class GrapeHarvesting(Task):
    name = "harvesting"
    directed = True
    grid_shape = (N_COLS, 2)
    cells = tuple((x, VINE_Y) for x in range(N_COLS)) + tuple((x, CRATE_Y) for x in range(N_COLS))
    cell_values = (0, WHITE, BLACK)

    def _enumerate(self) -> list[State]:
        states = []
        for whites in combinations(range(2 * N_COLS), 2):
            rest = [c for c in range(2 * N_COLS) if c not in whites]
            for blacks in combinations(rest, 2):
                cells = [0] * (2 * N_COLS)
                for c in whites:
                    cells[c] = WHITE
                for c in blacks:
                    cells[c] = BLACK
                states.append(tuple(cells))
        return states

    def actions(self, state: State) -> list[Action]:
        out = []
        for y in (VINE_Y, CRATE_Y):
            for x in range(N_COLS):
                if state[_cell(x, y)] == 0:
                    continue
                out.extend(
                    (x, y, dx, CRATE_Y) for dx in range(N_COLS) if state[_cell(dx, CRATE_Y)] == 0
                )
        return out

    def apply(self, state: State, action: Action) -> State | None:
        px, py, rx, ry = action
        if not (0 <= px < N_COLS and 0 <= rx < N_COLS and py in (0, 1) and ry == CRATE_Y):
            return None
        src, dst = _cell(px, py), _cell(rx, ry)
        if src == dst or state[src] == 0 or state[dst] != 0:
            return None
        cells = list(state)
        cells[dst], cells[src] = cells[src], 0
        return tuple(cells)

    def cell_center(self, x: float, y: float) -> tuple[float, float]:
        v = float(np.interp(y, (CRATE_Y, VINE_Y), (CRATE_V, VINE_V)))
        return (x + 0.5) * CELL, v

    # above the vine's cane, and the band between the vine's bunches and the crate
    reference_regions = ((0.0, 0.0, 1.0, 0.10), (0.0, 0.50, 1.0, 0.555))

    def empty_scene(self, size: int = 64) -> np.ndarray:
        return downsample(self._scene(check_size(size)))

    def _scene(self, size: int) -> np.ndarray:
        canvas = new_canvas(size, (0.50, 0.66, 0.48), (0.36, 0.48, 0.34))
        fill_rect(canvas, 0.0, 0.11, 1.0, 0.15, (0.40, 0.27, 0.16))  # the vine's cane
        fill_rect(canvas, 0.02, 0.57, 0.98, 0.97, (0.52, 0.36, 0.20))  # the crate
        for x in range(1, N_COLS):
            fill_rect(canvas, x * CELL - 0.008, 0.57, x * CELL + 0.008, 0.97, (0.38, 0.25, 0.13))
        return canvas

    def render(self, state: State, rng: np.random.Generator, size: int = 64) -> np.ndarray:
        size = check_size(size)
        state = self.states[self.state_id(state)]
        canvas = self._scene(size)
        light = Lighting.sample(rng, self.light_strength(rng))
        palette = dict(zip(GRAPE_COLORS, pull_colors(tuple(GRAPE_COLORS.values()), self.contrast)))
        for y in (VINE_Y, CRATE_Y):
            for x in range(N_COLS):
                kind = state[_cell(x, y)]
                if kind == 0:
                    continue
                u, v = self.cell_center(x, y)
                u += rng.uniform(-0.125, 0.125) * CELL * self.jitter
                v += rng.uniform(-0.125, 0.125) * CELL * self.jitter
                scale = rng.uniform(0.9, 1.1)
                offsets = OFFSETS[int(rng.integers(len(OFFSETS)))]
                angle = rng.uniform(-np.pi, np.pi) if y == CRATE_Y else rng.uniform(-0.15, 0.15)
                rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
                r = GRAPE_R * scale
                if y == VINE_Y:  # the stem that holds the bunch on the cane
                    fill_rect(canvas, u - 0.006, 0.15, u + 0.006, v - 2.5 * r, (0.35, 0.24, 0.12))
                color = palette[kind]
                for du, dv in (offsets * r) @ rot.T:
                    jitter = 1.0 + rng.uniform(-0.06, 0.06)
                    fill_disc(canvas, u + du, v + dv, r, color * jitter)
        return finish(light.apply(canvas), rng, 0.015 * self.noise)
