"""Simulated manipulation tasks (stand-ins for the paper's Unity scenes)."""

from __future__ import annotations

from enslsr.errors import ConfigError
from tasks.base import Action, State, Task
from tasks.harvesting import GrapeHarvesting
from tasks.stacking import BoxStacking

MAX_LIGHTING = 4.0  # beyond this the brightness factor can reach zero

TASKS: dict[str, type[Task]] = {"stacking": BoxStacking, "harvesting": GrapeHarvesting}


def get_task(name: str, lighting: float | None = None, contrast: float | None = None) -> Task:
    """The task called ``name`` ("stacking" or "harvesting"); ``lighting`` scales the range
    of the random lighting its renders use, ``contrast`` (0, 1] how far apart its object
    colours are (both default to the task's own, 1.0; other values make harder tasks)."""
    try:
        task = TASKS[name]()
    except KeyError:
        raise ConfigError(f"unknown task {name!r}; choose one of {sorted(TASKS)}") from None
    if lighting is not None:
        if isinstance(lighting, bool) or not isinstance(lighting, (int, float)):
            raise ConfigError(f"lighting must be a number, got {lighting!r}")
        if not 0.0 <= lighting <= MAX_LIGHTING:
            raise ConfigError(f"lighting must be in [0, {MAX_LIGHTING}], got {lighting!r}")
        task.lighting = float(lighting)
    if contrast is not None:
        if isinstance(contrast, bool) or not isinstance(contrast, (int, float)):
            raise ConfigError(f"contrast must be a number, got {contrast!r}")
        if not 0.0 < contrast <= 1.0:
            raise ConfigError(f"contrast must be in (0, 1], got {contrast!r}")
        task.contrast = float(contrast)
    return task


__all__ = ["Action", "BoxStacking", "GrapeHarvesting", "State", "TASKS", "Task", "get_task"]
