"""Interrupted long jobs: what a rerun finds. Every cache a rerun trusts is written whole or
not at all, a temporary file of a killed writer goes with the next write, and a process
started for its parent's lifetime (the demo's services and trainers, a benchmark's) stops
when that parent is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from enslsr.errors import ConfigError, DatasetError
from enslsr.files import replacing, sweep_temps, write_text
from enslsr.tasks import dataset as D


class Cut(KeyboardInterrupt):
    """Ctrl-C in the middle of a write."""


def _cut(*_a, **_kw):
    raise Cut()


def test_an_interrupted_write_leaves_neither_the_file_nor_its_temporary(tmp_path):
    target = tmp_path / "cache.json"
    target.write_text("old")
    with pytest.raises(Cut), replacing(target) as tmp:
        tmp.write_text("half")
        raise Cut()
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "cache.json"
    ]
    write_text(target, "new")
    assert target.read_text() == "new" and len(list(tmp_path.iterdir())) == 1


def test_a_killed_writers_temporary_goes_with_a_later_write(tmp_path):
    from enslsr.files import STALE_S

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"mapping.pt.{dead.pid}.1234.tmp"
    fresh = tmp_path / f"x.2025.npz.{dead.pid}.77.tmp"  # PID free here, but just written:
    live = tmp_path / f"mapping.pt.{os.getpid()}.99.tmp"  # (another host's?) / ours, running
    notes = [tmp_path / "notes.tmp", tmp_path / f"my-notes.{dead.pid}.tmp"]  # not a writer's
    for p in (stale, fresh, live, *notes):
        p.write_bytes(b"x")
    old = time.time() - STALE_S - 60
    for p in (stale, live, *notes):
        os.utime(p, (old, old))
    write_text(tmp_path / "train.json", "{}")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([fresh.name, live.name, *(p.name for p in notes), "train.json"])
    assert sweep_temps(tmp_path / "missing") == []


def test_a_truncated_states_file_is_one_error(tmp_path, small):
    D.save(small, tmp_path / "d")
    path = tmp_path / "d" / "states.npz"
    whole = path.read_bytes()
    for size in (len(whole) // 2, 0):
        path.write_bytes(whole[:size])
        with pytest.raises(DatasetError, match="cannot read the true states"):
            D.load(tmp_path / "d").states()


def test_two_saves_into_one_folder_take_turns(tmp_path):
    import threading

    sets = [D.generate("stacking", 30 + 10 * k, 6, seed=k, size=32) for k in range(2)]
    done = []
    threads = [
        threading.Thread(target=lambda ds=ds: done.append(D.save(ds, tmp_path / "d")))
        for ds in sets
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(done) == 2
    got = D.load(tmp_path / "d")  # whole: one of the two, its fingerprint verified
    assert got.fingerprint in {ds.fingerprint for ds in sets}


def test_an_interrupted_artifact_write_leaves_no_temporary(tmp_path, monkeypatch):
    from enslsr import files
    from enslsr.worker import artifact

    artifact.write(tmp_path / "a.slsr", "slsr", {"x": 1})
    monkeypatch.setattr(files.os, "replace", _cut)
    with pytest.raises(Cut):
        artifact.write(tmp_path / "a.slsr", "slsr", {"x": 2})
    assert [p.name for p in tmp_path.iterdir()] == ["a.slsr"]
    assert artifact.read(tmp_path / "a.slsr", "slsr")["x"] == 1


@pytest.fixture
def small():
    return D.generate("stacking", 30, 6, seed=0, size=32)


def test_a_dataset_rewrite_cut_short_is_no_dataset(tmp_path, small, monkeypatch):
    D.save(small, tmp_path / "d")
    other = D.generate("stacking", 30, 6, seed=1, size=32)
    monkeypatch.setattr(np, "savez", _cut)  # after observations.npy and holdout.npy
    with pytest.raises(Cut):
        D.save(other, tmp_path / "d")
    monkeypatch.undo()
    assert not (tmp_path / "d" / "manifest.json").exists()  # so `enslsr data` makes it again
    assert not [p for p in (tmp_path / "d").iterdir() if p.name.endswith(".tmp")]
    with pytest.raises(DatasetError, match="no manifest.json"):
        D.load(tmp_path / "d")
    D.save(other, tmp_path / "d")
    assert D.load(tmp_path / "d").fingerprint == other.fingerprint


@pytest.mark.parametrize("name", ["observations.npy", "tuples.npz"])
def test_a_truncated_dataset_file_is_one_error_not_a_traceback(tmp_path, small, name):
    D.save(small, tmp_path / "d")
    path = tmp_path / "d" / name
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 3])
    with pytest.raises(DatasetError, match="unreadable dataset"):
        D.load(tmp_path / "d")


def test_a_truncated_holdout_cache_is_rendered_again(tmp_path, small):
    from enslsr.experiments.questions import fresh_holdout
    from enslsr.tasks.holdout import UnreadableHoldout, load_holdout

    D.save(small, tmp_path / "d")
    ds = D.load(tmp_path / "d")
    path = tmp_path / "holdout-7.npz"
    clean = fresh_holdout(ds, path, {"holdout_seed": 7})
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])  # a write cut short by an older version
    with pytest.raises(UnreadableHoldout):
        load_holdout(path, ds)
    again = fresh_holdout(ds, path, {"holdout_seed": 7})
    assert np.array_equal(again.holdout, clean.holdout) and path.read_bytes() == whole
    # a holdout of another dataset is a real conflict: refused, not overwritten
    other = D.generate("stacking", 30, 6, seed=5, size=32)
    D.save(other, tmp_path / "o")
    with pytest.raises(DatasetError, match="holds the holdout of dataset"):
        fresh_holdout(D.load(tmp_path / "o"), path, {"holdout_seed": 7})
    assert path.read_bytes() == whole


def test_train_info_is_not_rewritten_when_it_says_the_same(tmp_path, small, monkeypatch):
    from enslsr.worker import workspace

    D.save(small, tmp_path / "d")
    ds = D.load(tmp_path / "d")
    path = workspace.write_train_info(tmp_path / "m", ds, 0)
    monkeypatch.setattr(workspace, "write_text", _cut)  # a read-only folder, say
    assert workspace.write_train_info(tmp_path / "m", ds, 0) == path  # nothing to write
    with pytest.raises(Cut):
        workspace.write_train_info(tmp_path / "m", ds, 1)


def test_the_demo_refuses_data_of_another_seed_and_members_of_another_task(tmp_path):
    from enslsr.experiments import demo

    kw = {"tuples": 20, "members": 1, "pairs": 5, "distributed": False, "holdout": 60}
    demo.run(tmp_path, steps=2, **kw)
    with pytest.raises(ConfigError, match="rendered with seed 0, not 1; use another --out"):
        demo.run(tmp_path, steps=2, seed=1, **kw)
    mapping = tmp_path / "models" / "member-00" / "mapping.pt"
    stamp = mapping.stat().st_mtime_ns
    with pytest.raises(ConfigError, match="members of a stacking demo, not harvesting"):
        demo.run(tmp_path, steps=2, task="harvesting", **kw)
    assert mapping.stat().st_mtime_ns == stamp  # the stacking members are kept


def test_experiment_refuses_an_out_it_cannot_write_before_any_work(tmp_path, capsys, monkeypatch):
    from pathlib import Path

    from enslsr.cli import main
    from enslsr.experiments import questions

    monkeypatch.setattr(questions, "run", _cut)
    afile = tmp_path / "afile"
    afile.write_text("")
    argv = ["experiment", "q1", "--task", "stacking", "--runs", str(tmp_path), "--out"]
    assert main([*argv, str(afile)]) == 2
    assert f"cannot create the folder {afile}" in capsys.readouterr().err
    # a folder that exists but takes no files (read-only), as the probe file finds out
    (tmp_path / "ro").mkdir()

    def refuse(self, data):
        raise OSError(30, "Read-only file system", str(self))

    monkeypatch.setattr(Path, "write_bytes", refuse)
    assert main([*argv, str(tmp_path / "ro")]) == 2
    err = capsys.readouterr().err
    assert "Read-only file system" in err and str(tmp_path / "ro") in err


def _gone(pid: int, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _parent(code: str) -> tuple[subprocess.Popen, int]:
    """A parent process that runs ``code`` (which prints its child's PID) and then sleeps."""
    body = textwrap.dedent(code) + "\nimport time\nfor _ in range(600):\n    time.sleep(0.1)\n"
    parent = subprocess.Popen(
        [sys.executable, "-c", body], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    line = parent.stdout.readline().strip()
    assert line.isdigit(), line
    return parent, int(line)


def test_a_child_tied_to_its_parent_stops_when_the_parent_is_killed():
    parent, child = _parent(
        """
        import subprocess, sys, os
        code = ("import os, time\\nfrom enslsr.runtime.signals import die_with_parent\\n"
                f"die_with_parent({os.getpid()})\\nfor _ in range(600): time.sleep(0.1)")
        p = subprocess.Popen([sys.executable, "-c", code])
        print(p.pid, flush=True)
        """
    )
    try:
        time.sleep(1.0)  # the child has asked the kernel by now
        assert not _gone(child, 0.1)
        parent.kill()  # SIGKILL: nothing of the parent's runs on the way out
        parent.wait(10)
        assert _gone(child), "the child outlived its killed parent"
    finally:
        for pid in (child,):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        parent.kill()
        parent.wait(10)


def test_an_owned_service_stops_when_the_process_that_spawned_it_is_killed(tmp_path):
    """The demo's router (and aggregator, workers) started with ``owned=True``."""
    from enslsr.deploy.process import free_port, start_time

    port = free_port()
    log = tmp_path / "router.log"
    parent, child = _parent(
        f"""
        from pathlib import Path
        from enslsr.deploy.process import spawn, wait_port
        p = spawn("router", ["router", "--listen", "tcp/127.0.0.1:{port}"], Path({str(log)!r}),
                  owned=True)
        wait_port({port}, 30)
        print(p.pid, flush=True)
        """
    )
    start = start_time(child)
    try:
        parent.kill()
        parent.wait(10)
        assert _gone(child), "the router outlived the process that owned it"
    finally:
        if start is not None and start_time(child) == start:
            os.kill(child, signal.SIGKILL)
        parent.kill()
        parent.wait(10)


def test_sighup_stops_a_command_unless_it_runs_under_nohup():
    from enslsr.runtime.signals import stop_signals

    before = signal.getsignal(signal.SIGHUP)
    try:
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
        assert signal.SIGHUP in stop_signals()
        signal.signal(signal.SIGHUP, signal.SIG_IGN)  # what nohup leaves
        assert signal.SIGHUP not in stop_signals()
        assert {signal.SIGINT, signal.SIGTERM} <= set(stop_signals())
    finally:
        signal.signal(signal.SIGHUP, before)


def test_a_command_hung_up_on_says_interrupted(tmp_path):
    """A terminal closed under a running command: one line, exit 128 + SIGHUP."""
    cmd = [sys.executable, "-m", "enslsr.cli", "bench", "wake", "--runs", "100000", "--json"]
    p = subprocess.Popen(  # SIGHUP at its default, whatever this process has (xdist: ignored)
        cmd,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL),
    )
    try:
        time.sleep(3.0)  # past the imports
        p.send_signal(signal.SIGHUP)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
        p.wait(10)
    assert p.returncode == 128 + signal.SIGHUP, err
    assert "enslsr bench: interrupted" in err and "Traceback" not in err


def test_the_wake_benchs_spinners_stop_when_the_bench_is_killed():
    parent, first = _parent(
        """
        from enslsr.experiments.bench_wake import busy_cores
        cm = busy_cores(2, max_s=120.0)
        pids = cm.__enter__()
        print(pids[0], flush=True)
        print(pids[1], flush=True)
        """
    )
    second = int(parent.stdout.readline().strip())
    try:
        parent.kill()
        parent.wait(10)
        assert _gone(first) and _gone(second), "a spinner outlived the killed bench"
    finally:
        for pid in (first, second):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
