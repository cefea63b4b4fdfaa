"""The experiment runner on a tiny scale: outputs, keys, resumption from the cache."""

from __future__ import annotations

import json

import pytest

from enslsr.errors import ConfigError
from enslsr.experiments import questions as Q

TINY = {"tuples": 80, "holdout": 40, "size": 32, "epochs": 1, "width": 4}


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    root = tmp_path_factory.mktemp("q")
    runs, out = root / "runs", root / "results"
    res = {
        q: Q.run(q, "stacking", runs=runs, out=out, members=3, pairs=15, progress=False, scale=TINY)
        for q in ("q1", "q2", "q3", "quality", "cmax")
    }
    return runs, out, res


def test_q1_keys_and_files(ran):
    runs, out, res = ran
    q1 = json.loads((out / "q1-stacking.json").read_text())
    assert q1 == res["q1"]
    assert q1["m"] == [3]
    for key in ("ensemble_all", "naive_all", "single_mean_all", "single_best_all"):
        assert len(q1[key]) == 1 and 0.0 <= q1[key][0] <= 100.0
    assert q1["single_min_all"][0] <= q1["single_mean_all"][0] <= q1["single_best_all"][0]
    assert len(q1["single"]) == 3
    for key in ("ensemble_optimal", "ensemble_duplicates", "ensemble_extra_actions"):
        assert len(q1[key]) == 1
    assert q1["ensemble_duplicates"] in ([0.0], [None])  # members answer distinct sequences
    for r in q1["single"]:
        assert r["exists_minus_all"] == pytest.approx(r["exists"] - r["all"], abs=0.01)
        assert "decoded_readable_pure_nodes" in r and "observed_readable_pure_nodes" in r
    assert (out / "q1-stacking.md").read_text().startswith("| m |")
    assert (out / "q1-stacking.png").read_bytes()[:4] == b"\x89PNG"


def test_q2_has_every_cmax(ran):
    _, out, res = ran
    q2 = res["q2"]
    assert q2["cmax"] == list(Q.Q2_CMAX)
    assert len(q2["single_all"]) == len(q2["single_exists"]) == len(Q.Q2_CMAX)
    assert (out / "q2-stacking.png").is_file() and "% exists" in (
        out / "q2-stacking.md"
    ).read_text()


def test_quality_compares_every_option(ran):
    _, out, res = ran
    rows = res["quality"]["options"]
    assert [r["option"] for r in rows] == [o[0] for o in Q.QUALITY_OPTIONS]
    assert rows[0]["distinct"] is False and rows[-1]["compose"] and rows[-1]["merge_quantile"]
    assert any(r["merge_evidence"] and r["compose"] and not r["merge_quantile"] for r in rows)
    for r in rows[1:]:
        assert r["ensemble_duplicates"] in (0.0, None)
    assert (out / "quality-stacking.md").read_text().startswith("| option |")
    cov = res["quality"]["coverage"]
    assert 0.0 <= cov["optimal_observed"] <= cov["optimal_composed"]
    assert cov["optimal_composed"] <= cov["optimal_chained"] <= 100.0
    assert cov["optimal_roadmap"] <= cov["optimal_chained"]
    assert "training data allows at best" in (out / "quality-stacking.md").read_text()


def test_cmax_sweeps_the_q1_ensemble_and_its_default_row_is_q1(ran):
    _, out, res = ran
    rows = res["cmax"]["rows"]
    assert [r["cmax"] for r in rows] == list(Q.CMAX_SWEEP) and Q.CMAX in Q.CMAX_SWEEP
    assert res["cmax"]["default_cmax"] == Q.CMAX == res["q1"]["cmax"]
    for r in rows:
        assert len(r["single_all"]) == len(r["single_exists_minus_all"]) == 3
        assert r["single_best_all"] == max(r["single_all"])
        assert r["members_with_wrong_plans"] == sum(w >= 1.0 for w in r["single_exists_minus_all"])
    # the row at the default c_max is q1's own ensemble at m = members
    row = rows[list(Q.CMAX_SWEEP).index(Q.CMAX)]
    q1 = res["q1"]
    assert row["ensemble_all"] == q1["ensemble_all"][-1] == row["ensemble_all_m3"]
    assert row["naive_all"] == q1["naive_all"][-1]
    assert row["single_all"] == [r["all"] for r in q1["single"]]
    md = (out / "cmax-stacking.md").read_text()
    assert md.startswith("| c_max |") and f"| {Q.CMAX} (default) |" in md
    head = md.splitlines()[0]  # three members: m = 3 is the ensemble, one column for it
    assert head.count("(m = 3)") == 2 and "3 / 3" not in head  # ENS-LSR's and naive's
    assert all(line.count("|") == head.count("|") for line in md.splitlines())
    assert (out / "cmax-stacking.png").read_bytes()[:4] == b"\x89PNG"


def test_q1_at_another_cmax_is_the_sweeps_row(ran, tmp_path):
    runs, _, res = ran
    other = next(c for c in Q.CMAX_SWEEP if c != Q.CMAX)

    kw = {"runs": runs, "out": tmp_path, "members": 3, "pairs": 15, "progress": False}
    q1 = Q.run("q1", "stacking", scale={**TINY, "cmax": other}, **kw)
    row = res["cmax"]["rows"][list(Q.CMAX_SWEEP).index(other)]
    assert q1["cmax"] == other and q1["single"][0]["member"] == f"m00-c{other}"
    assert q1["ensemble_all"][-1] == row["ensemble_all"]
    assert [r["all"] for r in q1["single"]] == row["single_all"]


def test_q3_has_every_measure(ran):
    _, _, res = ran
    for k in Q.Q3_MEASURES:
        assert len(res["q3"][f"{k}_all"]) == 1
    # the default measure of q3 is the one q1 reports
    assert res["q3"]["s_all"] == res["q1"]["ensemble_all"]


def test_rerun_reuses_the_cache_and_gives_the_same_result(ran):
    runs, out, res = ran
    mtimes = {p: p.stat().st_mtime for p in runs.rglob("*.pt")}
    again = Q.run(
        "q1", "stacking", runs=runs, out=out, members=3, pairs=15, progress=False, scale=TINY
    )
    assert {k: v for k, v in again.items() if k != "eval_s"} == {
        k: v for k, v in res["q1"].items() if k != "eval_s"
    }
    assert mtimes == {p: p.stat().st_mtime for p in runs.rglob("*.pt")}


def test_bad_arguments_are_named():
    with pytest.raises(ConfigError, match="q9"):
        Q.run("q9", "stacking")
    with pytest.raises(ConfigError, match="members"):
        Q.run("q1", "stacking", members=2)


def test_a_bad_cmax_is_refused_before_anything_is_made(tmp_path):
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ConfigError, match=f"cmax must be an integer >= 1, got {bad!r}"):
            Q.run("q1", "stacking", runs=tmp_path, out=tmp_path, scale={"cmax": bad})
    assert not list(tmp_path.iterdir())  # no dataset rendered, no member trained


@pytest.mark.parametrize(
    "setting, shown",
    [({"lighting": 1.5}, "lighting 1.0, not 1.5"), ({"contrast": 0.8}, "contrast 1.0, not 0.8")],
)
def test_a_cached_dataset_with_other_render_settings_is_refused(ran, setting, shown):
    runs, out, _ = ran
    with pytest.raises(ConfigError, match=shown):
        Q.run(
            "q1",
            "stacking",
            runs=runs,
            out=out,
            members=3,
            pairs=15,
            progress=False,
            scale={**TINY, **setting},
        )
