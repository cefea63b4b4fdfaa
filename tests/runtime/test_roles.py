"""Roles on the wire under ``enslsr deploy up --secure``: each role logs in with its own
password and the router's access control admits it only its part of the protocol.

Every check that something is refused comes after a positive control on an allowed key
of the same kind, seen by the same kind of observer, so "nothing arrived" cannot come
from an observer that sees nothing. Ordering, not waiting, decides that a forbidden
message had its chance: the refused session first makes an allowed round trip through the
router (which handles one session's messages in order), then the observer looks.
"""

from __future__ import annotations

import json
import stat

import msgpack
import pytest
import zenoh

from enslsr import wire
from enslsr.cli import main as cli_main
from enslsr.client.api import Client
from enslsr.deploy.deployment import Deployment
from enslsr.deploy.process import wait_until
from enslsr.deploy.roles import ROLES
from enslsr.errors import Code, TransportError
from enslsr.runtime.transport import zenoh_config
from enslsr.wire import PlanReply, PlanRequest
from tests.runtime.conftest import UP_S, pairs, race_two_aggregators

FORGED = b"forged"


@pytest.fixture(scope="module")
def secure(ensemble, tmp_path_factory):
    """(dataset, member ids, deployment) brought up by ``enslsr deploy up --secure``."""
    ds, folder = ensemble
    state = tmp_path_factory.mktemp("secure")
    argv = ["deploy", "up", "--slsr", str(folder), "--members", "2", "--port", "0"]
    argv += ["--secure", "--state", str(state), "--timeout", "90", "--json"]
    try:
        assert cli_main(argv) == 0
        dep = Deployment.load(state)
        yield ds, dep.member_ids(), dep
    finally:
        if (state / "deploy.json").is_file():
            Deployment.load(state).down()
    assert not (state / "secure").exists()  # down forgets the credentials


def session(dep: Deployment, role: str):
    return zenoh.open(zenoh_config("client", config_file=dep.config(role), lease_ms=None))


def client(dep: Deployment) -> Client:
    return Client(dep.endpoint, config_file=dep.config("client"), connect_timeout=UP_S)


def serve_fake(s, key: str, body: bytes = FORGED):
    """A queryable on ``key`` that answers every query with ``body`` at once."""
    return s.declare_queryable(key, lambda q: q.reply(str(q.key_expr), body))


def answers(s, key: str, payload: bytes | None = None) -> list[bytes]:
    """The payloads of every ok reply to one get on ``key``."""
    replies = s.get(
        key,
        payload=payload,
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=5.0,
    )
    return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]


def eventually(probe, want, timeout: float = 20.0) -> bool:
    """``probe()`` returns ``want`` within ``timeout`` (an allowed declaration of one
    session reaches another's view after a moment)."""
    return wait_until(lambda: probe() == want, timeout, interval=0.05) is not None


def tokens(s, key: str) -> list[str]:
    return [str(r.ok.key_expr) for r in s.liveliness().get(key, timeout=5.0) if r.ok is not None]


def request(ds, seed: int = 0, query_id: str = "") -> bytes:
    s, g = pairs(ds, 1, seed=seed)[0]
    return PlanRequest(s, g, 5000, images=False, query_id=query_id).encode()


def only_real_plan_replies(bodies: list[bytes], members: list[str]) -> bool:
    return bool(bodies) and all(PlanReply.decode(b).answered == members for b in bodies)


def watch_results(s):
    return s.declare_subscriber("enslsr/default/result", zenoh.handlers.FifoChannel(256))


def results_until(sub, query_id: str) -> list[bytes] | None:
    """Every result published up to and including the one of ``query_id`` (None: not
    there yet)."""
    got: list[bytes] = []

    def seen():
        while (sample := sub.handler.try_recv()) is not None:
            got.append(sample.payload.to_bytes())
            m = msgpack.unpackb(got[-1]) if got[-1] != FORGED else {}
            if m.get("query_id") == query_id:
                return True
        return False

    return got if wait_until(seen, 30, interval=0.05) else None


def test_credentials_are_private_random_and_per_role(secure):
    _, members, dep = secure
    folder = dep.secure_dir
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    files = sorted(p.name for p in folder.iterdir())
    assert files == sorted(["users.txt", "router.json5", *(f"{r}.json5" for r in ROLES)])
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.iterdir())
    users = dict(line.split(":", 1) for line in (folder / "users.txt").read_text().split())
    assert sorted(users) == sorted(ROLES) and len(set(users.values())) == len(ROLES)
    assert all(len(pw) >= 24 for pw in users.values())
    for role in ROLES:
        cfg = json.loads((folder / f"{role}.json5").read_text())
        assert cfg["transport"]["auth"]["usrpwd"] == {"user": role, "password": users[role]}
        assert cfg["connect"]["endpoints"] == [dep.endpoint]
    st = dep.status()
    assert st["secure"] and st["client_config"] == dep.config("client")
    assert st["live_members"] == members


def test_a_wrong_password_or_none_gets_no_session(secure, tmp_path):
    ds, members, dep = secure
    with client(dep) as c:  # the positive control: the client role's own password
        assert c.plan(*pairs(ds, 1)[0], deadline=5.0).answered == members
    cfg = json.loads(open(dep.config("client")).read())
    cfg["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(json.dumps(cfg))
    for config_file in (str(wrong), None):
        with pytest.raises(TransportError) as e:
            Client(dep.endpoint, config_file=config_file)
        assert e.value.code == Code.NO_AGGREGATOR
        assert "refused the session" in str(e.value) and "--config" in str(e.value)


def test_a_client_given_only_the_config_file_connects_to_its_router(secure):
    """deploy/README's `Client(config_file=...)`: the file names the deployment's router
    (here on a free port, not the default 7447), and no default endpoint replaces it."""
    ds, members, dep = secure
    assert dep.port != 7447
    with Client(config_file=dep.config("client"), connect_timeout=UP_S) as c:
        assert c.where == dep.endpoint
        assert c.plan(*pairs(ds, 1)[0], deadline=5.0).answered == members


def test_a_client_asks_but_cannot_serve_a_member_the_plan_key_or_publish_results(secure):
    ds, members, dep = secure
    with (
        client(dep) as attacker,
        client(dep) as user,
        session(dep, "aggregator") as agg_view,
        session(dep, "worker") as worker,
    ):
        # positive controls: the client role may ask; a worker's member queryable and
        # token are seen by the aggregator role and by clients
        assert attacker.plan(*pairs(ds, 1)[0], deadline=5.0).answered == members
        probe = serve_fake(worker, "enslsr/probe/member/probe/plan", b"probe")
        probe_token = worker.liveliness().declare_token("enslsr/probe/alive/member/probe")
        assert eventually(lambda: answers(agg_view, "enslsr/probe/member/probe/plan"), [b"probe"])
        assert eventually(
            lambda: tokens(user.session, "enslsr/probe/alive/member/*"),
            ["enslsr/probe/alive/member/probe"],
        )
        results = watch_results(user.session)

        # forbidden: a member (queryable + token), the plan key, a publication on result
        a = attacker.session
        fakes = [serve_fake(a, wire.member_plan_key("default", "evil"))]
        fakes.append(serve_fake(a, wire.plan_key("default")))
        fakes.append(serve_fake(a, "enslsr/*/plan"))
        token = a.liveliness().declare_token(wire.member_token_key("default", "evil"))
        a.put(wire.result_key("default"), FORGED)
        attacker.status()  # a round trip: the router has handled all of the above

        assert answers(agg_view, wire.member_plan_key("default", "evil")) == []
        assert tokens(user.session, wire.member_token_key("default", "evil")) == []
        bodies = answers(user.session, wire.plan_key("default"), request(ds, 1))
        assert only_real_plan_replies(bodies, members), bodies
        assert [i.member for i in user.status().members] == members
        reply = PlanReply.decode(user.request(request(ds, 2, "after-forgery"), 5.0))
        published = results_until(results, "after-forgery")
        assert reply.answered == members and published is not None
        assert FORGED not in published  # it would have come before the real result
        for q in [*fakes, probe]:
            q.undeclare()
        token.undeclare(), probe_token.undeclare()


def test_a_worker_serves_its_member_but_cannot_serve_plan_status_or_publish(secure):
    ds, members, dep = secure
    with (
        session(dep, "worker") as w,
        session(dep, "aggregator") as agg_view,
        client(dep) as user,
    ):
        # positive controls: a member queryable and token in the member space
        probe = serve_fake(w, "enslsr/probe/member/w1/plan", b"probe")
        probe_token = w.liveliness().declare_token("enslsr/probe/alive/member/w1")
        assert eventually(lambda: answers(agg_view, "enslsr/probe/member/w1/plan"), [b"probe"])
        assert eventually(
            lambda: tokens(user.session, "enslsr/probe/alive/member/w1"),
            ["enslsr/probe/alive/member/w1"],
        )
        results = watch_results(user.session)

        # forbidden: plan, status, a wildcard over everything, keys outside the member
        # space, the aggregator's token, a publication on result
        fakes = [
            serve_fake(w, key)
            for key in (
                wire.plan_key("default"),
                wire.status_key("default"),
                "enslsr/**",
                "enslsr/probe/member/w1/plan/more",
                "enslsr/probe/members/w1/plan",
            )
        ]
        token = w.liveliness().declare_token("enslsr/probe/alive/aggregator")
        w.put(wire.result_key("default"), FORGED)
        # a round trip through the router (its own token comes back from it too)
        assert "enslsr/probe/alive/member/w1" in tokens(w, "enslsr/probe/alive/member/*")

        bodies = answers(user.session, wire.plan_key("default"), request(ds, 3))
        assert only_real_plan_replies(bodies, members), bodies
        status = answers(user.session, wire.status_key("default"))
        assert len(status) == 1 and wire.Status.decode(status[0]).ensemble == "default"
        assert tokens(user.session, "enslsr/probe/alive/aggregator") == []
        assert answers(agg_view, "enslsr/probe/member/w1/plan/more") == []
        reply = PlanReply.decode(user.request(request(ds, 4, "after-worker-forgery"), 5.0))
        published = results_until(results, "after-worker-forgery")
        assert reply.answered == members and published is not None
        assert FORGED not in published
        for q in [*fakes, probe]:
            q.undeclare()
        token.undeclare(), probe_token.undeclare()


def test_the_aggregator_serves_plan_but_cannot_serve_a_member(secure):
    ds, members, dep = secure
    with session(dep, "aggregator") as a, client(dep) as user:
        # positive control: the aggregator role may declare a plan queryable
        probe = serve_fake(a, wire.plan_key("probe"), b"probe")
        ask = request(ds, 5)
        assert eventually(lambda: answers(user.session, wire.plan_key("probe"), ask), [b"probe"])
        # forbidden: a queryable on a real member's key (the real aggregator's fan-out
        # would take its reply) and a member token
        fake = serve_fake(a, wire.member_plan_key("default", members[0]))
        token = a.liveliness().declare_token(wire.member_token_key("default", "agg-evil"))
        tokens(a, wire.member_token_pattern("default"))  # a round trip through the router
        bodies = answers(user.session, wire.plan_key("default"), request(ds, 6))
        assert only_real_plan_replies(bodies, members), bodies
        assert [i.member for i in user.status().members] == members
        assert tokens(user.session, wire.member_token_key("default", "agg-evil")) == []
        fake.undeclare(), token.undeclare(), probe.undeclare()


def test_aggregators_started_at_once_see_each_others_claims(secure, monkeypatch):
    """Under access control too, the aggregator role may hold a claim and follow the
    others' (another ensemble than the deployment's, which keeps serving)."""
    ds, members, dep = secure
    race_two_aggregators(
        monkeypatch, [dep.endpoint], dep.config("aggregator"), dep.config("client")
    )
    with client(dep) as c:
        claims = tokens(c.session, "enslsr/default/alive/aggregator-claim/*")
        assert len(claims) == 1, claims  # the deployment's aggregator holds its claim
        assert c.plan(*pairs(ds, 1, seed=4)[0], deadline=5.0).answered == members


def test_a_second_aggregator_sees_the_first_and_refuses(secure, tmp_path):
    """The aggregator role may look up the aggregator token, so a second aggregator of the
    ensemble refuses to start under access control too."""
    from enslsr.deploy.process import spawn

    ds, members, dep = secure
    argv = ["aggregator", "--ensemble", "default", "--connect", dep.endpoint]
    dup = spawn("agg-dup", [*argv, "--config", dep.config("aggregator")], tmp_path / "dup.log")
    try:
        assert dup.wait(60) == 2
        log = (tmp_path / "dup.log").read_text()
        assert "another aggregator already serves ensemble default" in log, log
    finally:
        dup.stop()
    with client(dep) as c:
        assert c.plan(*pairs(ds, 1, seed=3)[0], deadline=5.0).answered == members
