"""``make demo``'s cache: reused when it matches, redone (not an error) when it does not."""

from __future__ import annotations

import json

from enslsr.defaults import DEFAULT_CMAX
from enslsr.experiments import demo
from enslsr.worker import artifact

KW = {"tuples": 20, "members": 1, "pairs": 5, "distributed": False, "holdout": 60}


def test_the_demo_reuses_its_cache_and_redoes_a_stale_member(tmp_path):
    summary = demo.run(tmp_path, steps=2, **KW)
    text = demo.report(summary)
    assert f"single m00-c{DEFAULT_CMAX}" in text and "naive ensemble" in text and "ENS-LSR" in text
    assert (tmp_path / "summary.json").is_file()
    assert list(summary["phases_s"]) == ["data", "train", "roadmaps", "evaluate", "plan"]
    assert "train " in text.splitlines()[-1]  # the last line: seconds in all and per step
    mapping = tmp_path / "models" / "member-00" / "mapping.pt"
    slsr = tmp_path / "models" / "slsr" / f"m00-c{DEFAULT_CMAX}.slsr"
    evaluation = tmp_path / "evaluation.json"
    first = (mapping.stat().st_mtime_ns, slsr.stat().st_mtime_ns, evaluation.stat().st_mtime_ns)
    again = demo.run(tmp_path, steps=2, **KW)  # same settings: nothing is redone
    assert (mapping.stat().st_mtime_ns, slsr.stat().st_mtime_ns) == first[:2]
    assert evaluation.stat().st_mtime_ns == first[2]  # nor evaluated again
    assert [again[k] for k in ("single", "naive", "ensemble")] == [
        json.loads(json.dumps(summary[k])) for k in ("single", "naive", "ensemble")
    ]
    evaluation.write_text('{"key": ')  # a write cut short: evaluated again, no crash
    assert demo.run(tmp_path, steps=2, **KW)["ensemble"] == again["ensemble"]
    assert json.loads(evaluation.read_text())["results"]["ensemble"] == again["ensemble"]
    # Other settings (as after an update of the demo's defaults): the member is trained
    # again and its S-LSR rebuilt, where train_member alone refuses the stale folder.
    assert (tmp_path / "plan.png").is_file()
    demo.run(tmp_path, steps=3, **KW)
    assert artifact.read(mapping, "mapping")["manifest"]["config"]["steps"] == 3
    assert slsr.stat().st_mtime_ns != first[1]
    assert evaluation.stat().st_mtime_ns != first[2]  # a new member: evaluated anew


def test_the_demo_renders_with_its_settings_and_refuses_a_cache_of_others(tmp_path):
    import pytest

    from enslsr.errors import ConfigError

    summary = demo.run(tmp_path, steps=2, render={"lighting": 1.6, "contrast": None}, **KW)
    assert summary["render"]["lighting"] == 1.6 and summary["steps"] == 2
    assert summary["batch_size"] == demo.DEMO_BATCH
    with pytest.raises(ConfigError, match="lighting 1.6, not 1.0"):
        demo.run(tmp_path, steps=2, render={"lighting": 1.0}, **KW)


def test_side_by_side_trains_each_missing_member_in_its_own_process_once(tmp_path):
    from enslsr.tasks import dataset as D
    from enslsr.worker.train import TrainConfig, is_trained
    from enslsr.worker.workspace import member_dir

    ds = D.generate("stacking", 20, 5, seed=0)
    D.save(ds, tmp_path / "data")
    models = tmp_path / "models"
    demo.train_side_by_side(tmp_path / "data", ds, models, 2, seed=0, steps=2)
    cfg = TrainConfig(steps=2, batch_size=demo.DEMO_BATCH)  # the demo's batch by default
    assert all(is_trained(ds, member_dir(models, m), member=m, seed=0, cfg=cfg) for m in (0, 1))
    stamps = [(member_dir(models, m) / "mapping.pt").stat().st_mtime_ns for m in (0, 1)]
    demo.train_side_by_side(tmp_path / "data", ds, models, 2, seed=0, steps=2)  # all reused
    assert stamps == [(member_dir(models, m) / "mapping.pt").stat().st_mtime_ns for m in (0, 1)]
    # another batch size is another training run: both members trained again, with it
    demo.train_side_by_side(tmp_path / "data", ds, models, 2, seed=0, steps=2, batch_size=4)
    four = TrainConfig(steps=2, batch_size=4)
    assert all(is_trained(ds, member_dir(models, m), member=m, seed=0, cfg=four) for m in (0, 1))


def test_the_demo_without_progress_prints_nothing_itself(tmp_path, capfd):
    """``enslsr demo --quiet`` (and ``--json``, whose stdout is the one JSON line)."""
    summary = demo.run(tmp_path, steps=2, progress=False, **KW)
    out, err = capfd.readouterr()
    assert (out, err) == ("", "") and summary["ensemble"] is not None
    demo.run(tmp_path / "loud", steps=2, **KW)
    assert "[demo] rendering" in capfd.readouterr().out


def test_the_demo_report_counts_the_plans_over_zenoh_in_words():
    row = {"member": "m00-c10", "all": 100.0, "exists": 100.0}
    summary = {"pairs": 3, "cmax": 10, "single": [row], "naive": row, "ensemble": row}
    summary |= {"wall_s": 1.0, "phases_s": {}}
    for plans, said in ((1, "1 plan in 2.0 ms"), (2, "2 plans in 2.0 ms")):
        summary["distributed"] = {
            "answered": ["m00-c10"],
            "plans": plans,
            "query_ms": 2.0,
            "plan_png": "p.png",
        }
        assert said in demo.report(summary)
