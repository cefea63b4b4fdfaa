"""One S-LSR: build on a tiny trained member, save/load, refusals, input checks, plans."""

from __future__ import annotations

import re

import numpy as np
import pytest

from enslsr.errors import ArtifactError, InputError
from enslsr.plan import Plan
from enslsr.tasks import dataset as D
from enslsr.worker.model import ModelConfig
from enslsr.worker.roadmap import Roadmap, RoadmapConfig, reverse_action
from enslsr.worker.slsr import SLSR, build_slsr, load_mapping
from enslsr.worker.train import TrainConfig, train_member
from enslsr.worker.workspace import name_of

SIZE = 32
CFG = TrainConfig(epochs=1, batch_size=16, model=ModelConfig(image_size=SIZE, width=4, hidden=32))


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    ds = D.generate("stacking", 40, 12, seed=0, size=SIZE)
    D.save(ds, tmp_path_factory.mktemp("data"))
    return ds


@pytest.fixture(scope="module")
def mapping(ds, tmp_path_factory):
    return train_member(
        ds, tmp_path_factory.mktemp("m") / "member-00", member=0, seed=0, cfg=CFG, progress=False
    )


@pytest.fixture(scope="module")
def member(ds, mapping):
    return build_slsr(mapping, ds, config=RoadmapConfig(cmax=5))


@pytest.fixture(scope="module")
def saved(member, tmp_path_factory):
    return member.save(tmp_path_factory.mktemp("slsr") / f"{name_of(member)}.slsr")


def test_build_records_the_roadmap_in_the_manifest(member, ds):
    m = member.manifest
    assert m["cmax"] == 5 and member.roadmap.cmax == 5 and m["min_node_size"] == 1
    assert m["nodes"] == len(member.roadmap.centroids)
    assert m["edges"] == len(member.roadmap.edges)
    assert m["threshold"] == member.roadmap.threshold
    assert member.roadmap.n_components() <= 5
    assert member.fingerprint == ds.fingerprint
    assert name_of(member) == "m00-c5"
    assert m["mapping_id"].startswith(ds.fingerprint[:8] + "-m00-s")
    comp = np.concatenate(member.roadmap.compositions) if member.roadmap.compositions else []
    assert len(set(np.asarray(comp).tolist())) == len(comp)  # every observation at most once
    assert all(0 <= c < len(ds.observations) for c in np.asarray(comp).tolist())


def test_encode_gives_float32_latent_means(member, ds):
    z = member.encode(ds.holdout)
    assert z.shape == (len(ds.holdout), 12) and z.dtype == np.float32
    np.testing.assert_allclose(member.encode(ds.holdout[3]), z[3:4], atol=1e-6)  # one image


def test_save_load_round_trip(member, saved, ds):
    back = SLSR.load(saved, dataset_fingerprint=ds.fingerprint)
    want, got = member.roadmap.to_arrays(), back.roadmap.to_arrays()
    assert set(got) == set(want)
    for k in want:
        if isinstance(want[k], np.ndarray):
            assert got[k].dtype == want[k].dtype, k
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
        else:
            assert got[k] == want[k], k
    np.testing.assert_array_equal(back.encode(ds.holdout), member.encode(ds.holdout))
    assert back.manifest == member.manifest and name_of(back) == name_of(member)
    assert back.cfg == member.cfg


def test_load_with_another_fingerprint_is_refused(saved, ds):
    with pytest.raises(ArtifactError, match=re.escape(ds.fingerprint)):
        SLSR.load(saved, dataset_fingerprint="0" * 32)


def test_a_corrupt_slsr_is_refused(saved, tmp_path):
    raw = bytearray(saved.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    bad = tmp_path / "bad.slsr"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match="corrupt"):
        SLSR.load(bad)


def test_a_mapping_file_is_not_an_slsr(mapping):
    with pytest.raises(ArtifactError, match="expected 'slsr'"):
        SLSR.load(mapping)
    model, manifest = load_mapping(mapping)
    assert model.cfg == CFG.model and not model.training and manifest["member"] == 0


def test_build_on_another_dataset_is_refused(mapping):
    other = D.generate("stacking", 20, 4, seed=9, size=SIZE)
    with pytest.raises(ArtifactError, match=re.escape(other.fingerprint)):
        build_slsr(mapping, other, config=RoadmapConfig(cmax=5))


@pytest.mark.parametrize("which", ["start", "goal"])
@pytest.mark.parametrize(
    "bad, shown",
    [
        (np.zeros((16, 16, 3), np.uint8), "must have shape (32, 32, 3), got (16, 16, 3)"),
        (np.zeros((32, 32, 4), np.uint8), "got (32, 32, 4)"),
        (np.full((32, 32, 3), 1.5), "float values must lie in [0, 1]"),
        (np.full((32, 32, 3), np.nan, np.float32), "holds NaN or infinite values"),
        (np.zeros((32, 32, 3), np.int64), "must be uint8 RGB (or float32/float64 in [0, 1]"),
        (np.zeros((32, 32, 3), np.float16), "as on the wire), got float16"),
        (np.zeros((0, 32, 32, 3), np.uint8), "an empty batch"),
    ],
    ids=["16px", "rgba", "float>1", "nan", "int64", "float16", "empty"],
)
def test_plan_validates_its_images(member, ds, which, bad, shown):
    good = ds.holdout[0]
    start, goal = (bad, good) if which == "start" else (good, bad)
    with pytest.raises(InputError, match=re.escape(shown)) as err:
        member.plan(start, goal)
    assert str(err.value).startswith(which)


def test_plan_names_the_shape_of_a_grey_image(member, ds):
    with pytest.raises(InputError, match=re.escape("got (32, 32)")):
        member.plan(np.zeros((32, 32), np.uint8), ds.holdout[0])


@pytest.mark.parametrize("which", ["start", "goal"])
def test_plan_refuses_a_batch_of_images_for_one(member, ds, which):
    """A batch for the start (or goal) once planned from its first image, silently."""
    batch, one = ds.holdout[:2], ds.holdout[2]
    start, goal = (batch, one) if which == "start" else (one, batch)
    with pytest.raises(InputError, match=re.escape(f"{which} must be one image")):
        member.plan(start, goal)
    assert member.plan(ds.holdout[:1], one) is not None  # a batch of one is one image


def assert_visual_plan(vp: Plan, size: int) -> None:
    k = len(vp.nodes) - 1
    assert vp.images.shape == (k + 1, size, size, 3) and vp.images.dtype == np.uint8
    assert vp.actions.shape == (k, 4)
    assert vp.latents.shape == (k + 1, 12)


def test_plan_from_an_image_to_itself_is_one_node(member, ds):
    plans = member.plan(ds.holdout[0], ds.holdout[0])
    assert len(plans) == 1 and isinstance(plans[0], Plan)
    assert_visual_plan(plans[0], SIZE)
    assert plans[0].actions.shape == (0, 4)


def test_plans_of_the_built_roadmap_are_well_formed(member, ds):
    for s, g in [(0, 1), (2, 3), (4, 5), (6, 7), (8, 9)]:
        plans = member.plan(ds.holdout[s], ds.holdout[g], max_plans=3)
        assert isinstance(plans, list) and len(plans) <= 3
        for vp in plans:
            assert_visual_plan(vp, SIZE)
            np.testing.assert_array_equal(vp.images, member.decode(vp.latents))
        bare = member.plan(ds.holdout[s], ds.holdout[g], max_plans=3, images=False)
        assert [vp.nodes for vp in bare] == [vp.nodes for vp in plans]
        assert all(vp.images is None for vp in bare)


@pytest.fixture(scope="module")
def two_islands(member, ds):
    """The member's encoder over a hand-made roadmap: nodes 0-1 and 2-3, not joined.

    Each node's centroid is the code of one holdout image, so that image snaps to it."""
    z = member.encode(ds.holdout[:4])
    d = np.abs(z[:, None] - z[None]).sum(-1)
    assert (d[~np.eye(4, dtype=bool)] > 0).all()  # four distinct codes
    u01, u23 = np.array([0, 1, 2, 3], np.float32), np.array([3, 0, 1, 1], np.float32)
    roadmap = Roadmap(
        False,
        2,
        1.0,
        z.astype(np.float32),
        [np.array([k]) for k in range(4)],
        np.array([[0, 1], [2, 3]]),
        np.stack([u01, u23]),
        np.array([1, 1]),
    )
    assert roadmap.n_components() == 2
    return SLSR(member.model, roadmap, dict(member.manifest)), u01, u23


def test_plan_along_an_edge_both_ways(two_islands, ds):
    slsr, u01, _ = two_islands
    [vp] = slsr.plan(ds.holdout[0], ds.holdout[1])
    assert vp.nodes == (0, 1)
    assert_visual_plan(vp, SIZE)
    np.testing.assert_array_equal(vp.actions, u01[None])
    [back] = slsr.plan(ds.holdout[1], ds.holdout[0])
    assert back.nodes == (1, 0)
    np.testing.assert_array_equal(back.actions, reverse_action(u01)[None])


@pytest.mark.parametrize("s, g", [(0, 2), (3, 1)], ids=["0->2", "3->1"])
def test_no_path_between_islands_is_an_empty_list(two_islands, ds, s, g):
    slsr, _, _ = two_islands
    assert slsr.plan(ds.holdout[s], ds.holdout[g]) == []


def test_each_node_keeps_its_nearest_real_observation(member, ds, saved):
    rm = member.roadmap
    assert member.node_images.shape == (len(rm.centroids), SIZE, SIZE, 3)
    lat = member.encode(ds.observations)
    for k, comp in enumerate(rm.compositions):
        d = np.abs(lat[comp] - rm.centroids[k]).sum(axis=1)
        np.testing.assert_array_equal(member.node_images[k], ds.observations[comp[np.argmin(d)]])
    back = SLSR.load(saved)
    np.testing.assert_array_equal(back.node_images, member.node_images)


@pytest.mark.parametrize("kind", ["none", "decoded", "observed", "both", True, False])
def test_plans_carry_the_images_asked_for(member, ds, kind):
    plans = member.plan(ds.holdout[0], ds.holdout[3], images=kind, max_plans=2)
    want_dec = kind in ("decoded", "both", True)
    want_obs = kind in ("observed", "both", True)
    for p in plans:
        assert (p.images is not None) == want_dec and (p.observations is not None) == want_obs
        if want_obs:
            np.testing.assert_array_equal(p.observations, member.node_images[list(p.nodes)])


def test_an_unknown_image_kind_is_refused(member, ds):
    from enslsr.errors import ConfigError

    with pytest.raises(ConfigError, match="'thumbnails'"):
        member.plan(ds.holdout[0], ds.holdout[1], images="thumbnails")


def test_slsrs_of_one_mapping_module_share_its_weights_and_each_querys_encode(
    ds, mapping, saved, tmp_path
):
    import threading

    from enslsr.worker.slsr import LatentCodes, share_mappings

    other_mapping = train_member(
        ds, tmp_path / "member-01", member=1, seed=1, cfg=CFG, progress=False
    )
    a, b = SLSR.load(saved), build_slsr(mapping, ds, config=RoadmapConfig(cmax=2))
    c = build_slsr(other_mapping, ds, config=RoadmapConfig(cmax=5))
    assert a.mapping_key == b.mapping_key != c.mapping_key
    assert a.model is not b.model
    assert share_mappings([a, b, c]) == 1 and a.model is b.model and c.model is not a.model

    calls: list[str] = []
    for s in (a, c):  # count the encodes each mapping module really runs
        enc = s.encode
        s.encode = lambda x, enc=enc, s=s: (calls.append(s.mapping_key), enc(x))[1]
    b.encode = a.encode
    start, goal = ds.holdout[0], ds.holdout[1]
    want = {id(s): s.plan(start, goal, images=False) for s in (a, b, c)}
    calls.clear()
    codes = LatentCodes()
    out: dict = {}
    threads = [
        threading.Thread(
            target=lambda s=s: out.__setitem__(
                id(s), s.plan(start, goal, images=False, codes=codes)
            )
        )
        for s in (a, b, c) * 3
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(calls) == sorted([a.mapping_key, c.mapping_key])  # once per module
    assert codes.hits == 7
    for s in (a, b, c):
        got = [p.actions.tobytes() for p in out[id(s)]]
        assert got == [p.actions.tobytes() for p in want[id(s)]]
    a.plan(goal, start, images=False, codes=codes)  # another query: encoded anew
    assert len(calls) == 3


def test_float_images_plan_as_the_wire_takes_them(member, ds):
    """Float images in [0, 1] are accepted in this process as over Zenoh, rounded to the
    same uint8 bytes (wire.codec.check_image), so both paths plan the same query."""
    from enslsr.wire.codec import check_image

    a, b = ds.holdout[0], ds.holdout[3]
    fa, fb = a / 255.0, (b / 255.0).astype(np.float32)
    assert np.array_equal(check_image(fa, "start"), a)
    want = member.plan(a, b, images=False)
    got = member.plan(fa, fb, images=False)
    assert [p.nodes for p in got] == [p.nodes for p in want]


def test_decode_checks_its_latents(member):
    d = member.cfg.latent_dim
    assert member.decode(np.zeros((2, d))).shape == (2, SIZE, SIZE, 3)
    for bad, shown in (
        (np.zeros((1, d + 1)), f"must have shape (N, {d})"),
        (np.zeros((0, d)), "N >= 1"),
        (np.full((1, d), np.nan), "NaN or infinite"),
    ):
        with pytest.raises(InputError, match=re.escape(shown)):
            member.decode(bad)
