"""data -> train -> build -> plan -> evaluate through the command line, on a tiny problem."""

from __future__ import annotations

import json

from PIL import Image

from enslsr.cli import main
from tasks import dataset as D

KEYS = {"task", "method", "member", "pairs", "any", "all", "exists"}


def run(capsys, *argv: str) -> list[dict]:
    """Run the CLI, require success and a quiet stderr; return its JSON stdout lines."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert err == ""
    return [json.loads(line) for line in out.splitlines()]


def test_cli_end_to_end(tmp_path, capsys):
    data, models = tmp_path / "D", tmp_path / "M"
    [made] = run(
        capsys,
        "data",
        "--task",
        "stacking",
        "--tuples",
        60,
        "--holdout",
        30,
        "--size",
        32,
        "--seed",
        0,
        "--out",
        data,
        "--preview",
        tmp_path / "P.png",
        "--quiet",
    )
    ds = D.load(data)
    assert made["fingerprint"] == ds.fingerprint and made["tuples"] == 60
    assert ds.observations.shape == (120, 32, 32, 3) and ds.holdout.shape == (30, 32, 32, 3)
    with Image.open(tmp_path / "P.png") as im:
        assert im.format == "PNG"

    trained = run(
        capsys,
        "train",
        "--data",
        data,
        "--members",
        2,
        "--seed",
        0,
        "--out",
        models,
        "--epochs",
        2,
        "--width",
        4,
        "--threads",
        1,
        "--quiet",
    )
    assert [t["member"] for t in trained] == [0, 1]
    for m in (0, 1):
        assert (models / f"member-{m:02d}" / "mapping.pt").is_file()
    info = json.loads((models / "train.json").read_text())
    assert info["dataset_fingerprint"] == ds.fingerprint

    built = run(capsys, "build", "--models", models, "--cmax", 5, 20)
    names = sorted(p.name for p in (models / "slsr").glob("*.slsr"))
    assert names == ["m00-c20.slsr", "m00-c5.slsr", "m01-c20.slsr", "m01-c5.slsr"]
    assert len(built) == 4
    for b in built:
        cmax = 5 if b["slsr"].endswith("-c5.slsr") else 20
        assert b["components"] <= cmax and b["nodes"] >= 0 and b["edges"] >= 0

    start, goal = tmp_path / "a.png", tmp_path / "b.png"
    Image.fromarray(ds.holdout[0]).save(start)
    Image.fromarray(ds.holdout[1]).save(goal)
    [planned] = run(
        capsys,
        "plan",
        "--slsr",
        models / "slsr" / "m00-c20.slsr",
        "--start",
        start,
        "--goal",
        goal,
        "--out",
        tmp_path / "plan.png",
    )
    assert planned["plans"] == len(planned["actions"])
    assert all(len(step) == 4 for plan in planned["actions"] for step in plan)
    with Image.open(tmp_path / "plan.png") as im:
        assert im.format == "PNG" and im.width >= 2 * 32

    both = [models / "slsr" / "m00-c20.slsr", models / "slsr" / "m01-c20.slsr"]
    argv = [
        "evaluate",
        "--data",
        data,
        "--slsr",
        *both,
        "--pairs",
        20,
        "--seed",
        0,
        "--json",
        "--threads",
        1,
    ]
    rows = run(capsys, *argv)
    assert len(rows) == 2
    assert [r["member"] for r in rows] == ["m00-c20", "m01-c20"]
    for r in rows:
        assert KEYS <= set(r), r
        assert r["task"] == "stacking" and r["method"] == "single" and r["pairs"] == 20
        assert 0.0 <= r["all"] <= r["any"] <= r["exists"] <= 100.0
    assert run(capsys, *argv) == rows  # the same query pairs and plans again
    for method in ("naive", "ensemble"):
        [ens] = run(capsys, *argv, "--method", method)
        assert KEYS <= set(ens) and ens["method"] == method
        assert ens["member"] == "m00-c20+m01-c20" and ens["pairs"] == 20
        assert 0.0 <= ens["all"] <= ens["any"] <= ens["exists"] <= 100.0
    [edit] = run(capsys, *argv, "--method", "ensemble", "--similarity", "su_edit")
    assert edit["similarity"] == "su_edit"
    assert main([str(a) for a in argv] + ["--method", "ensemble", "--similarity", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
