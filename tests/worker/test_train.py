"""Training one member: determinism, member subsets, resuming, refusals, the loss terms."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from enslsr.errors import ArtifactError, ConfigError
from enslsr.tasks import dataset as D
from enslsr.worker import artifact
from enslsr.worker.model import VAE, ModelConfig, to_tensor
from enslsr.worker.train import (
    TrainConfig,
    loss_terms,
    member_seed,
    split_tuples,
    train_member,
    weights_digest,
)

SIZE = 32
MODEL = ModelConfig(image_size=SIZE, width=4, hidden=32)
CFG = TrainConfig(epochs=2, batch_size=16, model=MODEL)


def train(ds, out, *, member=0, seed=0, cfg=CFG, **kw):
    return train_member(ds, out, member=member, seed=seed, cfg=cfg, progress=False, **kw)


def tensors_equal(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def ds():
    return D.generate("stacking", 40, 10, seed=0, size=SIZE)


@pytest.fixture(scope="module")
def other_ds():
    return D.generate("stacking", 40, 10, seed=1, size=SIZE)


@pytest.fixture(scope="module")
def runs(ds, tmp_path_factory):
    """mapping.pt contents of member 0 (twice) and member 1, same ensemble seed."""
    root = tmp_path_factory.mktemp("train")
    out = {}
    for name, member in (("m0", 0), ("m0-again", 0), ("m1", 1)):
        path = train(ds, root / name, member=member)
        assert path == root / name / "mapping.pt"
        assert not (root / name / "checkpoint.pt").exists()
        out[name] = artifact.read(path, "mapping")
    return out


@pytest.fixture(scope="module")
def checkpoint_dir(ds, tmp_path_factory):
    """A folder holding a one-epoch checkpoint of member 0 (of a two-epoch run)."""
    out = tmp_path_factory.mktemp("ckpt")
    assert train(ds, out, max_epochs_this_call=1) == out / "checkpoint.pt"
    return out


def test_same_seed_twice_gives_identical_weights_and_history(runs):
    a, b = runs["m0"], runs["m0-again"]
    assert tensors_equal(a["state_dict"], b["state_dict"])
    assert a["history"] == b["history"]
    assert len(a["history"]) == CFG.epochs
    assert [h["epoch"] for h in a["history"]] == [1, 2]
    strip = lambda m: {k: v for k, v in m.items() if k != "training_time_s"}  # noqa: E731
    assert strip(a["manifest"]) == strip(b["manifest"])
    # the manifest's digest shows it without loading the weights; another member differs
    assert a["manifest"]["weights_sha256"] == b["manifest"]["weights_sha256"]
    assert a["manifest"]["weights_sha256"] != runs["m1"]["manifest"]["weights_sha256"]
    assert a["manifest"]["weights_sha256"] == weights_digest(a["state_dict"])


def test_the_weights_digest_sees_one_changed_value_a_dtype_and_a_name():
    import torch

    sd = {"a": torch.zeros(3), "b": torch.ones(2, 2)}
    d = weights_digest(sd)
    assert d == weights_digest({"b": torch.ones(2, 2), "a": torch.zeros(3)})  # order-free
    changed = {**sd, "a": torch.tensor([0.0, 0.0, 1e-7])}
    assert weights_digest(changed) != d
    assert weights_digest({**sd, "a": torch.zeros(3, dtype=torch.float64)}) != d
    assert weights_digest({"c": sd["a"], "b": sd["b"]}) != d


def test_a_member_records_what_it_was_trained_with(runs):
    """Weights are reproducible per machine, not across CPUs: the manifest says which."""
    import torch

    on = runs["m0"]["manifest"]["trained_on"]
    assert on["torch"] == str(torch.__version__) and on["device"] == "cpu"
    assert on["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert isinstance(on["threads"], int) and on["threads"] >= 1
    assert isinstance(on["cpu"], str) and isinstance(on["machine"], str)


def test_another_member_gets_other_weights_and_another_subset(runs, ds):
    m0, m1 = runs["m0"]["manifest"], runs["m1"]["manifest"]
    assert (m0["member"], m1["member"]) == (0, 1)
    assert m0["member_seed"] == member_seed(0, 0) != m1["member_seed"] == member_seed(0, 1)
    assert not tensors_equal(runs["m0"]["state_dict"], runs["m1"]["state_dict"])
    t0, _ = split_tuples(ds.n_tuples, CFG.subset, m0["member_seed"])
    t1, _ = split_tuples(ds.n_tuples, CFG.subset, m1["member_seed"])
    assert len(t0) == len(t1) == m0["train_tuples"]
    assert not np.array_equal(t0, t1)


def test_manifest_records_config_data_seed_and_time(runs, ds):
    m = runs["m0"]["manifest"]
    assert m["config"] == CFG.to_dict()
    assert TrainConfig.from_dict(m["config"]) == CFG
    assert m["dataset_fingerprint"] == ds.fingerprint
    assert m["seed"] == 0 and m["task"] == "stacking"
    assert isinstance(m["training_time_s"], float) and m["training_time_s"] >= 0
    assert m["train_tuples"] + m["validation_tuples"] == ds.n_tuples
    assert m["final"] == runs["m0"]["history"][-1]
    assert set(m["validation"]) == {"recon", "kl", "contrast"}


def test_member_seed_is_stable_and_distinct():
    seeds = {member_seed(s, m) for s in range(3) for m in range(4)}
    assert len(seeds) == 12
    assert member_seed(7, 2) == member_seed(7, 2)


@pytest.mark.parametrize(
    "n, subset", [(20, 0.85), (40, 0.85), (81, 0.85), (33, 0.5), (10, 1.0)], ids=lambda v: str(v)
)
def test_split_sizes_disjoint_and_complete(n, subset):
    train_idx, val_idx = split_tuples(n, subset, seed=11)
    assert len(train_idx) == max(1, round(subset * n))
    assert len(train_idx) + len(val_idx) == n
    assert not set(train_idx.tolist()) & set(val_idx.tolist())
    np.testing.assert_array_equal(np.sort(np.concatenate([train_idx, val_idx])), np.arange(n))
    assert np.all(np.diff(train_idx) > 0) and np.all(np.diff(val_idx) > 0)
    again = split_tuples(n, subset, seed=11)
    np.testing.assert_array_equal(again[0], train_idx)


def test_resume_equals_an_uninterrupted_run(ds, runs, tmp_path):
    out = tmp_path / "resumed"
    ckpt = train(ds, out, max_epochs_this_call=1)
    assert ckpt == out / "checkpoint.pt" and not (out / "mapping.pt").exists()
    assert artifact.read(ckpt, "checkpoint")["state"]["epoch"] == 1
    final = train(ds, out)
    assert final == out / "mapping.pt" and not ckpt.exists()
    got, want = artifact.read(final, "mapping"), runs["m0"]
    assert tensors_equal(got["state_dict"], want["state_dict"])
    assert got["history"] == want["history"]
    assert got["manifest"]["validation"] == want["manifest"]["validation"]


def test_an_existing_mapping_is_returned_without_training(ds, runs, tmp_path):
    out = tmp_path / "done"
    first = train(ds, out)
    before = first.read_bytes()
    assert train(ds, out) == first and first.read_bytes() == before


def test_a_checkpoint_of_another_dataset_is_refused(ds, other_ds, checkpoint_dir):
    with pytest.raises(ArtifactError, match="dataset") as err:
        train(other_ds, checkpoint_dir)
    assert ds.fingerprint in str(err.value) and other_ds.fingerprint in str(err.value)
    assert (checkpoint_dir / "checkpoint.pt").exists()  # left alone
    assert not (checkpoint_dir / "mapping.pt").exists()


@pytest.mark.parametrize(
    "kw",
    [
        {"cfg": TrainConfig(epochs=2, batch_size=16, lr=5e-4, model=MODEL)},
        {"cfg": TrainConfig(epochs=3, batch_size=16, model=MODEL)},
        {"seed": 1},
        {"member": 1},
    ],
    ids=["other-lr", "other-epochs", "other-seed", "other-member"],
)
def test_a_checkpoint_of_another_config_or_seed_is_refused(ds, checkpoint_dir, kw):
    with pytest.raises(ArtifactError, match="another configuration or seed"):
        train(ds, checkpoint_dir, **kw)
    assert (checkpoint_dir / "checkpoint.pt").exists()
    assert not (checkpoint_dir / "mapping.pt").exists()


def test_a_finished_mapping_of_another_dataset_is_refused(ds, other_ds, tmp_path):
    out = tmp_path / "m"
    train(ds, out, cfg=TrainConfig(epochs=1, batch_size=16, model=MODEL))
    with pytest.raises(ArtifactError, match="dataset"):
        train(other_ds, out, cfg=TrainConfig(epochs=1, batch_size=16, model=MODEL))


def test_image_size_mismatch_is_named(ds, tmp_path):
    cfg = TrainConfig(epochs=1, model=ModelConfig(image_size=64, width=4, hidden=32))
    with pytest.raises(ConfigError, match="32 px but the model expects 64"):
        train(ds, tmp_path / "m", cfg=cfg)


@pytest.mark.parametrize(
    "kw, shown",
    [
        ({"epochs": 0}, "epochs must be an integer >= 1, got 0"),
        ({"batch_size": 1}, "batch_size must be an integer >= 2, got 1"),
        ({"dm_every": 0}, "dm_every must be an integer >= 1, got 0"),
        ({"subset": 0.0}, "got 0.0"),
        ({"subset": 1.5}, "got 1.5"),
        ({"lr": 0.0}, "lr must be > 0, got 0.0"),
        ({"gamma": -1.0}, "gamma must be >= 0, got -1.0"),
        ({"beta_max": -2.0}, "beta_max must be >= 0, got -2.0"),
        ({"steps": 2.5}, "steps must be an integer >= 1, got 2.5"),
        ({"steps": "5"}, "steps must be an integer >= 1, got '5'"),
        ({"lr": float("nan")}, "lr must be a finite number, got nan"),
        ({"gamma": float("inf")}, "gamma must be a finite number, got inf"),
    ],
    ids=[
        "epochs=0",
        "batch_size=1",
        "dm_every=0",
        "subset=0",
        "subset=1.5",
        "lr=0",
        "gamma=-1",
        "beta_max=-2",
        "steps=2.5",
        "steps=str",
        "lr=nan",
        "gamma=inf",
    ],
)
def test_train_config_errors_name_the_bad_value(kw, shown):
    with pytest.raises(ConfigError, match=re.escape(shown)):
        TrainConfig(**kw)


@pytest.mark.parametrize(
    "kw, pattern",
    [
        ({"image_size": 24}, r"image_size\b.*\b24\b"),
        ({"image_size": 0}, r"image_size\b.*\b0\b"),
        ({"latent_dim": 0}, re.escape("latent_dim must be >= 1, got 0")),
        ({"width": 0}, re.escape("width must be >= 1, got 0")),
        ({"hidden": -1}, re.escape("hidden must be >= 1, got -1")),
    ],
    ids=["size=24", "size=0", "latent=0", "width=0", "hidden=-1"],
)
def test_model_config_errors_name_the_bad_value(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        ModelConfig(**kw)


def test_config_dict_round_trip():
    cfg = TrainConfig(epochs=3, gamma=10.0, model=ModelConfig(image_size=32, width=8))
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


@pytest.fixture(scope="module")
def pair_batch():
    """An eval-mode VAE (z = mu) and two batches of 3 distinct random images."""
    torch.manual_seed(0)
    model = VAE(MODEL).eval()
    rng = np.random.default_rng(0)
    x1 = to_tensor(rng.integers(0, 256, size=(3, SIZE, SIZE, 3), dtype=np.uint8))
    x2 = to_tensor(rng.integers(0, 256, size=(3, SIZE, SIZE, 3), dtype=np.uint8))
    with torch.no_grad():
        l1 = (model.encode(x1)[0] - model.encode(x2)[0]).abs().sum(dim=1)
    assert (l1 > 0).all()
    return model, x1, x2, l1


@torch.no_grad()
def test_contrastive_term_is_the_l1_distance_for_no_action_pairs(pair_batch):
    model, x1, x2, l1 = pair_batch
    _, _, contrast, dist, act = loss_terms(model, x1, x2, torch.zeros(3, dtype=torch.uint8), dm=5.0)
    torch.testing.assert_close(dist, l1)
    torch.testing.assert_close(contrast, l1.mean())
    assert not act.any()


@torch.no_grad()
def test_contrastive_term_is_zero_for_action_pairs_beyond_dm(pair_batch):
    model, x1, x2, l1 = pair_batch
    a = torch.ones(3, dtype=torch.uint8)
    _, _, far, _, act = loss_terms(model, x1, x2, a, dm=0.5 * l1.min().item())
    assert far.item() == 0.0 and act.all()
    dm = l1.max().item() + 1.0  # every pair closer than dm: hinge dm - distance
    _, _, near, _, _ = loss_terms(model, x1, x2, a, dm=dm)
    torch.testing.assert_close(near, (dm - l1).mean())


@torch.no_grad()
def test_contrastive_term_mixes_both_kinds(pair_batch):
    model, x1, x2, l1 = pair_batch
    dm = float(l1[0]) + 2.0
    _, _, contrast, _, _ = loss_terms(
        model, x1, x2, torch.tensor([1, 0, 1], dtype=torch.uint8), dm=dm
    )
    want = (torch.relu(dm - l1[0]) + l1[1] + torch.relu(dm - l1[2])) / 3
    torch.testing.assert_close(contrast, want)


@torch.no_grad()
def test_reconstruction_and_kl_terms(pair_batch):
    model, x1, x2, _ = pair_batch
    recon, kl, _, _, _ = loss_terms(model, x1, x2, torch.zeros(3, dtype=torch.uint8), dm=1.0)
    x = torch.cat([x1, x2])
    xh, mu, logvar, _ = model(x)
    torch.testing.assert_close(recon, 0.5 * ((xh - x) ** 2).sum() / 6)
    torch.testing.assert_close(kl, -0.5 * (1 + logvar - mu**2 - logvar.exp()).sum() / 6)
    assert kl.item() >= 0


def test_the_step_budget_sets_the_epochs_unless_they_are_given():
    from enslsr.worker.train import resolve_epochs

    per_epoch = -(-2125 // 64)
    assert resolve_epochs(TrainConfig(), 2125).epochs == round(2400 / per_epoch) == 71
    assert resolve_epochs(TrainConfig(steps=640), 2125).epochs == round(640 / per_epoch)
    assert resolve_epochs(TrainConfig(epochs=3, steps=640), 2125).epochs == 3


def test_is_trained_says_exactly_when_train_member_would_reuse(ds, other_ds, tmp_path):
    from enslsr.worker.train import is_trained

    assert not is_trained(ds, tmp_path, member=0, seed=0, cfg=CFG)  # nothing there
    train(ds, tmp_path, max_epochs_this_call=1)
    assert not is_trained(ds, tmp_path, member=0, seed=0, cfg=CFG)  # a checkpoint only
    train(ds, tmp_path)
    assert is_trained(ds, tmp_path, member=0, seed=0, cfg=CFG)
    assert not is_trained(ds, tmp_path, member=1, seed=0, cfg=CFG)  # another member's seed
    assert not is_trained(ds, tmp_path, member=0, seed=1, cfg=CFG)
    assert not is_trained(other_ds, tmp_path, member=0, seed=0, cfg=CFG)
    assert not is_trained(ds, tmp_path, member=0, seed=0, cfg=TrainConfig(epochs=3, model=MODEL))


def test_images_pooled_once_train_exactly_as_images_pooled_every_batch():
    """Training pools its dataset once (shrunk_images); a step on those images is the step
    on the images pooled batch by batch, bit for bit (values, gradients, the layout)."""
    from enslsr.worker.train import batch_pair, shrunk_images

    ds = D.generate("stacking", 40, 4, seed=3, size=64, progress=False)
    images = torch.as_tensor(ds.observations)
    idx = torch.tensor([5, 0, 17, 3, 39, 11])
    i, j, a = torch.as_tensor(ds.i)[idx], torch.as_tensor(ds.j)[idx], torch.as_tensor(ds.a)[idx]
    grads = []
    for once in (False, True):
        torch.manual_seed(0)
        model = VAE(ModelConfig(width=8))
        small = shrunk_images(model, images, chunk=16)  # chunks: pooled piece by piece
        x1, x2 = batch_pair(images, small if once else None, i, j)
        torch.manual_seed(1)  # the same reparameterisation noise
        terms = loss_terms(model, x1, x2, a, 0.5, "z", shrunk=once)
        sum(terms[:3]).backward()
        grads.append([p.grad.clone() for p in model.parameters()] + list(terms[:4]))
    assert all(torch.equal(u, v) for u, v in zip(*grads))
    assert small.shape == (len(images), 32, 32, 3) and small.dtype == torch.float32
    assert shrunk_images(VAE(ModelConfig(image_size=32, width=4)), images[:, :32, :32]) is None
