"""`enslsr bench roadmap` wiring: a cached member's latent map reaches run_bench intact."""

import json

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
