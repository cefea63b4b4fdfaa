"""Datasets of tuples (O_i, O_j, a, u), observations stored once, true states kept apart.

On disk a dataset is a folder:

- ``observations.npy``  uint8 (N, S, S, 3), every training observation once;
- ``tuples.npz``        ``i``, ``j`` (observation indices), ``a`` (1 = action), ``u`` (T, 4);
- ``holdout.npy``       uint8 (H, S, S, 3), observations no member trains on;
- ``states.npz``        true state ids of both, read by evaluation only (``labels``: the
                        names of the ids, for imported string labels); absent for an
                        unlabelled imported dataset;
- ``manifest.json``     task, sizes, seed, mix, and a content fingerprint, written last (a
                        folder without it is a dataset whose writing did not finish).

A dataset is *simulated* (rendered here: ``task`` names a simulated task, whose rules judge
plans) or *imported* (``origin: imported``, from the LSR pickle or the folder format of
:mod:`tasks.formats`): then ``task`` is the dataset's name, ``action`` says what its action
vectors are (:class:`tasks.actions.ActionSpec`), ``directed`` whether its roadmaps are,
``labelled`` whether it has state labels, and ``rules`` names a simulated task only when its
labels are that task's state ids (an export of a simulated dataset).

Each tuple renders two fresh observations (as in the paper, where every tuple carries two
images). With probability ``action_fraction`` a tuple applies a uniformly chosen legal
action to a uniformly chosen state (a = 1); otherwise both images show the same state under
different nuisance factors (a = 0).
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from enslsr.errors import ConfigError, DatasetError, check_int
from enslsr.files import folder_lock, replacing, write_text
from enslsr.seeding import make_rng
from enslsr.tasks import Task, get_task
from enslsr.tasks.actions import ActionSpec, spec_of_task
from enslsr.tasks.render import check_size

FORMAT = "enslsr.dataset"
VERSION = 1
# Datasets written before the manifest recorded render settings (or one of them) were
# rendered with these.
OLD_RENDER = {
    "lighting": 1.0,
    "contrast": 1.0,
    "noise": 1.0,
    "jitter": 1.0,
    "harsh": 0.0,
    "harsh_lighting": 2.5,
}
DEFAULT_TUPLES = {"stacking": 2500, "harvesting": 5000}
DEFAULT_HOLDOUT = 1000
DEFAULT_ACTION_FRACTION = 0.7


@dataclass
class Dataset:
    task: Task | None  # the simulated task whose rules judge plans; None: imported data
    observations: np.ndarray  # (N, S, S, 3) uint8
    i: np.ndarray  # (T,) int64
    j: np.ndarray  # (T,) int64
    a: np.ndarray  # (T,) uint8
    u: np.ndarray  # (T, A) float32
    holdout: np.ndarray  # (H, S, S, 3) uint8
    manifest: dict
    _states: dict | None = None
    path: Path | None = None

    @property
    def fingerprint(self) -> str:
        return self.manifest["fingerprint"]

    @property
    def n_tuples(self) -> int:
        return len(self.i)

    @property
    def name(self) -> str:
        """The simulated task's name, or the imported dataset's."""
        return str(self.manifest["task"])

    @property
    def imported(self) -> bool:
        return self.manifest.get("origin", "simulated") == "imported"

    @property
    def directed(self) -> bool:
        """Whether roadmaps built on this dataset are directed graphs."""
        if self.imported:
            return bool(self.manifest["directed"])
        return bool(self.task.directed)

    @property
    def action(self) -> ActionSpec:
        """What the action vectors are (the simulated tasks: grid pick-and-places)."""
        if self.imported:
            return ActionSpec.from_dict(self.manifest["action"])
        return spec_of_task(self.task)

    @property
    def labelled(self) -> bool:
        """Whether every observation has a state label (simulated datasets: true states)."""
        return bool(self.manifest.get("labelled", True))

    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """True state ids (or state label ids) of (observations, holdout). For evaluation
        only; an unlabelled dataset raises DatasetError."""
        if self._states is None:
            if not self.labelled:
                raise DatasetError(
                    f"{self.path or self.name} has no state labels: import it with "
                    "states.csv or the pickle's state fields to evaluate plans"
                )
            if self.path is None:
                raise DatasetError("this dataset has no true states attached")
            try:
                with np.load(self.path / "states.npz", allow_pickle=False) as f:
                    self._states = {"observations": f["observations"], "holdout": f["holdout"]}
                    if "labels" in f:
                        self._states["labels"] = f["labels"]
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
                raise DatasetError(
                    f"{self.path}: cannot read the true states ({type(e).__name__}: {e})"
                ) from e
        return self._states["observations"], self._states["holdout"]

    @property
    def label_names(self) -> np.ndarray | None:
        """The names of the state label ids (imported string labels), else None: the ids
        are the labels themselves."""
        self.states()
        return self._states.get("labels")


def content_key(manifest: dict) -> str:
    """What, beside the arrays, the fingerprint covers: the simulated task whose rules the
    dataset follows, else (imported data) its graph direction and action spec."""
    if manifest.get("origin", "simulated") != "imported":
        return str(manifest["task"])
    if manifest.get("rules"):
        return str(manifest["rules"])
    spec = json.dumps(manifest["action"], sort_keys=True)
    return f"imported/{'directed' if manifest['directed'] else 'undirected'}/{spec}"


def fingerprint(task: str, observations, i, j, a, u, holdout) -> str:
    """Content fingerprint; ``task`` is :func:`content_key` (a simulated task's name)."""
    h = hashlib.sha256(f"{FORMAT}/{VERSION}/{task}".encode())
    for arr in (observations, i, j, a, u, holdout):
        arr = np.ascontiguousarray(arr)
        h.update(f"{arr.dtype.str}{arr.shape}".encode())
        if arr.size:  # (an empty holdout: its shape alone)
            h.update(memoryview(arr).cast("B"))
    return h.hexdigest()[:32]


def generate(
    task: str | Task,
    n_tuples: int | None = None,
    n_holdout: int = DEFAULT_HOLDOUT,
    *,
    seed: int,
    size: int = 64,
    action_fraction: float = DEFAULT_ACTION_FRACTION,
    progress: bool = False,
    lighting: float | None = None,
    contrast: float | None = None,
    noise: float | None = None,
    jitter: float | None = None,
    harsh: float | None = None,
    harsh_lighting: float | None = None,
) -> Dataset:
    """Render a dataset for ``task``; the same arguments give the same bytes. ``lighting``
    scales the random lighting range and ``contrast`` sets how far apart the object colours
    are (see :func:`tasks.get_task`); both are recorded in the manifest, and the loaded
    dataset's task renders the same way."""
    if isinstance(task, str):
        task = get_task(task, lighting, contrast, noise, jitter, harsh, harsh_lighting)
    elif any(v is not None for v in (lighting, contrast, noise, jitter, harsh, harsh_lighting)):
        raise ConfigError("pass lighting and contrast with a task name, not with a Task object")
    n_tuples = DEFAULT_TUPLES[task.name] if n_tuples is None else n_tuples
    for name, value, lo in (("tuples", n_tuples, 1), ("holdout", n_holdout, 2)):
        check_int(name, value, lo)
    if not 0.0 <= action_fraction <= 1.0:
        raise ConfigError(
            f"action_fraction must be in [0, 1], got {action_fraction!r}", "action_fraction"
        )
    size = check_size(size)  # before the image arrays are allocated
    rng = make_rng(seed)
    n_act = int(round(n_tuples * action_fraction))
    if n_act == 0:  # a roadmap's nodes and edges come from the action tuples
        raise ConfigError(
            f"action_fraction {action_fraction} of {n_tuples} tuples gives no action tuple, "
            "and a roadmap needs them: raise it or the tuples",
            "action_fraction",
        )
    flags = rng.permutation(np.r_[np.ones(n_act, np.uint8), np.zeros(n_tuples - n_act, np.uint8)])
    movable = [s for s in range(task.n_states) if task.actions(task.states[s])]
    obs = np.empty((2 * n_tuples, size, size, 3), np.uint8)
    obs_states = np.empty(2 * n_tuples, np.int64)
    u = np.zeros((n_tuples, 4), np.float32)
    it = range(n_tuples)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"render {task.name}", unit="tuple")
    for t in it:
        if flags[t]:
            s = int(movable[rng.integers(len(movable))])
            acts = task.actions(task.states[s])
            act = acts[int(rng.integers(len(acts)))]
            s2 = task.state_id(task.apply(task.states[s], act))
            u[t] = act
        else:
            s = s2 = int(rng.integers(task.n_states))
        for k, st in ((2 * t, s), (2 * t + 1, s2)):
            obs[k] = task.render(task.states[st], rng, size)
            obs_states[k] = st
    hold_states = rng.integers(task.n_states, size=n_holdout).astype(np.int64)
    holdout = np.stack([task.render(task.states[s], rng, size) for s in hold_states])
    i = np.arange(0, 2 * n_tuples, 2, dtype=np.int64)
    j = i + 1
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "task": task.name,
        "seed": int(seed),
        "size": int(size),
        "tuples": int(n_tuples),
        "action_tuples": int(n_act),
        "action_fraction": float(action_fraction),
        "observations": int(len(obs)),
        "holdout": int(n_holdout),
        "render": task.render_params,
        "fingerprint": fingerprint(task.name, obs, i, j, flags, u, holdout),
    }
    states = {"observations": obs_states, "holdout": hold_states}
    return Dataset(task, obs, i, j, flags, u, holdout, manifest, states)


def save(ds: Dataset, out: str | Path) -> Path:
    """Write ``ds`` to the folder ``out``. The manifest goes first and comes back last, and
    each file is written whole or not at all, so a folder whose writing was interrupted
    has no manifest and is never taken for a dataset (``enslsr data`` makes it again); two
    processes saving into one folder take turns (a lock on the folder), so the last one's
    dataset is what the folder holds."""
    out = Path(out)
    with folder_lock(out):
        _save(ds, out)
    ds.path = out
    return out


def _save(ds: Dataset, out: Path) -> None:
    (out / "manifest.json").unlink(missing_ok=True)  # the old one, if this is a rewrite

    def put(name: str, fn, **arrays) -> None:
        with replacing(out / name) as tmp, open(tmp, "wb") as f:
            fn(f, **arrays)

    put("observations.npy", np.save, arr=ds.observations)
    put("holdout.npy", np.save, arr=ds.holdout)
    put("tuples.npz", np.savez, i=ds.i, j=ds.j, a=ds.a, u=ds.u)
    if ds.labelled:
        obs_states, hold_states = ds.states()
        names = ds.label_names
        extra = {} if names is None else {"labels": names}
        put("states.npz", np.savez, observations=obs_states, holdout=hold_states, **extra)
    else:
        (out / "states.npz").unlink(missing_ok=True)
    write_text(out / "manifest.json", json.dumps(ds.manifest, indent=2) + "\n")


def load(path: str | Path, *, verify: bool = True) -> Dataset:
    """Load a dataset folder; with ``verify`` the content must match its fingerprint."""
    path = Path(path)
    mpath = path / "manifest.json"
    if not mpath.is_file():
        raise DatasetError(
            f"{path} is not a dataset folder (no manifest.json); make one with `enslsr data`"
        )
    try:
        manifest = json.loads(mpath.read_text())
        if not isinstance(manifest, dict):
            raise DatasetError(f"{mpath}: the manifest is not a JSON object")
        expected = manifest["fingerprint"]
        if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
            raise DatasetError(
                f"{mpath}: unknown dataset format {manifest.get('format')!r} "
                f"version {manifest.get('version')!r}"
            )
        made = manifest.get("render", {})
        if not isinstance(made, dict) or not set(made) <= set(OLD_RENDER):
            raise DatasetError(f"{mpath}: unknown render settings {made!r}")
        made = {**OLD_RENDER, **made}
        origin = manifest.get("origin", "simulated")
        if origin == "simulated":
            task = get_task(manifest["task"], **made)
        elif origin == "imported":
            rules = manifest.get("rules")
            task = get_task(rules, **made) if rules else None
            ActionSpec.from_dict(manifest["action"])
            if not isinstance(manifest.get("directed"), bool):
                raise DatasetError(f"{mpath}: 'directed' must be true or false")
        else:
            raise DatasetError(f"{mpath}: unknown dataset origin {origin!r}")
        obs = np.load(path / "observations.npy", allow_pickle=False)
        holdout = np.load(path / "holdout.npy", allow_pickle=False)
        with np.load(path / "tuples.npz", allow_pickle=False) as f:
            i, j, a, u = (f[k] for k in ("i", "j", "a", "u"))
    except DatasetError:
        raise
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        zipfile.BadZipFile,
        json.JSONDecodeError,
        ConfigError,
    ) as e:
        raise DatasetError(f"{path}: unreadable dataset ({type(e).__name__}: {e})") from e
    if verify:
        got = fingerprint(content_key(manifest), obs, i, j, a, u, holdout)
        if got != expected:
            raise DatasetError(
                f"{path}: content fingerprint {got} does not match the manifest's "
                f"{expected}; the dataset was changed or is corrupt"
            )
    return Dataset(task, obs, i, j, a, u, holdout, manifest, None, path)


def preview(ds: Dataset, out: str | Path, *, n: int = 12, seed: int = 0, scale: int = 2) -> Path:
    """A contact sheet of ``n`` sample tuples (O_i | O_j with a and u) for a person to check."""
    from PIL import Image, ImageDraw

    rng = make_rng(seed)
    picks = rng.choice(ds.n_tuples, size=min(n, ds.n_tuples), replace=False)
    s = ds.observations.shape[1] * scale
    cols = 3
    rows = -(-len(picks) // cols)
    cell_w, cell_h = 2 * s + 12, s + 16
    sheet = Image.new("RGB", (cols * cell_w, rows * cell_h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, t in enumerate(picks):
        x0, y0 = (k % cols) * cell_w, (k // cols) * cell_h
        for m, idx in enumerate((ds.i[t], ds.j[t])):
            im = Image.fromarray(ds.observations[idx]).resize((s, s), Image.NEAREST)
            sheet.paste(im, (x0 + m * (s + 2), y0))
        grid = ds.action.kind == "grid"
        shown = tuple(int(v) if grid else round(float(v), 2) for v in ds.u[t])
        label = f"a=1 u={shown}" if ds.a[t] else "a=0 (no action)"
        draw.text((x0 + 2, y0 + s + 2), label, fill=(0, 0, 0))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out
