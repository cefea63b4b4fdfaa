"""The on-disk layout of an ensemble's models folder, in one place.

::

    MODELS/train.json              which dataset the members were trained on
    MODELS/member-00/mapping.pt    a trained mapping module (checkpoint.pt while training)
    MODELS/slsr/m00-c20.slsr       the S-LSR of member 0 at c_max 20 (min node size 1)
    MODELS/slsr/m00-c10-n4.slsr    ... at c_max 10, min node size 4

The command line, the experiments, the demo, the benchmarks and the deployment all find
members, S-LSRs and datasets through these functions.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from numbers import Integral
from pathlib import Path

from enslsr.defaults import DEFAULT_VOTE
from enslsr.errors import ArtifactError, ConfigError
from enslsr.files import write_text
from enslsr.seeding import check_seed
from enslsr.tasks import dataset as D
from enslsr.worker import artifact
from enslsr.worker.roadmap import RoadmapConfig, action_join
from enslsr.worker.slsr import SLSR, build_slsr
from enslsr.worker.train import TrainConfig, train_member

TRAIN_INFO = "train.json"
SLSR_DIR = "slsr"
SLSR_SUFFIX = ".slsr"
MAPPING = "mapping.pt"


def member_dir(models: Path, member: int) -> Path:
    return Path(models) / f"member-{int(member):02d}"


def mapping_path(models: Path, member: int) -> Path:
    return member_dir(models, member) / MAPPING


def slsr_name(member: int, cmax: int, min_node_size: int = 1) -> str:
    """A member's id: ``m00-c20``, with ``-n4`` when the minimum node size is not 1."""
    size = f"-n{int(min_node_size)}" if int(min_node_size) != 1 else ""
    return f"m{int(member):02d}-c{int(cmax)}{size}"


def name_of(slsr: SLSR) -> str:
    """The id of an S-LSR, from what its artifact records."""
    rc = slsr.manifest.get("roadmap_config", {})
    return slsr_name(slsr.manifest["member"], slsr.roadmap.cmax, rc.get("min_node_size", 1))


def one_dataset(named: Iterable[tuple[object, dict]]) -> str | None:
    """The dataset fingerprint every (name, manifest) pair records (None when none records
    one); a ConfigError naming two that differ, since members of two datasets cannot be
    compared (node similarity compares training-observation ids)."""
    seen: dict[str, object] = {}
    for name, manifest in named:
        fp = (manifest or {}).get("dataset_fingerprint")
        if fp:
            seen.setdefault(str(fp), name)
    if len(seen) > 1:
        (fa, a), (fb, b) = list(seen.items())[:2]
        raise ConfigError(f"{a} was built on dataset {fa} but {b} on {fb}", "slsr")
    return next(iter(seen), None)


def member_names(slsrs: Sequence[SLSR]) -> list[str]:
    """The S-LSRs' ids, in order, for an ensemble of them: a ConfigError when two share an
    id or they were built on two datasets."""
    names = [name_of(s) for s in slsrs]
    # two datasets first: S-LSRs of two runs share names (m00-c10) and that is the cause
    one_dataset(zip(names, (s.manifest for s in slsrs), strict=True))
    if len(set(names)) != len(names):
        raise ConfigError(
            f"two S-LSRs share a name: {names} (in this process a member's id is its "
            "manifest's, m<member>-c<c_max>, whatever the file is called)",
            "slsr",
        )
    return names


def slsr_path(
    models: Path, member: int, cmax: int, min_node_size: int = 1, folder: Path | None = None
) -> Path:
    """Where the S-LSR of ``member`` lives: ``MODELS/slsr/`` unless ``folder`` is given."""
    folder = Path(models) / SLSR_DIR if folder is None else Path(folder)
    return folder / f"{slsr_name(member, cmax, min_node_size)}{SLSR_SUFFIX}"


def write_train_info(models: Path, ds: D.Dataset, seed: int) -> Path:
    """Record the dataset and ensemble seed of a models folder (``train.json``)."""
    if ds.path is None:
        raise ConfigError("the dataset must be saved before members are trained on it", "data")
    info = {
        "data": str(Path(ds.path).resolve()),
        "dataset_fingerprint": ds.fingerprint,
        "task": ds.name,
        "seed": int(seed),
    }
    path = Path(models) / TRAIN_INFO
    text = json.dumps(info, indent=2) + "\n"
    try:
        if path.read_text() == text:  # a resumed or finished folder: nothing to write
            return path
    except OSError:
        pass
    return write_text(path, text)


def read_train_info(folder: Path) -> dict:
    """``train.json`` of a models folder, or of the models folder above an ``slsr/``."""
    folder = Path(folder)
    for path in (folder / TRAIN_INFO, folder.parent / TRAIN_INFO):
        if path.is_file():
            try:
                info = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise ConfigError(f"{path} is not readable JSON ({e})", "models") from e
            if not isinstance(info, dict) or "data" not in info:
                raise ConfigError(f"{path} does not name a dataset ('data')", "models")
            return info
    raise ConfigError(
        f"{folder} has no {TRAIN_INFO} (neither has its parent); name the dataset explicitly",
        "data",
    )


def dataset_for(folder: Path, data: str | Path | None = None) -> D.Dataset:
    """The dataset ``data``, else the one the models in ``folder`` were trained on."""
    return D.load(data if data is not None else read_train_info(folder)["data"])


def trained_members(models: Path) -> list[int]:
    """The member index of every trained mapping module in a models folder (as each
    mapping's manifest records it), ascending."""
    from enslsr.worker.slsr import load_mapping

    found = sorted(Path(models).glob(f"member-*/{MAPPING}"))
    return sorted(int(load_mapping(p)[1]["member"]) for p in found)


def train_members(
    ds: D.Dataset,
    models: Path,
    members: Iterable[int],
    *,
    seed: int,
    cfg: TrainConfig,
    progress: bool = True,
    redo_stale: bool = False,
    device: str = "cpu",
) -> list[Path]:
    """Train (or resume, or reuse) the given members; their ``mapping.pt`` paths. With
    ``redo_stale`` a member trained with other settings is deleted with its S-LSRs and
    trained again (for caches that are the caller's own, like the demo's)."""
    members = list(members)
    check_seed(seed)
    bad = [m for m in members if isinstance(m, bool) or not isinstance(m, Integral) or m < 0]
    if bad:
        raise ConfigError(f"member numbers must be integers >= 0, got {bad[0]!r}", "first_member")
    if (Path(models) / TRAIN_INFO).is_file() and not redo_stale:
        # a folder holds the members of one dataset and seed (an unreadable record is
        # written anew, as before)
        try:
            old = read_train_info(models)
        except ConfigError:
            old = {}
        was = (old.get("dataset_fingerprint", ds.fingerprint), old.get("seed", seed))
        if was != (ds.fingerprint, int(seed)):
            raise ConfigError(
                f"{models} holds members trained on dataset {old.get('dataset_fingerprint')} "
                f"with seed {old.get('seed')} ({TRAIN_INFO}); train into another folder, or "
                "give that dataset and seed",
                "out",
            )
    write_train_info(models, ds, seed)
    out = []
    kw = {"seed": seed, "cfg": cfg, "progress": progress, "device": device}
    for m in members:
        folder = member_dir(models, m)
        try:
            out.append(train_member(ds, folder, member=m, **kw))
        except ArtifactError:
            if not redo_stale:
                raise
            for path in [*folder.glob("*.pt"), *Path(models, SLSR_DIR).glob(f"m{m:02d}-*")]:
                path.unlink()
            out.append(train_member(ds, folder, member=m, **kw))
    return out


def load_or_build(
    models: Path,
    member: int,
    ds: D.Dataset,
    *,
    cmax: int,
    min_node_size: int = 1,
    folder: Path | None = None,
    device: str = "cpu",
    merge_rounds: int = 0,
    vote: int = DEFAULT_VOTE,
) -> SLSR:
    """The S-LSR of ``member`` at (``cmax``, ``min_node_size``): loaded when its file was
    built on this dataset from the member's current mapping module with today's roadmap
    settings, else built (encoding on
    ``device``) and saved. ``merge_rounds`` > 0 also joins nodes by action, in that many
    rounds (``RoadmapConfig.merge_by_action``; 0, the default: not at all); ``vote`` is how
    a query snaps to a node (``RoadmapConfig.vote``; 0: the nearest centroid)."""
    config = RoadmapConfig(
        cmax=cmax, min_node_size=min_node_size, vote=vote, **action_join(merge_rounds)
    )
    path = slsr_path(models, member, cmax, min_node_size, folder)
    if path.is_file():
        slsr = SLSR.load(path, dataset_fingerprint=ds.fingerprint, device=device)
        mapping = artifact.read(mapping_path(models, member), "mapping")["manifest"]
        # the S-LSR carries its mapping module's manifest: a member trained again since
        # (other weights, budget or training time) makes it stale
        same_mapping = all(slsr.manifest.get(k) == v for k, v in mapping.items())
        if same_mapping and slsr.manifest.get("roadmap_config") == config.to_dict():
            return slsr
    slsr = build_slsr(mapping_path(models, member), ds, config=config, device=device)
    slsr.save(path)
    return slsr


def slsr_files(paths: Sequence[str | Path]) -> list[Path]:
    """S-LSR files from a mix of files and folders (a folder gives its ``*.slsr`` files,
    sorted by name)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob(f"*{SLSR_SUFFIX}"))
            if not found:
                raise ConfigError(f"no *{SLSR_SUFFIX} files in {p}", "slsr")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise ConfigError(f"no S-LSR file or folder at {p}", "slsr")
    return out
