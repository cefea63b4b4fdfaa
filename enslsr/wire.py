"""The wire contract of the Zenoh runtime: keys, messages, arrays, error codes and limits.

Every process (worker, aggregator, client, launcher) builds its key expressions and its
messages here and nowhere else; ``docs/PROTOCOL.md`` is the same contract in prose for
clients in other languages. Messages are msgpack maps carrying the protocol version ``v``
and a ``kind``; arrays travel as ``{dtype, shape, data}`` with little-endian raw bytes.
Decoding validates everything a remote peer could get wrong and raises :class:`WireError`
with a code, so each service can answer bad input with an error reply and keep serving.

Nothing here imports Zenoh at module level: encode, decode and validation are pure and are
tested without a session. Only :func:`zenoh_config` imports it, when called.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, fields
from typing import Any

import msgpack
import numpy as np

from enslsr.errors import EnslsrError

PROTOCOL_VERSION = 1
DEFAULT_ENSEMBLE = "default"
ROOT = "enslsr"

# Limits (documented in docs/PROTOCOL.md).
MAX_IMAGE_SIDE = 256  # pixels, each side of a start or goal image
MAX_REQUEST_BYTES = 4 * 1024 * 1024  # a plan request (two images plus options)
MAX_REPLY_BYTES = 64 * 1024 * 1024  # a member's or the aggregator's reply
MAX_PLANS = 100  # candidate plans per member and query
DEFAULT_MAX_PLANS = 20
DEFAULT_DEADLINE_MS = 2000
MAX_DEADLINE_MS = 60_000
MAX_NDIM = 8
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
DTYPES = ("uint8", "int32", "int64", "float32", "float64")
METHODS = ("ensemble", "naive")


class Code:
    """Error codes of error replies (``code`` field); clients switch on these strings."""

    BAD_MESSAGE = "BAD_MESSAGE"  # not msgpack, not a map, a field missing or of a wrong type
    BAD_VERSION = "BAD_VERSION"  # protocol version other than PROTOCOL_VERSION
    BAD_IMAGE = "BAD_IMAGE"  # wrong shape, dtype, size, or non-finite / out-of-range values
    TOO_LARGE = "TOO_LARGE"  # payload over its byte limit
    UNKNOWN_ENSEMBLE = "UNKNOWN_ENSEMBLE"  # no aggregator serves the ensemble named in the key
    NO_MEMBERS = "NO_MEMBERS"  # no live member of a matching dataset
    QUORUM = "QUORUM"  # fewer members answered than the request's min_members
    DEADLINE = "DEADLINE"  # the deadline passed before any member answered
    OVERLOADED = "OVERLOADED"  # the service's bounded queue is full; retry later
    INTERNAL = "INTERNAL"  # a bug or an unexpected failure inside the service
    NO_AGGREGATOR = "NO_AGGREGATOR"  # client side: nothing answered on the plan key


ALL_CODES = tuple(v for k, v in vars(Code).items() if k.isupper())


class WireError(EnslsrError, ValueError):
    """A message broke the contract; ``code`` is one of :class:`Code`."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


class RemoteError(WireError):
    """An error reply from a service (or the client's own no-aggregator / timeout finding)."""

    member: str = ""

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"


# ---------------------------------------------------------------------------- key expressions


def check_name(name: str, what: str = "name") -> str:
    """Ensemble and member names are single key chunks: letters, digits, ``_.-``."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise WireError(Code.BAD_MESSAGE, f"{what} {name!r} must match {NAME_RE.pattern}")
    return name


def plan_key(ensemble: str) -> str:
    """The aggregator's queryable: clients send plan requests here."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/plan"


PLAN_KEY_ANY = f"{ROOT}/*/plan"


def status_key(ensemble: str) -> str:
    """The aggregator's status queryable (live members, counters)."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/status"


def result_key(ensemble: str) -> str:
    """Where the aggregator publishes every selected plan set."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/result"


def member_plan_key(ensemble: str, member: str) -> str:
    """One member's queryable for candidate plans."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/member/{check_name(member, 'member')}/plan"


def member_plan_fanout(ensemble: str) -> str:
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/member/*/plan"


def member_info_key(ensemble: str, member: str) -> str:
    """One member's queryable for its :class:`MemberInfo`."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/member/{check_name(member, 'member')}/info"


def member_token_key(ensemble: str, member: str) -> str:
    """The liveliness token a member holds while it serves."""
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/alive/member/{check_name(member, 'member')}"


def member_token_pattern(ensemble: str) -> str:
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/alive/member/*"


def aggregator_token_key(ensemble: str) -> str:
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}/alive/aggregator"


def key_chunk(key: str, index: int) -> str:
    """Chunk ``index`` of a key expression (``enslsr/ENS/...`` -> index 1 is ENS)."""
    parts = str(key).split("/")
    return parts[index] if len(parts) > index else ""


# ---------------------------------------------------------------------------- arrays


_LITTLE = {np.dtype(n).newbyteorder("<"): n for n in DTYPES}


def pack_array(a: np.ndarray) -> dict:
    """``{dtype, shape, data}`` with C-order little-endian bytes."""
    a = np.asarray(a)
    name = _LITTLE.get(a.dtype)  # a dict lookup: dtype.name is slow, and replies hold many arrays
    if name is not None:
        data = a.tobytes()  # C order, already little-endian
    else:
        name = a.dtype.name
        if name not in DTYPES:
            raise WireError(Code.BAD_MESSAGE, f"dtype {name} cannot travel; use one of {DTYPES}")
        data = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes()
    return {"dtype": name, "shape": list(a.shape), "data": data}


def unpack_array(m: Any, what: str = "array") -> np.ndarray:
    """The array of a ``{dtype, shape, data}`` map, checked for a consistent byte length."""
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, f"{what} must be a map {{dtype, shape, data}}")
    dtype, shape, data = m.get("dtype"), m.get("shape"), m.get("data")
    if dtype not in DTYPES:
        raise WireError(Code.BAD_MESSAGE, f"{what}: dtype {dtype!r} not one of {DTYPES}")
    ok_shape = isinstance(shape, list) and len(shape) <= MAX_NDIM
    if not ok_shape or not all(isinstance(s, int) and 0 <= s < 2**31 for s in shape):
        raise WireError(Code.BAD_MESSAGE, f"{what}: shape {shape!r} is not a list of sizes")
    if not isinstance(data, bytes):
        raise WireError(Code.BAD_MESSAGE, f"{what}: data must be binary")
    dt = np.dtype(dtype).newbyteorder("<")
    if len(data) != math.prod(shape) * dt.itemsize:
        raise WireError(
            Code.BAD_MESSAGE, f"{what}: {len(data)} bytes do not fit shape {shape} of {dtype}"
        )
    return np.frombuffer(data, dtype=dt).astype(dtype).reshape(shape)  # a writable copy


def check_image(a: np.ndarray, what: str, side: int | None = None) -> np.ndarray:
    """An RGB image (H, W, 3) as uint8; float images must be finite and in [0, 1].

    ``side`` (the members' image size) is checked where it is known.
    """
    if a.ndim != 3 or a.shape[2] != 3:
        raise WireError(Code.BAD_IMAGE, f"{what} must have shape (H, W, 3), got {a.shape}")
    h, w = a.shape[:2]
    if h > MAX_IMAGE_SIDE or w > MAX_IMAGE_SIDE:
        raise WireError(
            Code.TOO_LARGE, f"{what} is {h}x{w}; the limit is {MAX_IMAGE_SIDE} per side"
        )
    if side is not None and (h, w) != (side, side):
        raise WireError(Code.BAD_IMAGE, f"{what} must be {side}x{side} RGB, got {h}x{w}")
    if a.dtype == np.uint8:
        return a
    if a.dtype.kind != "f":
        raise WireError(Code.BAD_IMAGE, f"{what} must be uint8 (or float in [0, 1]), got {a.dtype}")
    if not np.isfinite(a).all():
        raise WireError(Code.BAD_IMAGE, f"{what} holds NaN or infinite values")
    if a.size and (a.min() < 0.0 or a.max() > 1.0):
        raise WireError(Code.BAD_IMAGE, f"{what}: float values must lie in [0, 1]")
    return (a.astype(np.float64) * 255.0 + 0.5).astype(np.uint8)


# ---------------------------------------------------------------------------- framing


def encode_map(kind: str, body: dict) -> bytes:
    return msgpack.packb({"v": PROTOCOL_VERSION, "kind": kind, **body}, use_bin_type=True)


def decode_map(payload: bytes, kinds: tuple[str, ...], limit: int = MAX_REPLY_BYTES) -> dict:
    """The checked map of one message whose ``kind`` is one of ``kinds``."""
    if len(payload) > limit:
        raise WireError(Code.TOO_LARGE, f"message of {len(payload)} bytes; the limit is {limit}")
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types on garbage
        raise WireError(Code.BAD_MESSAGE, f"not a msgpack message ({type(e).__name__})") from e
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, "a message must be a msgpack map")
    if m.get("v") != PROTOCOL_VERSION:
        raise WireError(
            Code.BAD_VERSION,
            f"protocol version {m.get('v')!r}; this side speaks {PROTOCOL_VERSION}",
        )
    if m.get("kind") not in kinds:
        raise WireError(Code.BAD_MESSAGE, f"kind {m.get('kind')!r}; expected one of {kinds}")
    return m


def _get(m: dict, key: str, types: type | tuple, default: Any = ...) -> Any:
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, f"expected a map holding {key!r}, got {type(m).__name__}")
    if key not in m or m[key] is None:
        if default is ...:
            raise WireError(Code.BAD_MESSAGE, f"field {key!r} is missing")
        return default
    v = m[key]
    if isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must be {types}, got a bool")
    if not isinstance(v, types):
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must be {types}, got {type(v).__name__}")
    return v


def _names(v: list) -> list[str]:
    if not all(isinstance(x, str) for x in v):
        raise WireError(Code.BAD_MESSAGE, "member lists must hold strings")
    return list(v)


def _int_in(m: dict, key: str, lo: int, hi: int, default: int) -> int:
    v = _get(m, key, (int, float), default)
    if isinstance(v, float) and not math.isfinite(v):
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must be finite, got {v}")
    if not lo <= v <= hi:
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} = {v} outside [{lo}, {hi}]")
    return int(v)


# ---------------------------------------------------------------------------- messages


@dataclass
class PlanRequest:
    """Client -> aggregator, and aggregator -> members (with the remaining deadline)."""

    start: np.ndarray
    goal: np.ndarray
    deadline_ms: int = DEFAULT_DEADLINE_MS
    max_plans: int = DEFAULT_MAX_PLANS
    with_images: bool = True
    min_members: int = 1
    method: str = "ensemble"
    query_id: str = ""

    KIND = "plan_request"

    def encode(self) -> bytes:
        return encode_map(
            self.KIND,
            {
                "query_id": self.query_id,
                "start": pack_array(self.start),
                "goal": pack_array(self.goal),
                "deadline_ms": int(self.deadline_ms),
                "max_plans": int(self.max_plans),
                "decode": bool(self.with_images),
                "min_members": int(self.min_members),
                "method": self.method,
            },
        )

    @classmethod
    def decode(cls, payload: bytes) -> PlanRequest:
        m = decode_map(payload, (cls.KIND,), MAX_REQUEST_BYTES)
        method = _get(m, "method", str, "ensemble")
        if method not in METHODS:
            raise WireError(Code.BAD_MESSAGE, f"method {method!r} not one of {METHODS}")
        return cls(
            start=check_image(unpack_array(m.get("start"), "start"), "start"),
            goal=check_image(unpack_array(m.get("goal"), "goal"), "goal"),
            deadline_ms=_int_in(m, "deadline_ms", 1, MAX_DEADLINE_MS, DEFAULT_DEADLINE_MS),
            max_plans=_int_in(m, "max_plans", 1, MAX_PLANS, DEFAULT_MAX_PLANS),
            with_images=_get(m, "decode", bool, True),
            min_members=_int_in(m, "min_members", 0, 10_000, 1),
            method=method,
            query_id=_get(m, "query_id", str, "")[:128],
        )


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
        vals = {k: _get(m, k, t) for k, t in spec.items()}
        return cls(**vals, pid=_get(m, "pid", int, 0), host=_get(m, "host", str, ""))

    def encode(self) -> bytes:
        return encode_map(self.KIND, {"info": self.to_map()})

    @classmethod
    def decode(cls, payload: bytes) -> MemberInfo:
        return cls.from_map(decode_map(payload, (cls.KIND,)).get("info"))


@dataclass(frozen=True)
class WirePlan:
    """One plan as it travels: duck-types :class:`worker.planner.Plan` for the selection."""

    nodes: tuple[int, ...]
    latents: np.ndarray  # (k + 1, d) float32
    actions: np.ndarray  # (k, 4) float32
    compositions: tuple[np.ndarray, ...]  # k + 1 int64 arrays of training observation ids
    images: np.ndarray | None = None  # (k + 1, S, S, 3) uint8 when decoded

    def to_map(self) -> dict:
        return {
            "nodes": [int(n) for n in self.nodes],
            "latents": pack_array(np.asarray(self.latents, np.float32)),
            "actions": pack_array(np.asarray(self.actions, np.float32)),
            "compositions": [pack_array(np.asarray(c, np.int64)) for c in self.compositions],
            "images": None if self.images is None else pack_array(self.images),
        }

    @classmethod
    def from_map(cls, m: Any) -> WirePlan:
        if not isinstance(m, dict):
            raise WireError(Code.BAD_MESSAGE, "a plan must be a map")
        nodes = _get(m, "nodes", list)
        if not all(isinstance(n, int) for n in nodes) or not nodes:
            raise WireError(Code.BAD_MESSAGE, "plan nodes must be a non-empty list of ints")
        k = len(nodes) - 1
        actions = unpack_array(m.get("actions"), "actions")
        latents = unpack_array(m.get("latents"), "latents")
        comps = tuple(unpack_array(c, "composition") for c in _get(m, "compositions", list))
        if actions.shape != (k, 4) or latents.ndim != 2 or len(latents) != k + 1:
            raise WireError(Code.BAD_MESSAGE, f"plan arrays do not fit its {k + 1} nodes")
        if len(comps) != k + 1 or any(c.ndim != 1 for c in comps):
            raise WireError(Code.BAD_MESSAGE, "a plan needs one 1-D composition per node")
        if not np.isfinite(actions).all() or not np.isfinite(latents).all():
            raise WireError(Code.BAD_MESSAGE, "plan actions and latents must be finite")
        images = m.get("images")
        images = None if images is None else unpack_array(images, "images")
        return cls(tuple(nodes), latents, actions, comps, images)


@dataclass
class MemberReply:
    """Member -> aggregator: the member's candidate plans for one query."""

    info: MemberInfo
    plans: list[WirePlan]
    plan_ms: float = 0.0  # inside the planner
    query_id: str = ""
    wait_ms: float = 0.0  # from arrival at the member to the planner taking it up

    KIND = "member_reply"

    def encode(self) -> bytes:
        return encode_map(
            self.KIND,
            {
                "query_id": self.query_id,
                "info": self.info.to_map(),
                "plans": [p.to_map() for p in self.plans],
                "plan_ms": float(self.plan_ms),
                "wait_ms": float(self.wait_ms),
            },
        )

    @classmethod
    def decode(cls, payload: bytes) -> MemberReply:
        m = decode_map(payload, (cls.KIND,))
        plans = [WirePlan.from_map(p) for p in _get(m, "plans", list)]
        return cls(
            MemberInfo.from_map(m.get("info")),
            plans,
            float(_get(m, "plan_ms", (int, float), 0.0)),
            _get(m, "query_id", str, ""),
            float(_get(m, "wait_ms", (int, float), 0.0)),
        )


@dataclass
class SelectedPlan:
    """One plan of the output set P*: who proposed it, its index there and its score."""

    member: str
    index: int
    score: float | None
    plan: WirePlan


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

    KIND = "plan_reply"

    def encode(self) -> bytes:
        plans = [
            {"member": p.member, "index": p.index, "score": p.score, **p.plan.to_map()}
            for p in self.plans
        ]
        names = ("ensemble", "method", "answered", "missing", "excluded", "failed", "timings_ms")
        body = {k: getattr(self, k) for k in (*names, "query_id")}
        return encode_map(self.KIND, {**body, "plans": plans})

    @classmethod
    def decode(cls, payload: bytes) -> PlanReply:
        m = decode_map(payload, (cls.KIND,))
        plans = []
        for p in _get(m, "plans", list):
            score = p.get("score") if isinstance(p, dict) else None
            plans.append(
                SelectedPlan(
                    _get(p, "member", str),
                    _get(p, "index", int),
                    None if score is None else float(score),
                    WirePlan.from_map(p),
                )
            )
        return cls(
            ensemble=_get(m, "ensemble", str),
            method=_get(m, "method", str),
            plans=plans,
            answered=_names(_get(m, "answered", list)),
            missing=_names(_get(m, "missing", list, [])),
            excluded=_names(_get(m, "excluded", list, [])),
            failed={k: str(v) for k, v in _get(m, "failed", dict, {}).items()},
            timings_ms=dict(_get(m, "timings_ms", dict, {})),
            query_id=_get(m, "query_id", str, ""),
        )


def error_reply(code: str, message: str, query_id: str = "", member: str = "") -> bytes:
    """An error reply map; services send it with ``query.reply_err`` (members name
    themselves, since an error reply carries no key)."""
    body = {"code": code, "message": message, "query_id": query_id}
    return encode_map("error", {**body, "member": member} if member else body)


def decode_error(payload: bytes) -> RemoteError:
    """The :class:`RemoteError` of an error reply (``member`` set when a member sent it);
    Zenoh's own errors (plain text) become DEADLINE or INTERNAL so a caller always gets a
    code."""
    try:
        m = decode_map(payload, ("error",))
        err = RemoteError(_get(m, "code", str), _get(m, "message", str))
        err.member = _get(m, "member", str, "")
    except WireError:
        text = payload[:200].decode("utf-8", "replace")
        code = Code.DEADLINE if "imeout" in text else Code.INTERNAL
        err = RemoteError(code, f"transport error: {text}")
        err.member = ""
    return err


def encode_status(ensemble: str, members: list[MemberInfo], counters: dict) -> bytes:
    return encode_map(
        "status",
        {"ensemble": ensemble, "members": [i.to_map() for i in members], "counters": counters},
    )


def decode_status(payload: bytes) -> dict:
    m = decode_map(payload, ("status",))
    return {
        "ensemble": _get(m, "ensemble", str),
        "members": [MemberInfo.from_map(i) for i in _get(m, "members", list)],
        "counters": dict(_get(m, "counters", dict, {})),
    }


# ---------------------------------------------------------------------------- transport


def transport_settings(
    mode: str,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    lease_ms: int | None = None,
) -> dict[str, Any]:
    """The Zenoh config keys every process of the project sets (multicast scouting off,
    explicit endpoints), as a plain dict so it is testable without Zenoh."""
    if mode not in ("router", "client", "peer"):
        raise WireError(Code.BAD_MESSAGE, f"zenoh mode {mode!r} not router, client or peer")
    s: dict[str, Any] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
    }
    if mode == "client":
        s["connect/timeout_ms"] = 3000  # fail within seconds, not never, when no router
    if lease_ms is not None:
        s["transport/link/tx/lease"] = int(lease_ms)
    # Queries and replies promoted to shared memory can be dropped when the receiver stalls
    # (zenoh#2628, ZENOH-NOTES): a hung member must cost its own answer only.
    s["transport/shared_memory/transport_optimization/messages"] = ["put"]
    return s


def zenoh_config(
    mode: str,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: str | None = None,
    lease_ms: int | None = None,
):
    """A ``zenoh.Config``: from ``config_file`` (JSON5, e.g. deploy/*.json5 with TLS and
    access control) when given, then our settings on top; multicast scouting is always off."""
    import zenoh

    cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    settings = transport_settings(mode, connect=connect, listen=listen, lease_ms=lease_ms)
    if config_file:  # the file's endpoints win unless given on the command line
        settings = {k: v for k, v in settings.items() if not (k.endswith("/endpoints") and not v)}
    for key, value in settings.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def open_session(config, what: str, code: str | None = None):
    """``zenoh.open`` with Zenoh's failure (no router, port taken, bad TLS files) turned into
    one line naming what could not start: a RemoteError with ``code`` for clients, else a
    plain project error for the services' command lines."""
    import zenoh

    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        why = str(e).split(" at /")[0]  # drop Zenoh's source location
        if code is None:
            raise EnslsrError(f"{what}: {why}") from e
        raise RemoteError(code, f"{what} ({why})") from e


class StopSignal:
    """Set by SIGINT/SIGTERM (or by :meth:`set`); the services' main loops poll it.

    The handler only assigns a bool: a handler that took a lock (``threading.Event.set``)
    can deadlock when a second signal lands while the first handler holds that lock.
    """

    def __init__(self) -> None:
        self._set = False

    def install(self) -> StopSignal:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)
        return self

    def _handler(self, *_: object) -> None:
        self._set = True

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, poll_s: float = 0.1) -> None:
        """Block until set (checked every ``poll_s`` seconds)."""
        import time

        while not self._set:
            time.sleep(poll_s)
