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

# Two actions are the same action when their Euclidean distance is below this (the paper's
# equality rule in its weighted edit distance; for grid actions: the same cells).
SAME_ACTION_TOL = 0.5
# Which images a plan carries: the decoded latent plan, the nodes' real observations, both.
IMAGE_KINDS = ("none", "decoded", "observed", "both")


@dataclass(frozen=True)
class Plan:
    """One plan with k actions: k + 1 nodes from start to goal."""

    nodes: tuple[int, ...]
    latents: np.ndarray  # (k + 1, d) float32 node centroids
    actions: np.ndarray  # (k, A) float32 actions, node i -> node i + 1
    compositions: tuple[np.ndarray, ...]  # k + 1 arrays of training observation ids
    images: np.ndarray | None = None  # (k + 1, S, S, 3) uint8 decoded node centroids
    observations: np.ndarray | None = None  # (k + 1, S, S, 3) uint8 a real image per node

    def with_images(
        self, images: np.ndarray | None = None, observations: np.ndarray | None = None
    ) -> Plan:
        return replace(self, images=images, observations=observations)


def float_image_to_uint8(a: np.ndarray, what: str, error=None) -> np.ndarray:
    """A float image (or batch) with finite values in [0, 1] as uint8, rounded once for
    both paths: the wire (``wire.codec.check_image``) and the in-process planner
    (``SLSR.check_images``) take the same float images to the same bytes and refuse the
    same ones, with ``error(message)`` (default :class:`~enslsr.errors.InputError`)."""
    from enslsr.errors import InputError

    make = error or InputError
    if not np.isfinite(a).all():
        raise make(f"{what} holds NaN or infinite values")
    if a.size and (a.min() < 0.0 or a.max() > 1.0):
        raise make(f"{what}: float values must lie in [0, 1]")
    return (np.asarray(a, np.float64) * 255.0 + 0.5).astype(np.uint8)


def image_kind(images: bool | str) -> str:
    """The image kind a request asks for: one of IMAGE_KINDS (True: both, False: none)."""
    from enslsr.errors import ConfigError

    if isinstance(images, bool):
        return "both" if images else "none"
    if images not in IMAGE_KINDS:
        raise ConfigError(f"images must be one of {IMAGE_KINDS}, got {images!r}", "images")
    return images


def same_actions(a: np.ndarray, b: np.ndarray, tol: float = SAME_ACTION_TOL) -> bool:
    """Whether two action plans are the same sequence: equal length, and every pair of
    actions closer than ``tol`` (Euclidean)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    return bool(len(a) == 0 or np.all(np.linalg.norm(a - b, axis=-1) < tol))


def avoided_actions(value) -> np.ndarray:
    """``avoid_first`` as a float64 array of actions (K, A); ConfigError naming the value
    when it holds anything but finite actions of one width (nothing to avoid passes)."""
    from enslsr.errors import ConfigError

    try:
        avoid = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):  # ragged lists, strings, objects
        avoid = None
    if avoid is None or (avoid.size and (avoid.ndim != 2 or not np.isfinite(avoid).all())):
        raise ConfigError(
            f"avoid_first must be finite actions (K, A), got {value!r}", "avoid_first"
        )
    return avoid


@dataclass(frozen=True)
class SelectedPlan:
    """One plan of the output set P*: the member that proposed it, the plan's index among
    that member's candidates, and its cumulative score (None for the naive ensemble)."""

    member: str
    index: int
    score: float | None
    plan: Plan
