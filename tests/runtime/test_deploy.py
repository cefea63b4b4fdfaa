"""``enslsr deploy up/status/add/remove/down`` and ``enslsr plan --connect`` end to end, and
the deployment library's refusals (a running member, an unknown one, an S-LSR of another
dataset, a worker that exits, a taken port, a recycled PID)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from enslsr.cli import main as cli_main
from enslsr.deploy.deployment import Deployment
from enslsr.deploy.process import Process, start_time, wait_until
from enslsr.errors import ConfigError, EnslsrError


def run(capsys, *argv) -> tuple[int, dict]:
    rc = cli_main([str(a) for a in argv] + ["--json"])
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    return rc, (json.loads(lines[-1]) if lines else {"stderr": err})


def maps_torch(pid: int) -> bool:
    """Whether process ``pid`` has torch's shared library mapped."""
    with open(f"/proc/{pid}/maps") as f:
        return any("libtorch" in line for line in f)


def test_deploy_lifecycle_and_remote_plan(ensemble, tmp_path, capsys, monkeypatch):
    from tests.runtime.conftest import foreign_slsr

    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))
    state = tmp_path / "state"
    common = ["--state", state, "--timeout", 90]
    try:
        rc, up = run(capsys, "deploy", "up", "--slsr", folder, "--members", 2, "--port", 0, *common)
        assert rc == 0, up
        assert up["live_members"] == [p.stem for p in paths[:2]] and up["aggregator"]
        assert up["fingerprint"] == ds.fingerprint  # pinned from the S-LSRs, not first-come
        rc, again = run(capsys, "deploy", "up", "--slsr", folder, "--port", 0, *common)
        assert rc == 2 and "bring it down first" in again["stderr"]

        rc, st = run(capsys, "deploy", "status", *common)
        assert rc == 0 and all(st["workers"].values())
        # the services that plan nothing never load torch (about 200 MB each); workers do
        dep = Deployment.load(state)
        assert not maps_torch(dep.router.pid) and not maps_torch(dep.aggregator.pid)
        assert all(maps_torch(p.pid) for p in dep.workers.values())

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
        rc, twice = run(capsys, "deploy", "add", "--slsr", paths[2], *common)
        assert rc == 2 and f"member {paths[2].stem} already runs" in twice["stderr"]
        # a file that is no S-LSR of this dataset is refused before a worker starts; a
        # worker that exits fails the add at once and is not recorded
        other = foreign_slsr(tmp_path)
        capsys.readouterr()  # what making it printed
        rc, foreign = run(capsys, "deploy", "add", "--slsr", other, *common)
        assert rc == 2 and "was built on dataset" in foreign["stderr"], foreign
        rc, png = run(capsys, "deploy", "add", "--slsr", start, *common)
        assert rc == 2 and str(start) in png["stderr"], png
        dep = Deployment.load(state)
        assert len(dep.workers) == 3
        spawn_worker = dep.start_worker
        monkeypatch.setattr(  # the worker refuses --threads 0 and exits
            dep, "start_worker", lambda p, m=None: spawn_worker(p, m, "--threads", "0")
        )
        with pytest.raises(EnslsrError, match="exited before its members joined"):
            dep.add(paths[3], timeout=90)
        assert Deployment.load(state).member_ids() == [p.stem for p in paths[:3]]
        rc, st = run(capsys, "deploy", "status", *common)
        assert rc == 0 and all(st["workers"].values())
        rc, removed = run(capsys, "deploy", "remove", "--member", paths[0].stem, *common)
        assert rc == 0 and removed["live_members"] == [p.stem for p in paths[1:3]]
        assert removed["removed"] == [paths[0].stem]
        rc, unknown = run(capsys, "deploy", "remove", "--member", "nobody", *common)
        assert rc == 2 and "--member: no member nobody" in unknown["stderr"]
        rc, planned = run(capsys, *argv, "--connect", up["endpoint"])
        assert rc == 0 and planned["answered"] == [p.stem for p in paths[1:3]]
        # the summary for a person says what went, not only the status after it
        rc = cli_main([str(a) for a in ["deploy", "remove", "--member", paths[2].stem, *common]])
        said = capsys.readouterr().out
        assert rc == 0 and said.startswith(f"removed {paths[2].stem}\n"), said

        dep = Deployment.load(state)
        procs = list(dep.processes().values())
        rc, down = run(capsys, "deploy", "down", *common)
        assert rc == 0 and set(down["stopped"]) == {"router", "aggregator", *dep.workers}
        assert not any(p.alive() for p in procs)
        rc, gone = run(capsys, "deploy", "status", *common)
        assert rc == 2 and "bring one up first" in gone["stderr"]
        rc, again = run(capsys, "deploy", "down", *common)  # down twice: nothing to stop
        assert rc == 0 and again["stopped"] == []
        rc, planned = run(capsys, *argv, "--connect", up["endpoint"], "--deadline", 1)
        assert rc == 2 and "NO_AGGREGATOR: cannot reach a Zenoh router" in planned["stderr"]
        assert "refused the session" not in planned["stderr"]  # nothing listens there now
    finally:  # whatever failed above, stop what the deployment started, by recorded PID
        if (state / "deploy.json").is_file():
            Deployment.load(state).down()


def test_members_started_by_hand_beside_the_recorded_ones_are_healthy(tmp_path):
    dep = Deployment(tmp_path / "state")
    dep.members = {"worker-a": ["a"], "worker-b": ["b"]}
    up = {"router": True, "aggregator": True, "workers": {"worker-a": True, "worker-b": True}}
    assert dep.healthy({**up, "live_members": ["a", "b"]})
    assert dep.healthy({**up, "live_members": ["a", "b", "by-hand"]})
    assert not dep.healthy({**up, "live_members": ["a", "by-hand"]})
    assert not dep.healthy(
        {**up, "workers": {"worker-a": True, "worker-b": False}, "live_members": ["a", "b"]}
    )


def test_up_on_a_taken_port_is_refused(ensemble, tmp_path):
    _, folder = ensemble
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConfigError, match=f"port {port} is taken") as e:
            Deployment.up(sorted(folder.glob("*.slsr"))[:1], tmp_path / "state", port=port)
    assert e.value.field == "port"
    assert not (tmp_path / "state" / "deploy.json").exists()  # nothing was started


def test_up_refuses_slsrs_of_two_datasets(ensemble, tmp_path):
    from tests.runtime.conftest import foreign_slsr

    _, folder = ensemble
    other = foreign_slsr(tmp_path)
    with pytest.raises(ConfigError, match="was built on dataset"):
        Deployment.up([sorted(folder.glob("*.slsr"))[0], other], tmp_path / "state", port=0)


def test_a_recycled_pid_is_never_signalled(tmp_path):
    """A record whose PID now belongs to another process (another start time) is not ours:
    not alive, and stop() sends it nothing."""
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        real = start_time(other.pid)
        stale = Process("worker", other.pid, str(int(real) - 1), "", [])  # started earlier
        assert not stale.alive() and not stale.send(9)
        assert stale.stop() is None
        assert other.poll() is None  # untouched
        assert Process("worker", other.pid, real, "", []).alive()
    finally:
        other.kill()
        other.wait()


def test_a_process_that_ignores_sigterm_is_killed():
    code = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "print('ready', flush=True); time.sleep(60)"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    rec = Process("stubborn", p.pid, start_time(p.pid), "", [], p)
    assert rec.stop(timeout=0.5) == -9 and not rec.alive()
    p.stdout.close()


def test_distributed_demo_runs_and_tears_down(ensemble, tmp_path):
    from enslsr.experiments.demo_distributed import run as demo

    _, folder = ensemble
    files = sorted(folder.glob("*.slsr"))
    # exactly the files given (as the demo gives the ones it evaluated), not the folder's
    summary = demo(tmp_path, [files[0], files[2]])
    assert summary["answered"] == [files[0].stem, files[2].stem]
    with Image.open(summary["plan_png"]) as im:
        assert im.format == "PNG"
    assert not (tmp_path / "deploy" / "deploy.json").exists()  # the deployment came down


def test_an_operator_repairs_a_deployment_with_restart_and_add(ensemble, tmp_path, capsys):
    """Killed processes are started again by `deploy restart` with their recorded settings
    (so status and down keep telling the truth), a member of a dead packed worker re-added
    takes over its record, and down says what had already ended."""
    import signal

    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))[:3]
    state = tmp_path / "state"
    common = ["--state", state, "--timeout", 90]
    names = [p.stem for p in paths]
    try:
        argv = ["deploy", "up", "--slsr", *paths, "--members-per-worker", 2, "--port", 0]
        rc, up = run(capsys, *argv, *common)
        assert rc == 0 and up["live_members"] == names, up
        dep = Deployment.load(state)
        assert dep.worker_of(names[0]) == dep.worker_of(names[1]) == "worker-00"
        # worker-NAME.log, NAME the record's key: a member "00" added later gets its own log
        assert Path(dep.workers["worker-00"].log).name == "worker-worker-00.log"
        killed = [dep.aggregator, dep.workers["worker-00"]]
        dep.signal("aggregator", signal.SIGKILL), dep.signal("worker-00", signal.SIGKILL)
        assert wait_until(lambda: not any(p.alive() for p in killed), 10)
        rc, st = run(capsys, "deploy", "status", *common)
        assert rc == 1 and not st["aggregator"] and not st["workers"]["worker-00"]
        assert st["not_live"] == names and not st["aggregator_answers"]
        rc, fixed = run(capsys, "deploy", "restart", *common)
        assert rc == 0 and fixed["restarted"] == ["aggregator", "worker-00"], fixed
        assert fixed["live_members"] == names and fixed["not_live"] == []
        rc, st = run(capsys, "deploy", "status", *common)
        assert rc == 0  # healthy again, by the record's own check
        rc, busy = run(capsys, "deploy", "restart", "aggregator", *common)
        assert rc == 2 and "aggregator runs (pid" in busy["stderr"]

        Deployment.load(state).signal("router", signal.SIGKILL)
        assert wait_until(lambda: not Deployment.load(state).router.alive(), 10)
        rc, fixed = run(capsys, "deploy", "restart", "router", *common)
        assert rc == 0 and fixed["restarted"] == ["router"] and fixed["live_members"] == names

        # the packed worker dies again; its first member is added back on its own
        Deployment.load(state).signal("worker-00", signal.SIGKILL)
        assert wait_until(lambda: not Deployment.load(state).workers["worker-00"].alive(), 10)
        rc, added = run(capsys, "deploy", "add", "--slsr", paths[0], *common)
        assert rc == 0 and names[0] in added["live_members"], added
        dep = Deployment.load(state)
        assert dep.worker_of(names[0]) == names[0] and dep.members["worker-00"] == [names[1]]
        rc, gone = run(capsys, "deploy", "remove", "--member", names[1], "--timeout", 30, *common)
        assert rc == 0 and gone["removed"] == [names[1]] and "worker-00" not in gone["workers"]
        rc, down = run(capsys, "deploy", "down", *common)
        assert (
            rc == 0
            and down["gone"] == []
            and set(down["stopped"]) == {"router", "aggregator", names[0], names[2]}
        )
    finally:
        if (state / "deploy.json").is_file():
            Deployment.load(state).down()


def test_a_deployment_is_a_context_manager_and_checks_its_arguments(ensemble, tmp_path):
    ds, folder = ensemble
    path = sorted(folder.glob("*.slsr"))[0]
    for kw, shown in (
        ({"members_per_worker": 1.5}, "members_per_worker must be an integer >= 1"),
        ({"timeout": -1}, "timeout must be a number of seconds > 0"),
    ):
        with pytest.raises(ConfigError, match=shown):
            Deployment.up([path], tmp_path / "bad", port=0, **kw)
        assert not (tmp_path / "bad" / "deploy.json").exists()  # nothing started
    with Deployment.up([path], tmp_path / "cm", port=0) as dep:
        procs = list(dep.processes().values())
        assert all(p.alive() for p in procs)
    assert not any(p.alive() for p in procs)
    assert not (tmp_path / "cm" / "deploy.json").exists()


def test_failed_repairs_leave_the_record_true(ensemble, tmp_path, capsys):
    """A failed add puts the record back; a member id that names a packed worker is
    refused; a restarted worker that exits fails the restart at once, naming it; an
    aggregator this deployment did not start blocks `restart aggregator`."""
    import shutil
    import signal

    from enslsr.deploy.process import spawn

    ds, folder = ensemble
    own = tmp_path / "slsr"
    own.mkdir()
    paths = [Path(shutil.copy(p, own)) for p in sorted(folder.glob("*.slsr"))[:3]]
    names = [p.stem for p in paths]
    state = tmp_path / "state"
    common = ["--state", state, "--timeout", 60]
    hand = None
    try:
        argv = ["deploy", "up", "--slsr", *paths[:2], "--members-per-worker", 2, "--port", 0]
        rc, up = run(capsys, *argv, *common)
        assert rc == 0, up
        rc, taken = run(
            capsys, "deploy", "add", "--slsr", paths[2], "--member", "worker-00", *common
        )
        assert rc == 2 and "names a worker of this deployment" in taken["stderr"]
        dep = Deployment.load(state)
        dead = dep.workers["worker-00"]
        dep.signal("worker-00", signal.SIGKILL)
        assert wait_until(lambda: not dead.alive(), 10)
        # add waits out the dead worker's lease first, so a stale listing is no success
        rc, failed = run(
            capsys, "deploy", "add", "--slsr", paths[0], *common[:2], "--timeout", 0.01
        )
        assert rc == 2, failed
        assert Deployment.load(state).members == {"worker-00": names[:2]}  # as it was
        paths[0].unlink(), paths[1].unlink()  # the worker cannot start again
        rc, broken = run(capsys, "deploy", "restart", "worker-00", *common)
        assert rc == 2 and "started worker-00, but worker worker-00 exited" in broken["stderr"]
        assert "no S-LSR file" in broken["stderr"]

        dep = Deployment.load(state)
        agg = dep.aggregator
        dep.signal("aggregator", signal.SIGKILL)
        assert wait_until(lambda: not agg.alive(), 10)
        hand = spawn("hand", ["aggregator", "--connect", dep.endpoint], tmp_path / "hand.log")
        assert wait_until(lambda: dep.roster() is not None, 30)
        rc, blocked = run(capsys, "deploy", "restart", "aggregator", *common)
        assert rc == 2 and "did not start serves the ensemble" in blocked["stderr"]
    finally:
        if hand is not None:
            hand.stop()
        if (state / "deploy.json").is_file():
            Deployment.load(state).down()


def test_two_commands_at_once_keep_every_worker_and_a_member_served_by_hand_is_refused(
    ensemble, tmp_path, capsys
):
    """Two `deploy add` started together on one state folder, and the library's add in
    this process beside them, run one after the other (the state lock), so the record
    keeps all three workers and `down` stops them; `add` of a member
    that a process this deployment did not start already serves is refused before any
    worker starts (its old listing passed for the new worker joining)."""
    from enslsr.deploy.process import spawn

    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))[:4]
    names = [p.stem for p in paths]
    state = tmp_path / "state"
    common = ["--state", state, "--timeout", 90]
    hand, adds = None, []
    try:
        rc, up = run(capsys, "deploy", "up", "--slsr", paths[0], "--port", 0, *common)
        assert rc == 0, up
        import threading

        lib_added: list = []
        lib = threading.Thread(  # the library's add in this process, beside the commands
            target=lambda: lib_added.append(Deployment.load(state).add(paths[3], timeout=90))
        )
        for p in paths[1:3]:
            argv = ["deploy", "add", "--slsr", p, *common, "--json"]
            adds.append(
                subprocess.Popen(
                    [sys.executable, "-m", "enslsr.cli", *map(str, argv)],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                )
            )
        lib.start()
        outs = [a.communicate(timeout=180) for a in adds]
        lib.join(180)
        assert [a.returncode for a in adds] == [0, 0] and len(lib_added) == 1, outs
        assert any("waiting for another deploy command" in err for _, err in outs), outs
        dep = Deployment.load(state)
        assert dep.member_ids() == names[:4]
        assert listed(dep) == set(names[:4])

        extra = sorted(folder.glob("*.slsr"))[4]
        hand = spawn(
            "hand",
            ["worker", "--slsr", str(extra), "--connect", dep.endpoint],
            tmp_path / "hand.log",
        )
        assert wait_until(lambda: extra.stem in listed(dep), 60)
        rc, refused = run(capsys, "deploy", "add", "--slsr", extra, *common)
        assert rc == 2 and f"member {extra.stem} already serves ensemble" in refused["stderr"]
        assert "did not start" in refused["stderr"]
        assert Deployment.load(state).member_ids() == names[:4]  # nothing recorded
        procs = list(Deployment.load(state).processes().values())
        rc, down = run(capsys, "deploy", "down", *common)
        assert rc == 0 and len(down["stopped"]) == 6, down  # router, aggregator, 4 workers
        assert not any(p.alive() for p in procs)
    finally:
        for a in adds:
            if a.poll() is None:
                a.kill()
                a.wait()
        if hand is not None:
            hand.stop()
        if (state / "deploy.json").is_file():
            Deployment.load(state).down()


def listed(dep: Deployment) -> set[str]:
    """The members the deployment's aggregator lists (none while it does not answer)."""
    st = dep.roster()
    return {i.member for i in st.members} if st else set()


def test_the_state_lock_waits_then_names_its_holder(tmp_path):
    import os
    import threading

    from enslsr.deploy.deployment import state_lock

    told: list[str] = []
    failed: list[Exception] = []
    done = threading.Event()

    def short():
        try:
            with state_lock(tmp_path / "s", wait=0.3, say=told.append):
                pass
        except ConfigError as e:
            failed.append(e)

    def later():
        with state_lock(tmp_path / "s", wait=30):
            done.set()

    with state_lock(tmp_path / "s", create=True):
        with state_lock(tmp_path / "s"):  # the same thread again: re-entrant
            pass
        other = threading.Thread(target=short)  # another thread contends like a process
        other.start()
        other.join(10)
        assert len(failed) == 1 and f"another deploy command (pid {os.getpid()})" in str(failed[0])
        assert len(told) == 1 and "waiting for another deploy command" in told[0]
        t = threading.Thread(target=later)
        t.start()
        assert not done.wait(0.3)  # still held here
    t.join(10)
    assert done.is_set()  # taken as soon as it was let go
    with pytest.raises(ConfigError, match="no deployment recorded in"):
        with state_lock(tmp_path / "typo" / "deep"):
            pass
    assert not (tmp_path / "typo").exists()  # a mistyped --state creates nothing


def test_a_lock_file_that_cannot_be_written_is_locked_for_reading(tmp_path, monkeypatch):
    """A read-only state folder: `down` must still stop the processes."""
    import errno
    import os

    from enslsr.deploy.deployment import state_lock

    (tmp_path / "deploy.lock").write_text("")
    real = os.open

    def read_only(path, flags, *a):
        if flags & (os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, flags, *a)

    monkeypatch.setattr(os, "open", read_only)
    told: list[str] = []
    with state_lock(tmp_path, say=told.append):
        pass
    assert told == []
    (tmp_path / "deploy.lock").unlink()
    with state_lock(tmp_path, say=told.append):  # none there and none can be made
        pass
    assert len(told) == 1 and "going on without the lock" in told[0]


def test_down_stops_its_own_processes_when_the_record_is_gone_or_unreadable(tmp_path):
    import shutil

    from enslsr.deploy.process import spawn

    for spoil in ("folder", "record"):
        state = tmp_path / spoil
        dep = Deployment(state, port=0)
        dep.router = spawn("router", ["router", "--listen", dep.endpoint], state / "r.log")
        dep.save()
        if spoil == "folder":
            shutil.rmtree(state)
        else:
            dep.state_file.write_text("{ not json")
        try:
            assert dep.down()["stopped"] == ["router"]
            assert not dep.router.alive()
        finally:
            dep.router.stop()


def test_commands_on_a_mistyped_state_folder_create_nothing(capsys, tmp_path):
    typo = tmp_path / "typo" / "deep"
    for argv in (["add", "--slsr", tmp_path / "x.slsr"], ["remove", "--member", "m"], ["restart"]):
        rc, out = run(capsys, "deploy", *argv, "--state", typo)
        assert rc == 2 and "no deployment recorded" in out["stderr"]
    assert not (tmp_path / "typo").exists()
