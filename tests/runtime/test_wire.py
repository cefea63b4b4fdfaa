"""The wire contract without a network: round trips, every refusal with its code, the
aggregator's pure roster and combine step, and the worker's pure answer function."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from enslsr import wire
from enslsr.aggregator.ensemble import choose, select_plans
from enslsr.aggregator.service import Roster, combine
from enslsr.errors import ALL_CODES, Code, RemoteError, TransportError, WireError
from enslsr.plan import Plan, SelectedPlan
from enslsr.runtime.transport import transport_settings
from enslsr.wire import MemberInfo, MemberReply, PlanReply, PlanRequest, Status

IMG = np.arange(32 * 32 * 3, dtype=np.uint8).reshape(32, 32, 3)


def info(member="m00-c20", fp="fp0", size=32) -> MemberInfo:
    return MemberInfo(member, "default", "stacking", fp, 20, "x-m00-s0", size, 12, 5, 4)


def plan(actions, comps) -> Plan:
    k = len(actions)
    return Plan(
        tuple(range(k + 1)),
        np.zeros((k + 1, 12), np.float32),
        np.asarray(actions, np.float32).reshape(k, 4),
        tuple(np.asarray(c, np.int64) for c in comps),
    )


@pytest.mark.parametrize("dtype", ["uint8", "int32", "int64", "float32", "float64"])
def test_array_round_trip(dtype):
    a = (np.arange(24) % 7).astype(dtype).reshape(2, 3, 4)
    b = wire.unpack_array(msgpack.unpackb(msgpack.packb(wire.pack_array(a))))
    assert b.dtype == a.dtype and np.array_equal(a, b)


def test_request_round_trip():
    req = PlanRequest(IMG, IMG[::-1].copy(), 1500, 7, "observed", 2, "naive", "q1")
    back = PlanRequest.decode(req.encode())
    assert np.array_equal(back.start, IMG) and np.array_equal(back.goal, IMG[::-1])
    assert (back.deadline_ms, back.max_plans, back.images) == (1500, 7, "observed")
    assert (back.min_members, back.method, back.query_id) == (2, "naive", "q1")


def test_reply_round_trip():
    p = plan([[0, 0, 1, 1]], [[1, 2], [3]])
    r = PlanReply(
        "default",
        "ensemble",
        [SelectedPlan("m00-c20", 0, 1.5, p)],
        ["m00-c20"],
        ["m01-c20"],
        [],
        {"m02-c20": "BAD_IMAGE: x"},
        {"total": 1.0},
        "q",
    )
    back = PlanReply.decode(r.encode())
    assert back.missing == ["m01-c20"] and back.failed == r.failed
    [sp] = back.plans
    assert sp.member == "m00-c20" and sp.score == 1.5
    assert np.array_equal(sp.plan.actions, p.actions)
    assert [c.tolist() for c in sp.plan.compositions] == [[1, 2], [3]]
    mr = MemberReply.decode(MemberReply(info(), [p], 2.0, "q", 0.5, 1.25).encode())
    assert mr.info == info() and mr.plans[0].nodes == p.nodes
    assert (mr.plan_ms, mr.wait_ms, mr.plan_cpu_ms) == (2.0, 0.5, 1.25)
    assert back.agreement is None  # optional: absent from an aggregator that does not say
    r.agreement = 0.75
    assert PlanReply.decode(r.encode()).agreement == 0.75


@pytest.mark.parametrize("value", [1.5, -0.1, float("nan"), "high", True])
def test_reply_agreement_outside_0_1_is_refused(value):
    m = msgpack.unpackb(PlanReply("default", "ensemble", [], []).encode())
    m["agreement"] = value
    with pytest.raises(WireError, match="agreement") as e:
        PlanReply.decode(msgpack.packb(m, use_bin_type=True))
    assert e.value.code == Code.BAD_MESSAGE


def _req_map(**over):
    m = msgpack.unpackb(PlanRequest(IMG, IMG).encode())
    m.update(over)
    return msgpack.packb(m, use_bin_type=True)


NAN = np.full((32, 32, 3), np.nan, np.float32)
BAD = {
    "garbage": (b"\xc1\xff not msgpack", Code.BAD_MESSAGE),
    "not-a-map": (msgpack.packb([1, 2]), Code.BAD_MESSAGE),
    "version": (_req_map(v=99), Code.BAD_VERSION),
    "no-version": (msgpack.packb({"kind": "plan_request"}), Code.BAD_VERSION),
    "kind": (_req_map(kind="member_reply"), Code.BAD_MESSAGE),
    "missing-goal": (_req_map(goal=None), Code.BAD_MESSAGE),
    "short-data": (_req_map(start={"dtype": "uint8", "shape": [32, 32, 3], "data": b"x"}), None),
    "gray": (_req_map(start=wire.pack_array(IMG[..., 0])), Code.BAD_IMAGE),
    "int32": (_req_map(start=wire.pack_array(IMG.astype(np.int32))), Code.BAD_IMAGE),
    "nan": (_req_map(goal=wire.pack_array(NAN)), Code.BAD_IMAGE),
    "range": (_req_map(goal=wire.pack_array(np.full((32, 32, 3), 2.0))), Code.BAD_IMAGE),
    "huge-side": (_req_map(goal=wire.pack_array(np.zeros((300, 300, 3), np.uint8))), None),
    "huge-bytes": (b"\x00" * (wire.MAX_REQUEST_BYTES + 1), Code.TOO_LARGE),
    "deadline-nan": (_req_map(deadline_ms=float("nan")), Code.BAD_MESSAGE),
    "deadline-big": (_req_map(deadline_ms=10**9), Code.BAD_MESSAGE),
    "plans-bool": (_req_map(max_plans=True), Code.BAD_MESSAGE),
    "method": (_req_map(method="vote"), Code.BAD_MESSAGE),
    "images-kind": (_req_map(images="thumbnails"), Code.BAD_MESSAGE),
    "images-bool": (_req_map(images=True), Code.BAD_MESSAGE),
}
BAD["short-data"] = (BAD["short-data"][0], Code.BAD_MESSAGE)
BAD["huge-side"] = (BAD["huge-side"][0], Code.TOO_LARGE)


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_requests_have_codes(name):
    payload, code = BAD[name]
    with pytest.raises(WireError) as e:
        PlanRequest.decode(payload)
    assert e.value.code == code, e.value.message


def test_float_images_in_unit_range_are_accepted():
    req = PlanRequest.decode(_req_map(start=wire.pack_array(np.ones((32, 32, 3), np.float32))))
    assert req.start.dtype == np.uint8 and int(req.start.max()) == 255


def test_error_reply_and_transport_errors():
    e = wire.decode_error(wire.error_reply(Code.NO_MEMBERS, "none", "q", "m1"))
    assert isinstance(e, RemoteError)
    assert (e.code, e.message, e.member) == (Code.NO_MEMBERS, "none", "m1")
    for text in (b"Timeout", b"\xc1"):  # not a service's error map: the transport's own
        t = wire.decode_error(text)
        assert isinstance(t, TransportError) and t.code == Code.DEADLINE


def test_keys_and_names():
    assert wire.member_plan_key("e", "m1") == "enslsr/e/member/m1/plan"
    assert wire.key_chunk(wire.member_plan_key("e", "m1"), 3) == "m1"
    assert wire.key_chunk(wire.member_token_key("e", "m1"), 4) == "m1"
    for bad in ("", "a/b", "*", "a b", "x" * 65):
        with pytest.raises(WireError) as e:
            wire.plan_key(bad)
        assert e.value.code == Code.BAD_MESSAGE and repr(bad) in e.value.message


def test_transport_settings_never_scout():
    for mode in ("router", "client"):
        s = transport_settings(mode, connect=["tcp/127.0.0.1:1"])
        assert s["scouting/multicast/enabled"] is False and s["listen/endpoints"] == []
        assert s["transport/shared_memory/enabled"] is False


def test_roster_excludes_other_data():
    r = Roster()
    for m in ("a", "b", "c"):
        r.join(m)
    r.set_info(info("a", "fp0"))
    r.set_info(info("b", "fp1"))
    assert r.split() == (["a", "c"], ["b"])  # c's info not known yet: still asked
    r.leave("a")  # decided again by who is live: never stuck on a member that left
    assert r.live() == ["b", "c"] and r.fingerprint == "fp1"
    assert Roster("fp1").split() == ([], [])


def test_combine_names_the_missing_and_matches_select_plans():
    p1, p2 = plan([[0, 0, 1, 1]], [[1], [2]]), plan([[0, 0, 2, 2]], [[1], [3]])
    replies = {m: MemberReply(info(m), ps) for m, ps in {"a": [p1, p2], "b": [p1]}.items()}
    req = PlanRequest(IMG, IMG)
    out = combine(req, "default", ["a", "b", "c"], replies, {}, [])
    want = select_plans(["a", "b"], [[p1, p2], [p1]])
    assert [(p.member, p.index) for p in out.plans] == [(c.member, c.index) for c in want]
    assert out.answered == ["a", "b"] and out.missing == ["c"]
    assert out.agreement == choose(["a", "b"], [[p1, p2], [p1]]).agreement == 1.0
    with pytest.raises(RemoteError) as e:
        combine(req, "default", [], {}, {}, [])
    assert e.value.code == Code.NO_MEMBERS
    with pytest.raises(RemoteError) as e:
        combine(PlanRequest(IMG, IMG, min_members=3), "default", ["a", "b", "c"], replies, {}, [])
    assert e.value.code == Code.QUORUM and "c" in e.value.message
    with pytest.raises(RemoteError) as e:
        combine(req, "default", ["a"], {}, {}, [])
    assert e.value.code == Code.DEADLINE


def test_avoid_first_travels_and_the_aggregator_selects_among_the_rest():
    p1, p2 = plan([[0, 0, 1, 1]], [[1], [2]]), plan([[0, 0, 2, 2]], [[1], [3]])
    replies = {m: MemberReply(info(m), ps) for m, ps in {"a": [p1, p2], "b": [p1]}.items()}
    req = PlanRequest.decode(PlanRequest(IMG, IMG, avoid_first=((0, 0, 1, 1),)).encode())
    assert req.avoid_first == ((0.0, 0.0, 1.0, 1.0),)
    assert PlanRequest.decode(PlanRequest(IMG, IMG).encode()).avoid_first == ()
    out = combine(req, "default", ["a", "b"], replies, {}, [])
    assert [(p.member, p.index) for p in out.plans] == [("a", 1)]  # a's own index of p2
    wide = PlanRequest(IMG, IMG, avoid_first=((0, 0, 1),))  # the members' actions have 4
    with pytest.raises(RemoteError, match="3 values") as e:
        combine(wide, "default", ["a", "b"], replies, {}, [])
    assert e.value.code == Code.BAD_MESSAGE


@pytest.mark.parametrize(
    "bad",
    [
        [[0, 0, 1, float("nan")]],
        [[0, 0, 1, True]],
        [[0, 0], [0, 0, 1]],
        [[]],
        [[0, 0, 1, 1]] * 17,
        ["0011"],
        5,
    ],
)
def test_bad_avoid_first_is_refused_by_name(bad):
    m = msgpack.unpackb(PlanRequest(IMG, IMG).encode())
    m["avoid_first"] = bad
    with pytest.raises(WireError, match="avoid_first") as e:
        PlanRequest.decode(msgpack.packb(m))
    assert e.value.code == Code.BAD_MESSAGE


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

DECODERS = {
    "plan_request": PlanRequest,
    "member_reply": MemberReply,
    "plan_reply": PlanReply,
    "status": Status,
}


def decoded_or_refused(cls, data: bytes) -> None:
    """Either a message that encodes back to one that decodes equal, or a WireError with a
    known code and a message; never anything else."""
    try:
        msg = cls.decode(data)
    except WireError as e:
        assert e.code in ALL_CODES and e.message, (e.code, e.message)
        return
    again = cls.decode(msg.encode())
    assert again.encode() == msg.encode()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_any_bytes_decode_to_a_message_or_a_coded_wire_error(data):
    """Garbage never escapes as anything but WireError (so no service loop can die of it)."""
    for cls in DECODERS.values():
        decoded_or_refused(cls, data)


FIELDS = st.sampled_from(
    "start goal deadline_ms max_plans images min_members method query_id info plans plan_ms "
    "plan_cpu_ms wait_ms avoid_first quorum grace_ms "
    "member index score nodes latents actions compositions ensemble answered missing "
    "excluded failed timings_ms members counters dtype shape data dataset_fingerprint "
    "fingerprint agreement".split()
)
MAPS = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=8)
    | st.just(wire.pack_array(IMG)),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(FIELDS | st.text(max_size=4), inner, max_size=6)
    ),
    max_leaves=12,
)


@settings(max_examples=600, deadline=None)
@given(MAPS, st.sampled_from(sorted(DECODERS)))
def test_well_formed_msgpack_of_any_shape_is_decoded_or_refused_with_a_code(body, kind):
    m = {"v": wire.PROTOCOL_VERSION, "kind": kind}
    m |= body if isinstance(body, dict) else {"x": body}
    decoded_or_refused(DECODERS[kind], msgpack.packb(m, use_bin_type=True))


def test_the_gather_policy_round_trips_and_bad_values_are_refused():
    img = np.zeros((8, 8, 3), np.uint8)
    req = PlanRequest(img, img, quorum=3, grace_ms=40)
    back = PlanRequest.decode(req.encode())
    assert (back.quorum, back.grace_ms) == (3, 40)
    assert (PlanRequest.decode(PlanRequest(img, img).encode()).quorum, back.deadline_ms) == (
        0,
        req.deadline_ms,
    )
    for field, bad in (("quorum", -1), ("grace_ms", 10**9), ("quorum", 1.5)):
        m = msgpack.unpackb(req.encode())
        m[field] = bad
        with pytest.raises(WireError) as err:
            PlanRequest.decode(msgpack.packb(m))
        assert err.value.code == Code.BAD_MESSAGE and field in err.value.message


def test_member_info_carries_the_action_spec_and_plans_of_any_width():
    from dataclasses import replace

    spec = {"kind": "image", "width": 6, "image_size": [256, 192]}
    i = replace(info(), task="tshirt", action=spec)
    p = Plan(
        (0, 1, 2),
        np.zeros((3, 12), np.float32),
        np.arange(12, dtype=np.float32).reshape(2, 6) / 7,
        tuple(np.asarray([k], np.int64) for k in range(3)),
    )
    back = MemberReply.decode(MemberReply(i, [p], query_id="q").encode())
    assert back.info.action == spec and back.info.task == "tshirt"
    assert back.plans[0].actions.shape == (2, 6)
    assert back.plans[0].actions.tobytes() == p.actions.tobytes()
    m = i.to_map() | {"action": {"kind": "grid", "width": 4, "grid": [3, "x"]}}
    with pytest.raises(WireError) as e:
        MemberInfo.from_map(m)
    assert e.value.code == Code.BAD_MESSAGE and "grid" in str(e.value)
    # unknown fields of a newer member are dropped, not refused
    m = i.to_map() | {"action": {"kind": "vector", "width": 3, "future": 1}}
    assert MemberInfo.from_map(m).action == {"kind": "vector", "width": 3}
