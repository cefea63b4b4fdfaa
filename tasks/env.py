"""The simulated tasks as Gymnasium environments, a thin layer over :mod:`enslsr.tasks`.

Importing this module registers ``enslsr/BoxStacking-v0`` and ``enslsr/GrapeHarvesting-v0``
(``gymnasium.make("enslsr.tasks.env:enslsr/BoxStacking-v0")`` imports it for you).

* Observation: the scene rendered as RGB uint8 ``(size, size, 3)``, with fresh nuisance
  (lighting, positions, pixel noise) at every step, as a camera would see it.
* Action: one pick-and-place on the task's grid cells, ``MultiDiscrete`` over
  ``(p_x, p_y, r_x, r_y)``. An action the task's rules forbid leaves the scene unchanged
  (``info["legal"]`` is False); one outside the action space is refused (ValueError).
* ``reset(seed=..., options={"start": s, "goal": g})``: a state (tuple of cells) or a state
  id for each; a missing one is drawn with the episode's generator (the goal among the
  states reachable from the start, a start among the states that reach the goal, other
  than the given one when there is one). Unknown keyword settings of the environment
  are refused.
* Stepping on after ``terminated`` is allowed (the scene simply goes on); a loop that
  wants one episode stops at ``terminated``.
* Reward 1 and ``terminated`` when the true state equals the goal state, else 0; never
  truncated by the environment itself (``gymnasium.make`` adds a time limit of
  ``MAX_EPISODE_STEPS``).
* ``info``: ``state``, ``state_id``, ``goal_state``, ``legal`` (of the last action; True
  after reset), ``action`` (the last action, None after reset) and ``distance`` (true
  number of actions to the goal, -1 when it cannot be reached). The goal image, rendered
  once per episode, is ``env.goal_image`` and ``info["goal_image"]`` after reset.

Everything random comes from ``self.np_random``, so a seeded episode repeats exactly.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from enslsr.errors import ConfigError
from enslsr.tasks import State, Task, get_task
from enslsr.tasks.render import check_size

ENV_IDS = {"stacking": "enslsr/BoxStacking-v0", "harvesting": "enslsr/GrapeHarvesting-v0"}
MAX_EPISODE_STEPS = 100  # the time limit gymnasium.make adds
OPTIONS = ("start", "goal")
RENDER_SETTINGS = ("noise", "jitter", "harsh", "harsh_lighting")  # besides lighting, contrast


class TaskEnv(gym.Env):
    """One simulated task (``"stacking"``, ``"harvesting"`` or a :class:`Task`) as an
    environment; ``size``, ``lighting`` and ``contrast`` as for the task's datasets."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        task: str | Task = "stacking",
        *,
        size: int = 64,
        lighting: float | None = None,
        contrast: float | None = None,
        render_mode: str | None = "rgb_array",
        **render: float | None,
    ) -> None:
        """``render``: the other render settings by name (noise, jitter, harsh,
        harsh_lighting; see :func:`tasks.get_task`)."""
        if isinstance(task, Task):
            if (
                lighting is not None
                or contrast is not None
                or any(v is not None for v in render.values())
            ):
                raise ConfigError("pass render settings with a task name, not a Task")
            self.task = task
        else:
            unknown = sorted(set(render) - set(RENDER_SETTINGS))
            if unknown:
                raise ConfigError(
                    f"unknown environment settings {unknown}; the render settings are "
                    f"{['lighting', 'contrast', *RENDER_SETTINGS]}",
                    "render",
                )
            self.task = get_task(task, lighting, contrast, **render)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.size = check_size(size)
        cols, rows = self.task.grid_shape
        self.action_space = spaces.MultiDiscrete([cols, rows, cols, rows])
        self.observation_space = spaces.Box(0, 255, (self.size, self.size, 3), np.uint8)
        self._distances: dict[int, np.ndarray] = {}
        self.state: State | None = None
        self.goal: State | None = None
        self._frame: np.ndarray | None = None
        self._goal_image: np.ndarray | None = None

    # -- the Gymnasium contract --------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """A new episode: start and goal from ``options`` or drawn; the start observation."""
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ConfigError(
                f"options must be a dict (start, goal), got {type(options).__name__}", "options"
            )
        options = dict(options or {})
        unknown = sorted(set(options) - set(OPTIONS))
        if unknown:
            raise ConfigError(f"unknown reset options {unknown}; use {list(OPTIONS)}", "options")
        start = self._state(options.get("start"), "start")
        goal = self._state(options.get("goal"), "goal")
        if start is None and goal is not None:  # a start the goal can be reached from
            can = np.flatnonzero(self.task.reachability[:, goal])
            others = can[can != goal]
            pool = others if len(others) else can
            start = int(pool[self.np_random.integers(len(pool))])
        if start is None:
            start = int(self.np_random.integers(self.task.n_states))
        if goal is None:
            reach = np.flatnonzero(self.task.reachability[start])
            others = reach[reach != start]
            pool = others if len(others) else reach
            goal = int(pool[self.np_random.integers(len(pool))])
        self.state, self.goal = self.task.states[start], self.task.states[goal]
        self._goal_image = self.task.render(self.goal, self.np_random, self.size)
        self._frame = self.task.render(self.state, self.np_random, self.size)
        info = self._info(legal=True, action=None)
        info["goal_image"] = self._goal_image.copy()
        return self._frame.copy(), info

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Execute one pick-and-place; an illegal one changes nothing but the picture."""
        if self.state is None:
            raise ConfigError("call reset() before step()")
        act = self._action(action)
        nxt = self.task.apply(self.state, act)
        if nxt is not None:
            self.state = nxt
        self._frame = self.task.render(self.state, self.np_random, self.size)
        done = self.state == self.goal
        info = self._info(legal=nxt is not None, action=act)
        return self._frame.copy(), float(done), done, False, info

    def render(self) -> np.ndarray | None:
        """The frame of the last reset or step (None with ``render_mode=None``)."""
        if self.render_mode is None or self._frame is None:
            return None
        return self._frame.copy()

    # -- beyond the contract -----------------------------------------------------------------
    @property
    def goal_image(self) -> np.ndarray:
        """The goal scene as observed once at reset (fixed for the episode)."""
        if self._goal_image is None:
            raise ConfigError("call reset() before asking for the goal image")
        return self._goal_image.copy()

    def observe(self) -> np.ndarray:
        """Another picture of the current scene (new nuisance, no action), as a robot takes
        a second look; it becomes the frame ``render()`` returns."""
        if self.state is None:
            raise ConfigError("call reset() before observe()")
        self._frame = self.task.render(self.state, self.np_random, self.size)
        return self._frame.copy()

    def distance(self, state: State | None = None) -> int:
        """True number of actions from ``state`` (default: the current one) to the goal,
        -1 when the goal cannot be reached."""
        if self.goal is None:
            raise ConfigError("call reset() before asking for a distance")
        s = self.state if state is None else state
        return int(self._to_goal(self.task.state_id(self.goal))[self.task.state_id(s)])

    # -- helpers -----------------------------------------------------------------------------
    def _state(self, value, name: str) -> int | None:
        if value is None:
            return None
        if isinstance(value, np.ndarray) and value.ndim == 0:  # a 0-d array is one id
            value = value[()]
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if not 0 <= value < self.task.n_states:
                raise ConfigError(
                    f"{name} state id {value} outside [0, {self.task.n_states})", "options"
                )
            return int(value)
        try:
            return self.task.state_id(tuple(int(v) for v in value))
        except (TypeError, ValueError):
            raise ConfigError(
                f"{name} must be a {self.task.name} state or a state id, got {value!r}", "options"
            ) from None

    def _action(self, action) -> tuple[int, int, int, int]:
        a = np.asarray(action)
        if (
            a.shape != (4,)
            or a.dtype.kind not in "iu"
            or not self.action_space.contains(a.astype(self.action_space.dtype))
        ):
            raise ConfigError(
                f"action must be 4 integer cells within {self.action_space.nvec.tolist()}, "
                f"got {action!r}",
                "action",
            )
        return tuple(int(v) for v in a)  # type: ignore[return-value]

    def _to_goal(self, goal: int) -> np.ndarray:
        """Distances to ``goal`` from every state (breadth first on reversed transitions)."""
        if goal not in self._distances:
            preds: list[list[int]] = [[] for _ in range(self.task.n_states)]
            for s, succ in enumerate(self.task.successors):
                for t in succ:
                    preds[t].append(s)
            dist = np.full(self.task.n_states, -1, dtype=np.int64)
            dist[goal] = 0
            todo = deque([goal])
            while todo:
                t = todo.popleft()
                for s in preds[t]:
                    if dist[s] < 0:
                        dist[s] = dist[t] + 1
                        todo.append(s)
            self._distances[goal] = dist
        return self._distances[goal]

    def _info(self, *, legal: bool, action) -> dict:
        return {
            "state": self.state,
            "state_id": self.task.state_id(self.state),
            "goal_state": self.goal,
            "legal": bool(legal),
            "action": action,
            "distance": self.distance(),
        }


def register_envs() -> None:
    """Register both environments with Gymnasium (once; importing this module does it)."""
    for task, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="enslsr.tasks.env:TaskEnv",
                kwargs={"task": task},
                max_episode_steps=MAX_EPISODE_STEPS,
            )


register_envs()
