"""Simulated manipulation tasks (stand-ins for the paper's Unity scenes)."""

from __future__ import annotations

from enslsr.errors import ConfigError
from enslsr.tasks.base import Action, State, Task
from enslsr.tasks.harvesting import GrapeHarvesting
from enslsr.tasks.stacking import BoxStacking

MAX_LIGHTING = 4.0  # beyond this the brightness factor can reach zero

TASKS: dict[str, type[Task]] = {"stacking": BoxStacking, "harvesting": GrapeHarvesting}


def get_task(
    name: str,
    lighting: float | None = None,
    contrast: float | None = None,
    noise: float | None = None,
    jitter: float | None = None,
    harsh: float | None = None,
    harsh_lighting: float | None = None,
) -> Task:
    """The task called ``name`` ("stacking" or "harvesting"); ``lighting`` scales the range
    of the random lighting its renders use, ``contrast`` (0, 1] how far apart its object
    colours are (both default to the task's own, 1.0; other values make harder tasks)."""
    try:
        task = TASKS[name]()
    except KeyError:
        raise ConfigError(f"unknown task {name!r}; choose one of {sorted(TASKS)}", "task") from None
    settings = (
        ("lighting", lighting, lambda v: 0.0 <= v <= MAX_LIGHTING, f"[0, {MAX_LIGHTING}]"),
        ("contrast", contrast, lambda v: 0.0 < v <= 1.0, "(0, 1]"),
        ("noise", noise, lambda v: 0.0 <= v <= 20.0, "[0, 20]"),
        ("jitter", jitter, lambda v: 0.0 <= v <= 3.0, "[0, 3]"),
        ("harsh", harsh, lambda v: 0.0 <= v <= 1.0, "[0, 1]"),
        (
            "harsh_lighting",
            harsh_lighting,
            lambda v: 0.0 <= v <= MAX_LIGHTING,
            f"[0, {MAX_LIGHTING}]",
        ),
    )
    for key, value, ok, interval in settings:
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}", key)
        if not ok(value):
            raise ConfigError(f"{key} must be in {interval}, got {value!r}", key)
        setattr(task, key, float(value))
    return task


__all__ = ["Action", "BoxStacking", "GrapeHarvesting", "State", "TASKS", "Task", "get_task"]
