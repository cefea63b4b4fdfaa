"""q4 on a tiny scale: outputs and keys, the fixed goals, resumption from the cache."""

from __future__ import annotations

import json

import pytest

from enslsr.cli import main
from enslsr.errors import ConfigError
from enslsr.experiments import q4
from enslsr.tasks.env import TaskEnv

TINY = {"tuples": 80, "holdout": 40, "size": 32, "epochs": 1, "width": 4}
KW = dict(members_n=2, episodes=3, repetitions=1, max_steps=3, scarce=60, progress=False)


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    root = tmp_path_factory.mktemp("q4")
    runs, out = root / "runs", root / "results"
    return runs, out, q4.run("stacking", runs=runs, out=out, scale=TINY, **KW)


def test_outputs_and_keys(ran):
    runs, out, res = ran
    saved = json.loads((out / "q4-stacking.json").read_text())
    assert saved == res
    for key in ("ensemble_success", "single_best_success", "single_mean_success", "naive_success"):
        assert 0.0 <= res[key] <= 100.0 and res[key] == res["default"][key]
    assert res["default"]["tuples"] == 80 and res["scarce"]["tuples"] == 60
    assert len(res["default"]["members"]) == 2 * len(q4.CMAXES)
    assert all(m.endswith(f"-n{q4.MIN_NODE_SIZE}") for m in res["default"]["members"])
    for size in ("default", "scarce"):
        r = res[size]
        assert len(r["fixed"]["ensemble"]) == 5 and all(0 <= h <= 1 for h in r["fixed"]["ensemble"])
        assert r["single_best"] in r["random"]["single"]
        assert [a["min_agreement"] for a in r["abstention"]] == list(q4.THRESHOLDS)
        assert r["abstention"][0]["success"] == r["ensemble_success"]
    md = (out / "q4-stacking.md").read_text()
    assert "ENS-LSR (paper, folding) | 5/5 | 5/5 | 4/5 | 5/5 | 3/5 | 88 %" in md
    assert "min agreement" in md
    for png in ("q4-stacking.png", "q4-stacking-strip.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    assert (runs / "tuples-60" / "stacking" / "data" / "manifest.json").is_file()


def test_rerun_reuses_every_cached_episode_set(ran):
    runs, out, res = ran
    cached = sorted((runs / "stacking" / "q4").glob("*.json"))
    assert cached and (runs / "tuples-60" / "stacking" / "q4" / "ensemble-random.json").is_file()
    mtimes = {p: p.stat().st_mtime_ns for p in cached}
    again = q4.run("stacking", runs=runs, out=out, scale=TINY, **KW)
    assert {k: v for k, v in again.items() if k != "eval_s"} == {
        k: v for k, v in res.items() if k != "eval_s"
    }
    assert mtimes == {p: p.stat().st_mtime_ns for p in cached}


def test_shards_split_the_episode_sets_and_a_last_run_assembles_them(ran):
    runs, out, res = ran
    caches = [runs / "tuples-60" / "stacking" / "q4"]  # the scarce size's sets: enough work
    files = {p for c in caches for p in c.glob("*.json")}
    results = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    for p in files:
        p.unlink()
    made, left = [], []
    for i in range(2):
        before = {p for c in caches for p in c.glob("*.json")}
        r = q4.run("stacking", runs=runs, out=out, scale=TINY, shard=(i, 2), **KW)
        made.append({p for c in caches for p in c.glob("*.json")} - before)
        left.append(r["scarce"]["left_to_other_shards"])
        assert r["default"]["left_to_other_shards"] == []  # every default-size set cached
        assert r["shard"] == f"{i}/2" and "ensemble_success" not in r
    assert made[0] and made[1] and not made[0] & made[1] and made[0] | made[1] == files
    assert len(left[0]) == len(made[1]) and left[1] == []  # shard 1 found shard 0's sets
    assert results == {p: p.stat().st_mtime_ns for p in out.iterdir()}  # shards write none
    assert not any(p.suffix == ".tmp" for c in caches for p in c.iterdir())
    mtimes = {p: p.stat().st_mtime_ns for p in files}
    again = q4.run("stacking", runs=runs, out=out, scale=TINY, **KW)
    assert _outcomes(again) == _outcomes(res)  # the same episodes, step for step
    assert mtimes == {p: p.stat().st_mtime_ns for p in files}  # nothing computed again


def _outcomes(obj, path=""):
    """Every figure of a q4 result but the wall-clock ones (latencies, eval_s), flattened."""
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = enumerate(obj)
    else:
        return {path: obj}
    out = {}
    for k, v in items:
        if k not in ("latency_ms", "eval_s"):
            out |= _outcomes(v, f"{path}/{k}")
    return out


@pytest.mark.parametrize("shard", ["2/2", "1", "a/b", "-1/2"])
def test_a_bad_shard_is_named(shard, capsys, tmp_path):
    argv = ["experiment", "q4", "--task", "stacking", "--runs", str(tmp_path), "--quiet"]
    assert main([*argv, "--out", str(tmp_path), f"--shard={shard}"]) == 2
    err = capsys.readouterr().err
    assert "--shard" in err and repr(shard) in err, err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("task", sorted(q4.FIXED))
def test_fixed_goals_are_distinct_legal_and_of_growing_length(task):
    start, goals = q4.FIXED[task]
    env = TaskEnv(task, size=16)
    dist = [env.reset(options={"start": start, "goal": g})[1]["distance"] for g in goals]
    assert len(set(goals)) == 5 and all(d > 0 for d in dist) and dist == sorted(dist)
    assert len(q4.fixed_episodes(task, 3)) == 15


def test_bad_arguments_are_named():
    with pytest.raises(ConfigError, match="task"):
        q4.run("folding")
    with pytest.raises(ConfigError, match="repetitions"):
        q4.run("stacking", repetitions=0)


@pytest.mark.parametrize(
    "extra, flag",
    [
        (["--repetitions", "0"], "--repetitions"),
        (["--episodes", "0"], "--episodes"),
        (["--max-steps", "0"], "--max-steps"),
        (["--members", "1"], "--members"),
    ],
)
def test_the_command_names_bad_flags(extra, flag, capsys, tmp_path):
    argv = ["experiment", "q4", "--task", "stacking", "--runs", str(tmp_path), "--quiet"]
    assert main([*argv, "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr experiment: error: ") and flag in err, err
    assert not any(tmp_path.iterdir())  # refused before anything was rendered or trained


@pytest.mark.parametrize(
    "experiment, extra, shown",
    [
        ("q1", ["--steps", "0"], "--steps must be an integer >= 1, got 0"),
        ("q1", ["--pairs", "0"], "--pairs must be an integer >= 1, got 0"),
        ("q1", ["--seed", "-1"], "--seed must be an integer in [0, 4294967295]"),
        ("q1", ["--holdout-seed", "-1"], "--holdout-seed must be an integer in [0, 4294967295]"),
        ("q1", ["--episodes", "5"], "--episodes is an option of q4, not q1"),
        ("q3", ["--zenoh"], "--zenoh is an option of q4, not q3"),
        ("q2", ["--cmax", "5"], "--cmax is swept by q2 itself"),
        ("cmax", ["--cmax", "5"], "--cmax is swept by cmax itself"),
        ("q4", ["--pairs", "10"], "--pairs is not an option of q4"),
        ("q4", ["--holdout-seed", "3"], "--holdout-seed is not an option of q4"),
        ("q4", ["--zenoh", "--shard", "0/2"], "--shard does not apply to q4 --zenoh"),
        ("q4", ["--deadline", "3"], "--deadline applies to q4 --zenoh only"),
        ("q4", ["--zenoh", "--members", "3", "--members-per-worker", "5"], "needs 3 or more"),
        ("q4", ["--shard", "2/2"], "--shard must be I/N with 0 <= I < N, got '2/2'"),
    ],
)
def test_experiment_refuses_what_it_would_ignore_before_any_work(
    experiment, extra, shown, capsys, tmp_path
):
    argv = ["experiment", experiment, "--task", "stacking", "--runs", str(tmp_path), "--quiet"]
    assert main([*argv, "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr experiment: error: ") and shown in err, err
    flag = extra[0] if extra[0] != "--zenoh" or len(extra) == 1 else extra[-2]
    assert err.count(f"{flag} ") + err.count(f"{flag}:") <= 2 and err.count("\n") == 1, err
    assert f"{flag}: {flag}" not in err, err
    assert not any(tmp_path.iterdir())  # refused before anything was rendered or trained


def test_a_runs_folder_of_another_preset_is_refused(tmp_path):
    """Data rendered with the paper preset's lighting is not reused for the easy preset
    (which leaves lighting to the task: 1.0)."""
    from enslsr.experiments.questions import prepare

    tiny = {"tuples": 40, "holdout": 10, "size": 32, "epochs": 1, "width": 4}
    prepare("stacking", tmp_path, 1, 0, progress=False, scale={**tiny, "lighting": 1.6})
    with pytest.raises(ConfigError, match=r"rendered with lighting 1.6, not 1.0") as e:
        prepare("stacking", tmp_path, 1, 0, progress=False, scale=tiny)
    assert e.value.field == "runs"
    with pytest.raises(ConfigError, match="use another runs folder") as e:
        prepare("stacking", tmp_path, 1, 1, progress=False, scale={**tiny, "lighting": 1.6})
    assert e.value.field == "runs"  # another seed: named as the runs folder, not --out
