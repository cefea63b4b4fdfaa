"""A fixed, task-aware reader of scene images: which state does an image show?

It undoes each image's lighting (a smooth per-channel gain, fitted where the task's scene
is known: regions no object covers), then reads each cell of the task's grid on its own:
the mean colour of a small patch at the cell's centre, classified by a Gaussian
discriminant (a mean and a covariance per cell and content) fitted once on renders of
random states under the task's own nuisance (lighting, colour contrast, position noise),
drawn with a fixed seed. The reader never sees a model: it judges whether an image (a
decoded node, a node's stored observation) shows the state it is supposed to show, as a
person reading the plan would. It must read real renders without error
(``tests/experiments/test_reader.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from enslsr.seeding import make_rng
from enslsr.tasks import Task

CALIBRATION_SEED = 20261216
CALIBRATION_RENDERS = 600
PATCH = 0.035  # half-width of the sampled patch, as a fraction of the image side
RIDGE = 1e-4  # added to the covariance diagonal (a cell content with constant colour)


def _patches(task: Task, size: int) -> list[tuple[slice, slice, float, float]]:
    """Each cell's patch (rows, columns) and its centre (u, v)."""
    half = max(int(round(PATCH * size)), 1)
    out = []
    for x, y in task.cells:
        u, v = task.cell_center(x, y)
        cx, cy = int(u * size), int(v * size)
        out.append((slice(cy - half, cy + half), slice(cx - half, cx + half), u, v))
    return out


@lru_cache(maxsize=16)
def _lighting_model(task: Task, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reference pixel mask, the empty scene there, the least-squares solver of a planar
    gain field over those pixels)."""
    mask = np.zeros((size, size), dtype=bool)
    for u0, v0, u1, v1 in task.reference_regions:
        mask[int(np.ceil(v0 * size)) : int(v1 * size), int(np.ceil(u0 * size)) : int(u1 * size)] = (
            True
        )
    vv, uu = np.nonzero(mask)
    design = np.stack([np.ones(len(uu)), (uu + 0.5) / size - 0.5, (vv + 0.5) / size - 0.5], 1)
    return mask, task.empty_scene(size)[mask], np.linalg.pinv(design)


def features(task: Task, images: np.ndarray) -> np.ndarray:
    """(N, cells, 3): each cell patch's mean RGB with the image's lighting undone.

    The lighting (brightness, tint, a directional ramp) is a per-channel gain that varies
    smoothly over the image; it is fitted as a plane per channel on the reference regions,
    where the scene is known, and divided out at each cell."""
    imgs = np.asarray(images)
    if imgs.ndim == 3:
        imgs = imgs[None]
    size = imgs.shape[1]
    imgs = imgs.astype(np.float32) / 255.0
    mask, empty, solve = _lighting_model(task, size)
    ratio = imgs[:, mask] / np.maximum(empty, 1e-3)  # (N, M, 3)
    coef = np.einsum("pm,nmc->npc", solve, ratio)  # (N, 3 params, 3 channels)
    out = np.empty((len(imgs), len(task.cells), 3), np.float32)
    for k, (ys, xs, u, v) in enumerate(_patches(task, size)):
        gain = coef[:, 0] + coef[:, 1] * (u - 0.5) + coef[:, 2] * (v - 0.5)
        rgb = imgs[:, ys, xs].reshape(len(imgs), -1, 3).mean(axis=1)
        out[:, k] = rgb / np.maximum(gain, 1e-3)
    return out


@dataclass(frozen=True)
class StateReader:
    """Per-cell Gaussian discriminants; ``read`` gives state ids (-1: not a legal state)."""

    task: Task
    size: int
    means: np.ndarray  # (cells, values, 3)
    precisions: np.ndarray  # (cells, values, 3, 3)
    log_dets: np.ndarray  # (cells, values)

    @classmethod
    def fit(cls, task: Task, size: int = 64, *, n: int = CALIBRATION_RENDERS) -> StateReader:
        rng = make_rng(CALIBRATION_SEED)
        states = rng.integers(task.n_states, size=n)
        imgs = np.stack([task.render(task.states[s], rng, size) for s in states])
        feats = features(task, imgs)
        values = np.array([task.states[s] for s in states])  # (n, cells)
        n_cells, n_vals, dim = len(task.cells), len(task.cell_values), feats.shape[2]
        means = np.zeros((n_cells, n_vals, dim))
        precisions = np.zeros((n_cells, n_vals, dim, dim))
        log_dets = np.zeros((n_cells, n_vals))
        for c in range(n_cells):
            for k, v in enumerate(task.cell_values):
                f = feats[values[:, c] == v, c].astype(np.float64)
                if len(f) < 2 * dim:  # this cell never (or hardly) holds v: never read it
                    means[c, k], precisions[c, k], log_dets[c, k] = np.inf, np.eye(dim), 0.0
                    continue
                cov = np.cov(f.T) + RIDGE * np.eye(dim)
                means[c, k] = f.mean(axis=0)
                precisions[c, k] = np.linalg.inv(cov)
                log_dets[c, k] = np.linalg.slogdet(cov)[1]
        return cls(task, size, means, precisions, log_dets)

    def cell_values(self, images: np.ndarray) -> np.ndarray:
        """(N, cells): the content read in each cell (the most likely class)."""
        f = features(self.task, images).astype(np.float64)  # (N, C, F)
        d = f[:, :, None, :] - self.means[None]  # (N, C, V, F)
        maha = np.einsum("ncvf,cvfg,ncvg->ncv", d, self.precisions, d) + self.log_dets[None]
        maha = np.where(np.isfinite(maha), maha, np.inf)
        return np.asarray(self.task.cell_values)[np.argmin(maha, axis=2)]

    def read(self, images: np.ndarray) -> np.ndarray:
        """(N,) state id each image shows, -1 where the cells read no legal state."""
        index = self.task._index  # the task's own state -> id table
        return np.array(
            [index.get(tuple(int(v) for v in row), -1) for row in self.cell_values(images)],
            dtype=np.int64,
        )


@lru_cache(maxsize=8)
def _cached(name: str, lighting: float, contrast: float, size: int) -> StateReader:
    from enslsr.tasks import get_task

    return StateReader.fit(get_task(name, lighting, contrast), size)


def reader_for(task: Task, size: int) -> StateReader:
    """The reader of ``task`` at image size ``size`` (fitted once per process)."""
    p = task.render_params
    return _cached(task.name, p["lighting"], p["contrast"], int(size))
