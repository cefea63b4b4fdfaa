"""Task presets: the paper's regime by default, the tasks' own rendering by name."""

from __future__ import annotations

import json

import pytest

from enslsr.cli import main
from enslsr.defaults import DEFAULT_PRESET, PRESETS, preset, preset_of
from enslsr.errors import ConfigError


def test_the_default_preset_is_the_papers_regime():
    assert DEFAULT_PRESET == "paper"
    assert preset("paper", "stacking")["lighting"] > 1.0
    assert preset("paper", "harvesting")["contrast"] < 1.0
    assert {k for k in preset("easy", "stacking") if k != "steps"} == set()


@pytest.mark.parametrize("task", ["stacking", "harvesting"])
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_presets_render_settings_are_recognised(task, name):
    render = {k: v for k, v in preset(name, task).items() if k != "steps"}
    assert preset_of(task, {"lighting": 1.0, "contrast": 1.0, **render}) == name


def test_other_settings_match_no_preset():
    assert preset_of("stacking", {"lighting": 1.3, "contrast": 1.0}) is None
    assert preset_of("stacking", {"lighting": 1.6, "contrast": 1.0, "harsh": 0.1}) is None


@pytest.mark.parametrize(
    ("name", "task", "field"), [("hard", "stacking", "preset"), ("paper", "folding", "task")]
)
def test_an_unknown_preset_or_task_names_the_value(name, task, field):
    with pytest.raises(ConfigError, match=repr(name if field == "preset" else task)) as err:
        preset(name, task)
    assert err.value.field == field


def _data(tmp_path, capsys, *args):
    out = tmp_path / "d"
    rc = main(
        [
            "data",
            "--task",
            "stacking",
            "--tuples",
            "8",
            "--holdout",
            "4",
            "--size",
            "16",
            "--out",
            str(out),
            "--json",
            "--quiet",
            *args,
        ]
    )
    assert rc == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_enslsr_data_renders_the_paper_preset_unless_told(tmp_path, capsys):
    assert _data(tmp_path, capsys)["render"]["lighting"] == 1.6
    assert _data(tmp_path, capsys, "--preset", "easy")["render"]["lighting"] == 1.0
    # an explicit setting wins over the preset
    assert _data(tmp_path, capsys, "--lighting", "1.2")["render"]["lighting"] == 1.2


@pytest.mark.parametrize(
    ("argv", "render"),
    [
        ([], {"lighting": 1.4}),  # the demo's own quick setting
        (["--preset", "paper"], {"lighting": 1.6}),
        (["--preset", "easy"], {}),
        (["--lighting", "1.2"], {"lighting": 1.2}),
        (["--task", "harvesting"], {"contrast": 0.78}),
    ],
)
def test_the_demo_renders_its_own_setting_unless_a_preset_or_a_value_is_given(
    monkeypatch, capsys, argv, render
):
    from enslsr.experiments import demo

    seen = {}

    def fake_run(out, **kw):  # what the command line hands the demo, not a demo run
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(demo, "run", fake_run)
    with pytest.raises(SystemExit):
        main(["demo", "--out", "x", *argv])
    assert {k: v for k, v in seen["render"].items() if v is not None} == render
    assert seen["steps"] == demo.DEMO_STEPS == 1800
    assert seen["batch_size"] == demo.DEMO_BATCH == 32


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--steps", "0"], "--steps must be an integer >= 1, got 0"),
        (["--batch-size", "1"], "--batch-size must be an integer >= 2, got 1"),
        (["--members", "0"], "--members must be an integer >= 1, got 0"),
        (["--tuples", "0"], "--tuples must be an integer >= 1, got 0"),
        (["--lighting", "-1"], "--lighting must be"),
    ],
)
def test_the_demo_refuses_bad_values_before_any_work(capsys, tmp_path, argv, shown):
    out = tmp_path / "d"
    assert main(["demo", "--out", str(out), "--in-process", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and shown in err, err
    assert not out.exists()


def test_the_demo_refuses_a_cache_of_another_size(capsys, tmp_path):
    from enslsr.tasks import dataset as D

    out = tmp_path / "d"
    ds = D.generate("stacking", 40, 10, seed=0, size=32, progress=False, lighting=1.4)
    D.save(ds, out / "data-stacking")  # the demo's own rendering, another size
    assert main(["demo", "--out", str(out), "--in-process", "--tuples", "50"]) == 2
    err = capsys.readouterr().err
    assert "holds 40 tuples, not 50" in err and err.count("\n") == 1, err


def test_the_demo_help_names_its_budget(capsys):
    from enslsr.experiments import demo

    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default {demo.DEMO_STEPS})" in text and f"(default {demo.DEMO_BATCH})" in text
