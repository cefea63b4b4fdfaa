"""One ensemble member, an S-LSR: a mapping module plus its latent space roadmap.

``build_slsr`` encodes every dataset observation with the trained encoder (latent means),
builds the roadmap from the action tuples and returns the member; ``SLSR.plan`` encodes a
start and a goal image, finds all shortest paths between their nearest nodes and decodes
the latent plan into images. Artifacts are checksummed and loaded weights-only.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from enslsr.errors import ArtifactError, InputError
from enslsr.plan import Plan, float_image_to_uint8, image_kind
from enslsr.tasks.dataset import Dataset
from enslsr.worker import artifact
from enslsr.worker.model import VAE, ModelConfig, resolve_device, to_tensor
from enslsr.worker.planner import plan_paths
from enslsr.worker.roadmap import Roadmap, RoadmapConfig, build_roadmap
from enslsr.worker.train import TrainConfig

ENCODE_BATCH = 512


def read_manifest(path: str | Path) -> dict:
    """The manifest of an S-LSR artifact (checked like a full load, weights not built)."""
    return artifact.read(path, "slsr").get("manifest", {})


def load_mapping(path: str | Path, device: str = "cpu") -> tuple[VAE, dict]:
    """A trained mapping module (on ``device``) and its manifest, from ``mapping.pt``."""
    data = artifact.read(path, "mapping")
    return _model_from(data, path, device), data["manifest"]


def _model_from(data: dict, path, device: str = "cpu") -> VAE:
    dev = resolve_device(device)
    try:
        cfg = TrainConfig.from_dict(data["manifest"]["config"]).model
        model = VAE(cfg)
        model.load_state_dict(data["state_dict"])
    except (KeyError, TypeError, RuntimeError) as e:
        raise ArtifactError(f"{path}: the weights do not fit the recorded model ({e})") from e
    model.eval()
    return model.to(dev)


class SLSR:
    """A single Latent Space Roadmap system {xi, G, omega}."""

    def __init__(
        self, model: VAE, roadmap: Roadmap, manifest: dict, node_images: np.ndarray | None = None
    ) -> None:
        self.model = model
        self.roadmap = roadmap
        self.manifest = manifest
        self.node_images = node_images  # (nodes, S, S, 3) uint8: a real observation per node

    @property
    def cfg(self) -> ModelConfig:
        return self.model.cfg

    @property
    def fingerprint(self) -> str:
        return self.manifest["dataset_fingerprint"]

    @cached_property
    def mapping_key(self) -> str:
        """Identifies the mapping module's weights: S-LSRs built from one mapping module (the
        paper's c_max variants) have the same key and encode every image identically. The
        recorded mapping id and a digest of the weights, computed once."""
        h = hashlib.sha1()
        for name, t in sorted(self.model.state_dict().items()):
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
        return f"{self.manifest.get('mapping_id', '')}:{h.hexdigest()[:16]}"

    def check_images(self, images: np.ndarray, what: str = "image") -> np.ndarray:
        """Validate a batch (N, S, S, 3) or a single (S, S, 3) RGB image, uint8 or float in
        [0, 1] (taken to uint8 as the wire does, so both paths plan the same bytes); return
        a non-empty uint8 batch."""
        arr = orig = np.asarray(images)
        if arr.ndim == 3:
            arr = arr[None]
        s = self.cfg.image_size
        if arr.dtype != np.uint8 and arr.dtype not in (np.float32, np.float64):
            raise InputError(
                f"{what} must be uint8 RGB (or float32/float64 in [0, 1], as on the wire), "
                f"got {arr.dtype}"
            )
        if arr.ndim != 4 or arr.shape[1:] != (s, s, 3):
            raise InputError(f"{what} must have shape ({s}, {s}, 3), got {orig.shape}")
        if not len(arr):
            raise InputError(f"{what}: an empty batch")
        return float_image_to_uint8(arr, what) if arr.dtype.kind == "f" else arr

    def _one_image(self, image: np.ndarray, what: str) -> np.ndarray:
        """One checked (S, S, 3) uint8 image; a batch of several is refused, not cut."""
        arr = self.check_images(image, what)
        if len(arr) != 1:
            s = self.cfg.image_size
            raise InputError(
                f"{what} must be one image of shape ({s}, {s}, 3), got {np.shape(image)}"
            )
        return arr[0]

    @torch.no_grad()
    def encode(self, images: np.ndarray) -> np.ndarray:
        """Latent means (N, d) float32 of uint8 images (N, S, S, 3)."""
        arr = self.check_images(images)
        dev = self.model.device
        out = [
            self.model.encode(to_tensor(torch.as_tensor(arr[k : k + ENCODE_BATCH]).to(dev)))[0]
            for k in range(0, len(arr), ENCODE_BATCH)
        ]
        return torch.cat(out).cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def decode(self, z: np.ndarray) -> np.ndarray:
        """uint8 images (N, S, S, 3) of latent codes ``z`` (N, d), finite."""
        z = np.asarray(z, np.float32)
        d = self.model.cfg.latent_dim
        if z.ndim != 2 or z.shape[1] != d or not len(z):
            raise InputError(f"latents must have shape (N, {d}) with N >= 1, got {z.shape}")
        if not np.isfinite(z).all():
            raise InputError("latents hold NaN or infinite values")
        x = self.model.decode(torch.as_tensor(z).to(self.model.device))
        if self.model.pool > 1:  # back to the dataset's image size for display
            x = torch.nn.functional.interpolate(x, scale_factor=self.model.pool, mode="bilinear")
        return (x.permute(0, 2, 3, 1).clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)

    @property
    def grid_actions(self) -> bool:
        """Whether this member's actions are grid cells (its manifest's action spec): its
        plans are then distinct in the cells they pick and place, not only within the
        tolerance."""
        spec = (self.manifest or {}).get("action")
        return isinstance(spec, dict) and spec.get("kind") == "grid"

    def plan_latent(self, z_start, z_goal, *, max_plans: int = 100) -> list[Plan]:
        return plan_paths(
            self.roadmap, z_start, z_goal, max_plans=max_plans, cells=self.grid_actions
        )

    def plan(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        *,
        images: bool | str = "both",
        max_plans: int = 100,
        codes: LatentCodes | None = None,
    ) -> list[Plan]:
        """All shortest visual action plans from ``start`` to ``goal`` ([] when there is
        none), with the images ``images`` asks for (see :meth:`render`). With ``codes``
        the two images are encoded once for every S-LSR sharing this one's mapping module."""
        pair = np.stack([self._one_image(start, "start"), self._one_image(goal, "goal")])
        z = codes.encode(self, pair) if codes is not None else self.encode(pair)
        return self.render(self.plan_latent(z[0], z[1], max_plans=max_plans), images)

    def render(self, plans: list[Plan], images: bool | str = "both") -> list[Plan]:
        """The plans with their images: ``decoded`` (the decoder's image of each node's
        centroid), ``observed`` (each node's stored real observation), ``both`` or
        ``none``; True means both, False none."""
        kind = image_kind(images)
        if kind == "none":
            return plans
        out = []
        for p in plans:
            dec = self.decode(p.latents) if kind in ("decoded", "both") else None
            obs = None
            if kind in ("observed", "both") and self.node_images is not None:
                obs = self.node_images[list(p.nodes)]
            out.append(p.with_images(dec, obs))
        return out

    def save(self, path: str | Path) -> Path:
        state = self.model.state_dict()
        if self.model.device.type != "cpu":
            state = {k: v.cpu() for k, v in state.items()}
        return artifact.write(
            path,
            "slsr",
            {
                "manifest": self.manifest,
                "state_dict": state,
                "roadmap": {
                    k: (torch.as_tensor(v) if isinstance(v, np.ndarray) else v)
                    for k, v in self.roadmap.to_arrays().items()
                },
                **(
                    {"node_images": torch.as_tensor(self.node_images)}
                    if self.node_images is not None
                    else {}
                ),
            },
        )

    @classmethod
    def load(
        cls, path: str | Path, *, dataset_fingerprint: str | None = None, device: str = "cpu"
    ) -> SLSR:
        """Load an S-LSR (its encoder and decoder on ``device``); with
        ``dataset_fingerprint`` refuse one built on other data."""
        data = artifact.read(path, "slsr")
        manifest = data.get("manifest", {})
        if dataset_fingerprint is not None and manifest.get("dataset_fingerprint") != (
            dataset_fingerprint
        ):
            raise ArtifactError(
                f"{path} was built on dataset {manifest.get('dataset_fingerprint')}"
                f", not on {dataset_fingerprint}"
            )
        try:
            arrays = {
                k: (v.numpy() if isinstance(v, torch.Tensor) else v)
                for k, v in data["roadmap"].items()
            }
            roadmap = Roadmap.from_arrays(arrays)
        except (KeyError, ValueError, TypeError) as e:
            raise ArtifactError(f"{path}: malformed roadmap ({e})") from e
        model = _model_from(data, path, device)
        node_images = data.get("node_images")
        if node_images is not None:
            node_images = node_images.numpy()
            s = model.cfg.image_size
            if node_images.dtype != np.uint8 or node_images.shape != (
                len(roadmap.centroids),
                s,
                s,
                3,
            ):
                raise ArtifactError(f"{path}: node images do not fit the roadmap")
        return cls(model, roadmap, manifest, node_images)


class LatentCodes:
    """The latent codes of recent queries, shared by the S-LSRs of one process: S-LSRs with
    the same mapping module (:attr:`SLSR.mapping_key`) encode a query's images once. Safe
    across threads: members planning the same query at once wait for the first one's
    encode instead of repeating it. Keyed by the images' bytes; ``size`` queries kept."""

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self.hits = 0
        self._codes: OrderedDict[tuple[str, bytes], np.ndarray] = OrderedDict()
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()

    def encode(self, slsr: SLSR, images: np.ndarray) -> np.ndarray:
        """``slsr.encode(images)``, computed once per mapping module and image content."""
        arr = np.ascontiguousarray(images)
        mk = slsr.mapping_key
        key = (mk, hashlib.sha1(arr.tobytes() + repr(arr.shape).encode()).digest())
        with self._guard:
            lock = self._locks.setdefault(mk, threading.Lock())
        with lock:  # one encode per mapping module at a time; the others find its result
            with self._guard:
                z = self._codes.get(key)
            if z is not None:
                self.hits += 1
                return z.copy()
            z = slsr.encode(arr)
            with self._guard:
                self._codes[key] = z
                while len(self._codes) > self.size:
                    self._codes.popitem(last=False)
            return z.copy()


def share_mappings(slsrs: Sequence[SLSR]) -> int:
    """Let S-LSRs built from one mapping module hold one copy of its weights (same
    :attr:`SLSR.mapping_key`); returns how many copies were dropped."""
    first: dict[str, VAE] = {}
    dropped = 0
    for s in slsrs:
        model = first.setdefault(s.mapping_key, s.model)
        if model is not s.model:
            s.model, dropped = model, dropped + 1
    return dropped


def nearest_members(roadmap: Roadmap, latents: np.ndarray) -> np.ndarray:
    """For each node, the observation of its composition nearest to its centroid (L1, the
    roadmap's metric): the real image that shows the node to a person."""
    out = np.empty(len(roadmap.centroids), dtype=np.int64)
    for k, comp in enumerate(roadmap.compositions):
        d = np.abs(latents[comp] - roadmap.centroids[k]).sum(axis=1)
        out[k] = comp[int(np.argmin(d))]
    return out


def roadmap_digest(roadmap: Roadmap, node_images: np.ndarray | None) -> str:
    """SHA-256 of a roadmap's serialised arrays and settings and of its node images (in
    key order): equal exactly when two builds gave the same roadmap. With the mapping's
    ``weights_sha256`` it tells two S-LSRs apart by content, whatever their files' recorded
    training times."""
    h = hashlib.sha256()
    items = dict(roadmap.to_arrays())
    if node_images is not None:
        items["node_images"] = node_images
    for key in sorted(items):
        v = items[key]
        if isinstance(v, np.ndarray):
            v = np.ascontiguousarray(v)
            h.update(f"{key}|{v.dtype}|{v.shape}|".encode() + v.tobytes())
        else:
            h.update(f"{key}|{v!r}|".encode())
    return h.hexdigest()


def build_slsr(
    mapping_path: str | Path,
    ds: Dataset,
    *,
    config: RoadmapConfig | None = None,
    device: str = "cpu",
) -> SLSR:
    """Build the S-LSR of one mapping module on all of the dataset's tuples (encoded on
    ``device``). Edges are composed only for pick-and-place actions; an undirected
    roadmap walks an edge back the way the dataset's action spec says."""
    config = RoadmapConfig() if config is None else config
    model, manifest = load_mapping(mapping_path, device)
    if manifest["dataset_fingerprint"] != ds.fingerprint:
        raise ArtifactError(
            f"{mapping_path} was trained on dataset "
            f"{manifest['dataset_fingerprint']}, not on {ds.fingerprint}"
        )
    member = SLSR(model, None, dict(manifest))  # type: ignore[arg-type]
    latents = member.encode(ds.observations)
    act = ds.a.astype(bool)
    pairs = np.stack([ds.i[act], ds.j[act]], axis=1)
    spec = ds.action
    member.roadmap = build_roadmap(
        latents,
        np.arange(len(latents), dtype=np.int64),
        pairs,
        ds.u[act],
        directed=ds.directed,
        config=config,
        same_pairs=np.stack([ds.i[~act], ds.j[~act]], axis=1),
        pick_place=spec.pick_place,
        reverse=spec.reverse or "none",
    )
    member.node_images = ds.observations[nearest_members(member.roadmap, latents)]
    member.manifest.update(
        {
            "cmax": int(config.cmax),
            "min_node_size": int(config.min_node_size),
            "roadmap_config": config.to_dict(),
            "nodes": len(member.roadmap.centroids),
            "edges": int(len(member.roadmap.edges)),
            "threshold": float(member.roadmap.threshold),
            "task": ds.name,
            "action": spec.to_dict(),
            "directed": ds.directed,
            "mapping_id": f"{manifest['dataset_fingerprint'][:8]}-"
            f"m{manifest['member']:02d}-s{manifest['member_seed']}",
        }
    )
    if ds.task is not None:  # how its data looked: a simulation can render alike anywhere
        member.manifest["render"] = dict(ds.task.render_params)
    member.manifest["roadmap_sha256"] = roadmap_digest(member.roadmap, member.node_images)
    return member
