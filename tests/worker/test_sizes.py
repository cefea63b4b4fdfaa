"""Image sizes 64/128/256 (the residual VAE from 128 px), --device, and bench train (CPU)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from enslsr.cli import main as cli_main
from enslsr.errors import ConfigError
from enslsr.tasks import dataset as D
from enslsr.worker.model import VAE, ModelConfig, model_for_size, resolve_device, to_tensor
from enslsr.worker.slsr import build_slsr
from enslsr.worker.train import TrainConfig, train_member


@pytest.mark.parametrize(("size", "arch"), [(64, "conv"), (128, "resnet"), (256, "resnet")])
def test_model_for_size_picks_the_shape_and_round_trips(size, arch):
    cfg = model_for_size(size, width=2, hidden=16)
    assert cfg.arch == arch and cfg.image_size == size
    if arch == "resnet":
        assert cfg.input_size == size and cfg.dropout == pytest.approx(0.3)
    tc = TrainConfig(model=cfg)
    assert TrainConfig.from_dict(tc.to_dict()) == tc
    torch.manual_seed(0)
    model = VAE(cfg).eval()
    x = to_tensor(torch.randint(0, 256, (2, size, size, 3), dtype=torch.uint8))
    with torch.no_grad():
        mu, _ = model.encode(x)
        out = model.decode(mu)
    assert mu.shape == (2, cfg.latent_dim)
    assert out.shape == (2, 3, cfg.input_size, cfg.input_size)
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0


def test_resnet_is_deeper_than_conv():
    conv = VAE(ModelConfig(image_size=128, input_size=128, width=4))
    res = VAE(model_for_size(128, width=4))
    n_conv = sum(isinstance(m, torch.nn.Conv2d) for m in conv.encoder.modules())
    n_res = sum(isinstance(m, torch.nn.Conv2d) for m in res.encoder.modules())
    assert n_res > 2 * n_conv - 1


def test_conv_records_stay_as_before():
    assert "arch" not in ModelConfig().to_dict() and "dropout" not in ModelConfig().to_dict()


def test_resnet_needs_a_power_of_two():
    with pytest.raises(ConfigError, match="power of two"):
        ModelConfig(image_size=96, input_size=96, arch="resnet")


def test_devices():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda")
    with pytest.raises(ConfigError, match="device must be one of"):
        resolve_device("tpu")


def test_train_and_build_at_128_px(tmp_path):
    ds = D.generate("stacking", 12, 2, seed=0, size=128)
    cfg = TrainConfig(epochs=1, batch_size=8, model=model_for_size(128, width=2, hidden=16))
    path = train_member(ds, tmp_path / "m", member=0, seed=0, cfg=cfg, progress=False)
    D.save(ds, tmp_path / "d")
    slsr = build_slsr(path, D.load(tmp_path / "d"), device="cpu")
    z = slsr.encode(ds.observations[:3])
    assert z.shape == (3, 12) and np.isfinite(z).all()
    assert slsr.decode(z).shape == (3, 128, 128, 3)
    assert slsr.model.cfg.arch == "resnet"


def test_train_on_a_missing_cuda_says_so(tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is visible")
    D.save(D.generate("stacking", 6, 2, seed=0, size=32), tmp_path / "d")
    argv = ["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--epochs", "1"]
    assert cli_main([*argv, "--width", "2", "--quiet", "--device", "cuda"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--device" in err and "CUDA" in err


def test_bench_train_reports_images_per_second(capsys):
    argv = ["bench", "train", "--json", "--sizes", "64", "128", "--steps", "1", "--warmup", "0"]
    assert cli_main([*argv, "--batch-size", "2", "--device", "cpu", "--threads", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["bench"] == "train" and res["device"] == "cpu"
    assert [r["size"] for r in res["results"]] == [64, 128]
    assert [r["arch"] for r in res["results"]] == ["conv", "resnet"]
    for r in res["results"]:
        assert r["images_per_s"] > 0 and r["finite_loss"] and r["parameters"] > 0
