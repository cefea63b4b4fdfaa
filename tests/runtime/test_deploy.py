"""``enslsr deploy up/status/add/remove/down`` and ``enslsr plan --connect`` end to end."""

from __future__ import annotations

import json

from PIL import Image

from enslsr.cli import main as cli_main
from enslsr.cli_runtime import _teardown, alive


def run(capsys, *argv) -> tuple[int, dict]:
    rc = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    return rc, (json.loads(lines[-1]) if lines else {"stderr": err})


def test_deploy_lifecycle_and_remote_plan(ensemble, tmp_path, capsys):
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))
    state = tmp_path / "state"
    common = ["--state", state, "--timeout", 90]
    try:
        rc, up = run(
            capsys, "deploy", "up", "--ensemble", folder, "--members", 2, "--port", 0, *common
        )
        assert rc == 0, up
        assert up["live_members"] == [p.stem for p in paths[:2]] and up["aggregator"]
        rc, again = run(capsys, "deploy", "up", "--ensemble", folder, "--port", 0, *common)
        assert rc == 2 and "deploy down" in again["stderr"]

        rc, st = run(capsys, "deploy", "status", *common)
        assert rc == 0 and all(st["workers"].values())

        start, goal = tmp_path / "a.png", tmp_path / "b.png"
        Image.fromarray(ds.holdout[0]).save(start)
        Image.fromarray(ds.holdout[1]).save(goal)
        png = tmp_path / "plan.png"
        argv = ["plan", "--start", start, "--goal", goal, "--out", png]
        rc, planned = run(capsys, *argv, "--connect", up["endpoint"])
        assert rc == 0 and planned["answered"] == up["live_members"] and planned["missing"] == []
        with Image.open(png) as im:
            assert im.format == "PNG"

        rc, added = run(capsys, "deploy", "add", "--slsr", paths[2], *common)
        assert rc == 0 and added["live_members"] == [p.stem for p in paths[:3]]
        rc, removed = run(capsys, "deploy", "remove", "--member", paths[0].stem, *common)
        assert rc == 0 and removed["live_members"] == [p.stem for p in paths[1:3]]
        rc, planned = run(capsys, *argv, "--connect", up["endpoint"])
        assert rc == 0 and planned["answered"] == [p.stem for p in paths[1:3]]

        recorded = json.loads((state / "deploy.json").read_text())
        rc, down = run(capsys, "deploy", "down", *common)
        assert rc == 0
        procs = [recorded["router"], recorded["aggregator"], *recorded["workers"].values()]
        assert not any(alive(r) for r in procs)
        rc, gone = run(capsys, "deploy", "status", *common)
        assert rc == 2 and "deploy up" in gone["stderr"]
        rc, planned = run(capsys, *argv, "--connect", up["endpoint"], "--deadline", 1)
        assert rc == 2 and "NO_AGGREGATOR: cannot reach a Zenoh router" in planned["stderr"]
    finally:  # whatever failed above, stop what the deployment started, by recorded PID
        if (state / "deploy.json").is_file():
            _teardown(json.loads((state / "deploy.json").read_text()))


def test_distributed_demo_runs_and_tears_down(ensemble, tmp_path, capsys):
    from experiments.demo_distributed import run as demo

    _, folder = ensemble
    summary = demo(tmp_path, folder, members=2)
    assert summary["answered"] == [p.stem for p in sorted(folder.glob("*.slsr"))[:2]]
    with Image.open(summary["plan_png"]) as im:
        assert im.format == "PNG"
    assert not (tmp_path / "deploy" / "deploy.json").exists()  # deploy down ran
