"""Holdout sets rendered apart from a dataset: the same holdout states, fresh nuisance.

A dataset's own holdout was drawn together with its training data, so settings tuned on
it may fit its particular draws. :func:`render_holdout` renders the dataset's holdout
states again with another seed (new lighting, positions, bunch models and pixel noise);
evaluating on it checks that the figures do not depend on those draws. The file holds the
images and their true states, and names the dataset it belongs to (its fingerprint), so
it is never paired with another dataset.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from enslsr.errors import DatasetError
from enslsr.files import replacing
from enslsr.seeding import make_rng
from enslsr.tasks.dataset import Dataset

FORMAT = "enslsr.holdout"


@dataclass(frozen=True)
class Holdout:
    """Holdout images with their true states, for the dataset ``fingerprint``."""

    images: np.ndarray  # (H, S, S, 3) uint8
    states: np.ndarray  # (H,) int64 state ids
    fingerprint: str  # of the dataset whose holdout states these are
    seed: int


def render_holdout(ds: Dataset, seed: int) -> Holdout:
    """The holdout states of ``ds`` rendered again, with nuisance drawn from ``seed``."""
    _, states = ds.states()
    rng = make_rng(seed)
    size = ds.holdout.shape[1]
    images = np.stack([ds.task.render(ds.task.states[int(s)], rng, size) for s in states])
    return Holdout(images, np.asarray(states, dtype=np.int64), ds.fingerprint, int(seed))


class UnreadableHoldout(DatasetError):
    """The file is not a whole holdout file (truncated, foreign, or of an unknown format)."""


def save_holdout(h: Holdout, path: str | Path) -> Path:
    """Write ``h`` whole or not at all (an interrupted write leaves no file behind)."""
    path = Path(path)
    meta = {"format": FORMAT, "fingerprint": h.fingerprint, "seed": h.seed}
    with replacing(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, images=h.images, states=h.states, meta=np.array(json.dumps(meta)))
    return path


def load_holdout(path: str | Path, ds: Dataset) -> Holdout:
    """A holdout file of ``ds`` (refused when it belongs to another dataset)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            images, states, meta = f["images"], f["states"], json.loads(str(f["meta"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise UnreadableHoldout(f"{path}: not a holdout file ({e})") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise UnreadableHoldout(f"{path}: not a holdout file (format {got!r})")
    if meta.get("fingerprint") != ds.fingerprint:
        raise DatasetError(
            f"{path} holds the holdout of dataset {meta.get('fingerprint')}, not of "
            f"{ds.fingerprint}"
        )
    if images.shape[1:] != ds.holdout.shape[1:] or len(images) != len(states):
        raise DatasetError(f"{path}: images {images.shape} do not fit the dataset")
    return Holdout(images, states.astype(np.int64), meta["fingerprint"], int(meta["seed"]))


def with_holdout(ds: Dataset, h: Holdout) -> Dataset:
    """``ds`` with ``h`` in place of its own holdout (training data and fingerprint kept)."""
    from dataclasses import replace

    obs_states, _ = ds.states()
    return replace(ds, holdout=h.images, _states={"observations": obs_states, "holdout": h.states})
