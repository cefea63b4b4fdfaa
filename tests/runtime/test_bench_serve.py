"""``enslsr bench serve`` wiring on the tiny ensemble (figures are not checked, only keys)."""

from __future__ import annotations

import json
import tempfile

import pytest

from enslsr.cli import main as cli_main

KEYS = {
    "distributed_p50_ms",
    "distributed_p99_ms",
    "inprocess_p50_ms",
    "ratio_p50",
    "throughput_qps",
    "worker_rss_mb",
    "c1_p50_ms",
    "c2_p50_ms",
    "member_plan_cpu_hot_ms",
    "member_plan_cpu_after_idle_ms",
    "machine_pauses_per_s",
    "python_loop_cpu_after_idle_ms",
    "python_loop_cpu_after_spin_ms",
    "python_loop_cpu_after_idle_cores_busy_ms",
    "member_plan_cpu_after_spin_ms",
    "member_plan_cpu_after_idle_cores_busy_ms",
    "machine_pause_max_ms",
    "distributed_p99_over_p50",
    "floor_one_hop_p50_ms",
    "floor_two_hop_p50_ms",
    "floor_direct_one_hop_p50_ms",
    "floor_direct_two_hop_p50_ms",
    "router_two_hop_ms",
    "limit_p50_ms",
    "distributed_over_limit",
}


def test_bench_serve_prints_its_keys(ensemble, capsys, tmp_path, monkeypatch):
    _, folder = ensemble
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where its deployment lives
    argv = ["bench", "serve", "--members", "2", "--queries", "6", "--concurrency", "1", "2"]
    assert cli_main([*argv, "--slsr", str(folder), "--cmax", "20", "--json"]) == 0  # the folder's
    assert not list(tmp_path.iterdir())  # its deployment's state folder is gone
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert KEYS <= set(res), sorted(KEYS - set(res))
    assert res["identical_selections"] == "6/6" and res["members"] == 2
    assert res["member_plan_cpu_hot_ms"] > 0 and res["member_plan_cpu_after_idle_ms"] > 0
    # the floor was measured; the limit adds the slowest member's plan time to two hops
    assert res["floor_one_hop_p50_ms"] > 0
    assert 0 < res["pss_mb_total"] <= res["rss_mb_total"]  # PSS shares what RSS repeats
    assert 0 < res["floor_two_hop_p50_ms"] <= res["limit_p50_ms"]
    # ... and again between peers connected straight to each other, without the router
    assert res["floor_direct_one_hop_p50_ms"] > 0 and res["floor_direct_two_hop_p50_ms"] > 0
    routed, direct = res["floor_two_hop_p50_ms"], res["floor_direct_two_hop_p50_ms"]
    assert res["router_two_hop_ms"] == pytest.approx(routed - direct, abs=1e-3)
    assert res["process_plan_max_p50_ms"] == res["member_plan_max_p50_ms"]  # a worker each


def test_a_floor_peer_needs_a_router_or_a_listen_endpoint(capsys):
    assert cli_main(["bench", "floor-peer", "--role", "echo"]) == 2
    assert "needs --connect (a router) or --listen" in capsys.readouterr().err


def test_bench_serve_takes_the_members_at_one_cmax(ensemble, capsys):
    _, folder = ensemble
    argv = ["bench", "serve", "--members", "2", "--queries", "2", "--concurrency", "1"]
    assert cli_main([*argv, "--slsr", str(folder), "--cmax", "7", "--json"]) == 2
    err = capsys.readouterr().err  # none at that c_max: --cmax is what is wrong
    assert err.startswith("enslsr bench: error: --cmax: ") and err.count("\n") == 1, err
    assert "0 S-LSRs at c_max 7, not 2" in err
    argv[3] = "6"  # the folder holds 5 at c_max 20: too many members asked for
    assert cli_main([*argv, "--slsr", str(folder), "--cmax", "20", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr bench: error: --members: ") and "5 S-LSRs" in err, err


def test_bench_serve_packs_a_mapping_modules_members_in_one_worker(ensemble, capsys):
    _, folder = ensemble  # extra/: every mapping module at c_max 5 and 10, file neighbours
    argv = ["bench", "serve", "--members", "4", "--queries", "4", "--concurrency", "1"]
    argv += ["--slsr", str(folder.parent / "extra"), "--cmax", "5", "10"]
    assert cli_main([*argv, "--members-per-worker", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["members"] == 4 and res["members_per_worker"] == 2 and res["workers"] == 2
    assert res["identical_selections"] == "4/4"
    # the limit takes a worker's two members planned in turn, not the slowest one alone
    assert res["process_plan_max_p50_ms"] > res["member_plan_max_p50_ms"]
    assert cli_main([*argv, "--members-per-worker", "0", "--json"]) == 2
    assert "--members-per-worker must be an integer >= 1, got 0" in capsys.readouterr().err


def test_a_scratch_deployment_keeps_its_logs_when_the_body_fails(ensemble, tmp_path, monkeypatch):
    from enslsr.deploy.deployment import scratch

    _, folder = ensemble
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    try:
        with scratch(sorted(folder.glob("*.slsr"))[:1], "scratch-", port=0) as dep:
            procs = list(dep.processes().values())
            assert all(p.alive() for p in procs)
            raise KeyError("boom")
    except KeyError:
        pass
    [state] = tmp_path.iterdir()
    assert any((state / "logs").iterdir())  # kept for a person to read
    assert not any(p.alive() for p in procs)  # and every process stopped
