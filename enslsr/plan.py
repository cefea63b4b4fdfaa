"""The plan types shared by every part of the project (one per concept).

A :class:`Plan` is what a member proposes: its roadmap nodes from start to goal, their
latent centroids, the action between each pair of nodes and each node's composition (the
training observations clustered in it), with the plan's images when they were rendered.
A :class:`SelectedPlan` is one plan of an ensemble's output set, with the member that
proposed it and its Algorithm 1 score. The wire module converts both to and from messages.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Plan:
    """One plan with k actions: k + 1 nodes from start to goal."""

    nodes: tuple[int, ...]
    latents: np.ndarray  # (k + 1, d) float32 node centroids
    actions: np.ndarray  # (k, A) float32 actions, node i -> node i + 1
    compositions: tuple[np.ndarray, ...]  # k + 1 arrays of training observation ids
    images: np.ndarray | None = None  # (k + 1, S, S, 3) uint8, when rendered

    def with_images(self, images: np.ndarray | None) -> Plan:
        return replace(self, images=images)


@dataclass(frozen=True)
class SelectedPlan:
    """One plan of the output set P*: the member that proposed it, the plan's index among
    that member's candidates, and its cumulative score (None for the naive ensemble)."""

    member: str
    index: int
    score: float | None
    plan: Plan
