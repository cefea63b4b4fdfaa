"""Trust in what reaches the aggregator, with real processes on loopback (no access
control, so anyone may try): the ensemble's fingerprint is decided by the live members,
so a member built on other data, present before, during and after an aggregator restart,
never excludes the real ones; replies on a wildcard key or from a member without a
liveliness token are dropped, counted and logged once each."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
import zenoh

from enslsr import wire
from enslsr.client.api import Client
from enslsr.deploy.process import wait_until
from enslsr.errors import RemoteError, TransportError
from enslsr.wire import MemberReply
from tests.runtime.conftest import UP_S, Cluster, foreign_slsr, pairs
from tests.runtime.test_wire import info, plan

REAL = 3


@pytest.fixture(scope="module")
def alien(tmp_path_factory) -> Path:
    """One foreign S-LSR for the module's tests (they only read it)."""
    return foreign_slsr(tmp_path_factory.mktemp("foreign"))


@pytest.fixture(scope="module")
def mixed(ensemble, alien, tmp_path_factory):
    """(dataset, real member ids, cluster, client): three real members and "foreign",
    built on other data, all started before the aggregator (which has no pinned
    fingerprint)."""
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))[:REAL]
    c = Cluster(tmp_path_factory.mktemp("logs"))
    try:
        c.worker(alien, "foreign")  # the foreign member first: first-come would pick it
        for p in paths:
            c.worker(p)
        c.aggregator()
        with Client(c.endpoint, connect_timeout=UP_S) as client:
            c.wait_members(client, {p.stem for p in paths} | {"foreign"})
            c.paths = {p.stem: p for p in paths}
            yield ds, [p.stem for p in paths], c, client
    finally:
        c.close()


def first_answer(client, s, g):
    """The first plan reply the (re)started aggregator gives."""
    box = []

    def answered():
        try:
            box.append(client.plan(s, g, deadline=5.0, method="naive"))
            return True
        except (RemoteError, TransportError):
            return False

    assert wait_until(answered, 60, interval=0.1), "the aggregator never answered"
    return box[0]


@pytest.mark.parametrize("round_", range(5))
def test_a_foreign_member_never_excludes_the_real_ones_across_restarts(mixed, round_):
    ds, real, c, client = mixed
    fp = ds.fingerprint
    c.stop("aggregator", signal.SIGKILL if round_ % 2 else signal.SIGTERM)
    c.aggregator()
    s, g = pairs(ds, 1, seed=40 + round_)[0]
    reply = first_answer(client, s, g)  # the very first answer, not a settled one
    assert reply.answered == real and reply.excluded == ["foreign"], reply
    assert all(p.member != "foreign" for p in reply.plans)
    st = client.status()
    assert st.fingerprint == fp and st.excluded == ["foreign"]
    assert sorted(i.member for i in st.members) == sorted([*real, "foreign"])


def test_after_the_foreign_member_leaves_the_real_ones_still_answer(mixed, tmp_path):
    ds, real, c, client = mixed
    c.stop("foreign")
    c.wait_members(client, set(real))
    s, g = pairs(ds, 1, seed=50)[0]
    reply = client.plan(s, g)
    assert reply.answered == real and reply.excluded == []
    assert client.status().fingerprint == ds.fingerprint


def test_alone_the_foreign_member_decides_and_the_real_ones_take_over(ensemble, alien, tmp_path):
    """The fingerprint follows who is live: a foreign member alone decides it, the real
    members joining outvote it, and it is never stuck on a member that left."""
    ds, folder = ensemble
    paths = sorted(folder.glob("*.slsr"))[:2]
    c = Cluster(tmp_path / "logs")
    try:
        c.aggregator()
        c.worker(alien, "foreign")
        with Client(c.endpoint, connect_timeout=UP_S) as client:
            st = c.wait_members(client, {"foreign"})
            foreign_fp = st.members[0].dataset_fingerprint
            assert st.fingerprint == foreign_fp != ds.fingerprint
            for p in paths:
                c.worker(p)
            c.wait_members(client, {"foreign", *(p.stem for p in paths)})
            st = client.status()
            assert st.fingerprint == ds.fingerprint and st.excluded == ["foreign"]
            reply = client.plan(*pairs(ds, 1, seed=51)[0])
            assert reply.answered == [p.stem for p in paths] and reply.excluded == ["foreign"]
    finally:
        c.close()


def forged_reply(member: str) -> bytes:
    """A well-formed member reply with one plan, as a forger would send it."""
    return MemberReply(info(member), [plan([[0, 0, 1, 1]], [[1], [2]])], 1.0).encode()


def test_replies_on_a_wildcard_key_or_without_a_token_are_dropped(mixed):
    ds, real, c, client = mixed
    s = client.session
    sent: dict[str, int] = {"*": 0, "ghost": 0}

    def forger(member: str, key: str):
        def on_query(q):
            q.reply(key, forged_reply(real[0] if member == "*" else member))
            sent[member] += 1

        return on_query

    wildcard = wire.member_plan_fanout("default")  # enslsr/default/member/*/plan
    ghost = wire.member_plan_key("default", "ghost")  # a member that holds no token
    before = client.status().counters["dropped_replies"]
    queryables = [
        s.declare_queryable(wildcard, forger("*", wildcard)),
        s.declare_queryable(ghost, forger("ghost", ghost)),
    ]
    try:
        # the positive control: the forgers do get the aggregator's fan-out and answer.
        # A new queryable reaches the router a moment after its declaration, and a forged
        # reply counts only when it lands while the aggregator still gathers (one sent
        # after the real members had all answered is never read): at most 40 queries
        # until each forger has answered 4 and each has had a reply read.
        def logged() -> tuple[int, int]:
            lines = c.log("aggregator").splitlines()
            return (
                sum(f"reply on {wildcard} dropped: not a member's plan key" in x for x in lines),
                sum(f"reply on {ghost} dropped: member ghost holds no" in x for x in lines),
            )

        # every forged reply that reached the aggregator while it gathered is counted and
        # logged once
        def consistent():
            n = client.status().counters["dropped_replies"] - before
            w, g = logged()
            return n == w + g and 1 <= w <= sent["*"] and 1 <= g <= sent["ghost"]

        replies = []
        answered = lambda: sent["*"] >= 4 and sent["ghost"] >= 4  # noqa: E731
        for k in range(40):
            replies.append(client.plan(*pairs(ds, 1, seed=60 + k)[0], method="naive"))
            if answered() and wait_until(consistent, 0.5):
                break
        assert answered(), sent
        for r in replies:
            assert r.answered == real and r.missing == [] and r.failed == {}, r
            assert {p.member for p in r.plans} <= set(real)
        assert wait_until(consistent, 10), (logged(), sent)
    finally:
        for q in queryables:
            q.undeclare()


def test_overloaded_members_are_counted_and_logged(mixed):
    """Bursts of fan-outs against a member with room for one waiting query: its OVERLOADED
    answers are counted by the aggregator and logged (rate-limited) by both."""
    ds, real, c, client = mixed
    name = real[0]
    live = {i.member for i in client.status().members}
    c.stop(name)
    c.wait_members(client, live - {name})
    c.worker(c.paths[name], name, "--queue-size", "1")
    c.wait_members(client, live)
    s, g = pairs(ds, 1, seed=70)[0]

    def burst() -> int:
        sessions = []
        for _ in range(8):  # the aggregator takes up eight queries at once
            sessions.append(
                client.session.get(
                    wire.plan_key("default"),
                    payload=wire.PlanRequest(s, g, 5000, max_plans=100).encode(),
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    timeout=7.0,
                )
            )
        for replies in sessions:
            list(replies)
        return client.status().counters["member_overloaded"]

    assert wait_until(lambda: burst() > 0, 60, interval=0.0), "no member was overloaded"
    agg = lambda: "members answered OVERLOADED" in c.log("aggregator")  # noqa: E731
    member = lambda: "queue full, answered OVERLOADED" in c.log(name)  # noqa: E731
    assert wait_until(lambda: agg() and member(), 10)
    log = Path(c.procs[name].log)
    c.stop(name)
    assert "answered OVERLOADED)" in log.read_text()  # the total, in the stop line
    c.worker(c.paths[name], name)
    c.wait_members(client, live)
