"""Bring your own data: the LSR pickle and folder formats (import, export, refusals)."""

from __future__ import annotations

import csv
import json
import os
import pickle
import re

import numpy as np
import pytest

from enslsr.cli import main as cli_main
from enslsr.errors import ConfigError, DatasetError
from enslsr.tasks import dataset as D
from enslsr.tasks.formats import (
    ImportOptions,
    export_data,
    import_data,
    import_lsr_pickle,
    load_pickle,
)

ARRAYS = ("observations", "i", "j", "a", "u", "holdout")


@pytest.fixture(scope="module")
def stacking(tmp_path_factory):
    """A small simulated stacking dataset, saved and loaded back."""
    ds = D.generate("stacking", 40, 12, seed=5, size=16)
    return D.load(D.save(ds, tmp_path_factory.mktemp("stacking")))


@pytest.fixture(scope="module")
def harvesting(tmp_path_factory):
    """A small simulated harvesting dataset (directed), saved and loaded back."""
    ds = D.generate("harvesting", 40, 12, seed=6, size=16)
    return D.load(D.save(ds, tmp_path_factory.mktemp("harvesting")))


def _same(got: D.Dataset, want: D.Dataset) -> None:
    for name in ARRAYS:
        g, w = getattr(got, name), getattr(want, name)
        assert g.dtype == w.dtype and g.shape == w.shape, name
        assert g.tobytes() == w.tobytes(), name
    for g, w in zip(got.states(), want.states(), strict=True):
        assert g.dtype == w.dtype and g.tobytes() == w.tobytes()


@pytest.mark.parametrize("task", ["stacking", "harvesting"])
@pytest.mark.parametrize("fmt", ["folder", "lsr-pickle"])
def test_round_trip_is_bit_for_bit(request, tmp_path, fmt, task):
    stacking = request.getfixturevalue(task)
    out = tmp_path / ("export" if fmt == "folder" else "export.pkl")
    argv = ["data", "export", "--format", fmt, "--data", str(stacking.path), "--out", str(out)]
    assert cli_main([*argv, "--json", "--quiet"]) == 0  # --quiet as on every data command
    source = out
    if fmt == "lsr-pickle":  # the holdout travels as a second pickle
        extra = ["--holdout-from", str(tmp_path / "export.holdout.pkl"), "--task", task]
    else:
        extra = []
    back_dir = tmp_path / "back"
    argv = ["data", "import", str(source), "--format", fmt, "--out", str(back_dir), *extra]
    assert cli_main([*argv, "--json", "--quiet"]) == 0
    back = D.load(back_dir)
    _same(back, stacking)
    assert back.imported and back.labelled and back.task.name == task
    assert back.directed == stacking.directed
    assert back.fingerprint == stacking.fingerprint  # the same content: the same members
    assert len(back.manifest["source"]["sha256"]) == 64


def test_pickle_dedupes_and_records_the_checksum(tmp_path):
    import hashlib

    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (20, 20, 3), dtype=np.uint8) for _ in range(3)]
    recs = [
        (imgs[0], imgs[1], 1, np.array([[0, 0], [1, 2]])),
        (imgs[1], imgs[2], 1, np.array([[1, 2], [2, 2]])),
        (imgs[2], imgs[2].copy(), 0, np.zeros((2, 2))),
    ]
    path = tmp_path / "data.pkl"
    path.write_bytes(pickle.dumps(recs, protocol=2))
    ds = import_lsr_pickle(path, ImportOptions(size=16))
    assert len(ds.observations) == 3 and ds.observations.shape[1:] == (16, 16, 3)
    assert ds.i.tolist() == [0, 1, 2] and ds.j.tolist() == [1, 2, 2]
    assert ds.u.shape == (3, 4) and ds.u[1].tolist() == [1, 2, 2, 2]
    assert not ds.labelled
    assert ds.manifest["source"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_python2_pickle_read_with_latin1(tmp_path):
    # a protocol-2 pickle as Python 2 writes a str label: a SHORT_BINSTRING of raw bytes
    img = np.full((16, 16, 3), 7, np.uint8)
    recs = [(img, img, 0, np.zeros(4), "a", "a")]
    raw = pickle.dumps(recs, protocol=2).replace(b"X\x01\x00\x00\x00a", b"U\x01\xe9")
    path = tmp_path / "py2.pkl"
    path.write_bytes(raw)
    content, _ = load_pickle(path)
    assert content[0][4] == "\xe9"


class _Evil:
    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self):
        return (os.system, (f"touch {self.target}",))


def test_malicious_pickle_refused_and_not_run(tmp_path, capsys):
    target = tmp_path / "pwned"
    img = np.zeros((16, 16, 3), np.uint8)
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([(img, img, 1, _Evil(str(target)))]))
    code = cli_main(
        ["data", "import", str(path), "--format", "lsr-pickle", "--out", str(tmp_path / "o")]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert f"{os.system.__module__}.system" in err and "refused" in err
    assert not target.exists()
    assert not (tmp_path / "o").exists()


def _records(n: int = 3, size: int = 16):
    rng = np.random.default_rng(1)
    return [
        (
            rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
            rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
            1,
            np.array([0.0, 1.0, 2.0, 1.0]),
        )
        for _ in range(n)
    ]


def _refusal(tmp_path, recs=None, raw: bytes | None = None) -> str:
    path = tmp_path / "bad.pkl"
    path.write_bytes(raw if raw is not None else pickle.dumps(recs))
    with pytest.raises(DatasetError) as e:
        import_lsr_pickle(path)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_truncated_pickle(tmp_path):
    raw = pickle.dumps(_records())
    assert "truncated" in _refusal(tmp_path, raw=raw[: len(raw) // 2])


def test_wrong_arity(tmp_path):
    recs = _records()
    recs[1] = (*recs[1], 0)
    msg = _refusal(tmp_path, recs)
    assert "tuple 1" in msg and "5 fields" in msg


def test_mixed_image_sizes(tmp_path):
    recs = _records()
    recs[2] = (recs[2][0], np.zeros((20, 16, 3), np.uint8), 1, recs[2][3])
    msg = _refusal(tmp_path, recs)
    assert "tuple 2 image_2" in msg and "one size" in msg


def test_non_numeric_action(tmp_path):
    recs = _records()
    recs[1] = (recs[1][0], recs[1][1], 1, "left")
    msg = _refusal(tmp_path, recs)
    assert "tuple 1 action is not numeric" in msg


def test_folder_errors_name_the_line(stacking, tmp_path):
    out = tmp_path / "f"
    export_data("folder", stacking, out)
    rows = list(csv.reader(open(out / "tuples.csv")))
    rows[3][4] = "north"
    with open(out / "tuples.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(DatasetError, match=r"tuples.csv line 4 action column \w+ is not a number"):
        import_data("folder", out)


@pytest.mark.parametrize(
    "meta, shown",
    [
        ({"name": 123}, "'name' must be a string, got 123"),
        ({"name": ["a"]}, "'name' must be a string"),
        ({"task": ["stacking"]}, "'task' must be a string"),
        ({"action": "grid"}, "'action' must be a map"),
        ({"render": [1.6]}, "'render' must be a map"),
    ],
    ids=["name-int", "name-list", "task-list", "action-str", "render-list"],
)
def test_dataset_json_fields_of_the_wrong_type_are_named(stacking, tmp_path, meta, shown):
    out = tmp_path / "f"
    export_data("folder", stacking, out)
    d = json.loads((out / "dataset.json").read_text())
    (out / "dataset.json").write_text(json.dumps({**d, **meta}))
    with pytest.raises(DatasetError, match=re.escape(shown)):
        import_data("folder", out)


@pytest.mark.parametrize("labelled", [True, False])
def test_a_grid_action_outside_the_grid_is_refused(stacking, tmp_path, labelled):
    out = tmp_path / "f"
    export_data("folder", stacking, out)
    rows = list(csv.reader(open(out / "tuples.csv")))
    k = next(n for n, r in enumerate(rows) if n and r[2] == "1")
    rows[k][5] = "7"  # place_x on a 3 x 3 grid
    with open(out / "tuples.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    if not labelled:
        (out / "states.csv").unlink()
    with pytest.raises(ConfigError, match="grid actions are cells of a 3x3 grid"):
        import_data("folder", out)


def test_a_link_out_of_the_folder_is_refused(stacking, tmp_path):
    out = tmp_path / "f"
    export_data("folder", stacking, out)
    elsewhere = tmp_path / "elsewhere.png"
    (out / "images" / "h000000.png").rename(elsewhere)
    (out / "images" / "h000000.png").symlink_to(elsewhere)
    with pytest.raises(DatasetError, match="leads outside the folder"):
        import_data("folder", out)


def test_a_pickle_import_takes_the_render_settings_it_cannot_carry(stacking, tmp_path):
    pkl = tmp_path / "st.pkl"
    export_data("lsr-pickle", stacking, pkl)
    hold = str(tmp_path / "st.holdout.pkl")
    back = import_data(
        "lsr-pickle",
        pkl,
        ImportOptions(holdout_from=hold, task="stacking", render={"lighting": 1.6}),
    )
    assert back.manifest["render"]["lighting"] == 1.6 and back.task.lighting == 1.6
    assert back.fingerprint == stacking.fingerprint
    with pytest.raises(ConfigError, match="give --task"):
        import_data("lsr-pickle", pkl, ImportOptions(holdout_from=hold, render={"lighting": 1.6}))


def test_unlabelled_folder(stacking, tmp_path):
    out = tmp_path / "f"
    export_data("folder", stacking, out)
    (out / "states.csv").unlink()
    back = D.load(D.save(import_data("folder", out), tmp_path / "d"))
    assert not back.labelled and back.task is None
    assert not (tmp_path / "d" / "states.npz").exists()
    with pytest.raises(DatasetError, match="no state labels"):
        back.states()
    for name in ARRAYS:
        assert getattr(back, name).tobytes() == getattr(stacking, name).tobytes(), name


def test_a_member_trained_on_the_import_equals_one_trained_on_the_original(stacking, tmp_path):
    """Same content, same seed: the same weights (so the same % all at any c_max), and the
    same preset's training budget."""
    import torch

    from enslsr.defaults import preset_of
    from enslsr.worker import artifact
    from enslsr.worker.model import model_for_size
    from enslsr.worker.train import TrainConfig, train_member

    export_data("folder", stacking, tmp_path / "f")
    back = D.load(D.save(import_data("folder", tmp_path / "f"), tmp_path / "d"))
    render = (stacking.manifest.get("render", {}), back.manifest["render"])
    assert preset_of("stacking", render[0]) == preset_of(back.task.name, render[1])
    cfg = TrainConfig(epochs=1, batch_size=16, model=model_for_size(16, width=2, hidden=8))
    weights = []
    for name, ds in (("orig", stacking), ("back", back)):
        path = train_member(ds, tmp_path / name, member=1, seed=3, cfg=cfg, progress=False)
        weights.append(artifact.read(path, "mapping")["state_dict"])
    assert set(weights[0]) == set(weights[1])
    for k in weights[0]:
        assert torch.equal(weights[0][k], weights[1][k]), k


@pytest.mark.parametrize("protocol", [0, 2, 4, 5])
def test_numpy_pickles_of_every_protocol_load(tmp_path, protocol):
    recs = _records(2)
    recs[0] = (*recs[0][:3], np.float32(1.5) * np.ones((2, 2), np.float32))
    recs[1] = (*recs[1], np.int64(3), {"s": frozenset({1})})  # scalars and containers
    path = tmp_path / "p.pkl"
    path.write_bytes(pickle.dumps(recs, protocol=protocol))
    content, _ = load_pickle(path)
    for got, want in zip(content, recs, strict=True):
        for g, w in zip(got, want, strict=True):
            if isinstance(w, np.ndarray):
                assert g.dtype == w.dtype and g.tobytes() == w.tobytes()
            else:
                assert g == w


def test_text_labels_survive_both_formats(tmp_path):
    recs = [(*r, f"scene {k}", f"scene {k + 1}") for k, r in enumerate(_records(3))]
    path = tmp_path / "l.pkl"
    path.write_bytes(pickle.dumps(recs))
    ds = D.load(D.save(import_lsr_pickle(path, ImportOptions(holdout=1)), tmp_path / "d"))
    names = [str(ds.label_names[v]) for v in np.concatenate(ds.states())]
    assert set(names) <= {f"scene {k}" for k in range(4)}
    assert len(names) == len(ds.observations) + len(ds.holdout) and len(ds.holdout) == 1
    export_data("folder", ds, tmp_path / "f")
    back = D.load(D.save(import_data("folder", tmp_path / "f"), tmp_path / "b"))
    assert [str(back.label_names[v]) for v in np.concatenate(back.states())] == names
    export_data("lsr-pickle", back, tmp_path / "x.pkl")
    opts = ImportOptions(holdout_from=tmp_path / "x.holdout.pkl")
    again = import_lsr_pickle(tmp_path / "x.pkl", opts)
    assert [str(again.label_names[v]) for v in np.concatenate(again.states())] == names
    assert again.fingerprint == ds.fingerprint


def test_import_options_are_named_by_their_flags(tmp_path, capsys):
    rng = np.random.default_rng(2)
    recs = [
        (
            rng.integers(0, 256, (20, 30, 3), dtype=np.uint8),
            rng.integers(0, 256, (20, 30, 3), dtype=np.uint8),
            1,
            rng.standard_normal(3),
        )
        for _ in range(3)
    ]
    path = tmp_path / "r.pkl"
    path.write_bytes(pickle.dumps(recs))
    base = ["data", "import", str(path), "--format", "lsr-pickle", "--out", str(tmp_path / "o")]
    for extra, flag in (
        (["--action", "vector", "--directed"], "--size"),  # 30 x 20: not square
        (["--action", "vector", "--size", "16"], "--reverse"),  # undirected vectors
        (["--size", "16"], "--action"),  # negative values are no grid cells
    ):
        assert cli_main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and flag in err, (extra, err)
    assert cli_main([*base, "--action", "vector", "--size", "16", "--reverse", "negate"]) == 0
    ds = D.load(tmp_path / "o")
    assert ds.observations.shape == (6, 16, 16, 3) and ds.u.shape == (3, 3)
    assert ds.action.reverse == "negate" and ds.manifest["source_size"] == [30, 20]
