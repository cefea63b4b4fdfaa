"""What a dataset's action vector means: a pick-and-place (grid or image coordinates) or a
plain vector, and how an action is walked backwards along an undirected edge.

Every dataset records one :class:`ActionSpec` (the simulated tasks: a pick-and-place of
width 4 in their grid, laid out like their renders). The roadmap reverses and composes
actions only where the spec says they are pick-and-places; the PNG strips draw pick and
place marks for those and print the vector otherwise.

* ``grid``: ``(pick..., place...)`` in grid cells, the first half the pick, the second the
  place, each starting with (x, y); ``grid`` = (columns, rows). ``layout`` names a
  simulated task whose renders place the cells (its ``cell_center``); without one, cell
  (x, y) is drawn at ((x + 0.5) / columns, (y + 0.5) / rows) of the image, y down.
* ``image``: the same halves in pixel coordinates (u right, v down) of images of
  ``image_size`` = (width, height) pixels (the source images, before any resizing).
* ``vector``: any other action. It has no pick and place: edges are composed never, and an
  undirected roadmap needs ``reverse`` to walk an edge backwards: ``negate`` (the way back
  is -u, e.g. a displacement) or ``swap`` (the two halves trade places, as a pick and
  place do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enslsr.errors import ConfigError

KINDS = ("grid", "image", "vector")
REVERSALS = ("swap", "negate")


def _pair(value, name: str) -> tuple[int, int] | None:
    if value is None:
        return None
    ok = isinstance(value, (list, tuple)) and len(value) == 2
    ok = ok and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value)
    if not ok or min(value) < 1:
        raise ConfigError(f"{name} must be two integers >= 1, got {value!r}", name)
    return int(value[0]), int(value[1])


@dataclass(frozen=True)
class ActionSpec:
    """The meaning of a dataset's actions (see the module's docstring)."""

    kind: str
    width: int
    grid: tuple[int, int] | None = None  # (columns, rows) of a grid action
    image_size: tuple[int, int] | None = None  # (width, height) of an image action's pixels
    layout: str | None = None  # a simulated task whose renders place the grid cells
    reverse: str | None = None  # how a vector is walked backwards (pick-and-place: swap)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"action kind must be one of {KINDS}, got {self.kind!r}", "action")
        w = self.width
        if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1:
            raise ConfigError(f"the action width must be an integer >= 1, got {w!r}", "action")
        object.__setattr__(self, "width", int(w))
        object.__setattr__(self, "grid", _pair(self.grid, "grid"))
        object.__setattr__(self, "image_size", _pair(self.image_size, "image_size"))
        if self.pick_place:
            if w < 4 or w % 2:
                raise ConfigError(
                    f"a {self.kind} pick-and-place action has an even width >= 4 "
                    f"(pick x, y, ..., place x, y, ...); this one has {w} values",
                    "action",
                )
            if self.reverse not in (None, "swap"):
                raise ConfigError(
                    f"a pick-and-place is reversed by swapping pick and place, not "
                    f"{self.reverse!r}",
                    "reverse",
                )
            object.__setattr__(self, "reverse", "swap")
        elif self.reverse is not None and self.reverse not in REVERSALS:
            raise ConfigError(
                f"reverse must be one of {REVERSALS}, got {self.reverse!r}", "reverse"
            )
        if self.reverse == "swap" and w % 2:
            raise ConfigError(f"an action of width {w} has no two halves to swap", "reverse")
        if self.kind != "grid" and (self.grid is not None or self.layout is not None):
            raise ConfigError(f"grid and layout describe grid actions, not {self.kind}", "grid")
        if self.kind != "image" and self.image_size is not None:
            raise ConfigError(f"image_size describes image actions, not {self.kind}", "action")
        if self.layout is not None:
            from enslsr.tasks import TASKS

            if self.layout not in TASKS:
                raise ConfigError(
                    f"layout must name a simulated task ({sorted(TASKS)}), got {self.layout!r}",
                    "layout",
                )

    @property
    def pick_place(self) -> bool:
        """Whether the action is a pick-and-place (grid or image coordinates)."""
        return self.kind in ("grid", "image")

    def check_directed(self, directed: bool) -> None:
        """Refuse an undirected dataset whose actions cannot be walked backwards."""
        if not directed and self.reverse is None:
            raise ConfigError(
                "a plain-vector action has no known way back along an undirected edge: "
                "import it --directed, or say how it is reversed (--reverse negate|swap)",
                "reverse",
            )

    def to_dict(self) -> dict:
        out: dict = {"kind": self.kind, "width": self.width}
        for key in ("grid", "image_size"):
            if getattr(self, key) is not None:
                out[key] = list(getattr(self, key))
        for key in ("layout", "reverse"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> ActionSpec:
        if not isinstance(d, dict) or "kind" not in d or "width" not in d:
            raise ConfigError(f"an action spec is a map with kind and width, got {d!r}", "action")
        unknown = set(d) - {"kind", "width", "grid", "image_size", "layout", "reverse"}
        if unknown:
            raise ConfigError(f"unknown action spec fields {sorted(unknown)}", "action")
        return cls(**d)

    def positions(self, action: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
        """Pick and place of a pick-and-place action as image fractions (u right, v down)."""
        a = np.nan_to_num(np.asarray(action, dtype=np.float64).ravel(), nan=0.0)
        h = self.width // 2
        if self.kind == "image":
            w, hgt = self.image_size or (1, 1)
            return (a[0] / w, a[1] / hgt), (a[h] / w, a[h + 1] / hgt)
        if self.kind != "grid":
            raise ConfigError(f"a {self.kind} action has no pick and place to draw", "action")
        if self.layout is not None:
            from enslsr.tasks import get_task

            task = get_task(self.layout)
            px, py, rx, ry = task.discretize(np.r_[a[:2], a[h : h + 2]])
            return task.cell_center(px, py), task.cell_center(rx, ry)
        cols, rows = self.grid or (1, 1)
        hi = np.array([cols - 1, rows - 1], dtype=float)
        p, r = (np.clip(np.rint(v), 0, hi) for v in (a[:2], a[h : h + 2]))
        return ((p[0] + 0.5) / cols, (p[1] + 0.5) / rows), (
            (r[0] + 0.5) / cols,
            (r[1] + 0.5) / rows,
        )


def spec_of_task(task) -> ActionSpec:
    """The action spec of a simulated task: a pick-and-place of width 4 in its grid."""
    return ActionSpec("grid", 4, grid=tuple(task.grid_shape), layout=task.name)


def spec_of_manifest(manifest: dict) -> ActionSpec:
    """The action spec a dataset, mapping module or S-LSR manifest records; a manifest
    written before datasets recorded one belongs to a simulated task (its name)."""
    if manifest.get("action") is not None:
        return ActionSpec.from_dict(manifest["action"])
    from enslsr.tasks import get_task

    return spec_of_task(get_task(manifest.get("task", "")))
