"""Training throughput of the mapping module per image size, on the device it runs on.

``enslsr bench train --json`` renders a small stacking dataset at each size (64, 128 and
256 px by default), builds the mapping module ``--arch auto`` would train at that size
(:func:`worker.model.model_for_size`: the conv VAE below 128 px, the residual VAE from
128), and times full training steps of :mod:`worker.train` (forward pass on both images of
each tuple, the loss of the LSR papers, backward pass, Adam step) after ``warmup``
untimed steps. Throughput is training images per second (two per tuple).

Sizes are those a dataset renders (16 to 512 px, :func:`tasks.render.check_size`) and the
chosen mapping module takes (as ``enslsr data --size`` is checked); ``steps`` and
``warmup`` are at most :data:`MAX_STEPS` each and ``batch_size`` at most
:data:`MAX_BATCH`: the bench times a few hundred steps, not a training run.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Sequence

import numpy as np
import torch

from enslsr.errors import ConfigError, check_int
from enslsr.tasks import dataset as D
from enslsr.tasks.render import check_size
from enslsr.worker.model import VAE, model_for_size, resolve_device
from enslsr.worker.train import TrainConfig, batch_pair, loss_terms, shrunk_images

SIZES = (64, 128, 256)
MAX_STEPS = 1000  # timed steps, and untimed warmup steps, per size
MAX_BATCH = 1024  # tuples per step (the dataset rendered holds as many)


def check_sizes(sizes: Sequence[int], arch: str = "auto") -> None:
    """Refuse, before anything is rendered, a size no dataset or mapping module takes."""
    for s in sizes:
        try:
            model_for_size(check_size(s), arch)
        except ConfigError as e:
            raise ConfigError(f"sizes {s!r}: {e}", "sizes") from None


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def time_size(
    size: int,
    dev: torch.device,
    *,
    steps: int,
    warmup: int,
    batch_size: int,
    seed: int,
    arch: str = "auto",
) -> dict:
    """Train ``warmup + steps`` steps at ``size`` px; the timed steps' throughput."""
    cfg = TrainConfig(batch_size=batch_size, model=model_for_size(size, arch))
    ds = D.generate("stacking", batch_size, 2, seed=seed, size=size)
    torch.manual_seed(seed)
    model = VAE(cfg.model).to(dev).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    images = torch.as_tensor(ds.observations).to(dev)
    i, j = torch.as_tensor(ds.i).to(dev), torch.as_tensor(ds.j).to(dev)
    a = torch.as_tensor(ds.a).to(dev)
    small = shrunk_images(model, images)  # pooled once, as train_member does
    elapsed = 0.0
    for step in range(warmup + steps):
        _sync(dev)
        t0 = time.perf_counter()
        x1, x2 = batch_pair(images, small, i, j)
        recon, kl, contrast, _, _ = loss_terms(
            model, x1, x2, a, 1.0, cfg.contrast_on, shrunk=small is not None
        )
        loss = cfg.recon_scale * recon + cfg.beta_max * kl + cfg.gamma * contrast
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(dev)
        if step >= warmup:
            elapsed += time.perf_counter() - t0
    n_images = 2 * batch_size * steps
    return {
        "size": int(size),
        "arch": cfg.model.arch,
        "input_size": int(cfg.model.input_size),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "batch_size": int(batch_size),
        "steps": int(steps),
        "step_ms": round(1e3 * elapsed / steps, 1),
        "images_per_s": round(n_images / elapsed, 1),
        "finite_loss": bool(np.isfinite(loss.item())),
    }


def run_bench(
    sizes: Sequence[int] = SIZES,
    *,
    steps: int = 5,
    warmup: int = 1,
    batch_size: int | None = None,
    device: str = "auto",
    seed: int = 0,
    arch: str = "auto",
) -> dict:
    """Training throughput at each size on ``device`` (auto: cuda when torch sees one).
    ``batch_size`` (tuples per step) defaults to 64 on a GPU and 4 on the CPU, where a
    step of 64 tuples at 256 px takes minutes (about 2 s per tuple on one core)."""
    check_sizes(sizes, arch)
    dev = resolve_device(device)
    if batch_size is None:
        batch_size = 64 if dev.type == "cuda" else 4
    for name, value, lo, hi in (
        ("steps", steps, 1, MAX_STEPS),
        ("warmup", warmup, 0, MAX_STEPS),
        ("batch_size", batch_size, 2, MAX_BATCH),
    ):
        check_int(name, value, lo, hi, " (a benchmark)")
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else platform.processor()
    rows = [
        time_size(s, dev, steps=steps, warmup=warmup, batch_size=batch_size, seed=seed, arch=arch)
        for s in sizes
    ]
    return {
        "bench": "train",
        "device": dev.type,
        "device_name": name or platform.machine(),
        "cuda_available": bool(torch.cuda.is_available()),
        "torch": torch.__version__,
        "threads": int(torch.get_num_threads()),
        "results": rows,
    }
