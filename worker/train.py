"""Training one mapping module: VAE loss + the LSR contrastive action term.

Loss per tuple batch, as in the LSR papers: reconstruction (half the summed squared error per
image) + beta * KL (beta annealed 0 -> beta_max over the first ``beta_warmup`` of training)
+ gamma * contrastive, where a = 0 pairs are pulled together (L1 distance of the two
latent samples) and a = 1 pairs pushed beyond the minimum distance d_m (hinge). d_m grows by
``dm_step`` every ``dm_every`` epochs while the epoch's gap (smallest action-pair distance
minus largest no-action-pair distance) is not positive. Each member trains on its own
random ``subset`` of the tuples with its own seed; the rest is its validation split.
"""

from __future__ import annotations

import hashlib
import math
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from enslsr.errors import ArtifactError, ConfigError, check_int
from enslsr.seeding import check_seed, make_rng
from enslsr.tasks.dataset import Dataset
from enslsr.worker import artifact
from enslsr.worker.model import VAE, ModelConfig, resolve_device, to_tensor


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of one member's training, each with a default sized for 2 CPU cores."""

    epochs: int | None = None  # passes over the tuples; None: about ``steps`` optimizer steps
    steps: int = 2400  # training budget used when epochs is None (71 epochs at 2125 tuples)
    batch_size: int = 64  # tuples per step (two images each)
    lr: float = 1e-3  # Adam learning rate
    lr_drop_at: float = 0.75  # fraction of training after which the rate is divided by 10
    beta_max: float = 0.05  # final KL weight (0.5 let the KL squeeze states together)
    beta_warmup: float = 0.4  # fraction of training over which beta rises from 0
    gamma: float = 25.0  # weight of the contrastive action term
    recon_scale: float = 1.0  # weight of the reconstruction term
    dm_step: float = 0.1  # growth of the minimum action distance d_m
    dm_every: int = 1  # epochs between d_m updates
    subset: float = 0.85  # fraction of tuples this member trains on
    contrast_on: str = "z"  # latent samples ("z", as the LSR code) or means ("mu") contrasted
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        for name, lo in (("epochs", 1), ("steps", 1), ("batch_size", 2), ("dm_every", 1)):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), lo)
        floats = ("lr", "gamma", "beta_max", "beta_warmup", "recon_scale", "dm_step", "subset")
        for name in floats:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{name} must be a finite number, got {v!r}", name)
        if not 0.0 < self.subset <= 1.0:
            raise ConfigError(f"subset must be in (0, 1], got {self.subset}", "subset")
        if self.contrast_on not in ("mu", "z"):
            raise ConfigError(
                f"contrast_on must be 'mu' or 'z', got {self.contrast_on!r}", "contrast_on"
            )
        for name, value in (("lr", self.lr), ("gamma", self.gamma), ("beta_max", self.beta_max)):
            if value < 0 or (name == "lr" and value == 0):
                raise ConfigError(
                    f"{name} must be {'> 0' if name == 'lr' else '>= 0'}, got {value}", name
                )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        return cls(model=ModelConfig(**d.pop("model")), **d)


def member_seed(seed: int, member: int) -> int:
    """A member's own seed, derived from the ensemble seed and its index."""
    entropy = [check_seed(seed), check_int("member", member, 0)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def split_tuples(n_tuples: int, subset: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) tuple indices: a random ``subset`` fraction and the rest."""
    perm = make_rng(seed).permutation(n_tuples)
    k = max(1, int(round(subset * n_tuples)))
    return np.sort(perm[:k]), np.sort(perm[k:])


def loss_terms(model: VAE, x1, x2, a, dm: float, contrast_on: str = "mu", shrunk: bool = False):
    """Per-batch mean of the reconstruction, KL and contrastive terms, and pair distances.
    ``shrunk``: the images are already pooled to the network's input size
    (:func:`shrunk_images`)."""
    x = torch.cat([x1, x2])
    xh, mu, logvar, z = model(x, shrunk=shrunk)
    n = x.shape[0]
    recon = 0.5 * F.mse_loss(xh, x if shrunk else model.shrink(x), reduction="sum") / n
    kl = -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp()) / n
    z1, z2 = (mu if contrast_on == "mu" else z).chunk(2)
    dist = (z1 - z2).abs().sum(dim=1)
    act = a.bool()
    contrast = torch.where(act, F.relu(dm - dist), dist).mean()
    return recon, kl, contrast, dist.detach(), act


def shrunk_images(model: VAE, images: torch.Tensor, chunk: int = 512) -> torch.Tensor | None:
    """The dataset's uint8 (N, H, W, 3) images pooled once to the network's input size, as
    float (N, h, w, 3) (a batch of them, permuted, is what :func:`to_tensor` and
    :meth:`VAE.shrink` make of the same images, value for value and in the same memory
    layout); None where the network sees the full size (nothing to pool). Pooling every
    batch anew (twice: the input and the reconstruction target) was about a tenth of a
    training step."""
    if model.pool == 1:
        return None
    with torch.no_grad():
        parts = [
            model.shrink(to_tensor(images[k : k + chunk])).permute(0, 2, 3, 1)
            for k in range(0, len(images), chunk)
        ]
    return torch.cat(parts).contiguous()


def batch_pair(images: torch.Tensor, small: torch.Tensor | None, i, j):
    """The network's inputs (N, 3, h, w) for tuples' first (``i``) and second (``j``)
    images: from the pooled copy ``small`` (:func:`shrunk_images`) where there is one."""
    if small is not None:
        return small[i].permute(0, 3, 1, 2), small[j].permute(0, 3, 1, 2)
    return to_tensor(images[i]), to_tensor(images[j])


def resolve_epochs(cfg: TrainConfig, n_train: int) -> TrainConfig:
    """Fix ``epochs`` from the step budget when it was left to the default."""
    if cfg.epochs is not None:
        return cfg
    per_epoch = -(-n_train // cfg.batch_size)
    return replace(cfg, epochs=max(1, round(cfg.steps / per_epoch)))


def _beta(cfg: TrainConfig, epoch: int) -> float:
    warm = max(cfg.beta_warmup * cfg.epochs, 1e-9)
    return cfg.beta_max * min(1.0, epoch / warm)


def train_member(
    ds: Dataset,
    out: str | Path,
    *,
    member: int,
    seed: int,
    cfg: TrainConfig = TrainConfig(),
    progress: bool = True,
    max_epochs_this_call: int | None = None,
    device: str = "cpu",
) -> Path:
    """Train (or resume) one member into ``out``; return the path of its ``mapping.pt``.

    A checkpoint is written after every epoch, so an interrupted run resumes where it
    stopped (on any device). ``max_epochs_this_call`` stops early on purpose (tests of
    resuming). ``device``: ``cpu``, ``cuda`` or ``auto`` (see :func:`resolve_device`).
    """
    dev = resolve_device(device)
    out = Path(out)
    final = out / "mapping.pt"
    mseed, train_idx, val_idx, cfg = _run_of(ds, member, seed, cfg)
    if final.exists():
        _check_done(final, ds, cfg, mseed)
        return final
    if ds.observations.shape[1] != cfg.model.image_size:
        raise ConfigError(
            f"dataset images are {ds.observations.shape[1]} px but the model "
            f"expects {cfg.model.image_size}"
        )
    torch.manual_seed(mseed)
    model = VAE(cfg.model).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    state = {"epoch": 0, "dm": 0.0, "elapsed": 0.0, "history": []}
    ckpt = out / "checkpoint.pt"
    if ckpt.exists():
        state = _resume(ckpt, ds, cfg, mseed, model, opt)
    images = torch.as_tensor(ds.observations).to(dev)  # uint8, one copy on the device
    small = shrunk_images(model, images)  # pooled once (None: the network sees full size)
    i_all, j_all = torch.as_tensor(ds.i).to(dev), torch.as_tensor(ds.j).to(dev)
    a_all = torch.as_tensor(ds.a).to(dev)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs, initial=state["epoch"], desc=f"member {member}", unit="ep")
    gen = torch.Generator().manual_seed(mseed)
    w_recon = cfg.recon_scale
    done_now = 0
    while state["epoch"] < cfg.epochs:
        if max_epochs_this_call is not None and done_now >= max_epochs_this_call:
            break
        t0 = time.perf_counter()
        epoch = state["epoch"]
        for g in opt.param_groups:
            g["lr"] = cfg.lr * (0.1 if epoch >= cfg.lr_drop_at * cfg.epochs else 1.0)
        beta = _beta(cfg, epoch)
        gen.manual_seed(mseed + 7919 * (epoch + 1))  # resumable: the order depends on the epoch
        torch.manual_seed(mseed + 104729 * (epoch + 1))
        order = torch.as_tensor(train_idx)[torch.randperm(len(train_idx), generator=gen)].to(dev)
        sums = np.zeros(3)
        min_act, max_noact = np.inf, -np.inf
        model.train()
        for b in range(0, len(order), cfg.batch_size):
            idx = order[b : b + cfg.batch_size]
            x1, x2 = batch_pair(images, small, i_all[idx], j_all[idx])
            recon, kl, contrast, dist, act = loss_terms(
                model, x1, x2, a_all[idx], state["dm"], cfg.contrast_on, shrunk=small is not None
            )
            loss = w_recon * recon + beta * kl + cfg.gamma * contrast
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sums += len(idx) * np.array([recon.item(), kl.item(), contrast.item()])
            if act.any():
                min_act = min(min_act, dist[act].min().item())
            if (~act).any():
                max_noact = max(max_noact, dist[~act].max().item())
        gap = min_act - max_noact
        if gap <= 0 and (epoch + 1) % cfg.dm_every == 0:
            state["dm"] += cfg.dm_step
        rec, kl_, con = (sums / len(order)).tolist()
        state["history"].append(
            {
                "epoch": epoch + 1,
                "recon": rec,
                "kl": kl_,
                "contrast": con,
                "dm": state["dm"],
                "gap": gap,
                "beta": beta,
            }
        )
        state["epoch"] = epoch + 1
        state["elapsed"] += time.perf_counter() - t0
        done_now += 1
        _checkpoint(ckpt, ds, cfg, mseed, model, opt, state)
        if bar is not None:
            bar.set_postfix(
                recon=f"{rec:.1f}",
                kl=f"{kl_:.1f}",
                contrast=f"{con:.3f}",
                dm=f"{state['dm']:.1f}",
                gap=f"{gap:.2f}",
            )
            bar.update(1)
    if bar is not None:
        bar.close()
    if state["epoch"] < cfg.epochs:
        return ckpt
    manifest = {
        "member": int(member),
        "seed": int(seed),
        "member_seed": mseed,
        "task": ds.name,
        "action": ds.action.to_dict(),
        "directed": ds.directed,
        "dataset_fingerprint": ds.fingerprint,
        "config": cfg.to_dict(),
        "train_tuples": int(len(train_idx)),
        "validation_tuples": int(len(val_idx)),
        # wall-clock time differs between two runs of one seed; the digest of the weights
        # does not, so it is what shows a rerun reproduced a member
        "training_time_s": round(state["elapsed"], 2),
        "weights_sha256": weights_digest(model.state_dict()),
        "trained_on": trained_on(dev),
        "final": state["history"][-1],
        "validation": validation_loss(model, ds, val_idx, state["dm"], cfg.contrast_on),
    }
    artifact.write(
        final,
        "mapping",
        {
            "manifest": manifest,
            "state_dict": _cpu(model.state_dict(), dev),
            "history": state["history"],
        },
    )
    ckpt.unlink(missing_ok=True)
    return final


def weights_digest(state_dict: dict) -> str:
    """SHA-256 of a state dict's names, dtypes, shapes and bytes (in name order): equal
    exactly when the weights are bit for bit the same."""
    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


@torch.no_grad()
def validation_loss(
    model: VAE, ds: Dataset, idx: np.ndarray, dm: float, contrast_on: str = "mu"
) -> dict:
    """Mean loss terms on the member's held-back tuples (latent means, no sampling)."""
    if len(idx) == 0:
        return {}
    model.eval()
    dev = model.device
    images = torch.as_tensor(ds.observations)
    x1 = to_tensor(images[torch.as_tensor(ds.i[idx])].to(dev))
    x2 = to_tensor(images[torch.as_tensor(ds.j[idx])].to(dev))
    recon, kl, contrast, _, _ = loss_terms(
        model, x1, x2, torch.as_tensor(ds.a[idx]).to(dev), dm, contrast_on
    )
    return {"recon": recon.item(), "kl": kl.item(), "contrast": contrast.item()}


def _cpu(obj, dev: torch.device):
    """Tensors (in nested dicts and lists) trained on ``dev`` moved to the CPU, so
    artifacts load anywhere; a CPU run's objects are passed through as they are."""
    if dev.type == "cpu":
        return obj
    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: _cpu(v, dev) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_cpu(v, dev) for v in obj)
    return obj


def _checkpoint(path, ds, cfg, mseed, model, opt, state) -> None:
    artifact.write(
        path,
        "checkpoint",
        {
            "dataset_fingerprint": ds.fingerprint,
            "config": cfg.to_dict(),
            "member_seed": mseed,
            "state_dict": _cpu(model.state_dict(), model.device),
            "optimizer": _cpu(opt.state_dict(), model.device),
            "state": state,
        },
    )


def _check_same_run(path, record: dict, ds, cfg, mseed) -> None:
    """Refuse a checkpoint or finished member made from other data, config or seed."""
    if record["dataset_fingerprint"] != ds.fingerprint:
        raise ArtifactError(
            f"{path} was trained on dataset {record['dataset_fingerprint']}, not "
            f"{ds.fingerprint}; delete it or use its dataset"
        )
    if record["config"] != cfg.to_dict() or record["member_seed"] != mseed:
        raise ArtifactError(
            f"{path} was made with another configuration or seed; delete it to train again"
        )


def trained_on(device) -> dict:
    """What a member was trained with, beside its seed: the same seed gives bit-identical
    weights on one machine, but torch picks its CPU kernels by instruction set, and
    thousands of steps amplify their floating-point differences, so members trained on
    another CPU (or torch) can differ. Recorded, not checked."""
    return {
        "torch": str(torch.__version__),
        "device": str(device),
        "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "threads": int(torch.get_num_threads()),
        "machine": platform.machine(),
        "cpu": _cpu_model(),
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _run_of(ds: Dataset, member: int, seed: int, cfg: TrainConfig):
    """(member seed, train indices, validation indices, cfg with its epochs resolved): what
    identifies one member's run."""
    mseed = member_seed(seed, member)
    train_idx, val_idx = split_tuples(ds.n_tuples, cfg.subset, mseed)
    return mseed, train_idx, val_idx, resolve_epochs(cfg, len(train_idx))


def is_trained(ds: Dataset, out: str | Path, *, member: int, seed: int, cfg: TrainConfig) -> bool:
    """Whether ``out`` holds this member's finished ``mapping.pt`` for exactly this run
    (dataset, settings, seed): :func:`train_member` would then return it untouched."""
    final = Path(out) / "mapping.pt"
    if not final.exists():
        return False
    mseed, _, _, cfg = _run_of(ds, member, seed, cfg)
    try:
        _check_done(final, ds, cfg, mseed)
    except ArtifactError:
        return False
    return True


def _check_done(path, ds, cfg, mseed) -> None:
    _check_same_run(path, artifact.read(path, "mapping")["manifest"], ds, cfg, mseed)


def _resume(path, ds, cfg, mseed, model, opt) -> dict:
    ck = artifact.read(path, "checkpoint")
    _check_same_run(path, ck, ds, cfg, mseed)
    model.load_state_dict(ck["state_dict"])
    opt.load_state_dict(ck["optimizer"])
    return ck["state"]
