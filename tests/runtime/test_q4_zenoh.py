"""q4's fault run on loopback with the tiny ensemble: a worker killed, another stopped and
resumed, a member added while episodes run; every episode ends in both runs."""

from __future__ import annotations

from enslsr.experiments import execute as X
from enslsr.experiments.q4_zenoh import FAULTS, fault_run, zenoh_table
from enslsr.tasks.env import TaskEnv


def test_every_episode_ends_clean_and_under_faults(ensemble, tmp_path):
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))
    extra = folder.parent / "extra" / "m00-c5.slsr"  # shares member 0's mapping module
    eps = X.random_episodes(ds.task, 5, 3)
    res = fault_run(
        paths,
        extra,
        TaskEnv(ds.task, size=32),
        eps,
        seed=0,
        cfg=X.LoopConfig(max_steps=3),
        state=tmp_path / "deploy",
        members_per_worker=2,
        deadline=5.0,
    )
    assert res["workers"] == 3
    for run in ("clean", "faults"):
        assert res[run]["ended"] and res[run]["episodes"] == 5
        assert len(res["records"][run]) == 5
    events = res["fault_events"]
    assert [e["fault"] for e in events] == [f for f, _ in FAULTS]
    assert all(e.get("sent", True) for e in events) and all("episode" in e for e in events)
    assert res["clean"]["answered"] == {"min": 5, "max": 5, "last": 5}
    assert res["faults"]["answered"]["min"] < 5  # the killed worker's members were gone
    assert "faults" in zenoh_table({**res, "episodes": 5})
