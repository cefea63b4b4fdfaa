"""Closed-loop episodes against a real deployed ensemble on loopback: every episode ends,
and over Zenoh the loop takes exactly the steps the in-process ensemble takes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from enslsr.deploy.deployment import Deployment
from enslsr.experiments import execute as X
from enslsr.tasks.env import TaskEnv
from enslsr.worker.slsr import SLSR
from tests.conftest import another_stacking_dataset


@pytest.fixture(scope="module")
def deployed(ensemble, tmp_path_factory):
    """The five tiny S-LSRs served by three workers (two members each, one alone)."""
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))
    dep = Deployment.up(paths, tmp_path_factory.mktemp("state"), port=0, members_per_worker=2)
    try:
        yield ds, paths, dep
    finally:
        dep.down()


def _same_steps(recs):
    drop = ("latency_ms", "missing")
    return [{k: v for k, v in r.items() if k not in drop} for r in recs]


@pytest.mark.parametrize(("method", "no_repeat"), [("ensemble", 0), ("naive", 0), ("ensemble", 2)])
def test_episodes_over_zenoh_equal_the_in_process_ones(deployed, method, no_repeat):
    ds, paths, dep = deployed
    assert len(dep.workers) == 3
    eps = X.random_episodes(ds.task, 3, 7)
    cfg = X.LoopConfig(max_steps=4, no_repeat=no_repeat)  # with it, requests avoid_first
    with dep.client() as client:
        remote = X.RemotePlanner(client, method, deadline=10.0, max_plans=20)
        got = X.run_episodes(TaskEnv(ds.task, size=32), remote, eps, seed=2, cfg=cfg)
    local = X.InProcessPlanner([SLSR.load(p) for p in paths], method, max_plans=20)
    want = X.run_episodes(TaskEnv(ds.task, size=32), local, eps, seed=2, cfg=cfg)
    assert _same_steps(got) == _same_steps(want)
    assert sum(r["steps"] for r in got) > 0  # the loop acted, not only asked
    for r in got:
        assert r["stop"] in X.STOPS and r["query_errors"] == [] and set(r["missing"]) <= {0}
        assert len(r["latency_ms"]) == r["queries"] >= 1


def robot_example():
    """examples/robot_loop.py as a module."""
    spec = importlib.util.spec_from_file_location(
        "robot_loop", Path(__file__).parents[2] / "examples" / "robot_loop.py"
    )
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    return example


def test_the_robot_example_runs_an_episode(deployed):
    example = robot_example()
    _, _, dep = deployed
    assert example.main(dep.endpoint, "enslsr/BoxStacking-v0", size=32, seed=1) in (True, False)


def test_the_robot_example_refuses_an_ensemble_of_another_task(deployed):
    from enslsr.errors import ConfigError

    example = robot_example()
    _, _, dep = deployed
    with pytest.raises(ConfigError, match="the ensemble plans stacking, not harvesting"):
        example.main(dep.endpoint, "enslsr/GrapeHarvesting-v0", size=32, seed=1)
    with pytest.raises(ConfigError, match=r"the members take \[32\] px images, not 64"):
        example.main(dep.endpoint, "enslsr/BoxStacking-v0", size=64, seed=1)


def test_execute_over_zenoh_refuses_a_dataset_of_another_fingerprint(deployed, tmp_path, capsys):
    from enslsr.cli import main

    _, _, dep = deployed
    other = another_stacking_dataset(tmp_path / "other")
    capsys.readouterr()
    argv = ["execute", "--task", "stacking", "--connect", dep.endpoint, "--episodes", "1"]
    assert main([*argv, "--data", str(other), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr execute: error: --data") and "the members were built on" in err


def test_the_robot_example_without_a_router_is_one_line_and_exit_2():
    """Run as its docstring says: nothing listens on the port, so one error line, status 2."""
    import subprocess
    import sys

    from enslsr.deploy.process import free_port

    script = Path(__file__).parents[2] / "examples" / "robot_loop.py"
    argv = [sys.executable, str(script), "--connect", f"tcp/127.0.0.1:{free_port()}"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robot_loop: error: NO_AGGREGATOR"), lines
