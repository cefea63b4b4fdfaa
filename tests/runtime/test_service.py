"""Real processes on loopback: a router, the aggregator and five workers.

Equivalence with the in-process ensemble, bad input at both the aggregator and a worker,
members joining and leaving, and a bounded load run.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import msgpack
import numpy as np
import pytest

from enslsr import wire
from enslsr.aggregator.ensemble import plan_ensemble
from enslsr.client.api import Client
from enslsr.deploy.process import wait_until
from enslsr.errors import Code, RemoteError
from enslsr.wire import PlanRequest
from enslsr.worker.slsr import SLSR
from enslsr.worker.workspace import name_of
from tests.runtime.conftest import UP_S, pairs, race_two_aggregators

LOAD_QUERIES = int(os.environ.get("ENSLSR_LOAD_QUERIES", "400"))
LOAD_LIMIT_S = float(os.environ.get("ENSLSR_LOAD_LIMIT_S", "240"))


def signature(plans) -> list[tuple]:
    """What must be equal between the two ensembles: member, plan index, nodes, actions."""
    return [(m, i, tuple(n), a.tobytes()) for m, i, n, a in plans]


def test_distributed_equals_in_process_over_200_queries(up):
    ds, paths, _, client = up
    slsrs = [SLSR.load(p) for p in paths]  # sorted by name, as the aggregator orders them
    names = [name_of(s) for s in slsrs]
    nonempty = 0
    for k, (s, g) in enumerate(pairs(ds, 200, seed=1)):
        res = client.plan(s, g, deadline=10.0, images=False, max_plans=100)
        assert res.answered == names and res.missing == [] and res.failed == {}, k
        want = plan_ensemble(slsrs, s, g, max_plans=100)
        got = [(p.member, p.index, p.plan.nodes, p.plan.actions) for p in res.plans]
        exp = [(c.member, c.index, c.plan.nodes, c.plan.actions) for c in want]
        assert signature(got) == signature(exp), k
        assert [p.score for p in res.plans] == pytest.approx([c.score for c in want]), k
        nonempty += bool(want)
    assert nonempty >= 20  # the comparison is not only over empty selections


def test_float_images_travel_as_the_uint8_images_they_stand_for(up):
    """The client sends the uint8 image a float image in [0, 1] stands for (float16 too,
    a dtype the wire itself does not carry), so the plans are those of the uint8 query."""
    ds, paths, _, client = up
    for s, g in pairs(ds, 4, seed=4):
        want = client.plan(s, g, deadline=10.0, images=False)
        for dtype in (np.float16, np.float32, np.float64):
            got = client.plan(
                (s / 255).astype(dtype), (g / 255).astype(dtype), deadline=10.0, images=False
            )
            assert signature(
                [(p.member, p.index, p.plan.nodes, p.plan.actions) for p in got.plans]
            ) == signature(
                [(p.member, p.index, p.plan.nodes, p.plan.actions) for p in want.plans]
            ), dtype


def test_images_come_decoded_by_their_member(up):
    ds, paths, _, client = up
    slsrs = {name_of(s): s for s in map(SLSR.load, paths)}
    for k, (s, g) in enumerate(pairs(ds, 40, seed=2)):
        kind = ("both", "decoded", "observed")[k % 3]
        res = client.plan(s, g, deadline=10.0, images=kind)
        for sp in res.plans:
            p = sp.plan
            assert (p.images is None) == (kind == "observed")
            assert (p.observations is None) == (kind == "decoded")
            if p.images is not None:
                assert p.images.shape == (len(p.nodes), 32, 32, 3) and p.images.dtype == np.uint8
                ref = slsrs[sp.member].decode(p.latents)
                assert np.abs(p.images.astype(int) - ref.astype(int)).max() <= 1
            if p.observations is not None:  # the member's stored real image of each node
                want = slsrs[sp.member].node_images[list(p.nodes)]
                assert np.array_equal(p.observations, want)


def _raw(**over) -> bytes:
    img = np.zeros((32, 32, 3), np.uint8)
    m = msgpack.unpackb(PlanRequest(img, img).encode())
    m.update(over)
    return msgpack.packb(m, use_bin_type=True)


BAD_INPUT = {
    "malformed-msgpack": (b"\xc1\xc1\xc1", Code.BAD_MESSAGE),
    "protocol-version": (_raw(v=99), Code.BAD_VERSION),
    "wrong-shape": (_raw(start=wire.pack_array(np.zeros((16, 16, 3), np.uint8))), Code.BAD_IMAGE),
    "wrong-dtype": (_raw(goal=wire.pack_array(np.zeros((32, 32, 3), np.int64))), Code.BAD_IMAGE),
    "nan": (_raw(goal=wire.pack_array(np.full((32, 32, 3), np.nan, np.float32))), Code.BAD_IMAGE),
    # over 4 MiB, under the routers' drop limit: refused by whoever gets it
    "over-size": (
        _raw(start=wire.pack_array(np.zeros(wire.MAX_REQUEST_BYTES, np.uint8))),
        Code.TOO_LARGE,
    ),
}


@pytest.mark.parametrize("name", list(BAD_INPUT))
def test_bad_input_gets_an_error_reply_and_everyone_keeps_serving(up, name):
    ds, paths, c, client = up
    payload, code = BAD_INPUT[name]
    good = []

    def valid_queries():  # another client's queries meanwhile must all be answered
        for s, g in pairs(ds, 10, seed=3):
            good.append(client.plan(s, g, deadline=10.0, images=False))

    t = threading.Thread(target=valid_queries)
    t.start()
    with pytest.raises(RemoteError) as e:  # at the aggregator
        client.request(payload, 5.0)
    assert e.value.code == code, str(e.value)
    member = paths[0].stem
    with pytest.raises(RemoteError) as e:  # and straight at a member
        for r in client.session.get(wire.member_plan_key("default", member), payload=payload):
            raise wire.decode_error(r.err.payload.to_bytes())
    assert e.value.code == code and e.value.member == member, str(e.value)
    t.join(60)
    assert len(good) == 10 and all(len(r.answered) == len(paths) for r in good)
    assert all(p.alive() for p in c.procs.values())


def test_unknown_ensemble_gets_an_error_reply(up):
    _, _, c, client = up
    with Client(c.endpoint, ensemble="nope", connect_timeout=UP_S) as other:
        with pytest.raises(RemoteError) as e:
            other.plan(np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32, 3), np.uint8))
    assert e.value.code == Code.UNKNOWN_ENSEMBLE and "nope" in e.value.message
    assert "UNKNOWN_ENSEMBLE" not in c.log("aggregator")  # cheap refusals are not log spam
    assert all(p.alive() for p in c.procs.values())


def test_each_bad_query_is_logged_once(up):
    _, _, c, client = up
    marker = "q-logged-once"
    with pytest.raises(RemoteError) as e:
        client.request(_raw(v=7, query_id=marker), 5.0)
    assert e.value.code == Code.BAD_VERSION
    assert wait_until(lambda: "protocol version 7" in c.log("aggregator"), 10)
    assert c.log("aggregator").count("protocol version 7") == 1


def test_member_stopped_is_not_waited_for_and_started_is_used(up):
    ds, paths, c, client = up
    (s, g), names = pairs(ds, 1, seed=4)[0], [p.stem for p in paths]
    gone = names[2]
    assert c.stop(gone) == 0  # SIGTERM: a clean exit
    c.wait_members(client, set(names) - {gone})
    res = client.plan(s, g, deadline=30.0)
    assert res.answered == [n for n in names if n != gone] and res.missing == []
    assert res.timings_ms["total"] < 15_000  # not waited until the deadline
    c.worker(paths[2])
    c.wait_members(client, set(names))
    assert client.plan(s, g, deadline=10.0).answered == names


def test_bounded_load_run_loses_nothing(up):
    ds, paths, _, client = up
    queries = pairs(ds, LOAD_QUERIES, seed=5)
    t_end = time.monotonic() + LOAD_LIMIT_S
    outcomes: list[str] = []

    def one(q):
        if time.monotonic() > t_end:
            return "skipped"
        try:
            res = client.plan(*q, deadline=5.0, images=False)
            return "plans" if len(res.answered) == len(paths) else "partial"
        except RemoteError as e:
            return e.code

    with ThreadPoolExecutor(8) as pool:
        outcomes = list(pool.map(one, queries))
    assert len(outcomes) == LOAD_QUERIES
    counts = {k: outcomes.count(k) for k in set(outcomes)}
    print(f"load run: {LOAD_QUERIES} queries at concurrency 8: {counts}")
    assert set(counts) <= {"plans", "partial", "skipped", Code.OVERLOADED, Code.DEADLINE}
    assert counts.get("plans", 0) > 0


def test_a_storm_of_sigint_and_sigterm_still_exits_cleanly(up):
    """Signal handlers only set a flag: a second signal inside the first cannot deadlock."""
    ds, paths, c, client = up
    p = c.worker(paths[0], "extra-member")
    c.wait_members(client, {q.stem for q in paths} | {"extra-member"})
    for _ in range(20):
        os.kill(p.pid, signal.SIGINT)
        os.kill(p.pid, signal.SIGTERM)
    assert p.wait(15) == 0
    assert c.stop("extra-member") == 0
    c.wait_members(client, {q.stem for q in paths})


def test_protocol_document_example_runs(up):
    """docs/PROTOCOL.md's client, which uses only msgpack and zenoh, gets plans."""
    import re
    from pathlib import Path

    ds, paths, c, _ = up
    doc = (Path(__file__).resolve().parents[2] / "docs" / "PROTOCOL.md").read_text()
    code = re.findall(r"```python\n(.*?)```", doc, re.S)[-1]
    code = code.replace("tcp/127.0.0.1:7447", c.endpoint)
    start, goal = pairs(ds, 1, seed=6)[0]
    printed: list = []
    exec(code, {"start": start, "goal": goal, "print": lambda *a: printed.append(a)})
    [(kind, code_, members)] = printed
    assert kind == "plan_reply" and code_ is None and set(members) <= {p.stem for p in paths}


def test_one_process_hosts_two_members_and_duplicates_are_refused(up):
    ds, paths, c, client = up
    extra = paths[0].parent.parent / "extra"
    two = [extra / "m00-c5.slsr", extra / "m00-c10.slsr"]  # one mapping module, two roadmaps
    c.start("pair", ["worker", "--slsr", *map(str, two), "--connect", c.endpoint])
    names = {p.stem for p in paths}
    st = c.wait_members(client, names | {"m00-c5", "m00-c10"})
    ids = {i.member: i.mapping_id for i in st.members}
    assert ids["m00-c5"] == ids["m00-c10"] == ids["m00-c20"]
    s, g = pairs(ds, 1, seed=7)[0]
    assert {"m00-c5", "m00-c10"} <= set(client.plan(s, g, deadline=10.0).answered)
    dup = c.start("dup", ["worker", "--slsr", str(two[0]), "--connect", c.endpoint])
    assert dup.wait(60) == 2 and "already serves" in c.log("dup")
    c.procs.pop("dup")
    assert c.stop("pair") == 0
    c.wait_members(client, names)


def test_a_second_aggregator_for_the_ensemble_is_refused(up):
    """Two aggregators of one ensemble would both answer every query; the second refuses
    to start and the first keeps answering."""
    ds, paths, c, client = up
    dup = c.start("agg-dup", ["aggregator", "--ensemble", c.ensemble, "--connect", c.endpoint])
    assert dup.wait(60) == 2
    assert f"another aggregator already serves ensemble {c.ensemble}" in c.log("agg-dup")
    c.procs.pop("agg-dup")
    s, g = pairs(ds, 1, seed=8)[0]
    assert client.plan(s, g, deadline=10.0).answered == [p.stem for p in paths]


def test_two_aggregators_that_pass_the_look_at_once_leave_one_serving(cluster, monkeypatch):
    """Two aggregators started in the same instant both find no token; each holds a claim,
    and the one with the higher session id stops when it sees the other's (the look itself
    is skipped here, so the race is certain)."""
    race_two_aggregators(monkeypatch, [cluster.endpoint], None)


def test_two_aggregator_processes_started_together_leave_one(cluster):
    """The same with real processes: whichever way the race goes (the look or the claims),
    one aggregator keeps serving and the other exits with status 2."""
    argv = ["aggregator", "--ensemble", "race2", "--connect", cluster.endpoint]
    procs = [cluster.start(f"agg-{i}", argv) for i in (0, 1)]
    assert wait_until(lambda: any(not p.alive() for p in procs), 60, interval=0.1)
    time.sleep(1.0)
    gone = [i for i, p in enumerate(procs) if not p.alive()]
    assert len(gone) == 1, [cluster.log(f"agg-{i}") for i in (0, 1)]
    loser = gone[0]
    assert procs[loser].wait(5) == 2
    log = cluster.log(f"agg-{loser}")
    assert "another aggregator" in log and "race2" in log, log
    cluster.procs.pop(f"agg-{loser}")
    with Client(cluster.endpoint, ensemble="race2", connect_timeout=UP_S) as c:
        assert c.status(timeout=5.0).ensemble == "race2"


def test_selected_set_is_published_on_the_result_key(up):
    import zenoh

    ds, paths, c, client = up
    sub = client.session.declare_subscriber(
        wire.result_key("default"), zenoh.handlers.FifoChannel(64)
    )
    s, g = pairs(ds, 1, seed=8)[0]
    got: dict = {}

    def published():  # a query whose selection then shows up on the result key
        res = client.plan(s, g, deadline=10.0)
        for _ in range(50):
            sample = sub.handler.try_recv()
            if sample is None:
                time.sleep(0.02)
                continue
            pub = wire.PlanReply.decode(sample.payload.to_bytes())
            if pub.query_id == res.query_id:
                got.update(res=res, pub=pub)
                return True
        return False

    try:
        assert wait_until(published, 20, interval=0.0), "nothing published on the result key"
    finally:
        sub.undeclare()
    res, seen = got["res"], got["pub"]
    # with nobody subscribed (once the aggregator has seen the subscriber leave), replies
    # are no longer published
    count = lambda: client.status().counters["published"]  # noqa: E731

    def unpublished():
        before = count()
        client.plan(s, g, deadline=10.0)
        return count() == before

    assert wait_until(unpublished, 10, interval=0.05)
    assert seen.answered == res.answered
    assert [(p.member, p.index) for p in seen.plans] == [(p.member, p.index) for p in res.plans]


def test_quorum_not_met_is_an_error(up):
    ds, paths, _, client = up
    s, g = pairs(ds, 1, seed=9)[0]
    with pytest.raises(RemoteError) as e:
        client.plan(s, g, deadline=5.0, min_members=len(paths) + 1)
    assert e.value.code == Code.QUORUM
    assert len(client.plan(s, g, deadline=5.0, min_members=len(paths)).answered) == len(paths)


def test_a_closed_client_and_a_bad_status_timeout_are_named(up):
    from enslsr.client.api import Client
    from enslsr.errors import ConfigError

    ds, _, cluster, _ = up
    s, g = pairs(ds, 1, seed=2)[0]
    c = Client(cluster.endpoint, connect_timeout=30.0)
    with pytest.raises(ConfigError, match="timeout must be in") as err:
        c.status(timeout=-1)
    assert err.value.field == "timeout"
    c.close()
    for call in (lambda: c.plan(s, g), c.status):
        with pytest.raises(ConfigError, match="this Client is closed"):
            call()


@pytest.mark.parametrize(
    "change, code",
    [
        ({"min_members": 99}, Code.QUORUM),
        ({"start": np.zeros((16, 32, 3), np.uint8)}, Code.BAD_IMAGE),
        ({"deadline_ms": "soon"}, Code.BAD_MESSAGE),
    ],
    ids=["quorum", "bad-image", "bad-field"],
)
def test_an_error_reply_names_the_refused_query(up, change, code):
    """The aggregator's error reply echoes the request's query_id (protocol section 4)."""
    ds, _, _, client = up
    s, g = pairs(ds, 1, seed=9)[0]
    m = msgpack.unpackb(wire.PlanRequest(s, g, 5000, query_id="q-refused").encode())
    for k, v in change.items():
        m[k] = wire.pack_array(v) if isinstance(v, np.ndarray) else v
    with pytest.raises(RemoteError) as e:
        client.request(msgpack.packb(m), 5.0)
    assert e.value.code == code and e.value.query_id == "q-refused"


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"quorum": -1}, "quorum"),
        ({"quorum": True}, "quorum"),
        ({"grace": -0.1}, "grace"),
        ({"grace": float("nan")}, "grace"),
        ({"grace": 9.0, "deadline": 2.0}, "grace"),
        ({"deadline": -1.0}, "deadline"),
        ({"deadline": 0.0}, "deadline"),
        ({"deadline": 61.0}, "deadline"),
        ({"deadline": "2"}, "deadline"),
        ({"max_plans": 2.5}, "max_plans"),
        ({"max_plans": 0}, "max_plans"),
        ({"max_plans": 101}, "max_plans"),
        ({"min_members": 3.9}, "min_members"),
        ({"min_members": "3"}, "min_members"),
        ({"min_members": True}, "min_members"),
        ({"grace": "x"}, "grace"),
        ({"grace": None}, "grace"),
        ({"avoid_first": [[0, 2, 2, 1], [1]]}, "avoid_first"),
        ({"avoid_first": "abc"}, "avoid_first"),
    ],
)
def test_a_bad_gather_policy_is_refused_by_the_client_naming_it(up, kw, field):
    from enslsr.errors import ConfigError

    ds, _, _, client = up
    s, g = pairs(ds, 1, seed=2)[0]
    with pytest.raises(ConfigError, match=field) as err:
        client.plan(s, g, **kw)
    assert err.value.field == field
    assert client.plan(s, g, quorum=1, grace=0.0).plans is not None  # still serving
