"""The task contract: true states, rules as a transition function, and a renderer.

A task is a small, fully known world. Its states are enumerated once and numbered; the
transition function ``apply`` decides whether a pick-and-place action u = (p_x, p_y, r_x,
r_y) in grid coordinates maps one state to another. Rendering is kept apart from the rules
(as in Gymnasium's ``Env``) and is deterministic for a seed.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from functools import cached_property

import numpy as np

from enslsr.errors import ConfigError

EXTRA_RENDER_DEFAULTS = {"noise": 1.0, "jitter": 1.0, "harsh": 0.0, "harsh_lighting": 2.5}

State = tuple[int, ...]
Action = tuple[int, int, int, int]


class Task(ABC):
    """A simulated manipulation task with a known transition function."""

    name: str = ""
    directed: bool = False
    grid_shape: tuple[int, int] = (0, 0)  # (columns, rows) of the action grid
    cells: tuple[tuple[int, int], ...] = ()  # grid cell (x, y) of each entry of a state
    cell_values: tuple[int, ...] = ()  # what one entry can hold (the first: empty)
    lighting: float = 1.0  # strength of the random lighting in render (render.Lighting)
    contrast: float = 1.0  # how far apart the object colours are (render.pull_colors)
    noise: float = 1.0  # scale of the pixel noise in render (render.finish)
    jitter: float = 1.0  # scale of the random object position offsets in render
    harsh: float = 0.0  # fraction of images lit with ``harsh_lighting`` times the range
    harsh_lighting: float = 2.5  # lighting scale of those harsh images

    @abstractmethod
    def _enumerate(self) -> list[State]:
        """Every legal state, in a fixed order."""

    @abstractmethod
    def actions(self, state: State) -> list[Action]:
        """Every action that is legal in ``state``."""

    @abstractmethod
    def apply(self, state: State, action: Action) -> State | None:
        """The state ``action`` leads to, or None when the rules forbid it."""

    @abstractmethod
    def render(self, state: State, rng: np.random.Generator, size: int = 64) -> np.ndarray:
        """An RGB uint8 image (size, size, 3) of ``state`` under random nuisance factors."""

    @abstractmethod
    def cell_center(self, x: float, y: float) -> tuple[float, float]:
        """Image position (u, v) in [0, 1] (u right, v down) of grid cell (x, y)."""

    @abstractmethod
    def empty_scene(self, size: int = 64) -> np.ndarray:
        """The scene without objects under neutral light and without noise: float (S, S, 3)
        in [0, 1]. With :attr:`reference_regions` it lets a reader undo the lighting."""

    # (u0, v0, u1, v1) rectangles of the image that no object ever covers
    reference_regions: tuple[tuple[float, float, float, float], ...] = ()

    @cached_property
    def states(self) -> tuple[State, ...]:
        return tuple(self._enumerate())

    @property
    def render_params(self) -> dict:
        """The rendering settings a dataset records, so its loaded task renders the same way."""
        params = {"lighting": float(self.lighting), "contrast": float(self.contrast)}
        # the later settings only where they differ from their defaults, so manifests of
        # datasets rendered without them stay as they were
        for key, default in EXTRA_RENDER_DEFAULTS.items():
            if float(getattr(self, key)) != default:
                params[key] = float(getattr(self, key))
        return params

    def light_strength(self, rng: np.random.Generator) -> float:
        """The lighting scale of one image: ``lighting``, or for a random ``harsh`` fraction
        of images ``lighting * harsh_lighting`` (no random draw at all when harsh is 0, so
        default renders stay as they were)."""
        if self.harsh > 0 and rng.random() < self.harsh:
            return min(self.lighting * self.harsh_lighting, 4.0)
        return self.lighting

    @cached_property
    def _index(self) -> dict[State, int]:
        return {s: i for i, s in enumerate(self.states)}

    @property
    def n_states(self) -> int:
        return len(self.states)

    def state_id(self, state: State) -> int:
        try:
            return self._index[tuple(state)]
        except KeyError:
            raise ConfigError(f"{state!r} is not a legal {self.name} state") from None

    def discretize(self, action: np.ndarray) -> Action:
        """Round a (mean) action to grid cells, clipped to the grid, as the LSR code does
        (a NaN value goes to cell 0, as there); an action of another size is refused."""
        a = np.asarray(action, dtype=float)
        if a.size != 4:
            raise ConfigError(
                f"a {self.name} action is 4 values (p_x, p_y, r_x, r_y), got shape {a.shape}",
                "action",
            )
        a = a.reshape(4)
        cols, rows = self.grid_shape
        hi = np.array([cols - 1, rows - 1, cols - 1, rows - 1], dtype=float)
        r = np.clip(np.rint(np.nan_to_num(a, nan=-1.0)), 0, hi).astype(int)
        return (int(r[0]), int(r[1]), int(r[2]), int(r[3]))

    def apply_id(self, state_id: int, action: np.ndarray) -> int | None:
        """``apply`` on state ids with a real-valued action (discretized first)."""
        nxt = self.apply(self.states[state_id], self.discretize(action))
        return None if nxt is None else self._index[nxt]

    @cached_property
    def successors(self) -> tuple[tuple[int, ...], ...]:
        """For each state id, the ids one legal action away."""
        return tuple(
            tuple(sorted({self._index[self.apply(s, a)] for a in self.actions(s)}))
            for s in self.states
        )

    @cached_property
    def distances(self) -> np.ndarray:
        """D[s, g]: the fewest legal actions that take state s to state g (0 on the
        diagonal, -1 where g cannot be reached), by breadth-first search from every state."""
        n = self.n_states
        dist = np.full((n, n), -1, dtype=np.int16)
        for s in range(n):
            dist[s, s] = 0
            todo = deque([s])
            while todo:
                u = todo.popleft()
                for t in self.successors[u]:
                    if dist[s, t] < 0:
                        dist[s, t] = dist[s, u] + 1
                        todo.append(t)
        return dist

    @cached_property
    def reachability(self) -> np.ndarray:
        """Boolean matrix R[s, g]: g can be reached from s (s itself included)."""
        return self.distances >= 0
