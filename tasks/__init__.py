"""Simulated manipulation tasks (stand-ins for the paper's Unity scenes)."""

from __future__ import annotations

from enslsr.errors import ConfigError
from tasks.base import Action, State, Task
from tasks.harvesting import GrapeHarvesting
from tasks.stacking import BoxStacking

TASKS: dict[str, type[Task]] = {"stacking": BoxStacking, "harvesting": GrapeHarvesting}


def get_task(name: str) -> Task:
    """The task called ``name`` ("stacking" or "harvesting")."""
    try:
        return TASKS[name]()
    except KeyError:
        raise ConfigError(f"unknown task {name!r}; choose one of {sorted(TASKS)}") from None


__all__ = ["Action", "BoxStacking", "GrapeHarvesting", "State", "TASKS", "Task", "get_task"]
