"""Datasets of tuples: generation, the on-disk folder, fingerprints and the preview sheet."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from PIL import Image

from enslsr.errors import ConfigError, DatasetError
from enslsr.tasks import TASKS
from enslsr.tasks import dataset as D

ALL = sorted(TASKS)
SIZE = 16
ARRAYS = ("observations", "i", "j", "a", "u", "holdout")


def small(task: str = "stacking", seed: int = 0, **kw) -> D.Dataset:
    kw = {"n_tuples": 30, "n_holdout": 10, "size": SIZE, **kw}
    return D.generate(task, kw.pop("n_tuples"), kw.pop("n_holdout"), seed=seed, **kw)


@pytest.fixture(scope="module", params=ALL)
def saved(request, tmp_path_factory):
    """(generated dataset, loaded copy) of a small dataset of each task."""
    ds = small(request.param, seed=3)
    path = D.save(ds, tmp_path_factory.mktemp(f"data-{request.param}"))
    return ds, D.load(path)


def test_round_trip_keeps_arrays_states_and_fingerprint(saved):
    ds, back = saved
    for name in ARRAYS:
        got, want = getattr(back, name), getattr(ds, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert back.fingerprint == ds.fingerprint
    assert back.manifest == ds.manifest
    assert back.task.name == ds.task.name
    for got, want in zip(back.states(), ds.states(), strict=True):
        np.testing.assert_array_equal(got, want)


def test_shapes_and_dtypes(saved):
    ds, _ = saved
    t = ds.n_tuples
    assert ds.observations.shape == (2 * t, SIZE, SIZE, 3) and ds.observations.dtype == np.uint8
    assert ds.holdout.shape == (10, SIZE, SIZE, 3) and ds.holdout.dtype == np.uint8
    assert ds.u.shape == (t, 4) and ds.u.dtype == np.float32
    assert ds.a.dtype == np.uint8 and set(np.unique(ds.a).tolist()) <= {0, 1}
    obs_states, hold_states = ds.states()
    assert obs_states.shape == (2 * t,) and hold_states.shape == (10,)


def test_same_seed_gives_identical_bytes_other_seed_differs(tmp_path):
    one, two, other = small(seed=5), small(seed=5), small(seed=6)
    for name in ARRAYS:
        assert getattr(one, name).tobytes() == getattr(two, name).tobytes(), name
    assert one.fingerprint == two.fingerprint
    assert other.fingerprint != one.fingerprint
    assert not np.array_equal(other.observations, one.observations)
    # on disk: every file of the two folders is byte for byte the same
    p1, p2 = D.save(one, tmp_path / "one"), D.save(two, tmp_path / "two")
    names = sorted(p.name for p in p1.iterdir())
    assert names == ["holdout.npy", "manifest.json", "observations.npy", "states.npz", "tuples.npz"]
    for name in names:
        assert (p1 / name).read_bytes() == (p2 / name).read_bytes(), name


@pytest.mark.parametrize("task", ALL)
def test_no_action_tuples_show_one_state_action_tuples_follow_the_rules(task):
    ds = small(task, seed=1, n_tuples=60)
    obs_states, _ = ds.states()
    t = ds.task
    si, sj = obs_states[ds.i], obs_states[ds.j]
    noact = ds.a == 0
    assert noact.any() and (~noact).any()
    np.testing.assert_array_equal(si[noact], sj[noact])
    assert not ds.u[noact].any()
    for s, g, u in zip(si[~noact], sj[~noact], ds.u[~noact], strict=True):
        action = tuple(int(v) for v in u)
        assert np.array_equal(u, np.array(action, dtype=np.float32))  # grid cells, exactly
        assert t.apply(t.states[s], action) == t.states[g]


@pytest.mark.parametrize("task", ALL)
def test_every_observation_is_indexed_exactly_once(task):
    ds = small(task, seed=2)
    used = np.concatenate([ds.i, ds.j])
    assert used.min() >= 0 and used.max() < len(ds.observations)
    np.testing.assert_array_equal(np.sort(used), np.arange(len(ds.observations)))
    assert ds.manifest["observations"] == len(ds.observations) == 2 * ds.n_tuples


@pytest.mark.parametrize("fraction", [0.3, 0.7, 1.0], ids=lambda f: f"fraction={f}")
def test_action_fraction_is_respected(fraction):
    ds = small(seed=4, n_tuples=40, action_fraction=fraction)
    expected = int(round(40 * fraction))
    assert int(ds.a.sum()) == expected == ds.manifest["action_tuples"]
    assert ds.manifest["action_fraction"] == fraction


@pytest.mark.parametrize("tuples, fraction", [(40, 0.0), (1, 0.3)], ids=["none", "rounds-to-0"])
def test_data_without_an_action_tuple_is_refused(tuples, fraction):
    """A roadmap's nodes and edges come from the action tuples."""
    with pytest.raises(ConfigError, match="gives no action tuple"):
        small(seed=4, n_tuples=tuples, action_fraction=fraction)


def test_tampered_observations_are_refused_by_fingerprint(tmp_path):
    ds = small(seed=7)
    path = D.save(ds, tmp_path / "d")
    obs = np.load(path / "observations.npy")
    obs.reshape(-1)[123] ^= 0x01  # one bit of one pixel
    np.save(path / "observations.npy", obs)
    with pytest.raises(DatasetError, match="fingerprint") as err:
        D.load(path)
    assert ds.fingerprint in str(err.value)
    assert D.load(path, verify=False).observations.reshape(-1)[123] == obs.reshape(-1)[123]


def test_tampered_tuple_is_refused(tmp_path):
    ds = small(seed=7)
    path = D.save(ds, tmp_path / "d")
    np.savez(path / "tuples.npz", i=ds.j, j=ds.i, a=ds.a, u=ds.u)  # swapped pairs
    with pytest.raises(DatasetError, match="fingerprint"):
        D.load(path)


def test_missing_folder_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="no manifest.json"):
        D.load(tmp_path / "nowhere")


def test_missing_array_file_is_a_dataset_error(tmp_path):
    path = D.save(small(seed=8), tmp_path / "d")
    (path / "tuples.npz").unlink()
    with pytest.raises(DatasetError, match="unreadable"):
        D.load(path)


def test_foreign_manifest_is_refused(tmp_path):
    path = D.save(small(seed=8), tmp_path / "d")
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["version"] = 99
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="version 99"):
        D.load(path)


def test_lighting_is_recorded_and_the_loaded_task_renders_with_it(tmp_path):
    base, hard = small(seed=8), small(seed=8, lighting=2.0)
    assert base.manifest["render"] == {"lighting": base.task.lighting, "contrast": 1.0}
    assert hard.manifest["render"] == {"lighting": 2.0, "contrast": 1.0}
    assert not np.array_equal(base.observations, hard.observations)
    back = D.load(D.save(hard, tmp_path / "d"))
    assert back.task.lighting == 2.0
    rng = np.random.default_rng(0)
    assert np.array_equal(
        back.task.render(back.task.states[0], np.random.default_rng(0)),
        hard.task.render(hard.task.states[0], rng),
    )


@pytest.mark.parametrize("task", ALL)
def test_contrast_is_recorded_and_the_loaded_task_renders_with_it(tmp_path, task):
    base, hard = small(task, seed=8), small(task, seed=8, contrast=0.5)
    assert hard.manifest["render"] == {"lighting": 1.0, "contrast": 0.5}
    assert not np.array_equal(base.observations, hard.observations)
    back = D.load(D.save(hard, tmp_path / "d"))
    assert back.task.contrast == 0.5
    assert np.array_equal(
        back.task.render(back.task.states[3], np.random.default_rng(0)),
        hard.task.render(hard.task.states[3], np.random.default_rng(0)),
    )


@pytest.mark.parametrize("render", [None, {"lighting": 1.3}])
def test_a_dataset_without_render_settings_loads_as_the_old_default(tmp_path, render):
    """Manifests from before the render settings (or before contrast) still load."""
    path = D.save(small(seed=8), tmp_path / "d")
    manifest = json.loads((path / "manifest.json").read_text())
    if render is None:
        del manifest["render"]
    else:
        manifest["render"] = render
    (path / "manifest.json").write_text(json.dumps(manifest))
    task = D.load(path).task
    assert task.lighting == (render or {}).get("lighting", 1.0) and task.contrast == 1.0


@pytest.mark.parametrize(
    "render",
    [{"lighting": -1.0}, {"fog": 1}, [1.0], {"lighting": "x"}, {"lighting": 1.0, "contrast": 0}],
)
def test_bad_render_settings_are_a_dataset_error(tmp_path, render):
    path = D.save(small(seed=8), tmp_path / "d")
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["render"] = render
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError):
        D.load(path)


@pytest.mark.parametrize("lighting", [-0.5, 99.0, float("nan"), "bright"])
def test_bad_lighting_names_the_value(lighting):
    with pytest.raises(ConfigError, match="lighting"):
        small(seed=1, lighting=lighting)


@pytest.mark.parametrize("contrast", [0.0, -0.5, 1.5, float("nan"), True, "low"])
def test_bad_contrast_names_the_value(contrast):
    with pytest.raises(ConfigError, match=f"contrast.*{contrast!r}"):
        small(seed=1, contrast=contrast)


def test_full_contrast_keeps_the_palette_exactly():
    """contrast 1.0 renders with the palette's own float32 colours, so datasets made before
    the setting existed are reproduced bit for bit; lower contrast pulls toward the mean."""
    from enslsr.tasks import harvesting, stacking
    from enslsr.tasks.render import pull_colors

    for pal in (stacking.BOX_COLORS, tuple(harvesting.GRAPE_COLORS.values())):
        want = np.asarray(pal, np.float32)
        assert np.array_equal(np.stack(pull_colors(pal, 1.0)), want)
        half = np.stack(pull_colors(pal, 0.5))
        assert np.allclose(half, (want + want.mean(axis=0)) / 2)


@pytest.mark.parametrize("manifest", ["no-fingerprint", "not-an-object"])
def test_a_malformed_manifest_is_a_dataset_error(tmp_path, manifest):
    ds = small(seed=8)
    path = D.save(ds, tmp_path / "d")
    content = (
        {k: v for k, v in ds.manifest.items() if k != "fingerprint"}
        if manifest == "no-fingerprint"
        else [ds.manifest]
    )
    (path / "manifest.json").write_text(json.dumps(content))
    with pytest.raises(DatasetError):
        D.load(path)


def test_missing_states_file_is_a_dataset_error(tmp_path):
    path = D.save(small(seed=8), tmp_path / "d")
    (path / "states.npz").unlink()
    ds = D.load(path)
    with pytest.raises(DatasetError):
        ds.states()


@pytest.mark.parametrize(
    "kw, shown",
    [
        ({"n_tuples": 0}, "tuples must be an integer >= 1, got 0"),
        ({"n_tuples": -3}, "got -3"),
        ({"n_tuples": 2.5}, "tuples must be an integer >= 1, got 2.5"),
        ({"n_tuples": True}, "tuples must be an integer >= 1, got True"),
        ({"n_holdout": 1}, "holdout must be an integer >= 2, got 1"),
        ({"n_holdout": "10"}, "holdout must be an integer >= 2, got '10'"),
        ({"action_fraction": 1.5}, "action_fraction must be in [0, 1], got 1.5"),
        ({"action_fraction": -0.1}, "got -0.1"),
    ],
    ids=[
        "tuples=0",
        "tuples=-3",
        "tuples=2.5",
        "tuples=True",
        "holdout=1",
        "holdout=str",
        "fraction=1.5",
        "fraction=-0.1",
    ],
)
def test_bad_sizes_are_config_errors_naming_the_value(kw, shown):
    with pytest.raises(ConfigError, match=re.escape(shown)):
        small(**kw)


def test_an_image_size_is_checked_before_the_images_are_allocated():
    with pytest.raises(ConfigError, match="got 65536"):  # 96 GiB of images otherwise
        D.generate("stacking", 250_000, 5, seed=0, size=65536)


def test_unknown_task_is_a_config_error():
    with pytest.raises(ConfigError, match="'juggling'"):
        D.generate("juggling", 10, 5, seed=0, size=SIZE)


def test_preview_writes_a_png_pillow_opens(tmp_path):
    ds = small(seed=9, n_tuples=20)
    out = D.preview(ds, tmp_path / "sub" / "preview.png", n=12, scale=2)
    assert out == tmp_path / "sub" / "preview.png"
    with Image.open(out) as im:
        im.verify()
    with Image.open(out) as im:
        assert im.format == "PNG" and im.mode == "RGB"
        s = SIZE * 2
        assert im.size == (3 * (2 * s + 12), 4 * (s + 16))  # 12 tuples, 3 per row
        pixels = np.asarray(im).reshape(-1, 3)
        assert len(np.unique(pixels, axis=0)) > 2  # images and labels, not a blank sheet


@pytest.mark.parametrize("task", ALL)
@pytest.mark.parametrize(
    "setting", [{"noise": 2.0}, {"jitter": 0.5}, {"harsh": 0.5, "harsh_lighting": 3.0}]
)
def test_extra_render_settings_are_recorded_and_reproduced(tmp_path, task, setting):
    base, hard = small(task, seed=8), small(task, seed=8, **setting)
    # the later settings appear in the manifest only where they differ from their defaults
    assert base.manifest["render"] == {"lighting": 1.0, "contrast": 1.0}
    assert hard.manifest["render"] == {"lighting": 1.0, "contrast": 1.0, **setting}
    assert not np.array_equal(base.observations, hard.observations)
    again = small(task, seed=8, **setting)
    assert np.array_equal(again.observations, hard.observations)
    back = D.load(D.save(hard, tmp_path / "d"))
    for key, value in setting.items():
        assert getattr(back.task, key) == value
    assert back.fingerprint == hard.fingerprint


def test_harsh_lighting_touches_only_its_share_of_images():
    """harsh 0 draws nothing extra (default renders stay as they were); a harsh share
    renders about that share of images with the wider lighting."""
    plain = small(seed=3, n_tuples=200)
    zero = small(seed=3, n_tuples=200, harsh=0.0, harsh_lighting=3.0)
    assert np.array_equal(plain.observations, zero.observations)
    task = small(seed=3, harsh=0.25, harsh_lighting=3.0).task
    rng = np.random.default_rng(5)
    draws = [task.light_strength(rng) for _ in range(2000)]
    assert set(draws) == {1.0, 3.0}
    assert 0.2 < draws.count(3.0) / 2000 < 0.3


@pytest.mark.parametrize(
    "bad", [{"noise": -1.0}, {"jitter": 9.0}, {"harsh": 1.5}, {"harsh_lighting": 99.0}]
)
def test_bad_extra_render_settings_name_the_value(bad):
    (name,) = bad
    with pytest.raises(ConfigError, match=name):
        small(seed=1, **bad)
