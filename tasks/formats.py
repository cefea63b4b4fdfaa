"""Bring your own data: import from the LSR datasets' pickle format and from a plain
folder format, export to both (specified in docs/DATA.md).

* **lsr-pickle**: a Python pickle of a list of tuples ``(image_1, image_2, action_flag,
  action[, state_1, state_2])``: images uint8 (H, W, 3), ``action_flag`` 1 for an action
  pair and 0 for two views of one scene, the action any array that flattens to a vector of
  one fixed width, the optional state labels any int, string or array. A pickle can run
  code when it is loaded, so it is read by :class:`SafeUnpickler`, which builds numpy
  arrays, dtypes and scalars and plain containers only and refuses every other global by
  name (before anything is called). Python 2 pickles are read with latin-1.
* **folder**: image files (PNG or JPEG), ``tuples.csv`` (``image_1, image_2, action_flag``,
  then one column per action value), optional ``states.csv`` (``image, state``),
  ``holdout.csv`` (``image``) and ``dataset.json`` (name, action kind, direction).

Identical observations (the same pixels) are stored once, in order of first appearance
(``image_1`` before ``image_2``, tuple by tuple); the manifest records the source's SHA-256.
``holdout`` N sets N observations apart for evaluation: tuples are drawn in a seeded random
order, each drawn tuple's observations join the holdout until it holds N, and every tuple
that shows a holdout observation leaves training. A separate holdout file (a pickle of the
same format, or the folder's ``holdout.csv``) takes the place of the draw.

Every bad input is a one-line :class:`~enslsr.errors.DatasetError` naming the item
(``tuple 17 image_2``, ``tuples.csv line 5``); bad options are ConfigErrors naming the flag.
"""

from __future__ import annotations

import codecs
import csv
import hashlib
import io
import json
import pickle
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from enslsr.errors import ConfigError, DatasetError, check_int
from enslsr.seeding import make_rng
from enslsr.tasks import TASKS, get_task
from enslsr.tasks import dataset as D
from enslsr.tasks.actions import KINDS, REVERSALS, ActionSpec

FORMATS = ("lsr-pickle", "folder")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
MIN_SIZE = 16
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
INT_RE = re.compile(r"^-?[0-9]+$")
PICKLE_PROTOCOL = 4


# --------------------------------------------------------------------------- pickles


def _allowed_globals() -> dict[tuple[str, str], object]:
    """The only globals a dataset pickle may name: what numpy's own pickles of arrays,
    dtypes and scalars use (under the module names numpy 1, numpy 2 and Python 2 wrote),
    and the builtin containers and byte helpers of protocols 0-2."""
    reconstruct = np.empty(0).__reduce__()[0]
    scalar = np.float64(0).__reduce__()[0]
    frombuffer = np.arange(1).__reduce_ex__(5)[0]
    out: dict[tuple[str, str], object] = {("numpy", "ndarray"): np.ndarray}
    out[("numpy", "dtype")] = np.dtype
    for core in ("numpy.core", "numpy._core"):
        out[(f"{core}.multiarray", "_reconstruct")] = reconstruct
        out[(f"{core}.multiarray", "scalar")] = scalar
        out[(f"{core}.numeric", "_frombuffer")] = frombuffer
    out[("_codecs", "encode")] = codecs.encode
    for mod in ("builtins", "__builtin__"):
        for name, obj in (("set", set), ("frozenset", frozenset), ("bytearray", bytearray)):
            out[(mod, name)] = obj
    return out


class RefusedGlobal(DatasetError):
    """A pickle asked for a global outside the allowed set."""


class SafeUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays, dtypes, scalars and plain containers; refuses anything
    else by the global it names, before that global is looked up or called."""

    ALLOWED = _allowed_globals()

    def __init__(self, file, source: str = "the pickle") -> None:
        super().__init__(file, encoding="latin1")
        self.source = source

    def find_class(self, module: str, name: str):
        try:
            return self.ALLOWED[(module, name)]
        except KeyError:
            raise RefusedGlobal(
                f"{self.source}: refused: the pickle asks for {module}.{name}, which is not "
                "a numpy array, dtype, scalar or plain container (nothing was run)"
            ) from None

    def persistent_load(self, pid):
        raise RefusedGlobal(f"{self.source}: refused: the pickle holds a persistent id")


def load_pickle(path: str | Path) -> tuple[object, str]:
    """(content, SHA-256 of the file) of a dataset pickle, loaded with SafeUnpickler."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DatasetError(f"cannot read {path}: {e.strerror or e}") from e
    try:
        content = SafeUnpickler(io.BytesIO(raw), str(path)).load()
    except RefusedGlobal:
        raise
    except EOFError:
        raise DatasetError(f"{path}: truncated pickle (it ends before its last item)") from None
    except RecursionError:
        raise DatasetError(f"{path}: the pickle nests too deeply to read") from None
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise DatasetError(f"{path}: not a readable pickle ({type(e).__name__}: {e})") from None
    return content, hashlib.sha256(raw).hexdigest()


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class ImportOptions:
    """How to import (command-line flags; None: the folder's dataset.json, else the default).

    ``action``: the action kind (grid, image or vector; default grid, the LSR box-stacking
    convention); ``grid`` (columns, rows) of grid actions (default: from the largest
    values); ``reverse`` how a vector action is walked back on an undirected edge; ``task``
    a simulated task whose state ids the labels are (its rules then judge plans);
    ``holdout`` observations drawn with ``seed``, or ``holdout_from`` a pickle whose
    observations are the holdout (lsr-pickle only)."""

    size: int | None = None
    directed: bool | None = None
    holdout: int = 0
    holdout_from: str | Path | None = None
    seed: int = 0
    action: str | None = None
    grid: tuple[int, int] | None = None
    reverse: str | None = None
    task: str | None = None
    name: str | None = None
    # the simulated task's render settings the data was made with (lighting, contrast, ...;
    # over dataset.json's "render"): the lsr-pickle format carries none
    render: dict | None = None

    def __post_init__(self) -> None:
        s = self.size
        if s is not None:
            check_int("size", s, MIN_SIZE)
        h = check_int("holdout", self.holdout, 0)
        if h and self.holdout_from is not None:
            raise ConfigError(
                "holdout draws a holdout set; holdout_from names one: not both", "holdout"
            )
        make_rng(self.seed)
        if self.action is not None and self.action not in KINDS:
            raise ConfigError(f"action must be one of {KINDS}, got {self.action!r}", "action")
        if self.reverse is not None and self.reverse not in REVERSALS:
            raise ConfigError(
                f"reverse must be one of {REVERSALS}, got {self.reverse!r}", "reverse"
            )
        if self.task is not None and self.task not in TASKS:
            raise ConfigError(f"task must be one of {sorted(TASKS)}, got {self.task!r}", "task")
        if self.name is not None and not NAME_RE.match(str(self.name)):
            raise ConfigError(
                f"name must be 1-64 characters of [A-Za-z0-9_.-], got {self.name!r}", "name"
            )


def parse_grid(text: str) -> tuple[int, int]:
    """``COLSxROWS`` (as ``--grid 3x3``) -> (columns, rows)."""
    m = re.fullmatch(r"\s*([0-9]+)\s*[xX]\s*([0-9]+)\s*", str(text))
    if not m or min(int(m[1]), int(m[2])) < 1:
        raise ConfigError(f"grid must look like COLSxROWS (e.g. 3x3), got {text!r}", "grid")
    return int(m[1]), int(m[2])


# --------------------------------------------------------------------------- assembly


@dataclass
class _Images:
    """Distinct observations in order of first appearance (same pixels: same index)."""

    arrays: list[np.ndarray] = field(default_factory=list)
    labels: list[object] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    index: dict[bytes, int] = field(default_factory=dict)

    def add(self, img: np.ndarray, name: str, label, has_label: bool) -> int:
        key = hashlib.sha256(img.tobytes()).digest()
        k = self.index.get(key)
        if k is None:
            k = self.index[key] = len(self.arrays)
            self.arrays.append(img)
            self.labels.append(label)
            self.names.append(name)
        elif has_label and self.labels[k] != label:
            raise DatasetError(
                f"{name} shows the same pixels as {self.names[k]} but has state label "
                f"{label!r}, not {self.labels[k]!r}"
            )
        return k


@dataclass
class _Raw:
    """One tuple as a source gives it: where it is, its two images, flag, action, labels."""

    where: str
    images: tuple[np.ndarray, np.ndarray]
    names: tuple[str, str]
    flag: object
    action: object
    labels: tuple[object, object] | None


class _Checker:
    """Validates images (one shape for all), flags, actions (one width) and labels."""

    def __init__(self) -> None:
        self.shape: tuple[int, ...] | None = None
        self.first: str = ""
        self.width: int | None = None
        self.labelled: bool | None = None
        self.first_tuple = ""

    def image(self, img, name: str) -> np.ndarray:
        arr = np.asarray(img) if isinstance(img, np.ndarray) else None
        if arr is None:
            raise DatasetError(f"{name} is a {type(img).__name__}, not an image array")
        if arr.dtype != np.uint8:
            raise DatasetError(f"{name} has dtype {arr.dtype}; expected uint8 RGB (0..255)")
        if arr.ndim != 3 or arr.shape[2] != 3 or min(arr.shape[:2]) < 1:
            raise DatasetError(f"{name} has shape {arr.shape}; expected (H, W, 3) RGB")
        if self.shape is None:
            self.shape, self.first = arr.shape, name
        elif arr.shape != self.shape:
            raise DatasetError(
                f"{name} is {arr.shape[1]}x{arr.shape[0]} px but {self.first} is "
                f"{self.shape[1]}x{self.shape[0]}: all images must have one size"
            )
        return np.ascontiguousarray(arr)

    def flag(self, value, where: str) -> int:
        v = value
        if isinstance(v, np.ndarray) and v.shape in ((), (1,)):
            v = v.reshape(()).item()
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, (bool, int, float)) and v in (0, 1):
            return int(v)
        raise DatasetError(f"{where} action_flag must be 0 or 1, got {value!r}")

    def action(self, value, where: str, flag: int) -> np.ndarray | None:
        if value is None or (isinstance(value, str) and value == "" and not flag):
            if flag:
                raise DatasetError(f"{where} is an action pair (action_flag 1) without an action")
            return None
        try:
            arr = np.asarray(value)
        except Exception:  # noqa: BLE001 - ragged or exotic objects are not numeric
            arr = np.asarray([None])
        if arr.dtype.kind not in "biuf":
            raise DatasetError(f"{where} action is not numeric: {_short(value)}")
        arr = arr.astype(np.float64).ravel()
        if arr.size < 1 or not np.isfinite(arr).all():
            raise DatasetError(f"{where} action must hold finite numbers, got {_short(value)}")
        if self.width is None:
            self.width, self.first_tuple = arr.size, where
        elif arr.size != self.width:
            raise DatasetError(
                f"{where} action has {arr.size} values but {self.first_tuple}'s has "
                f"{self.width}: every action must have one width"
            )
        return arr

    def labels(self, raw: _Raw) -> None:
        has = raw.labels is not None
        if self.labelled is None:
            self.labelled = has
        elif has != self.labelled:
            raise DatasetError(
                f"{raw.where} {'has' if has else 'lacks'} state labels but the first tuple "
                f"{'lacks' if has else 'has'} them: label every tuple or none"
            )
        if has:
            for k, lab in enumerate(raw.labels):
                if lab is None:
                    raise DatasetError(f"{raw.where} state_{k + 1} is empty")


def _short(value, n: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def _label_key(value) -> object:
    """A state label as an int (integers) or a canonical string (anything else)."""
    v = value
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v.item()
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return v
    if isinstance(v, bytes):
        return v.decode("latin-1")
    if isinstance(v, str):
        return v
    if isinstance(v, float):
        return repr(v)
    try:
        return str(np.asarray(v).tolist())
    except Exception as e:  # noqa: BLE001
        raise DatasetError(f"a state label {_short(value)} is neither a number nor text") from e


def resize_image(image: np.ndarray, size: int) -> np.ndarray:
    """A uint8 RGB image resized to ``size`` x ``size`` the way ``data import --size``
    resizes (Lanczos)."""
    from PIL import Image

    return np.asarray(Image.fromarray(image).resize((size, size), Image.Resampling.LANCZOS))


def _resize(arrays: list[np.ndarray], size: int | None) -> np.ndarray:
    if not arrays:
        return np.zeros((0, size or 1, size or 1, 3), np.uint8)
    if size is None or arrays[0].shape[:2] == (size, size):
        return np.stack(arrays)
    return np.stack([resize_image(a, size) for a in arrays])


@dataclass(frozen=True)
class _Meta:
    """What a source says about itself (the folder's dataset.json; a pickle says nothing)."""

    name: str | None = None
    directed: bool | None = None
    action: dict | None = None
    task: str | None = None
    render: dict | None = None


def _assemble(
    raws: Iterable[_Raw],
    holdout_raws: Iterable[_Raw] | None,
    opts: ImportOptions,
    meta: _Meta,
    source: dict,
    default_name: str,
) -> D.Dataset:
    check = _Checker()
    train = _Images()
    rows: list[tuple[int, int, int, np.ndarray | None, str]] = []
    for raw in raws:
        flag = check.flag(raw.flag, raw.where)
        act = check.action(raw.action, raw.where, flag)
        check.labels(raw)
        has = raw.labels is not None
        ks = [
            train.add(check.image(img, name), name, _label_key(raw.labels[m]) if has else None, has)
            for m, (img, name) in enumerate(zip(raw.images, raw.names, strict=True))
        ]
        rows.append((ks[0], ks[1], flag, act, raw.where))
    if not rows:
        raise DatasetError(f"{source['file']}: no tuples")
    if check.width is None:
        raise DatasetError(f"{source['file']}: no tuple has an action (action_flag 1)")
    labelled = bool(check.labelled)
    hold = _Images()
    if holdout_raws is not None:
        for raw in holdout_raws:
            if raw.labels is None and labelled:
                raise DatasetError(f"{raw.where} has no state labels but the tuples have")
            has = labelled and raw.labels is not None
            for m, (img, name) in enumerate(zip(raw.images, raw.names, strict=True)):
                hold.add(
                    check.image(img, name), name, _label_key(raw.labels[m]) if has else None, has
                )
    # the drawn holdout: tuples in a seeded order give their observations
    if opts.holdout:
        n_obs = len(train.arrays)
        if opts.holdout >= n_obs:
            raise ConfigError(
                f"holdout {opts.holdout} leaves nothing to train on: the data has "
                f"{n_obs} distinct observations",
                "holdout",
            )
        chosen: dict[int, None] = {}
        for t in make_rng(opts.seed).permutation(len(rows)).tolist():
            for k in rows[t][:2]:
                if len(chosen) < opts.holdout:
                    chosen.setdefault(k)
            if len(chosen) >= opts.holdout:
                break
        for k in chosen:
            hold.arrays.append(train.arrays[k])
            hold.labels.append(train.labels[k])
            hold.names.append(train.names[k])
        rows = [r for r in rows if r[0] not in chosen and r[1] not in chosen]
        if not rows:
            raise ConfigError(f"holdout {opts.holdout} takes every tuple's observations", "holdout")
    # renumber the training observations in order of first appearance in kept tuples
    new_id: dict[int, int] = {}
    for r in rows:
        for k in r[:2]:
            new_id.setdefault(k, len(new_id))
    order = list(new_id)
    width = check.width
    i = np.array([new_id[r[0]] for r in rows], np.int64)
    j = np.array([new_id[r[1]] for r in rows], np.int64)
    a = np.array([r[2] for r in rows], np.uint8)
    u = np.stack([np.zeros(width) if r[3] is None else r[3] for r in rows]).astype(np.float32)
    if not a.any():
        raise DatasetError(f"{source['file']}: no training tuple is an action pair")
    src_h, src_w = check.shape[:2]
    if opts.size is None and src_h != src_w:
        raise ConfigError(
            f"the images are {src_w}x{src_h} px, not square: give a size (--size) to resize them",
            "size",
        )
    if opts.size is None and src_h < MIN_SIZE:
        raise ConfigError(f"the images are {src_w} px; pass size >= {MIN_SIZE}", "size")
    obs = _resize([train.arrays[k] for k in order], opts.size)
    holdout = _resize(hold.arrays, opts.size or src_h)
    spec, directed, rules = _spec(opts, meta, u[a.astype(bool)], width, (src_w, src_h), labelled)
    states = None
    names = None
    if labelled:
        labels = [train.labels[k] for k in order] + list(hold.labels)
        ids, names = _label_ids(labels, rules)
        states = {"observations": ids[: len(order)], "holdout": ids[len(order) :]}
        if names is not None:
            states["labels"] = names
    name = opts.name or meta.name or default_name
    if rules is not None:
        name = rules
    if not NAME_RE.match(name):
        raise ConfigError(f"name must be 1-64 characters of [A-Za-z0-9_.-], got {name!r}", "name")
    manifest = {
        "format": D.FORMAT,
        "version": D.VERSION,
        "task": name,
        "origin": "imported",
        "rules": rules,
        "directed": bool(directed),
        "action": spec.to_dict(),
        "labelled": labelled,
        "size": int(obs.shape[1]),
        "source_size": [int(src_w), int(src_h)],
        "tuples": int(len(i)),
        "action_tuples": int(a.sum()),
        "observations": int(len(obs)),
        "holdout": int(len(holdout)),
        "holdout_seed": int(opts.seed) if opts.holdout else None,
        "source": source,
    }
    if opts.render and rules is None:
        raise ConfigError("render settings belong to a simulated task's data; give --task", "task")
    if rules is not None:
        render = meta.render or {}
        if not isinstance(render, dict) or not set(render) <= set(D.OLD_RENDER):
            raise DatasetError(f"{source['file']}: unknown render settings {render!r}")
        manifest["render"] = {**D.OLD_RENDER, **render, **(opts.render or {})}
    manifest["fingerprint"] = D.fingerprint(D.content_key(manifest), obs, i, j, a, u, holdout)
    task = None
    if rules is not None:
        task = get_task(rules, **manifest["render"])
    return D.Dataset(task, obs, i, j, a, u, holdout, manifest, states)


def _check_in_grid(acts: np.ndarray, grid: tuple[int, int]) -> None:
    """Grid pick-and-places (pick x, y, place x, y per half of each row) within ``grid``
    (columns, rows), cells 0..cols-1 and 0..rows-1 (after rounding)."""
    h = acts.shape[1] // 2
    cells = np.rint(np.concatenate([acts[:, :2], acts[:, h : h + 2]]))
    hi = np.array(grid[:2]) - 1
    bad = np.flatnonzero(((cells < 0) | (cells > hi)).any(axis=1))
    if len(bad):
        row = int(bad[0]) % len(acts)
        raise ConfigError(
            f"grid actions are cells of a {grid[0]}x{grid[1]} grid, but action tuple {row} "
            f"holds {acts[row].tolist()}",
            "grid",
        )


def _spec(
    opts: ImportOptions,
    meta: _Meta,
    acts: np.ndarray,
    width: int,
    src: tuple[int, int],
    labelled: bool,
):
    """(action spec, directed, rules) from the options, the source's meta and the data.
    A simulated task's rules apply to labelled data only (the labels are its state ids)."""
    if not isinstance(meta.action or {}, dict):
        raise DatasetError(f"dataset.json: 'action' must be a map, got {meta.action!r}")
    given = dict(meta.action or {})
    if meta.task is not None and meta.task not in TASKS:
        raise DatasetError(f"dataset.json: unknown simulated task {meta.task!r}")
    if opts.task is not None and not labelled:
        raise ConfigError(
            f"task {opts.task} says the state labels are its state ids, but the data has "
            "no state labels",
            "task",
        )
    rules = (opts.task or meta.task) if labelled else None
    kind = opts.action or given.get("kind") or "grid"
    if given.get("width") not in (None, width):
        raise DatasetError(
            f"dataset.json says the action has {given['width']} values, the tuples have {width}"
        )
    directed = opts.directed if opts.directed is not None else meta.directed
    if rules is not None:
        task = get_task(rules)
        if kind != "grid" or width != 4:
            raise ConfigError(
                f"the {rules} task's actions are grid pick-and-places of width 4, not "
                f"{kind} of width {width}",
                "action",
            )
        if directed is not None and bool(directed) != task.directed:
            raise ConfigError(
                f"the {rules} task is {'directed' if task.directed else 'undirected'}",
                "directed",
            )
        if len(acts):
            _check_in_grid(acts, tuple(task.grid_shape))
        return ActionSpec("grid", 4, grid=task.grid_shape, layout=rules), task.directed, rules
    directed = bool(directed) if directed is not None else False
    keep = {k: given[k] for k in ("grid", "image_size", "layout", "reverse") if k in given}
    if kind != given.get("kind", kind):
        keep = {}
    if opts.reverse is not None:
        keep["reverse"] = opts.reverse
    if kind == "grid":
        if len(acts) and acts.min() < 0:
            raise ConfigError(
                f"grid actions are cells (>= 0), but an action holds {acts.min():g}: "
                "say what they are (action image or vector)",
                "action",
            )
        if opts.grid is not None:
            keep["grid"] = tuple(opts.grid)
        if keep.get("grid") is None and width % 2 == 0:
            h = width // 2
            hi = np.rint(np.maximum(acts[:, :2], acts[:, h : h + 2]).max(axis=0)).astype(int)
            keep["grid"] = (int(hi[0]) + 1, int(hi[1]) + 1)
    elif opts.grid is not None:
        raise ConfigError(f"grid describes grid actions, not {kind}", "grid")
    if kind == "grid" and keep.get("grid") is not None and width % 2 == 0 and len(acts):
        _check_in_grid(acts, tuple(keep["grid"]))
    if kind == "image" and keep.get("image_size") is None:
        keep["image_size"] = src
    spec = ActionSpec(kind, width, **keep)
    spec.check_directed(directed)
    return spec, directed, None


def _label_ids(labels: list, rules: str | None) -> tuple[np.ndarray, np.ndarray | None]:
    """int64 label ids, and their names where the labels are not all integers."""
    if all(isinstance(v, int) for v in labels):
        ids = np.array(labels, dtype=np.int64)
        if rules is not None:
            n = get_task(rules).n_states
            bad = ids[(ids < 0) | (ids >= n)]
            if len(bad):
                raise DatasetError(
                    f"state label {int(bad[0])} is not a {rules} state id (0..{n - 1})"
                )
        return ids, None
    if rules is not None:
        raise DatasetError(f"the labels of {rules} data are its state ids (integers)")
    text = [str(v) for v in labels]
    names, ids = np.unique(np.array(text, dtype=str), return_inverse=True)
    return ids.astype(np.int64), names


# --------------------------------------------------------------------------- lsr-pickle


def _pickle_records(content, path: Path, what: str = "tuple") -> Iterator[_Raw]:
    if not isinstance(content, (list, tuple)):
        raise DatasetError(
            f"{path}: expected a list of tuples (image_1, image_2, action_flag, action[, "
            f"state_1, state_2]), got a {type(content).__name__}"
        )
    for t, rec in enumerate(content):
        where = f"{what} {t}"
        if not isinstance(rec, (list, tuple)):
            raise DatasetError(f"{path}: {where} is a {type(rec).__name__}, not a tuple")
        if len(rec) not in (4, 6):
            raise DatasetError(
                f"{path}: {where} has {len(rec)} fields; expected 4 (image_1, image_2, "
                "action_flag, action) or 6 (with state_1, state_2)"
            )
        yield _Raw(
            f"{path.name} {where}",
            (rec[0], rec[1]),
            (f"{path.name} {where} image_1", f"{path.name} {where} image_2"),
            rec[2],
            rec[3],
            (rec[4], rec[5]) if len(rec) == 6 else None,
        )


def import_lsr_pickle(path: str | Path, opts: ImportOptions = ImportOptions()) -> D.Dataset:
    """A dataset from an LSR-format pickle (and ``opts.holdout_from``, one of holdout
    observations); see the module docstring."""
    path = Path(path)
    content, digest = load_pickle(path)
    source = {"format": "lsr-pickle", "file": path.name, "sha256": digest}
    hold = None
    if opts.holdout_from is not None:
        hpath = Path(opts.holdout_from)
        hcontent, hdigest = load_pickle(hpath)
        source["holdout_file"], source["holdout_sha256"] = hpath.name, hdigest
        hold = _pickle_records(hcontent, hpath)
    return _assemble(
        _pickle_records(content, path), hold, opts, _Meta(), source, _default_name(path)
    )


def _default_name(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", path.stem if path.suffix else path.name)
    return (stem.strip("-.") or "imported")[:64]


def holdout_path(path: str | Path) -> Path:
    """Where the lsr-pickle export puts the holdout: ``NAME.holdout.pkl`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.stem if path.suffix == '.pkl' else path.name}.holdout.pkl")


def _labels_out(ds: D.Dataset) -> tuple[list, list] | None:
    if not ds.labelled:
        return None
    obs, hold = ds.states()
    names = ds.label_names
    if names is None:
        return [int(v) for v in obs], [int(v) for v in hold]
    return [str(names[v]) for v in obs], [str(names[v]) for v in hold]


def export_lsr_pickle(ds: D.Dataset, out: str | Path) -> list[Path]:
    """Write the dataset's tuples as an LSR-format pickle, and its holdout (if any) as a
    second one (each holdout observation as a no-action tuple with itself, with its state
    labels). Returns the paths written."""
    out = Path(out)
    labels = _labels_out(ds)
    recs = []
    for t in range(ds.n_tuples):
        i, j = int(ds.i[t]), int(ds.j[t])
        rec = (ds.observations[i], ds.observations[j], int(ds.a[t]), ds.u[t].copy())
        recs.append(rec + ((labels[0][i], labels[0][j]) if labels else ()))
    written = [_write_pickle(out, recs)]
    if len(ds.holdout):
        zero = np.zeros(ds.u.shape[1], np.float32)
        hrecs = [
            (h, h, 0, zero.copy()) + ((labels[1][k], labels[1][k]) if labels else ())
            for k, h in enumerate(ds.holdout)
        ]
        written.append(_write_pickle(holdout_path(out), hrecs))
    return written


def _write_pickle(path: Path, obj) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(obj, f, protocol=PICKLE_PROTOCOL)
    return path


# --------------------------------------------------------------------------- folder


def _inside(root: Path, rel: str, where: str) -> Path:
    """``root / rel`` for a relative path that stays inside ``root``."""
    p = Path(rel)
    if not rel or p.is_absolute() or ".." in p.parts:
        raise DatasetError(f"{where}: image path {rel!r} must be relative, inside the folder")
    if p.suffix.lower() not in IMAGE_SUFFIXES:
        raise DatasetError(f"{where}: {rel!r} is not a PNG or JPEG file name")
    if not (root / p).resolve().is_relative_to(root.resolve()):  # a link out of the folder
        raise DatasetError(f"{where}: image path {rel!r} leads outside the folder (a link)")
    return root / p


class _FolderImages:
    """Reads each image file of a folder once."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.cache: dict[str, np.ndarray] = {}
        self.used: set[str] = set()

    def get(self, rel: str, where: str) -> np.ndarray:
        if rel not in self.cache:
            from PIL import Image, UnidentifiedImageError

            path = _inside(self.root, rel, where)
            try:
                with Image.open(path) as im:
                    self.cache[rel] = np.asarray(im.convert("RGB"), dtype=np.uint8)
            except FileNotFoundError:
                raise DatasetError(f"{where}: no image file {rel}") from None
            except (OSError, UnidentifiedImageError) as e:
                raise DatasetError(f"{where}: cannot read image {rel} ({e})") from None
        self.used.add(rel)
        return self.cache[rel]


def _read_csv(path: Path, required: tuple[str, ...]) -> tuple[list[str], list[tuple[int, list]]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise DatasetError(f"cannot read {path}: {e.strerror or e}") from e
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not UTF-8 text") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DatasetError(f"{path.name}: empty file; the first line names the columns") from None
    except csv.Error as e:
        raise DatasetError(f"{path.name} line 1: {e}") from None
    if tuple(header[: len(required)]) != required:
        raise DatasetError(
            f"{path.name}: the first columns must be {', '.join(required)}, got "
            f"{', '.join(header[: len(required)]) or 'none'}"
        )
    rows = []
    try:
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise DatasetError(
                    f"{path.name} line {reader.line_num}: {len(row)} cells, the header has "
                    f"{len(header)}"
                )
            rows.append((reader.line_num, [c.strip() for c in row]))
    except csv.Error as e:
        raise DatasetError(f"{path.name} line {reader.line_num}: {e}") from None
    return header, rows


def _number(cell: str, where: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DatasetError(f"{where} is not a number: {cell!r}") from None
    return v


def _folder_meta(root: Path) -> _Meta:
    path = root / "dataset.json"
    if not path.is_file():
        return _Meta()
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: not readable JSON ({e})") from None
    if not isinstance(d, dict):
        raise DatasetError(f"{path}: must hold a JSON object")
    unknown = set(d) - {"name", "directed", "action", "task", "render", "source"}
    if unknown:
        raise DatasetError(f"{path}: unknown fields {sorted(unknown)}")
    if "directed" in d and not isinstance(d["directed"], bool):
        raise DatasetError(f"{path}: 'directed' must be true or false")
    for key in ("name", "task"):
        if d.get(key) is not None and not isinstance(d[key], str):
            raise DatasetError(f"{path}: {key!r} must be a string, got {d[key]!r}")
    for key in ("action", "render", "source"):
        if d.get(key) is not None and not isinstance(d[key], dict):
            raise DatasetError(f"{path}: {key!r} must be a map, got {d[key]!r}")
    return _Meta(d.get("name"), d.get("directed"), d.get("action"), d.get("task"), d.get("render"))


def _folder_digest(root: Path, files: Iterable[str]) -> str:
    """SHA-256 over the folder's files: one line "relative path, file SHA-256" per file,
    in sorted order."""
    h = hashlib.sha256()
    for rel in sorted(set(files)):
        h.update(f"{rel}\t{hashlib.sha256((root / rel).read_bytes()).hexdigest()}\n".encode())
    return h.hexdigest()


def import_folder(root: str | Path, opts: ImportOptions = ImportOptions()) -> D.Dataset:
    """A dataset from the folder format (docs/DATA.md)."""
    root = Path(root)
    if not (root / "tuples.csv").is_file():
        raise DatasetError(f"{root} is not a dataset folder: no tuples.csv")
    if opts.holdout_from is not None:
        raise ConfigError("a folder names its holdout in holdout.csv", "holdout_from")
    meta = _folder_meta(root)
    images = _FolderImages(root)
    header, rows = _read_csv(root / "tuples.csv", ("image_1", "image_2", "action_flag"))
    if len(header) < 4:
        raise DatasetError("tuples.csv: no action columns after action_flag")
    labels: dict[str, str] | None = None
    if (root / "states.csv").is_file():
        _, srows = _read_csv(root / "states.csv", ("image", "state"))
        labels = {}
        for line, row in srows:
            if not row[1]:
                raise DatasetError(f"states.csv line {line}: empty state for {row[0]}")
            if labels.setdefault(row[0], row[1]) != row[1]:
                raise DatasetError(f"states.csv line {line}: a second state for {row[0]}")
        if labels and all(INT_RE.match(v) for v in labels.values()):
            labels = {k: int(v) for k, v in labels.items()}

    def label_of(rel: str, where: str):
        if labels is None:
            return None
        if rel not in labels:
            raise DatasetError(f"{where}: states.csv has no state for {rel}")
        return labels[rel]

    def tuples() -> Iterator[_Raw]:
        for line, row in rows:
            where = f"tuples.csv line {line}"
            flag_cell = row[2]
            flag = _number(flag_cell, f"{where} action_flag") if flag_cell else None
            cells = row[3:]
            if not any(cells):
                action = None
            else:
                action = [
                    _number(c, f"{where} action column {header[3 + k]}") if c else None
                    for k, c in enumerate(cells)
                ]
                if any(v is None for v in action):
                    raise DatasetError(f"{where}: an action column is empty")
            yield _Raw(
                where,
                (images.get(row[0], where), images.get(row[1], where)),
                (f"{where} image_1 {row[0]}", f"{where} image_2 {row[1]}"),
                flag,
                action,
                None if labels is None else (label_of(row[0], where), label_of(row[1], where)),
            )

    def holdouts() -> Iterator[_Raw]:
        _, hrows = _read_csv(root / "holdout.csv", ("image",))
        for line, row in hrows:
            where = f"holdout.csv line {line}"
            img = images.get(row[0], where)
            lab = label_of(row[0], where)
            yield _Raw(
                where,
                (img, img),
                (f"{where} {row[0]}",) * 2,
                0,
                None,
                None if labels is None else (lab, lab),
            )

    has_holdout = (root / "holdout.csv").is_file()
    if has_holdout and opts.holdout:
        raise ConfigError("the folder names its holdout in holdout.csv: do not draw one", "holdout")
    source = {"format": "folder", "file": root.name}
    ds = _assemble(
        tuples(),
        holdouts() if has_holdout else None,
        opts,
        meta,
        source,
        meta.name or _default_name(root),
    )
    listed = [
        n
        for n in ("tuples.csv", "states.csv", "holdout.csv", "dataset.json")
        if (root / n).is_file()
    ]
    ds.manifest["source"]["sha256"] = _folder_digest(root, [*listed, *images.used])
    return ds


def _fmt(x: np.float32) -> str:
    """The shortest text that reads back as the same float32."""
    return np.format_float_positional(np.float32(x), unique=True, trim="-")


def export_folder(ds: D.Dataset, out: str | Path) -> Path:
    """Write the dataset in the folder format: PNG images (lossless), tuples.csv,
    holdout.csv, states.csv when labelled, dataset.json. ``out`` must be new or empty."""
    from PIL import Image

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"{out} exists and is not an empty folder", "out")
    (out / "images").mkdir(parents=True, exist_ok=True)
    obs_names = [f"images/o{k:06d}.png" for k in range(len(ds.observations))]
    hold_names = [f"images/h{k:06d}.png" for k in range(len(ds.holdout))]
    for arr, rel in zip([*ds.observations, *ds.holdout], [*obs_names, *hold_names], strict=True):
        Image.fromarray(arr).save(out / rel)
    spec = ds.action
    width = ds.u.shape[1]
    cols = (
        ["pick_x", "pick_y", "place_x", "place_y"]
        if spec.pick_place and width == 4
        else [f"u{k}" for k in range(width)]
    )
    with open(out / "tuples.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image_1", "image_2", "action_flag", *cols])
        for t in range(ds.n_tuples):
            w.writerow(
                [obs_names[ds.i[t]], obs_names[ds.j[t]], int(ds.a[t]), *(_fmt(v) for v in ds.u[t])]
            )
    if len(ds.holdout):
        with open(out / "holdout.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["image"])
            w.writerows([n] for n in hold_names)
    labels = _labels_out(ds)
    if labels:
        with open(out / "states.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["image", "state"])
            w.writerows(zip([*obs_names, *hold_names], [*labels[0], *labels[1]], strict=True))
    meta: dict = {"name": ds.name, "directed": ds.directed, "action": spec.to_dict()}
    rules = ds.manifest.get("rules") if ds.imported else ds.name
    if rules:
        meta["task"] = rules
        meta["render"] = ds.manifest.get("render", ds.task.render_params)
    (out / "dataset.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out


def import_data(fmt: str, source: str | Path, opts: ImportOptions = ImportOptions()) -> D.Dataset:
    if fmt == "lsr-pickle":
        return import_lsr_pickle(source, opts)
    if fmt == "folder":
        return import_folder(source, opts)
    raise ConfigError(f"format must be one of {FORMATS}, got {fmt!r}", "format")


def export_data(fmt: str, ds: D.Dataset, out: str | Path) -> list[Path]:
    if fmt == "lsr-pickle":
        return export_lsr_pickle(ds, out)
    if fmt == "folder":
        return [export_folder(ds, out)]
    raise ConfigError(f"format must be one of {FORMATS}, got {fmt!r}", "format")
