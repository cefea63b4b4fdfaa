"""`enslsr bench` wiring: a cached member's latent map reaches run_bench intact, and every
bench command refuses a bad value in one line, naming its flag, before any work."""

import json

import pytest

import enslsr.experiments.bench_roadmap as bench
from enslsr.cli import main


def test_bench_roadmap_on_a_member_map(monkeypatch, capsys):
    small = bench.synthetic_latent_map(120, n_states=12, seed=3)
    monkeypatch.setattr(bench, "member_latent_map", lambda models=None: small)
    assert main(["bench", "roadmap", "--json", "--cmax", "5"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["source"] == "member" and res["points"] == len(small[0])
    assert res["components_ours"] <= res["cmax"] == 5
    assert res["edges_ours"] >= res["edges_published"]


def test_bench_roadmap_refuses_a_folder_without_members(tmp_path, capsys):
    assert main(["bench", "roadmap", "--json", "--models", str(tmp_path)]) == 2
    assert "no trained 2500-tuple stacking member" in capsys.readouterr().err


def test_bench_select_prints_json(capsys):
    from enslsr.cli import main

    assert (
        main(["bench", "select", "--json", "--members", "3", "--plans", "5", "--repeats", "1"]) == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert {"ours_ms", "loop_ms", "ratio", "identical"} <= set(res)
    assert res["identical"] is True and res["members"] == 3


def test_bench_wake_prints_its_four_timings(capsys):
    assert main(["bench", "wake", "--json", "--runs", "5", "--idle-ms", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    kinds = ("hot", "after_idle", "after_spin", "after_idle_cores_busy")
    assert all(res[f"python_loop_cpu_{k}_ms"] > 0 for k in kinds), res
    assert res["after_idle_over_hot"] == pytest.approx(
        res["python_loop_cpu_after_idle_ms"] / res["python_loop_cpu_hot_ms"], abs=1e-3
    )
    assert res["runs"] == 5 and res["idle_ms"] == 1 and res["cpus"] >= 1


def test_the_wake_bench_stops_its_spinners_by_pid():
    import os

    from enslsr.experiments.bench_wake import busy_cores

    with busy_cores(2, max_s=60.0) as pids:
        assert len(set(pids)) == 2
        for pid in pids:
            os.kill(pid, 0)  # running
    for pid in pids:  # killed and reaped: the PID is no longer ours
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def _never(what: str):
    def refuse(*args, **kwargs):
        raise AssertionError(f"{what} ran before the bad value was refused")

    return refuse


@pytest.fixture
def nothing_expensive(monkeypatch):
    """Training, deploying, encoding, rendering and timing all fail the test: a bad value
    must be refused before any of them."""
    for target in (
        "enslsr.experiments.bench_serve.ensure_ensemble",
        "enslsr.deploy.deployment.scratch",
        "enslsr.experiments.bench_roadmap.member_latent_map",
        "enslsr.experiments.bench_roadmap.synthetic_latent_map",
        "enslsr.experiments.bench_select.synthetic_candidates",
        "enslsr.experiments.bench_train.time_size",
        "enslsr.experiments.bench_wake.cpu_ms",
    ):
        monkeypatch.setattr(target, _never(target))


BAD = [
    ("roadmap --synthetic --tuples 0", "--tuples must be an integer in [1, 10000]", "got 0"),
    ("roadmap --synthetic --tuples -5", "--tuples must be an integer in [1, 10000]", "got -5"),
    ("roadmap --tuples 10001", "--tuples must be an integer in [1, 10000]", "got 10001"),
    ("roadmap --synthetic --cmax 0", "--cmax must be an integer >= 1", "got 0"),
    ("select --repeats 0", "--repeats must be an integer in [1, 100]", "got 0"),
    ("select --repeats -2", "--repeats must be an integer in [1, 100]", "got -2"),
    ("select --repeats 101", "--repeats must be an integer in [1, 100]", "got 101"),
    ("select --members 0", "--members must be an integer in [2, 50]", "got 0"),
    ("select --members -1", "--members must be an integer in [2, 50]", "got -1"),
    ("select --members 1", "--members must be an integer in [2, 50]", "got 1"),
    ("select --members 100000 --plans 1000", "--members must be", "got 100000"),
    ("select --plans 0", "--plans must be an integer in [1, 100]", "got 0"),
    ("select --plans 101", "--plans must be an integer in [1, 100]", "got 101"),
    ("select --members 50 --plans 60", "--plans 60 with 50 members", "over the bound of 2500"),
    ("serve --members 0", "--members must be an integer >= 1", "got 0"),
    ("serve --members 2 --queries 0", "--queries must be an integer >= 1", "got 0"),
    ("serve --members 2 --queries -3", "--queries must be an integer >= 1", "got -3"),
    ("serve --concurrency 0", "--concurrency must be an integer >= 1", "got 0"),
    ("serve --concurrency 1 -4", "--concurrency must be an integer >= 1", "got -4"),
    ("serve --cmax 10 0", "--cmax must be an integer >= 1", "got 0"),
    ("serve --members-per-worker 0", "--members-per-worker must be", "got 0"),
    ("soak --members 0", "--members must be an integer >= 1", "got 0"),
    ("soak --cmax 0", "--cmax must be an integer >= 1", "got 0"),
    ("soak --queries 0", "--queries must be an integer >= 1", "got 0"),
    ("soak --sessions 0", "--sessions must be an integer >= 1", "got 0"),
    ("soak --max-seconds -1", "--max-seconds must be > 0", "got -1.0"),
    ("soak --max-seconds 0", "--max-seconds must be > 0", "got 0.0"),
    ("soak --max-seconds nan", "--max-seconds must be > 0", "got nan"),
    ("soak --bad-every -1", "--bad-every must be an integer >= 0", "got -1"),
    ("soak --far-every -3", "--far-every must be an integer >= 0", "got -3"),
    ("wake --runs 0", "--runs must be an integer in [1, 100000]", "got 0"),
    ("wake --runs 100001", "--runs must be an integer in [1, 100000]", "got 100001"),
    ("wake --idle-ms 0", "--idle-ms must be an integer in [1, 1000]", "got 0"),
    ("wake --idle-ms 1001", "--idle-ms must be an integer in [1, 1000]", "got 1001"),
    ("train --sizes 65536", "--sizes 65536:", "[16, 512]"),
    ("train --sizes 8", "--sizes 8:", "[16, 512]"),
    ("train --sizes 64 100", "--sizes 100:", "multiple of input_size 32"),
    ("train --sizes 96 --arch resnet", "--sizes 96:", "power of two"),
    ("train --steps 0", "--steps must be an integer in [1, 1000]", "got 0"),
    ("train --steps 100000000", "--steps must be an integer in [1, 1000]", "got 100000000"),
    ("train --warmup -1", "--warmup must be an integer in [0, 1000]", "got -1"),
    ("train --warmup 1001", "--warmup must be an integer in [0, 1000]", "got 1001"),
    ("train --batch-size 1", "--batch-size must be an integer in [2, 1024]", "got 1"),
    ("train --batch-size 1025", "--batch-size must be an integer in [2, 1024]", "got 1025"),
]


@pytest.mark.parametrize(("argv", "says", "value"), BAD, ids=[b[0] for b in BAD])
def test_bench_refuses_a_bad_value_in_one_line_before_any_work(
    argv, says, value, nothing_expensive, capsys
):
    extra = ["--device", "cpu"] if argv.startswith("train") else []
    assert main(["bench", *argv.split(), *extra, "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1, err
    assert err.startswith("enslsr bench: error: --"), err
    assert says in err and value in err, err


def test_bench_select_takes_its_bounds(capsys):
    assert main(["bench", "select", "--json", "--members", "2", "--plans", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["members"] == 2 and res["plans_per_member"] == 1 and res["identical"] is True


def test_the_bench_libraries_refuse_bad_counts_too():
    from enslsr.errors import ConfigError
    from enslsr.experiments import bench_roadmap, bench_select

    with pytest.raises(ConfigError, match="repeats") as e:
        bench_select.run_bench(members=2, plans=1, repeats=0)
    assert e.value.field == "repeats"
    with pytest.raises(ConfigError) as e:
        bench_roadmap.synthetic_latent_map(0)
    assert e.value.field == "tuples"
    with pytest.raises(ConfigError) as e:
        bench_roadmap.run_bench(n_tuples=bench_roadmap.MAX_TUPLES + 1)
    assert e.value.field == "tuples"
