"""data -> train -> build -> plan -> evaluate through the command line, on a tiny problem."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from enslsr.cli import main
from enslsr.tasks import dataset as D

KEYS = {"task", "method", "member", "pairs", "any", "all", "exists"}


def run(capsys, *argv: str) -> dict:
    """Run the CLI with ``--json``, require success and a quiet stderr; return its JSON."""
    rc = main([str(a) for a in argv] + ["--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert err == ""
    [line] = out.splitlines()
    return json.loads(line)


def test_cli_end_to_end(tmp_path, capsys):
    data, models = tmp_path / "D", tmp_path / "M"
    made = run(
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
    assert [t["member"] for t in trained["members"]] == [0, 1]
    digests = [t["weights_sha256"] for t in trained["members"]]
    assert all(len(d) == 64 for d in digests) and digests[0] != digests[1]
    for m in (0, 1):
        assert (models / f"member-{m:02d}" / "mapping.pt").is_file()
    info = json.loads((models / "train.json").read_text())
    assert info["dataset_fingerprint"] == ds.fingerprint

    built = run(capsys, "build", "--models", models, "--cmax", 5, 20)["slsrs"]
    names = sorted(p.name for p in (models / "slsr").glob("*.slsr"))
    assert names == ["m00-c20.slsr", "m00-c5.slsr", "m01-c20.slsr", "m01-c5.slsr"]
    assert sorted(b["slsr"] + ".slsr" for b in built) == names
    for b in built:
        cmax = 5 if b["slsr"].endswith("-c5") else 20
        assert b["components"] <= cmax and b["nodes"] >= 0 and b["edges"] >= 0

    start, goal = tmp_path / "a.png", tmp_path / "b.png"
    Image.fromarray(ds.holdout[0]).save(start)
    Image.fromarray(ds.holdout[1]).save(goal)
    planned = run(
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
        "--threads",
        1,
    ]
    rows = run(capsys, *argv)["results"]
    assert len(rows) == 2
    assert [r["member"] for r in rows] == ["m00-c20", "m01-c20"]
    for r in rows:
        assert KEYS <= set(r), r
        assert r["task"] == "stacking" and r["method"] == "single" and r["pairs"] == 20
        assert 0.0 <= r["all"] <= r["any"] <= r["exists"] <= 100.0
    assert run(capsys, *argv)["results"] == rows  # the same query pairs and plans again
    for method in ("naive", "ensemble"):
        ens = run(capsys, *argv, "--method", method)
        assert KEYS <= set(ens) and ens["method"] == method
        assert ens["member"] == "m00-c20+m01-c20" and ens["pairs"] == 20
        assert 0.0 <= ens["all"] <= ens["any"] <= ens["exists"] <= 100.0
    edit = run(capsys, *argv, "--method", "ensemble", "--similarity", "su_edit")
    assert edit["similarity"] == "su_edit"
    with pytest.raises(SystemExit) as e:  # a usage error, named by argparse
        main([str(a) for a in argv] + ["--method", "ensemble", "--similarity", "nope"])
    assert e.value.code == 2 and "nope" in capsys.readouterr().err
