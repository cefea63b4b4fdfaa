"""``enslsr bench soak`` on the tiny ensemble, small (the 20 000-query run is in
results/README.md): every valid query gets a plan_reply, every bad one the outcome the
protocol names, every process keeps running; the figures are only checked for presence."""

from __future__ import annotations

import json

from enslsr.cli import main as cli_main
from enslsr.experiments.bench_soak import memory_figures, snapshot_points


def test_bench_soak_answers_every_valid_query_and_refuses_every_bad_one(ensemble, capsys):
    _, folder = ensemble
    argv = ["bench", "soak", "--slsr", str(folder), "--cmax", "20", "--members", "2"]
    argv += ["--queries", "300"]  # the tiny ensemble's folder holds c_max 20 S-LSRs
    argv += ["--sessions", "4", "--far-every", "150", "--max-seconds", "240", "--json"]
    assert cli_main(argv) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["queries"] == 300 and res["valid"] > 0 and res["bad"] > 0
    assert res["unanswered"] == 0 and res["bad_unexpected"] == 0, res["outcomes"]
    far = res["outcomes"]["far-over-size"]  # dropped by the router: never a service's answer
    assert sum(far.values()) == 2 and set(far) <= {"no reply", "timeout"}, far
    assert all(res["processes_alive_at_end"].values())
    assert res["logs"] is None  # a clean run removes its deployment folder
    procs = {"router", "aggregator", "worker-m00-c20", "worker-m01-c20"}
    # 300 queries: no after_1000 baseline, so no growth from it; the growth from the start
    assert res["rss_growth_mb"] is None and set(res["rss_growth_from_start_mb"]) == procs
    assert set(res["rss_mb"]) == {"start", "middle", "end"}
    for snap in res["rss_mb"].values():  # the peak is over every reading
        assert all(res["rss_peak_mb"][k] >= snap[k] for k in procs), (snap, res["rss_peak_mb"])
    assert res["client_shared_memory"] == "zenoh default (enabled)"


def test_bench_soak_names_the_flag_of_a_folder_it_cannot_serve(ensemble, capsys):
    _, folder = ensemble  # 5 S-LSRs at c_max 20; refused before anything is deployed
    argv = ["bench", "soak", "--slsr", str(folder), "--json"]
    assert cli_main([*argv, "--cmax", "7", "--members", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr bench: error: --cmax: ") and err.count("\n") == 1, err
    assert "0 S-LSRs at c_max 7, not 2" in err
    assert cli_main([*argv, "--cmax", "20", "--members", "6"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr bench: error: --members: ") and "5 S-LSRs" in err, err


def test_the_after_1000_snapshot_is_taken_only_after_1000_queries():
    assert snapshot_points(300) == {150: ["middle"]}
    assert snapshot_points(999) == {499: ["middle"]}
    assert snapshot_points(1) == {1: ["middle"]}
    assert snapshot_points(1000) == {500: ["middle"], 1000: ["after_1000"]}
    assert snapshot_points(2000) == {1000: ["after_1000", "middle"]}  # both, one moment
    assert snapshot_points(20_000) == {1000: ["after_1000"], 10_000: ["middle"]}


def test_memory_figures_fold_every_snapshot_into_the_peak():
    short = {"start": {"a": 50.0}, "middle": {"a": 53.0}, "end": {"a": 55.0}}
    res = memory_figures(short, {"a": 51.0})  # the sampler never saw the end's 55
    assert res["rss_peak_mb"] == {"a": 55.0}
    assert res["rss_growth_mb"] is None  # no after_1000 baseline in a short run
    assert res["rss_growth_from_start_mb"] == {"a": 5.0}
    assert list(res["rss_mb"]) == ["start", "middle", "end"]
    long = {**short, "after_1000": {"a": 54.0}}
    res = memory_figures(long, {"a": 70.0})
    assert res["rss_peak_mb"] == {"a": 70.0}
    assert res["rss_growth_mb"] == {"a": 1.0}  # the end minus after_1000, as before
    assert list(res["rss_mb"]) == ["start", "after_1000", "middle", "end"]
