"""The messages of the wire contract and their converters to and from the plan types.

Each message is a dataclass with ``encode`` (to bytes) and ``decode`` (from bytes, fully
checked: anything a remote peer could get wrong raises :class:`WireError` with a code).
Plans travel as maps; :func:`plan_to_map` and :func:`plan_from_map` are the only
converters between a :class:`~enslsr.plan.Plan` and its map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import msgpack
import numpy as np

from enslsr.defaults import DEFAULT_METHOD, METHODS
from enslsr.errors import Code, RemoteError, TransportError, WireError
from enslsr.plan import IMAGE_KINDS, Plan, SelectedPlan, image_kind
from enslsr.wire.codec import (
    check_image,
    decode_map,
    encode_map,
    get,
    get_int,
    get_names,
    get_str,
    pack_array,
    unpack_array,
)
from enslsr.wire.limits import (
    DEFAULT_DEADLINE_MS,
    DEFAULT_MAX_PLANS,
    MAX_ACTION_WIDTH,
    MAX_AVOID,
    MAX_DEADLINE_MS,
    MAX_MIN_MEMBERS,
    MAX_PLANS,
    MAX_QUERY_ID,
    MAX_REQUEST_BYTES,
)


@dataclass
class PlanRequest:
    """Client -> aggregator, and aggregator -> members (with the remaining deadline)."""

    start: np.ndarray
    goal: np.ndarray
    deadline_ms: int = DEFAULT_DEADLINE_MS
    max_plans: int = DEFAULT_MAX_PLANS
    images: str = "both"  # which images members render: one of IMAGE_KINDS
    min_members: int = 1
    method: str = DEFAULT_METHOD
    query_id: str = ""
    # gather policy: 0 waits for every live member (until the deadline); q > 0 answers
    # once q members have answered and ``grace_ms`` more has passed (or all answered)
    quorum: int = 0
    grace_ms: int = 0
    # first actions no selected plan may have (a closed loop's action just executed); the
    # aggregator drops the candidates beginning with one before it selects
    avoid_first: tuple[tuple[float, ...], ...] = ()

    KIND = "plan_request"

    def encode(self) -> bytes:
        """The request's bytes; a request over the limit is refused here (``TOO_LARGE``),
        since the routers drop it without a reply."""
        body = encode_map(
            self.KIND,
            {
                "query_id": self.query_id,
                "start": pack_array(self.start),
                "goal": pack_array(self.goal),
                "deadline_ms": int(self.deadline_ms),
                "max_plans": int(self.max_plans),
                "images": image_kind(self.images),
                "min_members": int(self.min_members),
                "method": self.method,
                "quorum": int(self.quorum),
                "grace_ms": int(self.grace_ms),
                **(
                    {"avoid_first": [[float(x) for x in a] for a in self.avoid_first]}
                    if len(self.avoid_first)
                    else {}
                ),
            },
        )
        if len(body) > MAX_REQUEST_BYTES:
            shapes = f"start {np.shape(self.start)}, goal {np.shape(self.goal)}"
            raise WireError(
                Code.TOO_LARGE,
                f"plan request of {len(body)} bytes ({shapes}) is over the "
                f"{MAX_REQUEST_BYTES}-byte limit",
            )
        return body

    @classmethod
    def decode(cls, payload: bytes) -> PlanRequest:
        m = decode_map(payload, (cls.KIND,), MAX_REQUEST_BYTES)
        method = get(m, "method", str, DEFAULT_METHOD)
        if method not in METHODS:
            raise WireError(Code.BAD_MESSAGE, f"method {method!r} not one of {METHODS}")
        return cls(
            start=check_image(unpack_array(m.get("start"), "start"), "start"),
            goal=check_image(unpack_array(m.get("goal"), "goal"), "goal"),
            deadline_ms=get_int(m, "deadline_ms", 1, MAX_DEADLINE_MS, DEFAULT_DEADLINE_MS),
            max_plans=get_int(m, "max_plans", 1, MAX_PLANS, DEFAULT_MAX_PLANS),
            images=_image_kind(get(m, "images", str, "both")),
            min_members=get_int(m, "min_members", 0, MAX_MIN_MEMBERS, 1),
            method=method,
            query_id=get_str(m, "query_id", MAX_QUERY_ID),
            quorum=get_int(m, "quorum", 0, MAX_MIN_MEMBERS, 0),
            grace_ms=get_int(m, "grace_ms", 0, MAX_DEADLINE_MS, 0),
            avoid_first=_actions(get(m, "avoid_first", list, [])),
        )


def _actions(value: list) -> tuple[tuple[float, ...], ...]:
    """``avoid_first``: at most MAX_AVOID actions of one width (1..MAX_ACTION_WIDTH), each
    a list of finite numbers."""
    if len(value) > MAX_AVOID:
        raise WireError(
            Code.BAD_MESSAGE, f"avoid_first has {len(value)} actions; the limit is {MAX_AVOID}"
        )
    out = []
    for a in value:
        ok = isinstance(a, list) and 1 <= len(a) <= MAX_ACTION_WIDTH
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in a)
        if not ok or not all(math.isfinite(x) for x in a):
            raise WireError(
                Code.BAD_MESSAGE, f"avoid_first action {a!r} is not a list of finite numbers"
            )
        out.append(tuple(float(x) for x in a))
    if len({len(a) for a in out}) > 1:
        raise WireError(Code.BAD_MESSAGE, "avoid_first actions differ in width")
    return tuple(out)


def _image_kind(value: str) -> str:
    if value not in IMAGE_KINDS:
        raise WireError(Code.BAD_MESSAGE, f"images {value!r} not one of {IMAGE_KINDS}")
    return value


@dataclass
class MemberInfo:
    """What a member tells about itself (its info queryable and every reply)."""

    member: str
    ensemble: str
    task: str
    dataset_fingerprint: str
    cmax: int
    mapping_id: str
    image_size: int
    latent_dim: int
    nodes: int
    edges: int
    pid: int = 0
    host: str = ""
    # what the member's actions are: kind (grid, image, vector), width, and for a grid
    # grid/layout, for image actions image_size, reverse (the dataset's action spec)
    action: dict = field(default_factory=dict)

    KIND = "member_info"

    def to_map(self) -> dict:  # flat fields only: a plain copy (asdict's deep copy is slow)
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_map(cls, m: Any) -> MemberInfo:
        if not isinstance(m, dict):
            raise WireError(Code.BAD_MESSAGE, "member info must be a map")
        s, i = (str,), (int,)
        spec = {"member": s, "ensemble": s, "task": s, "dataset_fingerprint": s, "cmax": i}
        spec |= {"mapping_id": s, "image_size": i, "latent_dim": i, "nodes": i, "edges": i}
        vals = {k: get(m, k, t) for k, t in spec.items()}
        action = _action_map(get(m, "action", dict, {}))
        return cls(**vals, pid=get(m, "pid", int, 0), host=get(m, "host", str, ""), action=action)

    def encode(self) -> bytes:
        return encode_map(self.KIND, {"info": self.to_map()})

    @classmethod
    def decode(cls, payload: bytes) -> MemberInfo:
        return cls.from_map(decode_map(payload, (cls.KIND,)).get("info"))


ACTION_FIELDS = {"kind": str, "width": int, "grid": list, "image_size": list}
ACTION_FIELDS |= {"layout": str, "reverse": str}


def _action_map(m: dict) -> dict:
    """A member's action spec: known fields of the right types (unknown ones dropped)."""
    out = {}
    for key, kind in ACTION_FIELDS.items():
        v = get(m, key, kind, None)
        if v is None:
            continue
        if kind is list and (len(v) != 2 or not all(type(x) is int for x in v)):
            raise WireError(Code.BAD_MESSAGE, f"action field {key!r} must be two integers")
        out[key] = list(v) if kind is list else v
    return out


def plan_to_map(p: Plan) -> dict:
    return {
        "nodes": [int(n) for n in p.nodes],
        "latents": pack_array(np.asarray(p.latents, np.float32)),
        "actions": pack_array(np.asarray(p.actions, np.float32)),
        "compositions": [pack_array(np.asarray(c, np.int64)) for c in p.compositions],
        "images": None if p.images is None else pack_array(p.images),
        "observations": None if p.observations is None else pack_array(p.observations),
    }


def plan_from_map(m: Any) -> Plan:
    """A :class:`Plan` from its map, every array checked against the plan's node count."""
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, "a plan must be a map")
    nodes = get(m, "nodes", list)
    if not nodes or not all(isinstance(n, int) and not isinstance(n, bool) for n in nodes):
        raise WireError(Code.BAD_MESSAGE, "plan nodes must be a non-empty list of ints")
    k = len(nodes) - 1
    actions = unpack_array(m.get("actions"), "actions")
    latents = unpack_array(m.get("latents"), "latents")
    comps = tuple(unpack_array(c, "composition") for c in get(m, "compositions", list))
    if actions.ndim != 2 or len(actions) != k or actions.shape[1] < 1:
        raise WireError(Code.BAD_MESSAGE, f"plan actions {actions.shape} do not fit {k + 1} nodes")
    if latents.ndim != 2 or len(latents) != k + 1:
        raise WireError(Code.BAD_MESSAGE, f"plan latents {latents.shape} do not fit {k + 1} nodes")
    if len(comps) != k + 1 or any(c.ndim != 1 or c.dtype.kind not in "iu" for c in comps):
        raise WireError(Code.BAD_MESSAGE, "a plan needs one 1-D integer composition per node")
    if not np.isfinite(actions).all() or not np.isfinite(latents).all():
        raise WireError(Code.BAD_MESSAGE, "plan actions and latents must be finite")
    pictures = []
    for field_ in ("images", "observations"):
        arr = m.get(field_)
        if arr is not None:
            arr = unpack_array(arr, field_)
            if arr.ndim != 4 or len(arr) != k + 1 or arr.dtype != np.uint8:
                raise WireError(Code.BAD_MESSAGE, f"plan {field_} {arr.shape} do not fit the plan")
        pictures.append(arr)
    return Plan(tuple(nodes), latents, actions, comps, *pictures)


@dataclass
class MemberReply:
    """Member -> aggregator: the member's candidate plans for one query."""

    info: MemberInfo
    plans: list[Plan]
    plan_ms: float = 0.0  # inside the planner
    query_id: str = ""
    wait_ms: float = 0.0  # from arrival at the member to the planner taking it up
    plan_cpu_ms: float = 0.0  # the planning thread's CPU time for it (other load aside)

    KIND = "member_reply"

    def encode(self) -> bytes:
        return encode_map(
            self.KIND,
            {
                "query_id": self.query_id,
                "info": self.info.to_map(),
                "plans": [plan_to_map(p) for p in self.plans],
                "plan_ms": float(self.plan_ms),
                "wait_ms": float(self.wait_ms),
                "plan_cpu_ms": float(self.plan_cpu_ms),
            },
        )

    @classmethod
    def decode(cls, payload: bytes) -> MemberReply:
        m = decode_map(payload, (cls.KIND,))
        plans = get(m, "plans", list)
        if len(plans) > MAX_PLANS:
            raise WireError(Code.BAD_MESSAGE, f"{len(plans)} plans; the limit is {MAX_PLANS}")
        return cls(
            MemberInfo.from_map(m.get("info")),
            [plan_from_map(p) for p in plans],
            float(get(m, "plan_ms", (int, float), 0.0)),
            get_str(m, "query_id", MAX_QUERY_ID),
            float(get(m, "wait_ms", (int, float), 0.0)),
            float(get(m, "plan_cpu_ms", (int, float), 0.0)),
        )


@dataclass
class PlanReply:
    """Aggregator -> client (and on the result key): the selected plans and what answered."""

    ensemble: str
    method: str
    plans: list[SelectedPlan]
    answered: list[str]
    missing: list[str] = field(default_factory=list)
    excluded: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)
    query_id: str = ""
    agreement: float | None = None  # in [0, 1]; None from an aggregator that does not say

    KIND = "plan_reply"

    def encode(self) -> bytes:
        plans = [
            {"member": p.member, "index": p.index, "score": p.score, **plan_to_map(p.plan)}
            for p in self.plans
        ]
        names = ("ensemble", "method", "answered", "missing", "excluded", "failed", "timings_ms")
        body = {k: getattr(self, k) for k in (*names, "query_id")}
        agreement = None if self.agreement is None else float(self.agreement)
        return encode_map(self.KIND, {**body, "plans": plans, "agreement": agreement})

    @classmethod
    def decode(cls, payload: bytes) -> PlanReply:
        m = decode_map(payload, (cls.KIND,))
        plans = []
        for p in get(m, "plans", list):
            score = get(p, "score", (int, float), None)
            plans.append(
                SelectedPlan(
                    get(p, "member", str),
                    get(p, "index", int),
                    None if score is None else float(score),
                    plan_from_map(p),
                )
            )
        failed = get(m, "failed", dict, {})
        timings = get(m, "timings_ms", dict, {})
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in failed.items()):
            raise WireError(Code.BAD_MESSAGE, "field 'failed' must map names to strings")
        if not all(isinstance(v, (int, float)) for v in timings.values()):
            raise WireError(Code.BAD_MESSAGE, "field 'timings_ms' must hold numbers")
        agreement = get(m, "agreement", (int, float), None)
        if agreement is not None and not 0.0 <= agreement <= 1.0:  # NaN fails both
            raise WireError(Code.BAD_MESSAGE, f"field 'agreement' = {agreement} outside [0, 1]")
        return cls(
            ensemble=get(m, "ensemble", str),
            method=get(m, "method", str),
            plans=plans,
            answered=get_names(m, "answered"),
            missing=get_names(m, "missing", []),
            excluded=get_names(m, "excluded", []),
            failed=dict(failed),
            timings_ms={k: float(v) for k, v in timings.items()},
            query_id=get_str(m, "query_id", MAX_QUERY_ID),
            agreement=None if agreement is None else float(agreement),
        )


def request_query_id(payload: bytes) -> str:
    """The ``query_id`` a plan request names, for the error reply that refuses it: ``""``
    when the payload is oversized, no msgpack map, or names none (or a bad one)."""
    if len(payload) > MAX_REQUEST_BYTES:
        return ""
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # garbage: the refusal says why, without an id
        return ""
    qid = m.get("query_id") if isinstance(m, dict) else None
    return qid if isinstance(qid, str) and len(qid) <= MAX_QUERY_ID else ""


def error_reply(code: str, message: str, query_id: str = "", member: str = "") -> bytes:
    """An error reply map; services send it with ``query.reply_err`` (members name
    themselves, since an error reply carries no key)."""
    body = {"code": code, "message": message, "query_id": query_id}
    return encode_map("error", {**body, "member": member} if member else body)


def decode_error(payload: bytes) -> RemoteError | TransportError:
    """The error an error reply stands for: a :class:`RemoteError` for a service's error
    map, a :class:`TransportError` (code DEADLINE) for anything else, which is Zenoh's own
    reply when it gave up on the query (its text, e.g. ``Timeout``)."""
    try:
        m = decode_map(payload, ("error",))
        return RemoteError(
            get(m, "code", str),
            get(m, "message", str),
            get(m, "member", str, ""),
            get(m, "query_id", str, ""),
        )
    except WireError:
        text = bytes(payload[:200]).decode("utf-8", "replace")
        return TransportError(Code.DEADLINE, f"the transport ended the query: {text}")


@dataclass
class Status:
    """The aggregator's status reply: its roster, the pinned fingerprint, its counters."""

    ensemble: str
    members: list[MemberInfo]
    counters: dict
    excluded: list[str] = field(default_factory=list)  # live members of other data
    fingerprint: str = ""  # the ensemble's dataset fingerprint ("" while undecided)

    KIND = "status"

    def encode(self) -> bytes:
        return encode_map(
            self.KIND,
            {
                "ensemble": self.ensemble,
                "members": [i.to_map() for i in self.members],
                "counters": self.counters,
                "excluded": self.excluded,
                "fingerprint": self.fingerprint,
            },
        )

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        m = decode_map(payload, (cls.KIND,))
        return cls(
            ensemble=get(m, "ensemble", str),
            members=[MemberInfo.from_map(i) for i in get(m, "members", list)],
            counters=dict(get(m, "counters", dict, {})),
            excluded=get_names(m, "excluded", []),
            fingerprint=get(m, "fingerprint", str, ""),
        )
