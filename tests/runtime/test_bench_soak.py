"""``enslsr bench soak`` on the tiny ensemble, small (the 20 000-query run is in
results/README.md): every valid query gets a plan_reply, every bad one the outcome the
protocol names, every process keeps running; the figures are only checked for presence."""

from __future__ import annotations

import json

from enslsr.cli import main as cli_main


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
    assert set(res["rss_growth_mb"]) == procs
    assert set(res["rss_mb"]) == {"start", "after_1000", "middle", "end"}
    assert res["client_shared_memory"] == "zenoh default (enabled)"
