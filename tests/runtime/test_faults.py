"""Faults with real processes: members killed or hung mid-query, all members gone, the
aggregator killed and restarted. Each test leaves the five members running for the next."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from enslsr.client.api import Client
from enslsr.deploy.process import wait_until
from enslsr.errors import Code, RemoteError, TransportError
from tests.runtime.conftest import UP_S, Cluster, foreign_slsr, pairs


def restore(c: Cluster, client, paths) -> None:
    """Start whichever of the five members is not running and wait for all of them. A
    member whose process is gone is restarted only once the aggregator no longer lists it
    (so a new process never meets the old one's token and exits as a duplicate)."""
    down = [p for p in paths if not c.running(p.stem)]
    for p in down:
        c.procs.pop(p.stem, None)
    if down:
        c.wait_members(client, {p.stem for p in paths} - {p.stem for p in down})
    for p in down:
        c.worker(p)
    c.wait_members(client, {p.stem for p in paths})


@pytest.fixture(autouse=True)
def five_members(up):
    """Each test starts with all five members live, even after an earlier test failed."""
    _, paths, c, client = up
    for p in paths:
        if c.running(p.stem):
            c.kill(p.stem, signal.SIGCONT)
    restore(c, client, paths)


def fanned_out(client, before: int) -> None:
    """Wait until the aggregator has sent a query out to the members since ``before``."""
    count = lambda: client.status(timeout=1.0).counters["fanouts"]  # noqa: E731
    assert wait_until(lambda: count() > before, 10), "the query never reached the members"


def in_thread(fn):
    """Run ``fn`` in a thread; return a getter for its result or exception."""
    box: dict = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as e:
            box["error"] = e

    t = threading.Thread(target=run)
    t.start()

    def get(timeout: float):
        t.join(timeout)
        assert not t.is_alive(), "the client call did not return"
        if "error" in box:
            raise box["error"]
        return box["value"]

    return get


def test_sigkill_two_of_five_during_a_query(up):
    ds, paths, c, client = up
    names = [p.stem for p in paths]
    victims = names[:2]
    for v in victims:  # hold the query inside them, then kill them mid-query
        c.kill(v, signal.SIGSTOP)
    s, g = pairs(ds, 1, seed=10)[0]
    deadline = 8.0
    before = client.status().counters["fanouts"]
    result = in_thread(lambda: client.plan(s, g, deadline=deadline))
    fanned_out(client, before)
    for v in victims:
        c.kill(v, signal.SIGKILL)
    res = result(deadline + 5)
    assert res.answered == names[2:]
    assert res.missing == victims
    assert res.timings_ms["total"] < deadline * 1e3
    for v in victims:
        c.stop(v)
    restore(c, client, paths)


def test_sigstop_one_member_holds_the_deadline(up):
    ds, paths, c, client = up
    names = [p.stem for p in paths]
    hung = names[3]
    c.kill(hung, signal.SIGSTOP)
    try:
        s, g = pairs(ds, 1, seed=11)[0]
        res = client.plan(s, g, deadline=1.0)  # under the 2 s lease: still "live"
        assert res.answered == [n for n in names if n != hung]
        assert res.missing == [hung]
        assert res.timings_ms["total"] <= 1000 + 250  # answered at the deadline, loosely
    finally:
        c.kill(hung, signal.SIGCONT)
    c.stop(hung, signal.SIGKILL)
    restore(c, client, paths)


def test_a_quorum_with_grace_does_not_wait_for_a_hung_member(up):
    """Gather policy: with quorum 4 of 5 and a short grace the hung member is left out as
    soon as the grace passes, long before the deadline; without it the query waits for it
    until the deadline (the test above)."""
    ds, paths, c, client = up
    names = [p.stem for p in paths]
    hung = names[1]
    c.kill(hung, signal.SIGSTOP)
    try:
        s, g = pairs(ds, 1, seed=13)[0]
        deadline = 1.8  # under the 2 s lease: the hung member stays live throughout
        res = client.plan(s, g, deadline=deadline, quorum=len(names) - 1, grace=0.05)
        assert res.answered == [n for n in names if n != hung]
        assert res.missing == [hung]
        assert res.timings_ms["total"] < deadline * 1e3 / 2
    finally:
        c.kill(hung, signal.SIGCONT)
    # once the member is back, a grace long enough for everyone lets everyone answer
    every = lambda: client.plan(s, g, deadline=5.0, quorum=2, grace=2.0).answered  # noqa: E731
    assert wait_until(lambda: every() == names, 15)
    restore(c, client, paths)


def test_all_members_gone_is_a_clear_no_members_error(up):
    ds, paths, c, client = up
    for p in paths:
        c.stop(p.stem)
    c.wait_members(client, set())
    s, g = pairs(ds, 1, seed=12)[0]
    t0 = time.monotonic()
    with pytest.raises(RemoteError) as e:
        client.plan(s, g, deadline=3.0)
    assert e.value.code == Code.NO_MEMBERS and "no members" in e.value.message
    assert time.monotonic() - t0 < 3.0 + 1.0  # within the deadline (client's own timeout)
    restore(c, client, paths)


def test_all_members_killed_mid_query(up):
    ds, paths, c, client = up
    for p in paths:
        c.kill(p.stem, signal.SIGSTOP)
    s, g = pairs(ds, 1, seed=13)[0]
    before = client.status().counters["fanouts"]
    result = in_thread(lambda: client.plan(s, g, deadline=6.0))
    fanned_out(client, before)
    for p in paths:
        c.kill(p.stem, signal.SIGKILL)
    with pytest.raises(RemoteError) as e:
        result(6.0 + 5)
    assert e.value.code == Code.NO_MEMBERS
    for p in paths:
        c.stop(p.stem)
    restore(c, client, paths)


def test_aggregator_killed_and_restarted(up):
    ds, paths, c, client = up
    s, g = pairs(ds, 1, seed=14)[0]
    assert len(client.plan(s, g).answered) == len(paths)
    worker_pids = {p.stem: c.procs[p.stem].pid for p in paths}
    c.stop("aggregator", signal.SIGKILL)
    with pytest.raises(TransportError) as e:
        client.plan(s, g, deadline=2.0)
    assert e.value.code == Code.NO_AGGREGATOR and "aggregator" in e.value.message
    c.aggregator()
    c.wait_members(client, {p.stem for p in paths})  # learnt again from liveliness history
    # the new aggregator found every live member before it took queries (the start-up get
    # is issued before the history subscriber, after which Zenoh's get finds nothing)
    last = [ln for ln in c.log("aggregator").splitlines() if "live at start" in ln][-1]
    assert f"{len(paths)} members live at start ({len(paths)} with info)" in last, last
    res = client.plan(s, g)
    assert res.answered == [p.stem for p in paths] and res.missing == []
    assert worker_pids == {p.stem: c.procs[p.stem].pid for p in paths}  # workers untouched


def test_fingerprint_mismatch_is_excluded(up, tmp_path):
    """A member built on other data joins: it is listed as excluded, never selected from."""
    ds, paths, c, client = up
    c.worker(foreign_slsr(tmp_path), "stranger")
    c.wait_members(client, {p.stem for p in paths} | {"stranger"})
    s, g = pairs(ds, 1, seed=15)[0]
    res = client.plan(s, g)
    assert res.excluded == ["stranger"] and "stranger" not in res.answered
    assert all(p.member != "stranger" for p in res.plans)
    c.stop("stranger")
    c.wait_members(client, {p.stem for p in paths})


def test_full_queue_answers_overloaded(ensemble, tmp_path):
    """An aggregator with room for one waiting query refuses the rest at once."""
    ds, folder = ensemble
    c = Cluster(tmp_path, ensemble="tiny")
    try:
        c.aggregator("--workers", "1", "--queue", "1")
        p = sorted(folder.glob("*.slsr"))[0]
        # a long lease: the stopped member stays live however slowly the queries start
        # (with the 2 s default a busy machine saw all four answered NO_MEMBERS)
        c.worker(p, None, "--lease-ms", "60000")
        with Client(c.endpoint, ensemble="tiny", connect_timeout=UP_S) as client:
            c.wait_members(client, {p.stem})
            c.kill(p.stem, signal.SIGSTOP)  # the one query taken up waits for its deadline
            s, g = pairs(ds, 1, seed=16)[0]
            getters = [in_thread(lambda: client.plan(s, g, deadline=1.5)) for _ in range(4)]
            codes = []
            for get in getters:
                try:
                    get(10)
                    codes.append("plans")
                except RemoteError as e:
                    codes.append(e.code)
            assert Code.OVERLOADED in codes and set(codes) <= {Code.OVERLOADED, Code.DEADLINE}
            c.kill(p.stem, signal.SIGCONT)
            c.wait_members(client, {p.stem})
            assert client.plan(s, g, deadline=5.0).answered == [p.stem]
    finally:
        c.close()


def _cli_plan(c: Cluster, tmp_path, start, goal, *extra: str) -> tuple[int, str]:
    """``enslsr plan --connect`` in its own process; (exit status, stderr)."""
    import subprocess
    import sys

    from PIL import Image

    Image.fromarray(start).save(tmp_path / "s.png")
    Image.fromarray(goal).save(tmp_path / "g.png")
    argv = ["plan", "--start", tmp_path / "s.png", "--goal", tmp_path / "g.png"]
    argv += ["--out", tmp_path / "p.png", "--connect", c.endpoint, *extra]
    p = subprocess.run(
        [sys.executable, "-m", "enslsr.cli", *map(str, argv)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return p.returncode, p.stderr


def test_plan_command_line_errors_are_one_line(up, tmp_path):
    import numpy as np

    ds, paths, c, client = up
    names = [p.stem for p in paths]
    s, g = pairs(ds, 1, seed=17)[0]
    # a square image of another size is resized to the members' (plan's --json names it);
    # one that is not square is refused before it is sent
    rc, err = _cli_plan(c, tmp_path, np.zeros((16, 32, 3), np.uint8), g)
    assert rc == 2 and err.count("\n") == 1 and "not square" in err, err
    rc, err = _cli_plan(c, tmp_path, np.zeros((16, 16, 3), np.uint8), g)
    assert rc == 0, err
    for name in names:
        c.kill(name, signal.SIGSTOP)
    try:
        rc, err = _cli_plan(c, tmp_path, s, g, "--deadline", "0.5")
        # DEADLINE while the stopped members are still live; NO_MEMBERS if the command
        # took longer to start than their 2 s lease (a busy machine): one line either way
        assert rc == 2 and err.count("\n") == 1, err
        assert "DEADLINE" in err or "NO_MEMBERS" in err, err
        c.wait_members(client, set(), timeout=30)  # every lease has expired
        rc, err = _cli_plan(c, tmp_path, s, g)
        assert rc == 2 and err.count("\n") == 1 and "NO_MEMBERS" in err, err
    finally:
        for name in names:
            c.kill(name, signal.SIGCONT)
    c.wait_members(client, set(names), timeout=30)  # the same processes, back by themselves


def test_hung_member_is_dropped_after_its_lease_and_rejoins_on_resume(up):
    ds, paths, c, client = up
    names = [p.stem for p in paths]
    hung = names[1]
    c.kill(hung, signal.SIGSTOP)
    try:
        c.wait_members(client, set(names) - {hung}, timeout=20)  # lease 2 s
        s, g = pairs(ds, 1, seed=18)[0]
        res = client.plan(s, g, deadline=20.0)
        assert hung not in res.answered and res.missing == []  # not expected any more
        assert res.timings_ms["total"] < 10_000  # so not waited for
    finally:
        c.kill(hung, signal.SIGCONT)
    c.wait_members(client, set(names), timeout=30)  # same process, back by itself
    assert client.plan(*pairs(ds, 1, seed=19)[0]).answered == names


def test_router_restart_everyone_reconnects(ensemble, tmp_path):
    from enslsr.deploy.process import wait_port

    ds, folder = ensemble
    c = Cluster(tmp_path, ensemble="again")
    try:
        c.aggregator()
        p = sorted(folder.glob("*.slsr"))[0]
        c.worker(p)
        with Client(c.endpoint, ensemble="again", connect_timeout=UP_S) as client:
            c.wait_members(client, {p.stem})
            c.stop("router", signal.SIGKILL)
            # a client that outlives its router is told so, not to start an aggregator
            # (a query in flight when the router died may end as DEADLINE first)
            seen: list = []

            def said() -> bool:
                seen.append(_plan_error(client, ds))
                return "connection to the router was lost" in str(seen[-1])

            assert wait_until(said, 20, interval=0.1), seen[-3:]
            c.start("router", ["router", "--listen", c.endpoint])
            assert wait_port(c.port, 20)
            c.wait_members(client, {p.stem}, timeout=60)  # the same client, reconnected
            assert client.plan(*pairs(ds, 1, seed=20)[0]).answered == [p.stem]
        assert all(proc.alive() for proc in c.procs.values())
        for name in ("aggregator", p.stem):  # the services' logs show the outage
            log = c.log(name)
            assert "lost the connection to router" in log and "connected to router" in log, name
    finally:
        c.close()


def _plan_error(client, ds) -> str | None:
    """The error text of one plan query, None when it was answered."""
    try:
        client.plan(*pairs(ds, 1, seed=21)[0], deadline=1.0)
    except (RemoteError, TransportError) as e:
        return str(e)
    return None
